//! The one IPC helper of the rig: every process opens its iceoryx2 node ([`Domain`]) and every
//! topic's writer ([`Writer`]) and reader ([`Reader`]) through this module, so every service is
//! created with exactly its [`TopicSpec`]'s QoS and under the rig domain's own iceoryx2
//! configuration ([`rig_core::iceoryx2_config`]).
//!
//! # Design
//! - *Threading.* Nodes and ports are `ipc_threadsafe` (as `rig_can::vbus`): a [`Writer`] or
//!   [`Reader`] is `Send` and may move to a thread (the supervisor), at the cost of an
//!   uncontended mutex per operation (tens of ns, see `benches/ipc_hop.rs`).
//! - *Waking.* A subscriber cannot be waited on, so each topic is paired with an iceoryx2 event
//!   service of the *same name* (iceoryx2 keys services by name and messaging pattern). The
//!   writer notifies after every send; a reader sleeps in `ppoll` on its listener's file
//!   descriptor (nanosecond timeout, unlike the WaitSet which rounds up to whole ms) and
//!   drains the listener when it woke readable, before it re-checks, so it never spins (a
//!   notification left pending only makes the next sleep return once). [`wait_any`] waits on
//!   several readers and any other file descriptors (a CAN socket) at once.
//! - *Sequence numbers.* [`Writer::publish`] stamps `stamp.seq` with the writer's own running
//!   number (0, 1, 2, ...). A reader tracks the last number per publisher (iceoryx2's
//!   publisher id), so [`Reader::lost`] is exact also on topics with several writers and
//!   across writer restarts (a restarted writer is a new publisher).
//! - *Deadlines.* A reader measures the writer's silence against the CLOCK_MONOTONIC time of
//!   the last receipt ([`Reader::silent_for`], with [`TopicSpec::deadline_ns`]). The event
//!   service's own iceoryx2 deadline is not set: its notifier then fails (and logs) every late
//!   notification, which in lock-step runs is the normal case.
//! - *Lock-step.* [`LockstepRunner`] and [`LockstepClient`] over [`STEP_REQUEST`] and
//!   [`STEP_DONE`], event-woken on both sides. On one CPU the runner yields once after each
//!   request, so the woken participant runs at once and its answer finds the runner runnable
//!   (two context switches a phase, not three).

mod domain;
mod error;
mod lockstep;
mod reader;
mod wait;
mod writer;

use iceoryx2::prelude::*;

#[cfg(doc)]
use crate::topics::{STEP_DONE, STEP_REQUEST, TopicSpec};

pub use crate::stamp::Stamped;
pub use domain::{Domain, NodeInfo};
pub use error::IpcError;
pub use lockstep::{LockstepClient, LockstepRunner, LockstepWatch, Participant, step_done_service};
pub use reader::Reader;
pub use wait::{FdWaitable, MAX_WAITABLES, ReadySet, Waitable, wait_any};
pub use writer::Writer;

/// The iceoryx2 service type used for every node and port of the rig.
pub type Ipc = ipc_threadsafe::Service;
