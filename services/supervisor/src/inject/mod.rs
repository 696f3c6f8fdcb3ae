//! Fault injection (docs/safety.md, "Fault injection"): the scenario's `[[faults]]` during
//! `rig up`, and `rig inject` on a running rig.
//!
//! | kind | how | lock-step | real time |
//! |---|---|---|---|
//! | drop, corrupt, delay, silence, bus-off | the virtual bus's bus-wide fault block ([`BusFaults`](rig_can::vbus::BusFaults)) with the fault's window on the senders' clocks | exact: windows on simulated time, draws seeded | windows on CLOCK_MONOTONIC from the rig's start |
//! | babble | frames from the injector's own bus endpoint | `rate_hz × step` frames (accumulated) between two steps, stamped with the step's time | a [`Babbler`](rig_can::vbus::Babbler) thread for the window |
//! | kill / pause | SIGKILL / SIGSTOP … SIGCONT to the service's pid | at the first step at or after `from_s`; a paused service does not answer its phase: the supervisor names it hung | at the first poll at or after `from_s` |
//! | hang | ptrace of the service's main thread only ([`Traced`]): `PTRACE_SEIZE`, `PTRACE_INTERRUPT`, the ptrace-stop consumed at once with `waitpid(__WALL)`, `PTRACE_DETACH` at `until_s` (and in [`Injector::stop`] and on drop); its other threads (heartbeat, signal handling) run on | as pause: the service does not answer its phase, the supervisor names it hung (its heartbeat still beats) | at the first poll at or after `from_s` |
//! | error-frame | one SocketCAN error frame from the injector's own bus endpoint at `from_s` (`CAN_ERR_BUSOFF`, or `CAN_ERR_CRTL` with RX and TX passive), the matching end frame at `until_s` (`CAN_ERR_RESTARTED`, or `CAN_ERR_CRTL` with `CAN_ERR_CRTL_ACTIVE`) | sent before the step at or after the edge, stamped with the step's time | stamped on CLOCK_MONOTONIC when sent |
//! | stall | SIGSTOP of the plant for the window: the loop wakes up late, skips, and reports it | refused (lock-step runs are immune by design) | as pause |
//! | topic-value | a rogue writer on the topic: the newest valid message with `field = value` | `rate_hz × step` messages between two steps | per poll, `rate_hz × elapsed` messages |
//!
//! Every action is logged (tracing `warn`) with the fault's name.
//!
//! # Faults that could never take effect
//! [`Injector::new`] refuses, before the rig starts, a fault whose window starts at or after
//! the end of the run (`from_s >= duration`: the run stops before its first instant) and a
//! kill, pause, hang or stall of a service that does not run (the recorder without
//! `rig up --record`, `rig-emu` with `--hardware`), which would otherwise stop the run
//! mid-way on "no running process" ([`refuse_ineffective`], with the [`RunInfo`] that
//! `rig up` passes: its duration and its services).
//!
//! # `rig inject`
//! * Options are checked first, with the loader's rules ([`FaultInjection::issues`](rig_config::faults::FaultInjection::issues)), and
//!   every problem is named by option, as a sentence (`--node is not used by --kind drop`,
//!   `--kind pause needs --service`, `--for -1 is out of range: …`); exit code 2. The
//!   numeric options take negative numbers, so that it is this check that answers them.
//! * Real time only: its windows are on CLOCK_MONOTONIC, and a lock-step rig's frames and
//!   steps carry simulated time, so no fault of it would ever take effect there. A rig runs
//!   in lock-step when the lock-step request log ([`rig_contract::STEP_REQUEST`]) has a
//!   writer: its supervisor, the [`rig_contract::ipc::LockstepRunner`], is the one writer
//!   there is in lock-step, and a real-time rig has none (the recorder of a recorded run
//!   reads the topic in both modes). [`runs_lockstep`] looks through a reader it drops at
//!   once (on a real-time rig without a recorder the topic is created and removed again in
//!   that call). A lock-step rig is refused, with the fault as a `[[faults]]` entry to put in
//!   the scenario instead.
//! * While the fault is on, it looks every 50 ms whether the rig still runs (its supervisor's
//!   node, or without a supervisor any node but its own, in `Domain::list_nodes_in`). When
//!   the rig stops (`rig down`, a killed service, the run's end), it ends the fault, closes
//!   its bus endpoints, ports and node, and, as nothing of the domain runs any more, removes
//!   what the supervisor's own cleanup had to leave because `rig inject` was still there
//!   (iceoryx2's `…_global_mgmt` file in /dev/shm, the domain's root directory); it says so,
//!   and exits 0 if the fault had started, 1 if not.
//!
//! # Error frames
//! On SocketCAN (and a socketcand server's SocketCAN) error frames come from the kernel's CAN
//! driver, which reports its controller's state to every socket; a user cannot send one, so
//! an `error-frame` fault on such a bus is refused, naming the bus. On the virtual bus the
//! injector's endpoint sends them like any frame: every endpoint (the sensors' detector, the
//! recorder) receives them in the bus's one order, so a lock-step run with them is exact.
//! They are not a [`BusFaults`](rig_can::vbus::BusFaults) configuration, so they do not take part in the bus faults'
//! one-at-a-time rule: an error-frame window may overlap any bus fault, except a drop,
//! corrupt or delay of every id or of id 0, which would act on the error frames (id 0) as on
//! any frame on the bus (the loader refuses that overlap, and error-frame windows that
//! overlap each other: the controller is in one state at a time). A fault that is still
//! active when the run or `rig inject` stops gets its end frame then.
//!
//! # Hang
//! Only the thread whose tid is the pid (the main thread, which runs the service's loop) is
//! traced; the heartbeat thread and ctrlc's signal thread run on, so the service looks alive
//! from outside while its loop makes no progress. The tracer is a thread: every ptrace call
//! of one hang comes from the thread that calls [`Injector::at`] (the supervisor's loop, or
//! `rig inject`'s). While traced, a process-directed signal (SIGTERM from a shutdown) goes to
//! a thread that is not stopped, which sets the service's stop flag; after the detach the
//! main loop sees it and the service stops as usual; a signal the stop took from the main
//! thread itself is given back at the detach. In `rig up` the supervisor is the tracer and
//! the services' parent: `std::process::Child::try_wait` (a `waitpid` on the pid) would take
//! an unconsumed ptrace-stop for an exit, so the stop is consumed right after the interrupt
//! (an exit found instead is left for the parent's reaping); `rig inject` traces a process
//! that is not its child, which needs CAP_SYS_PTRACE or a Yama `ptrace_scope` that allows it
//! (an EPERM names the service, the pid and the cause), and it must stay alive for the window
//! (on Ctrl-C it detaches and ends the fault). If the tracer dies, the kernel detaches and
//! the thread runs again.

mod bus;
mod checks;
mod cli;
mod ptrace;
mod schedule;
#[cfg(test)]
mod tests;
mod topic;

pub use bus::{bus_config, error_frames};
pub use checks::{RunInfo, refuse_ineffective, refuse_unsupported};
pub use cli::{InjectArgs, inject, option_of, runs_lockstep};
pub use ptrace::Traced;
pub use schedule::Injector;

use crate::SupervisorError;

/// Why an injection failed. Every variant names the fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InjectError {
    /// The fault cannot be applied to this rig.
    #[error("fault {fault:?} (kind {kind}): {reason}")]
    Unsupported {
        /// The fault's name.
        fault: String,
        /// Its kind.
        kind: &'static str,
        /// Why not.
        reason: String,
    },
    /// The virtual bus refused the fault or an endpoint.
    #[error("fault {fault:?}: virtual bus {bus}: {reason}")]
    Bus {
        /// The fault's name.
        fault: String,
        /// The bus.
        bus: String,
        /// The cause.
        reason: String,
    },
    /// The service to signal is not running.
    #[error("fault {fault:?}: service {service} has no running process on this rig")]
    NoProcess {
        /// The fault's name.
        fault: String,
        /// The service.
        service: String,
    },
    /// ptrace refused or failed (the `hang` fault).
    #[error("fault {fault:?}: cannot hang service {service} (pid {pid}): {reason}")]
    Trace {
        /// The fault's name.
        fault: String,
        /// The service.
        service: String,
        /// Its pid.
        pid: i32,
        /// The call that failed and why.
        reason: String,
    },
    /// The fault could never take effect in this run (its window starts after the run's
    /// end, or its service does not run).
    #[error("fault {fault:?} (kind {kind}) would never take effect: {reason}")]
    NeverTakesEffect {
        /// The fault's name.
        fault: String,
        /// Its kind.
        kind: &'static str,
        /// Why not.
        reason: String,
    },
    /// Publishing on a topic failed.
    #[error("fault {fault:?}: topic {topic}: {reason}")]
    Topic {
        /// The fault's name.
        fault: String,
        /// The topic.
        topic: &'static str,
        /// The cause.
        reason: String,
    },
}

impl From<InjectError> for SupervisorError {
    fn from(e: InjectError) -> Self {
        SupervisorError::Setup {
            what: "fault injection".into(),
            reason: e.to_string(),
        }
    }
}
