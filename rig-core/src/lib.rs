//! The rig's ground floor, below the hardware layer and the services:
//!
//! * [`clock`]: where timestamps come from ([`Clock`]: CLOCK_MONOTONIC or a [`SimClock`]) and
//!   the periodic [`Ticker`] on a clock, with its skip-and-count missed-tick policy;
//! * [`time`]: the nanosecond time type [`Nanos`] and the one conversion from seconds;
//! * [`domain`]: domain naming and the iceoryx2 configuration every process of a domain
//!   shares, with its own error type;
//! * [`error`]: [`Cause`], an underlying error kept as a value in the rig's error enums;
//! * [`service`]: the ids of the rig's processes ([`ServiceId`]);
//! * [`phase`]: the one table of lock-step phases ([`PHASES`]), which service computes when;
//! * [`cycle`]: the one wiring, a service's work in one cycle ([`Cycle`]), driven by its
//!   process and by the in-process rig.
//!
//! It depends on rig-config (for the naming rules) and iceoryx2 only; every other crate of the
//! rig may depend on it.

pub mod clock;
pub mod cycle;
pub mod domain;
pub mod error;
pub mod phase;
pub mod service;
pub mod time;

pub use clock::{Clock, MonotonicClock, SimClock, Tick, Ticker, monotonic_ns, sleep_until_ns};
pub use cycle::Cycle;
pub use domain::{
    DomainError, SHM_DIR, check_domain, domain_prefix, domain_root, iceoryx2_config, shm_files,
};
pub use error::{Cause, cause};
pub use phase::{PHASES, Phase, phase_of};
pub use service::ServiceId;
pub use time::{Nanos, ns_to_secs, secs_to_ns};

/// Numbers in messages: rig-config's rule ([`rig_config::fmt_num`]), for every layer.
pub use rig_config::fmt_num;
