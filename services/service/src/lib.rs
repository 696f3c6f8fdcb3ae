//! The shared process shell of the rig's services (`rig-emu`, `sensors`, `motor-driver`,
//! `plant`, `modulator`): what every service binary does around its step function, written
//! once.
//!
//! * [`CommonArgs`]: the command line every service (and `rig up`) takes: `--domain`,
//!   `--scenario`, `--config`, `--clock`, `--hardware`; [`CommonArgs::resolve`] turns it into
//!   the run's [`Resolved`] scenario, configuration and clock mode.
//! * [`Shell`]: tracing, SIGINT/SIGTERM (ctrlc with its `termination` feature) as a
//!   [`StopFlag`], the service's iceoryx2 node ([`Domain`]), the bus ([`Shell::open_bus`]) on
//!   the run's clock (a [`SimClock`] in lock-step runs), and the [`ServiceStatus`] heartbeat
//!   (10 Hz, from a thread of its own, with the counters in [`LiveStats`]).
//! * [`Shell::run_lockstep`]: the lock-step client loop (see [`LockstepEvent`]).
//! * [`main`]: a service binary's whole `main`.
//!
//! # Lock-step protocol, as the services run it
//! The supervisor publishes one [`rig_contract::StepRequest`] per (step, phase). A service
//! sets its simulated clock to the request's `t_ns` *first* (so the virtual bus stamps its
//! frames with simulated time), runs its phase ([`LockstepEvent::Step`]) and answers with
//! `StepDone`. A request with `last = true` is the run's *finish* step: the service does not
//! step; it drives its part of the safe state ([`LockstepEvent::Finish`]), answers and exits.
//! So a run of N steps publishes exactly N of every per-step message, as the in-process
//! runner does.

mod args;
mod error;
mod heartbeat;
mod helpers;
mod lockstep;
mod process;
mod shell;

#[cfg(doc)]
use rig_contract::ServiceStatus;
#[cfg(doc)]
use rig_contract::ipc::Domain;
#[cfg(doc)]
use rig_core::SimClock;

pub use args::{
    ClockArg, CommonArgs, DEFAULT_VIRTUAL_BUS, ModulationArgs, PolicyArg, Resolved, SchemeArg,
    ServiceCli, force_virtual,
};
pub use error::ServiceError;
pub use heartbeat::{HEARTBEAT_PERIOD, LiveStats};
pub use helpers::{describe_bus, drain_bus, publish_drained, read_inputs, secs, send_frame, timed};
pub use lockstep::LockstepEvent;
pub use process::{StopFlag, init_tracing, init_tracing_with_default, main};
pub use shell::Shell;
