//! Fault injection (docs/safety.md, "Fault injection"): the scenario's `[[faults]]` during
//! `rig up`, and `rig inject` on a running rig.
//!
//! | kind | how | lock-step | real time |
//! |---|---|---|---|
//! | drop, corrupt, delay, silence, bus-off | the virtual bus's bus-wide fault block ([`BusFaults`]) with the fault's window on the senders' clocks | exact: windows on simulated time, draws seeded | windows on CLOCK_MONOTONIC from the rig's start |
//! | babble | frames from the injector's own bus endpoint | `rate_hz × step` frames (accumulated) between two steps, stamped with the step's time | a [`Babbler`] thread for the window |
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
//! * Options are checked first, with the loader's rules ([`FaultInjection::issues`]), and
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
//! They are not a [`BusFaults`] configuration, so they do not take part in the bus faults'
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

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rig_can::vbus::{BabbleConfig, Babbler, BusFaults, FaultConfig, VbusOptions, VirtualBus};
use rig_can::{CanBus, CanFrame, FrameKind};
use rig_config::faults::{
    FaultErrorClass, FaultInjection, FaultIssue, FaultKind, FaultNode, FaultProblem, FaultTopic,
    MAX_STANDARD_ID, check_faults,
};
use rig_config::{BusSection, Checker, RigConfig};
use rig_contract::ipc::{Domain, Reader, Writer};
use rig_contract::{IMPEDANCE, ImpedanceCommand, SENSOR_SAMPLE, SensorSample, ServiceId};
use rig_core::{SimClock, secs_to_ns};

use crate::{DomainArg, SupervisorError};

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

/// Where a fault is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Pending,
    Active,
    Done,
}

struct Entry {
    fault: FaultInjection,
    seed: u64,
    phase: Phase,
    /// Fractional frames/messages owed (babble, topic-value).
    owed: f64,
    babbler: Option<Babbler>,
    /// The pid signalled by pause/stall (to SIGCONT it).
    stopped: Option<i32>,
    /// The main thread stopped by a hang (to detach it).
    traced: Option<Traced>,
    /// error-frame: the onset frame was sent, the end frame is owed.
    error_owed: bool,
}

/// Applies a list of faults to a rig, driven by the run's time ([`Injector::at`]).
pub struct Injector {
    entries: Vec<Entry>,
    lockstep: bool,
    /// Origin of the windows on the senders' clocks: 0 (simulated time) in lock-step,
    /// CLOCK_MONOTONIC at the start in real time.
    origin_ns: u64,
    domain: String,
    bus_name: String,
    queue_frames: u64,
    bus_faults: Option<BusFaults>,
    /// The bus fault configured now (index into `entries`).
    bus_current: Option<usize>,
    /// The injector's own bus endpoint (babble in lock-step, error frames).
    endpoint: Option<VirtualBus>,
    /// Its clock in lock-step (set to each step's time); real time: CLOCK_MONOTONIC.
    sim_clock: Option<SimClock>,
    samples: Option<(Reader<SensorSample>, Writer<SensorSample>, SensorSample)>,
    impedance: Option<(
        Reader<ImpedanceCommand>,
        Writer<ImpedanceCommand>,
        ImpedanceCommand,
    )>,
    last_t_ns: Option<u64>,
    /// What was done: (fault name, action) for the report and tests.
    pub log: Vec<(String, String)>,
}

impl std::fmt::Debug for Injector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Injector")
            .field("faults", &self.entries.len())
            .field("lockstep", &self.lockstep)
            .finish_non_exhaustive()
    }
}

/// The bus-wide fault configuration of a bus fault, its window on the senders' clocks.
pub fn bus_config(f: &FaultInjection, seed: u64, origin_ns: u64) -> FaultConfig {
    let mut c = FaultConfig {
        seed,
        ..FaultConfig::none()
    };
    match f.kind {
        FaultKind::Drop => {
            c.drop_probability = f.probability.unwrap_or(1.0);
            c.target_ids = f.ids.clone();
        }
        FaultKind::Corrupt => {
            c.corrupt_probability = f.probability.unwrap_or(1.0);
            c.corrupt_bits = f.bits.unwrap_or(1);
            c.target_ids = f.ids.clone();
        }
        FaultKind::Delay => {
            c.delay = Duration::from_nanos(secs_to_ns(f.delay_s.unwrap_or(0.0)));
            c.target_ids = f.ids.clone();
        }
        FaultKind::Silence | FaultKind::BusOff => {
            c.silenced_ids = f.node.map(|n| n.ids().to_vec()).unwrap_or_default();
        }
        _ => {}
    }
    c.with_window(
        origin_ns.saturating_add(secs_to_ns(f.from_s)),
        origin_ns.saturating_add(secs_to_ns(f.until_s)),
    )
}

/// The frame a babble fault sends: `frame_id` (default: the node's heartbeat id), a
/// standard frame up to 0x7FF, an extended one above (`None`: above 0x1FFFFFFF).
fn babble_frame(f: &FaultInjection) -> Option<CanFrame> {
    let id = f
        .frame_id
        .or_else(|| f.node.map(|n| 0x700 + u32::from(n.node_id())))
        .unwrap_or(MAX_STANDARD_ID);
    CanFrame::from_raw_parts(id, id > MAX_STANDARD_ID, FrameKind::Data, 8, [0xFF; 8], 0)
}

/// The onset and end frames of an `error-frame` fault, as SocketCAN reports the state.
pub fn error_frames(class: FaultErrorClass) -> (CanFrame, CanFrame) {
    use rig_can::error_class as e;
    let crtl = |d1: u8| CanFrame::error_frame(e::CRTL, [0, d1, 0, 0, 0, 0, 0, 0]);
    match class {
        FaultErrorClass::BusOff => (
            CanFrame::error_frame(e::BUSOFF, [0; 8]),
            CanFrame::error_frame(e::RESTARTED, [0; 8]),
        ),
        FaultErrorClass::ErrorPassive => (
            crtl(e::CRTL_RX_PASSIVE | e::CRTL_TX_PASSIVE),
            crtl(e::CRTL_ACTIVE),
        ),
    }
}

fn error_class_of(f: &CanFrame) -> u32 {
    match f.kind() {
        FrameKind::Error(class) => class,
        _ => 0,
    }
}

/// A service's main thread held in a ptrace-stop by this thread (the `hang` fault). Only the
/// thread whose tid is the pid is traced; the process's other threads run on. Detached by
/// [`Traced::detach`] or on drop (and by the kernel if the tracer dies).
#[derive(Debug)]
pub struct Traced {
    /// The pid (= the main thread's tid).
    pub pid: i32,
    /// A signal the stop took from the thread (a signal-delivery-stop), given back at the
    /// detach; 0: none.
    signal: i32,
    /// The `waitpid` status of the stop that was consumed.
    status: i32,
    /// This process is also the tracee's parent (`rig up`): an exit is left to the parent's
    /// own reaping instead of being consumed here.
    parent: bool,
    detached: bool,
}

/// A numeric field of /proc/<pid>/status (`PPid`, `TracerPid`).
fn proc_status_field(pid: i32, field: &str) -> Option<i32> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))
        .and_then(|v| v.trim().parse().ok())
}

/// Whether `pid` is a live process (not gone, not a zombie waiting for its parent).
fn alive(pid: i32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    let state = stat
        .rfind(')')
        .and_then(|i| stat[i + 1..].trim_start().chars().next());
    !matches!(state, None | Some('Z' | 'X'))
}

/// What allows tracing here (for an EPERM).
fn ptrace_policy() -> String {
    match std::fs::read_to_string("/proc/sys/kernel/yama/ptrace_scope") {
        Ok(v) => format!(
            "kernel.yama.ptrace_scope = {} (0: any process of the same user, 1: only descendants, 2: only with CAP_SYS_PTRACE, 3: none)",
            v.trim()
        ),
        Err(_) => "no Yama LSM: a process of the same user, or CAP_SYS_PTRACE".into(),
    }
}

fn ptrace_error(call: &str, pid: i32, e: &std::io::Error) -> String {
    match e.raw_os_error() {
        Some(libc::EPERM) => match proc_status_field(pid, "TracerPid") {
            Some(tracer) if tracer != 0 => {
                format!("{call}: {e}: it is already traced by pid {tracer}")
            }
            _ => format!(
                "{call}: {e}: this process may not trace it: tracing needs CAP_SYS_PTRACE (root) or a ptrace policy that allows it ({}); `rig up` traces its own children, `rig inject` traces a process that is not its child",
                ptrace_policy()
            ),
        },
        Some(libc::ESRCH) => {
            format!("{call}: {e}: no such process (or not stopped for this tracer)")
        }
        _ => format!("{call}: {e}"),
    }
}

impl Traced {
    /// Stops the main thread of `pid`: `PTRACE_SEIZE` (no options: a tracer that dies
    /// detaches, it does not kill), `PTRACE_INTERRUPT`, and at once the `waitpid(__WALL)`
    /// that consumes the resulting ptrace-stop, so that the parent's own reaping
    /// (`Child::try_wait`) never sees it. Err: the call that failed and why.
    pub fn stop_main_thread(pid: i32) -> Result<Self, String> {
        let parent = proc_status_field(pid, "PPid") == i32::try_from(std::process::id()).ok();
        let null = std::ptr::null_mut::<libc::c_void>();
        // SAFETY: ptrace(2) PTRACE_SEIZE takes no pointers here (addr unused, data = 0: no
        // options); it only attaches this thread as the tracer of the thread `pid`.
        if unsafe { libc::ptrace(libc::PTRACE_SEIZE, pid, null, null) } == -1 {
            return Err(ptrace_error(
                "PTRACE_SEIZE",
                pid,
                &std::io::Error::last_os_error(),
            ));
        }
        let mut t = Self {
            pid,
            signal: 0,
            status: 0,
            parent,
            detached: false,
        };
        // SAFETY: PTRACE_INTERRUPT of the thread just seized; addr and data unused.
        if unsafe { libc::ptrace(libc::PTRACE_INTERRUPT, pid, null, null) } == -1 {
            let e = std::io::Error::last_os_error();
            // Not stopped: PTRACE_DETACH cannot release it; the kernel does when the tracee
            // or this process ends.
            t.detached = true;
            return Err(ptrace_error("PTRACE_INTERRUPT", pid, &e));
        }
        if let Err(e) = t.wait_stop() {
            t.detached = true;
            return Err(e);
        }
        Ok(t)
    }

    /// Waits for the stop the interrupt causes and consumes it.
    fn wait_stop(&mut self) -> Result<(), String> {
        let pid_t = libc::id_t::try_from(self.pid).map_err(|_| format!("pid {}", self.pid))?;
        loop {
            // Look first without consuming (WNOWAIT): an exit must stay for the parent's
            // reaping when the parent is this process.
            // SAFETY: siginfo_t is plain data; all zeroes is a valid value.
            let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
            // SAFETY: waitid(2) writes one siginfo_t into `info`, which outlives the call.
            let r = unsafe {
                libc::waitid(
                    libc::P_PID,
                    pid_t,
                    &mut info,
                    libc::WEXITED | libc::WSTOPPED | libc::WNOWAIT | libc::__WALL,
                )
            };
            if r == -1 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(format!(
                    "waitid(WNOWAIT | __WALL) after PTRACE_INTERRUPT: {e}"
                ));
            }
            if matches!(
                info.si_code,
                libc::CLD_EXITED | libc::CLD_KILLED | libc::CLD_DUMPED
            ) {
                if !self.parent {
                    // Not our child: taking the tracer's report hands the exit to its parent.
                    let mut status = 0;
                    // SAFETY: waitpid(2) writes one int into `status`.
                    unsafe { libc::waitpid(self.pid, &mut status, libc::WNOHANG | libc::__WALL) };
                }
                return Err("it exited before its main thread stopped".into());
            }
            let mut status = 0;
            // SAFETY: waitpid(2) writes one int into `status`, which outlives the call.
            let r = unsafe { libc::waitpid(self.pid, &mut status, libc::__WALL) };
            if r == -1 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(format!("waitpid(__WALL) after PTRACE_INTERRUPT: {e}"));
            }
            if !libc::WIFSTOPPED(status) {
                return Err(format!(
                    "it exited before its main thread stopped (wait status {status:#x})"
                ));
            }
            self.status = status;
            if (status >> 16) != libc::PTRACE_EVENT_STOP {
                // A signal-delivery-stop: the thread is stopped as well; the signal it was
                // about to take is given back at the detach.
                self.signal = libc::WSTOPSIG(status);
            }
            return Ok(());
        }
    }

    /// How the thread stopped (for the log).
    pub fn describe_stop(&self) -> String {
        let event = self.status >> 16;
        if event == libc::PTRACE_EVENT_STOP {
            format!("PTRACE_EVENT_STOP ({event}), consumed by waitpid(__WALL)")
        } else {
            format!(
                "signal-delivery-stop (signal {}, given back at the detach), consumed by waitpid(__WALL)",
                libc::WSTOPSIG(self.status)
            )
        }
    }

    /// `PTRACE_DETACH`: the thread runs again (with the signal its stop took, if any).
    /// `Ok(false)`: there was nothing to detach, the process had died (a SIGKILL ends the
    /// stop; its exit is left to its parent). Err: it could not be detached.
    pub fn detach(mut self) -> Result<bool, String> {
        self.release()
    }

    fn release(&mut self) -> Result<bool, String> {
        if std::mem::replace(&mut self.detached, true) {
            return Ok(true);
        }
        let null = std::ptr::null_mut::<libc::c_void>();
        let sig = self.signal as usize as *mut libc::c_void;
        // SAFETY: PTRACE_DETACH of this thread's tracee; data is a signal number (0: none)
        // passed in the pointer-sized argument, addr is unused.
        if unsafe { libc::ptrace(libc::PTRACE_DETACH, self.pid, null, sig) } == -1 {
            let e = std::io::Error::last_os_error();
            if !self.parent {
                // A killed tracee reports its death to the tracer first: take the report so
                // that its parent gets its own.
                let mut status = 0;
                // SAFETY: waitpid(2) writes one int into `status`.
                unsafe { libc::waitpid(self.pid, &mut status, libc::WNOHANG | libc::__WALL) };
            }
            if e.raw_os_error() == Some(libc::ESRCH) && !alive(self.pid) {
                return Ok(false);
            }
            return Err(ptrace_error("PTRACE_DETACH", self.pid, &e));
        }
        Ok(true)
    }
}

impl Drop for Traced {
    fn drop(&mut self) {
        if let Err(e) = self.release() {
            tracing::warn!("rig: detaching pid {}: {e}", self.pid);
        }
    }
}

fn set_field_sample(s: &mut SensorSample, field: &str, v: f64) {
    match field {
        "column_angle_rad" => s.column_angle_rad = v,
        "sensor_torque_nm" => s.sensor_torque_nm = v,
        _ => s.grip_force_n = v,
    }
}

fn set_field_impedance(c: &mut ImpedanceCommand, field: &str, v: f64) {
    match field {
        "damping_nms_per_rad" => c.damping_nms_per_rad = v,
        "stiffness_nm_per_rad" => c.stiffness_nm_per_rad = v,
        _ => c.intent_rad = v,
    }
}

/// The first fault of `faults` that cannot be applied to the rig of `cfg` on `domain`
/// (stall in lock-step; bus faults, babble and error frames off the virtual bus).
pub fn refuse_unsupported(
    domain: &str,
    cfg: &RigConfig,
    faults: &[FaultInjection],
    lockstep: bool,
) -> Result<(), InjectError> {
    let is_virtual = matches!(cfg.bus, BusSection::Virtual { .. });
    for f in faults {
        let unsupported = |reason: String| InjectError::Unsupported {
            fault: f.name.clone(),
            kind: f.kind.name(),
            reason,
        };
        if lockstep && f.kind == FaultKind::Stall {
            return Err(unsupported(
                "lock-step runs are immune to stalls by design (the plant never checks its timing on simulated time); run with --clock real-time".into(),
            ));
        }
        if !is_virtual && f.kind == FaultKind::ErrorFrame {
            return Err(unsupported(format!(
                "error frames on {} come from the kernel, not from a user: the CAN driver reports its own controller's state (bus-off, error-passive) to every socket, and nothing a user writes changes that report; inject error frames on the virtual bus (`[bus] backend = \"virtual\"`)",
                rig_service::describe_bus(domain, &cfg.bus)
            )));
        }
        if !is_virtual && (f.kind.is_bus_fault() || f.kind == FaultKind::Babble) {
            return Err(unsupported(
                "bus faults need the virtual bus (`[bus] backend = \"virtual\"`)".into(),
            ));
        }
    }
    Ok(())
}

/// What the run the faults go into is: `rig up` knows its duration and its services;
/// `rig inject` the services that run on the domain.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// The run's length, s (`None`: until stopped: real time with `--duration 0`, or
    /// `rig inject` on a running rig).
    pub duration_s: Option<f64>,
    /// The services that run (the recorder only with `rig up --record`, `rig-emu` not with
    /// `--hardware`).
    pub services: Vec<ServiceId>,
}

/// The first fault of `faults` that could never take effect in `run`: a window that starts
/// at or after the run's end (the run stops before its first instant), or a kill, pause,
/// hang or stall of a service that does not run (the run would stop mid-way on "no running
/// process").
pub fn refuse_ineffective(faults: &[FaultInjection], run: &RunInfo) -> Result<(), InjectError> {
    for f in faults {
        let never = |reason: String| InjectError::NeverTakesEffect {
            fault: f.name.clone(),
            kind: f.kind.name(),
            reason,
        };
        if let Some(d) = run.duration_s
            && f.from_s >= d
        {
            return Err(never(format!(
                "its window starts at from_s = {} s, at or after the end of the run (duration {d} s); start it before {d} s or make the run longer (--duration)",
                f.from_s
            )));
        }
        if let Some(name) = f.service.as_deref().filter(|_| f.kind.takes("service"))
            && !run.services.iter().any(|s| s.name() == name)
        {
            let why = match name {
                "recorder" => {
                    "the recorder runs only in a recorded run (`rig up --record DIR`)".to_string()
                }
                "rig-emu" => "rig-emu does not run with --hardware (the real nodes do)".into(),
                _ => format!("it does not run on this rig (running: {})", {
                    let names: Vec<&str> = run.services.iter().map(|s| s.name()).collect();
                    names.join(", ")
                }),
            };
            return Err(never(format!("service {name} does not run: {why}")));
        }
    }
    Ok(())
}

impl Injector {
    /// An injector for `faults` (checked again here) on the rig of `cfg` on `domain`.
    /// `lockstep`: windows on simulated time; else on CLOCK_MONOTONIC from now. `run`: what
    /// the run is; a fault that could never take effect in it is refused
    /// ([`refuse_ineffective`]), as is one the rig cannot apply ([`refuse_unsupported`]).
    pub fn new(
        domain: &Domain,
        cfg: &RigConfig,
        faults: &[FaultInjection],
        scenario_seed: u64,
        lockstep: bool,
        run: &RunInfo,
    ) -> Result<Self, SupervisorError> {
        let mut c = Checker::new();
        check_faults(&mut c, faults);
        c.finish("[[faults]]").map_err(|source| {
            SupervisorError::Service(rig_service::ServiceError::Config {
                service: "rig",
                source,
            })
        })?;
        let (bus_name, queue_frames) = match &cfg.bus {
            BusSection::Virtual {
                name,
                reader_queue_frames,
            } => (Some(name.clone()), *reader_queue_frames),
            _ => (None, 0),
        };
        refuse_unsupported(domain.name(), cfg, faults, lockstep)?;
        refuse_ineffective(faults, run)?;
        let entries = faults
            .iter()
            .enumerate()
            .map(|(i, f)| Entry {
                seed: f.seed_for(scenario_seed, i),
                fault: f.clone(),
                phase: Phase::Pending,
                owed: 0.0,
                babbler: None,
                stopped: None,
                traced: None,
                error_owed: false,
            })
            .collect::<Vec<_>>();
        let origin_ns = if lockstep {
            0
        } else {
            rig_core::monotonic_ns()
        };
        let mut inj = Self {
            entries,
            lockstep,
            origin_ns,
            domain: domain.name().to_string(),
            bus_name: bus_name.unwrap_or_default(),
            queue_frames,
            bus_faults: None,
            bus_current: None,
            endpoint: None,
            sim_clock: None,
            samples: None,
            impedance: None,
            last_t_ns: None,
            log: Vec::new(),
        };
        let topic_err = |f: &FaultInjection, topic: &'static str, e: &dyn std::fmt::Display| {
            InjectError::Topic {
                fault: f.name.clone(),
                topic,
                reason: e.to_string(),
            }
        };
        // Ports opened now, before the run: nothing to create mid-run.
        for f in faults {
            if f.kind.is_bus_fault() && inj.bus_faults.is_none() {
                inj.bus_faults = Some(
                    BusFaults::open(&inj.domain, &inj.bus_name, inj.queue_frames)
                        .map_err(|e| inj.bus_error(f, &e))?,
                );
            }
            let sends =
                (f.kind == FaultKind::Babble && lockstep) || f.kind == FaultKind::ErrorFrame;
            if sends && inj.endpoint.is_none() {
                let mut opts = VbusOptions::default()
                    .node_name("rig-inject")
                    .queue_frames(inj.queue_frames);
                if lockstep {
                    let clock = SimClock::new(0);
                    opts = opts.clock(Arc::new(clock.clone()));
                    inj.sim_clock = Some(clock);
                }
                let ep = VirtualBus::open(&inj.domain, &inj.bus_name, opts)
                    .map_err(|e| inj.bus_error(f, &e))?;
                inj.endpoint = Some(ep);
            }
            if f.kind == FaultKind::TopicValue {
                match f.topic {
                    Some(FaultTopic::SensorSample) if inj.samples.is_none() => {
                        let t = SENSOR_SAMPLE.spec.name;
                        let r = domain
                            .reader(SENSOR_SAMPLE)
                            .map_err(|e| topic_err(f, t, &e))?;
                        let w = domain
                            .writer(SENSOR_SAMPLE)
                            .map_err(|e| topic_err(f, t, &e))?;
                        inj.samples = Some((r, w, SensorSample::default()));
                    }
                    Some(FaultTopic::Impedance) if inj.impedance.is_none() => {
                        let t = IMPEDANCE.spec.name;
                        let r = domain.reader(IMPEDANCE).map_err(|e| topic_err(f, t, &e))?;
                        let w = domain.writer(IMPEDANCE).map_err(|e| topic_err(f, t, &e))?;
                        inj.impedance = Some((r, w, ImpedanceCommand::default()));
                    }
                    _ => {}
                }
            }
        }
        Ok(inj)
    }

    fn bus_error(&self, f: &FaultInjection, e: &dyn std::fmt::Display) -> InjectError {
        InjectError::Bus {
            fault: f.name.clone(),
            bus: format!("{}/{}", self.domain, self.bus_name),
            reason: e.to_string(),
        }
    }

    /// Whether there is nothing to inject.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Whether a fault has started (been applied) yet.
    pub fn started(&self) -> bool {
        self.entries.iter().any(|e| e.phase != Phase::Pending)
    }

    /// Whether every fault's window has passed.
    pub fn finished(&self) -> bool {
        self.entries.iter().all(|e| e.phase == Phase::Done)
    }

    fn note(&mut self, name: &str, action: String) {
        tracing::warn!(fault = name, "rig: fault injection: {action}");
        self.log.push((name.to_string(), action));
    }

    /// Applies what is due at `t_ns` since the start of the run (lock-step: the simulated
    /// time of the step about to run; real time: wall time since the rig started). `pids`:
    /// the running services.
    pub fn at(&mut self, t_ns: u64, pids: &BTreeMap<ServiceId, i32>) -> Result<(), InjectError> {
        let dt_s = self
            .last_t_ns
            .map_or(0.0, |p| t_ns.saturating_sub(p) as f64 * 1e-9);
        if self.last_t_ns.is_none() && !self.lockstep {
            // Real time: t_ns counts from the run's start, which is now - t_ns.
            self.origin_ns = rig_core::monotonic_ns().saturating_sub(t_ns);
        }
        self.last_t_ns = Some(t_ns);
        let t_s = t_ns as f64 * 1e-9;
        if let Some(clock) = &self.sim_clock {
            clock.set_ns(t_ns);
        }
        if let Some(ep) = self.endpoint.as_mut() {
            // The injector reads nothing: keep its cursor from lagging.
            while let Ok(Some(_)) = ep.try_recv() {}
        }
        self.configure_bus(t_s)?;
        // Ends first, then starts: of two back-to-back windows the first ends before the
        // second starts (an error frame's end before the next one's onset).
        for i in 0..self.entries.len() {
            if self.entries[i].phase == Phase::Active && t_s >= self.entries[i].fault.until_s {
                self.end(i)?;
                self.entries[i].phase = Phase::Done;
            }
        }
        for i in 0..self.entries.len() {
            let (from, until, phase) = {
                let e = &self.entries[i];
                (e.fault.from_s, e.fault.until_s, e.phase)
            };
            let starts = phase == Phase::Pending && t_s >= from;
            let ends = phase != Phase::Done && t_s >= until;
            if starts {
                self.entries[i].phase = Phase::Active;
                self.start(i, pids)?;
            }
            if self.entries[i].phase == Phase::Active && !ends {
                self.during(i, dt_s, starts)?;
            }
            if ends {
                self.end(i)?;
                self.entries[i].phase = Phase::Done;
            }
        }
        Ok(())
    }

    /// Keeps the next bus fault configured (its window makes it exact on the senders'
    /// clocks; windows never overlap).
    fn configure_bus(&mut self, t_s: f64) -> Result<(), InjectError> {
        let Some(bf) = &self.bus_faults else {
            return Ok(());
        };
        if let Some(i) = self.bus_current
            && t_s < self.entries[i].fault.until_s
        {
            return Ok(());
        }
        let next = self
            .entries
            .iter()
            .enumerate()
            .filter(|(_, e)| e.fault.kind.is_bus_fault() && e.fault.until_s > t_s)
            .min_by(|a, b| a.1.fault.from_s.total_cmp(&b.1.fault.from_s))
            .map(|(i, _)| i);
        match next {
            Some(i) => {
                let e = &self.entries[i];
                let cfg = bus_config(&e.fault, e.seed, self.origin_ns);
                bf.set(&cfg).map_err(|err| self.bus_error(&e.fault, &err))?;
                let name = e.fault.name.clone();
                self.bus_current = Some(i);
                self.note(&name, format!("bus faults set: {cfg:?}"));
            }
            None if self.bus_current.is_some() => {
                bf.clear();
                self.bus_current = None;
            }
            None => {}
        }
        Ok(())
    }

    fn pid_of(
        &self,
        i: usize,
        pids: &BTreeMap<ServiceId, i32>,
    ) -> Result<(ServiceId, i32), InjectError> {
        let f = &self.entries[i].fault;
        let name = f.service.clone().unwrap_or_default();
        ServiceId::ALL
            .iter()
            .find(|s| s.name() == name)
            .and_then(|s| pids.get(s).map(|p| (*s, *p)))
            .ok_or(InjectError::NoProcess {
                fault: f.name.clone(),
                service: name,
            })
    }

    fn start(&mut self, i: usize, pids: &BTreeMap<ServiceId, i32>) -> Result<(), InjectError> {
        let f = self.entries[i].fault.clone();
        match f.kind {
            FaultKind::Kill => {
                let (s, pid) = self.pid_of(i, pids)?;
                // SAFETY: kill(2) on a service of this rig (its pid from the supervisor's
                // children or the domain's node list).
                unsafe { libc::kill(pid, libc::SIGKILL) };
                self.note(&f.name, format!("SIGKILL to {} (pid {pid})", s.name()));
            }
            FaultKind::Pause | FaultKind::Stall => {
                let (s, pid) = self.pid_of(i, pids)?;
                // SAFETY: as above; SIGCONT follows at the end of the window or on drop.
                unsafe { libc::kill(pid, libc::SIGSTOP) };
                self.entries[i].stopped = Some(pid);
                self.note(&f.name, format!("SIGSTOP to {} (pid {pid})", s.name()));
            }
            FaultKind::Hang => {
                let (s, pid) = self.pid_of(i, pids)?;
                let traced =
                    Traced::stop_main_thread(pid).map_err(|reason| InjectError::Trace {
                        fault: f.name.clone(),
                        service: s.name().to_string(),
                        pid,
                        reason,
                    })?;
                let how = traced.describe_stop();
                self.entries[i].traced = Some(traced);
                self.note(
                    &f.name,
                    format!(
                        "main thread of {} (pid {pid}) stopped (PTRACE_SEIZE, PTRACE_INTERRUPT: {how})",
                        s.name()
                    ),
                );
            }
            FaultKind::ErrorFrame => {
                let class = f.error.unwrap_or(FaultErrorClass::BusOff);
                let (onset, _) = error_frames(class);
                self.send(&f, &onset)?;
                self.entries[i].error_owed = true;
                self.note(
                    &f.name,
                    format!(
                        "error frame {} (class {:#x}) sent at t = {:.6} s",
                        class.name(),
                        error_class_of(&onset),
                        self.last_t_ns.unwrap_or(0) as f64 * 1e-9
                    ),
                );
            }
            FaultKind::Babble if !self.lockstep => {
                let frame = babble_frame(&f).ok_or_else(|| InjectError::Unsupported {
                    fault: f.name.clone(),
                    kind: f.kind.name(),
                    reason: format!("frame_id is not {}", rig_config::faults::CAN_ID_RULE),
                })?;
                let cfg = BabbleConfig {
                    frame,
                    rate_hz: f.rate_hz.unwrap_or(1000.0),
                    max_frames: None,
                };
                let opts = VbusOptions::default()
                    .node_name("rig-babbler")
                    .queue_frames(self.queue_frames);
                let b = Babbler::start(&self.domain, &self.bus_name, cfg, opts)
                    .map_err(|e| self.bus_error(&f, &e))?;
                self.entries[i].babbler = Some(b);
                self.note(&f.name, format!("babbling {frame:?} at {:?} Hz", f.rate_hz));
            }
            FaultKind::Babble | FaultKind::TopicValue => {
                self.note(
                    &f.name,
                    format!("{} from t = {} s", f.kind.name(), f.from_s),
                );
            }
            _ => {}
        }
        Ok(())
    }

    fn during(&mut self, i: usize, dt_s: f64, first: bool) -> Result<(), InjectError> {
        let f = self.entries[i].fault.clone();
        let rate = f.rate_hz.unwrap_or(1000.0);
        let owed = |e: &mut Entry| -> u64 {
            // The first call of a window sends one, then rate × elapsed.
            e.owed += if first { 1.0 } else { rate * dt_s };
            let n = e.owed.floor();
            e.owed -= n;
            n as u64
        };
        match f.kind {
            FaultKind::Babble if self.lockstep => {
                let n = owed(&mut self.entries[i]);
                if let Some(frame) = babble_frame(&f) {
                    for _ in 0..n {
                        self.send(&f, &frame)?;
                    }
                }
            }
            FaultKind::TopicValue => {
                let n = owed(&mut self.entries[i]);
                let field = f.field.clone().unwrap_or_default();
                let v = f.value.unwrap_or(f64::NAN);
                let t_ns = self.last_t_ns.unwrap_or(0);
                let err = |topic: &'static str, e: &dyn std::fmt::Display| InjectError::Topic {
                    fault: f.name.clone(),
                    topic,
                    reason: e.to_string(),
                };
                match f.topic {
                    Some(FaultTopic::SensorSample) => {
                        if let Some((r, w, tmpl)) = self.samples.as_mut() {
                            let t = SENSOR_SAMPLE.spec.name;
                            // The newest sample of the real writer (ours are skipped).
                            r.drain(|s| {
                                if s.validate().is_ok() {
                                    *tmpl = s;
                                }
                            })
                            .map_err(|e| err(t, &e))?;
                            for _ in 0..n {
                                let mut s = *tmpl;
                                set_field_sample(&mut s, &field, v);
                                s.stamp.t_ns = self.origin_ns + t_ns;
                                w.publish(s).map_err(|e| err(t, &e))?;
                            }
                        }
                    }
                    Some(FaultTopic::Impedance) => {
                        if let Some((r, w, tmpl)) = self.impedance.as_mut() {
                            let t = IMPEDANCE.spec.name;
                            r.drain(|c| {
                                if c.validate().is_ok() {
                                    *tmpl = c;
                                }
                            })
                            .map_err(|e| err(t, &e))?;
                            for _ in 0..n {
                                let mut c = *tmpl;
                                set_field_impedance(&mut c, &field, v);
                                c.stamp.t_ns = self.origin_ns + t_ns;
                                w.publish(c).map_err(|e| err(t, &e))?;
                            }
                        }
                    }
                    None => {}
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Sends one frame from the injector's endpoint (stamped by its clock: the step's time
    /// in lock-step).
    fn send(&mut self, f: &FaultInjection, frame: &CanFrame) -> Result<(), InjectError> {
        let bus = format!("{}/{}", self.domain, self.bus_name);
        let ep = self.endpoint.as_mut().ok_or_else(|| InjectError::Bus {
            fault: f.name.clone(),
            bus: bus.clone(),
            reason: "the injector has no endpoint on the bus".into(),
        })?;
        ep.send(frame).map_err(|e| InjectError::Bus {
            fault: f.name.clone(),
            bus,
            reason: e.to_string(),
        })
    }

    fn end(&mut self, i: usize) -> Result<(), InjectError> {
        let name = self.entries[i].fault.name.clone();
        if let Some(traced) = self.entries[i].traced.take() {
            let pid = traced.pid;
            let service = self.entries[i].fault.service.clone().unwrap_or_default();
            let detached = traced.detach().map_err(|reason| InjectError::Trace {
                fault: name.clone(),
                service: service.clone(),
                pid,
                reason,
            })?;
            self.note(
                &name,
                if detached {
                    format!("main thread of {service} (pid {pid}) detached (PTRACE_DETACH)")
                } else {
                    format!("{service} (pid {pid}) died while hung: nothing to detach")
                },
            );
        }
        if std::mem::take(&mut self.entries[i].error_owed) {
            let f = self.entries[i].fault.clone();
            let class = f.error.unwrap_or(FaultErrorClass::BusOff);
            let (_, end) = error_frames(class);
            self.send(&f, &end)?;
            self.note(
                &name,
                format!(
                    "error frame {} ended (class {:#x}, data[1] {:#04x}) at t = {:.6} s",
                    class.name(),
                    error_class_of(&end),
                    end.data()[1],
                    self.last_t_ns.unwrap_or(0) as f64 * 1e-9
                ),
            );
        }
        if let Some(pid) = self.entries[i].stopped.take() {
            // SAFETY: SIGCONT to the process this injector stopped.
            unsafe { libc::kill(pid, libc::SIGCONT) };
            self.note(&name, format!("SIGCONT to pid {pid}"));
        }
        if let Some(b) = self.entries[i].babbler.take() {
            let sent = b.stop().map_err(|e| InjectError::Bus {
                fault: name.clone(),
                bus: self.bus_name.clone(),
                reason: e.to_string(),
            })?;
            self.note(&name, format!("babbler stopped after {sent} frames"));
        }
        Ok(())
    }

    /// Ends every fault now: hung main threads detached, SIGCONT to stopped services,
    /// babblers stopped, owed error-frame ends sent, bus faults cleared.
    pub fn stop(&mut self) {
        for i in 0..self.entries.len() {
            if self.entries[i].phase != Phase::Done {
                if let Err(e) = self.end(i) {
                    tracing::warn!("rig: ending fault injection: {e}");
                }
                self.entries[i].phase = Phase::Done;
            }
        }
        if let Some(bf) = &self.bus_faults {
            bf.clear();
        }
        self.bus_current = None;
    }
}

impl Drop for Injector {
    fn drop(&mut self) {
        self.stop();
    }
}

/// `rig inject`'s options: one fault, applied now (or `--after` seconds from now) to the
/// rig running on `--domain`, in real time. The numeric options take negative numbers
/// (`--for -1`), so that the check, not the parser, names the option and its range.
#[derive(Debug, clap::Args)]
pub struct InjectArgs {
    /// The rig's domain.
    #[command(flatten)]
    pub domain: DomainArg,
    /// What to inject.
    #[arg(long, value_parser = parse_kind)]
    pub kind: FaultKind,
    /// A name for the logs [default: the kind].
    #[arg(long)]
    pub name: Option<String>,
    /// Start this many seconds from now (0 to 86400).
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "SECONDS",
        allow_negative_numbers = true
    )]
    pub after: f64,
    /// How long the fault lasts, > 0 (kill: ignored).
    #[arg(
        long = "for",
        default_value_t = 1.0,
        value_name = "SECONDS",
        allow_negative_numbers = true
    )]
    pub for_s: f64,
    /// drop, corrupt: probability per frame, in [0, 1].
    #[arg(long, allow_negative_numbers = true)]
    pub probability: Option<f64>,
    /// drop, corrupt, delay: raw CAN ids, hex with 0x or decimal, repeatable: standard
    /// (<= 0x7FF) or extended (<= 0x1FFFFFFF); standard and extended frames alike match.
    #[arg(long = "id", value_parser = parse_id, allow_negative_numbers = true)]
    pub ids: Vec<u32>,
    /// corrupt: bits flipped per frame, 1 to 64.
    #[arg(long, value_parser = parse_bits, allow_negative_numbers = true)]
    pub bits: Option<u8>,
    /// delay: seconds, in (0, 60].
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub delay: Option<f64>,
    /// silence, babble, bus-off: steering | grip | motor.
    #[arg(long, value_parser = parse_node)]
    pub node: Option<FaultNode>,
    /// babble, topic-value: per second, in (0, 100000].
    #[arg(long, allow_negative_numbers = true)]
    pub rate: Option<f64>,
    /// babble: the id babbled: standard (<= 0x7FF) or, above, an extended frame
    /// (<= 0x1FFFFFFF) [default: the node's heartbeat id].
    #[arg(long, value_parser = parse_id, allow_negative_numbers = true)]
    pub frame_id: Option<u32>,
    /// error-frame: bus-off | error-passive.
    #[arg(long, value_parser = parse_error_class)]
    pub error: Option<FaultErrorClass>,
    /// kill, pause, hang, stall: the service.
    #[arg(long)]
    pub service: Option<String>,
    /// topic-value: sensor-sample | impedance.
    #[arg(long, value_parser = parse_topic)]
    pub topic: Option<FaultTopic>,
    /// topic-value: the field.
    #[arg(long)]
    pub field: Option<String>,
    /// topic-value: the value (nan, inf, -inf or a number).
    #[arg(long, allow_hyphen_values = true)]
    pub value: Option<f64>,
    /// Seed of the random draws.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
}

fn parse_kind(s: &str) -> Result<FaultKind, String> {
    FaultKind::ALL
        .into_iter()
        .find(|k| k.name() == s)
        .ok_or_else(|| {
            let names: Vec<&str> = FaultKind::ALL.iter().map(|k| k.name()).collect();
            format!("{s:?} is not a fault kind ({})", names.join(", "))
        })
}

fn parse_error_class(s: &str) -> Result<FaultErrorClass, String> {
    FaultErrorClass::ALL
        .into_iter()
        .find(|c| c.name() == s)
        .ok_or_else(|| format!("{s:?} is not an error-frame class (bus-off, error-passive)"))
}

fn parse_node(s: &str) -> Result<FaultNode, String> {
    FaultNode::ALL
        .into_iter()
        .find(|n| n.name() == s)
        .ok_or_else(|| format!("{s:?} is not a node (steering, grip, motor)"))
}

fn parse_topic(s: &str) -> Result<FaultTopic, String> {
    FaultTopic::ALL
        .into_iter()
        .find(|t| t.name() == s)
        .ok_or_else(|| format!("{s:?} is not a topic (sensor-sample, impedance)"))
}

/// A CAN id, hex with `0x` or decimal; the range is the fault check's
/// ([`rig_config::faults::CAN_ID_RULE`]), except for a negative number.
fn parse_id(s: &str) -> Result<u32, String> {
    if s.strip_prefix('-')
        .is_some_and(|n| n.parse::<f64>().is_ok())
    {
        return Err(format!(
            "{s} is out of range: expected {}",
            rig_config::faults::CAN_ID_RULE
        ));
    }
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u32::from_str_radix(h, 16),
        None => s.parse(),
    };
    r.map_err(|e| format!("{s:?} is not a CAN id (hex with 0x, or decimal): {e}"))
}

/// `--bits`: an integer in [1, 64] (checked here: it does not fit the field otherwise).
fn parse_bits(s: &str) -> Result<u8, String> {
    match s.parse::<i64>() {
        Ok(b) if (1..=64).contains(&b) => Ok(b as u8),
        Ok(_) => Err(format!(
            "{s} is out of range: expected an integer in [1, 64]"
        )),
        Err(e) => Err(format!("{s:?} is not an integer: {e}")),
    }
}

/// The `rig inject` option of a `[[faults]]` key.
pub fn option_of(key: &str) -> &'static str {
    match key {
        "name" => "--name",
        "from_s" => "--after",
        "until_s" => "--for",
        "probability" => "--probability",
        "ids" => "--id",
        "bits" => "--bits",
        "delay_s" => "--delay",
        "node" => "--node",
        "rate_hz" => "--rate",
        "frame_id" => "--frame-id",
        "error" => "--error",
        "service" => "--service",
        "topic" => "--topic",
        "field" => "--field",
        "value" => "--value",
        "seed" => "--seed",
        _ => "--kind",
    }
}

impl InjectArgs {
    /// The fault these options describe (not yet checked: [`Self::problems`]).
    pub fn fault(&self) -> FaultInjection {
        let mut f = FaultInjection::new(
            self.name.as_deref().unwrap_or(self.kind.name()),
            self.kind,
            self.after,
            self.after + self.for_s,
        );
        f.seed = Some(self.seed);
        f.probability = self.probability;
        f.ids = self.ids.clone();
        f.bits = self.bits;
        f.delay_s = self.delay;
        f.node = self.node;
        f.rate_hz = self.rate;
        f.frame_id = self.frame_id;
        f.error = self.error;
        f.service = self.service.clone();
        f.topic = self.topic;
        f.field = self.field.clone();
        f.value = self.value;
        f
    }

    /// What is wrong with these options, one sentence each naming the options (`--node is
    /// not used by --kind drop`, `--kind pause needs --service`); empty: nothing.
    pub fn problems(&self) -> Vec<String> {
        self.fault()
            .issues()
            .iter()
            .map(|i| self.sentence(i))
            .collect()
    }

    fn sentence(&self, i: &FaultIssue) -> String {
        let opt = option_of(i.key);
        let kind = i.kind.name();
        match &i.problem {
            FaultProblem::NotUsed { .. } => {
                let users: Vec<&str> = FaultKind::taking(i.key).iter().map(|k| k.name()).collect();
                format!(
                    "{opt} is not used by --kind {kind} (only by --kind {})",
                    users.join(", ")
                )
            }
            FaultProblem::Missing { allowed } => format!("--kind {kind} needs {opt} ({allowed})"),
            // The window's end is --after + --for: name --for's own value.
            FaultProblem::OutOfRange { .. } if i.key == "until_s" => format!(
                "--for {} is out of range: expected a positive, finite number of seconds",
                self.for_s
            ),
            FaultProblem::OutOfRange { value, allowed } => {
                format!("{opt} {value} is out of range: expected {allowed}")
            }
            FaultProblem::Invalid { .. } if i.key == "ids" => format!(
                "--id is given {} times: at most {} ids are allowed",
                self.ids.len(),
                rig_config::faults::MAX_FAULT_IDS
            ),
            FaultProblem::Invalid { value, allowed } => {
                format!("{opt} {value} is not valid: expected {allowed}")
            }
        }
    }
}

/// How often `rig inject` looks whether the rig it injects into still runs.
const RIG_CHECK_PERIOD: Duration = Duration::from_millis(50);

/// Whether the rig on `domain` runs in lock-step: its supervisor is then the lock-step
/// runner, the one writer of the request log [`rig_contract::STEP_REQUEST`] (a real-time rig
/// has none: the recorder of a recorded run reads the topic in both modes, so it may exist
/// without a writer). Looked at through a reader that is dropped at once: on a rig where
/// the topic does not exist, it is created and removed again by this call, nothing of it
/// stays.
pub fn runs_lockstep(domain: &Domain) -> Result<bool, SupervisorError> {
    let requests = domain.reader(rig_contract::STEP_REQUEST)?;
    Ok(requests.writers() > 0)
}

/// Why the rig on `domain` is gone (`None`: it still runs): the supervisor `rig inject`
/// found (`supervisor`, its pid) has no live node any more, or, without a supervisor, no
/// node but this process's is alive.
fn rig_gone(domain: &str, supervisor: Option<i32>) -> Option<String> {
    let me = i32::try_from(std::process::id()).ok();
    let nodes = match Domain::list_nodes_in(domain) {
        Ok(n) => n,
        Err(e) => {
            tracing::debug!("rig inject: listing the nodes of domain {domain}: {e}");
            return None;
        }
    };
    match supervisor {
        Some(pid) => (!nodes
            .iter()
            .any(|n| n.alive && n.pid == Some(pid) && n.name == ServiceId::Supervisor.name()))
        .then(|| format!("its supervisor (node rig, pid {pid}) is gone")),
        None => (!nodes.iter().any(|n| n.alive && n.pid != me))
            .then(|| "no node of the domain is alive".to_string()),
    }
}

/// After `rig inject` closed everything it opened on `domain`: if nothing of the domain
/// runs any more (the rig stopped while the fault was on, and its supervisor's cleanup
/// found this process still there), removes what iceoryx2 leaves of a domain (its
/// `…_global_mgmt` file in /dev/shm, the root directory). Returns how many files were
/// removed.
fn clean_if_gone(domain: &str) -> usize {
    match Domain::list_nodes_in(domain) {
        Ok(nodes) if !nodes.iter().any(|n| n.alive) => {}
        _ => return 0,
    }
    match rig_can::vbus::remove_domain_files(domain) {
        Ok(r) => {
            if !r.remaining_shm_files.is_empty() {
                tracing::warn!(
                    "rig inject: domain {domain}: left in /dev/shm: {:?}",
                    r.remaining_shm_files
                );
            }
            r.removed_files.len()
        }
        Err(e) => {
            tracing::warn!("rig inject: cleaning domain {domain}: {e}");
            0
        }
    }
}

/// How a `rig inject` on a running rig ended.
#[derive(Debug, Clone, PartialEq)]
enum Ended {
    /// The fault's window passed.
    Window,
    /// Ctrl-C or SIGTERM.
    Interrupted,
    /// The rig stopped during the fault (`started`: the fault had been applied).
    RigGone {
        at_s: f64,
        why: String,
        started: bool,
    },
    /// The rig runs in lock-step: refused.
    Lockstep,
}

/// `rig inject`: applies one fault to the rig running on the domain, in real time, and
/// returns when its window has passed, on Ctrl-C/SIGTERM, or when the rig stops, each of
/// which ends the fault first (a hung main thread detached, a paused service continued, an
/// error frame's end sent). The process stays alive for the window: it is the tracer of a
/// `hang`. Refused: invalid options (named, exit code 2), a lock-step rig (its frames carry
/// simulated time: scenario `[[faults]]` are the way there), a fault that could never take
/// effect (a service that does not run). When the rig stops during the fault, `rig inject`
/// closes its endpoints and removes what is left of the domain.
pub fn inject(a: &InjectArgs) -> Result<ExitCode, SupervisorError> {
    let problems = a.problems();
    if !problems.is_empty() {
        for p in &problems {
            eprintln!("rig inject: {p}");
        }
        return Ok(ExitCode::from(2));
    }
    for id in a
        .ids
        .iter()
        .chain(&a.frame_id)
        .filter(|&&id| id > MAX_STANDARD_ID)
    {
        println!(
            "rig inject: note: {id:#x} is above 0x7FF, so it is an extended (29-bit) id; the rig's own nodes send standard ids only"
        );
    }
    let domain_name = a.domain.resolve()?;
    let nodes = Domain::list_nodes_in(&domain_name)?;
    if !nodes.iter().any(|n| n.alive) {
        println!("rig inject: no rig is running on domain {domain_name}");
        return Ok(ExitCode::FAILURE);
    }
    let pids: BTreeMap<ServiceId, i32> = nodes
        .iter()
        .filter(|n| n.alive)
        .filter_map(|n| {
            let s = ServiceId::ALL.iter().find(|s| s.name() == n.name)?;
            Some((*s, n.pid?))
        })
        .collect();
    let supervisor = pids.get(&ServiceId::Supervisor).copied();
    // The rig's bus and configuration, as its supervisor published them (never the default
    // scenario's: a rig on vbus1 would see no fault).
    let rig = crate::info::running_rig(&domain_name, "rig-inject")?;
    tracing::info!("rig inject: the rig on {}", crate::info::describe(&rig));
    let cfg = rig.config;
    let fault = a.fault();
    let interrupted = Arc::new(AtomicBool::new(false));
    let flag = interrupted.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Release)).map_err(|e| {
        SupervisorError::Setup {
            what: "installing the SIGINT/SIGTERM handler of rig inject".into(),
            reason: e.to_string(),
        }
    })?;
    let t0 = Instant::now();
    let domain = Domain::open(&domain_name, "rig-inject")?;
    let ended = inject_on(
        &domain,
        &cfg,
        &fault,
        a.seed,
        &pids,
        supervisor,
        &interrupted,
    );
    // Every port and endpoint went with the injector; the node goes now. If the rig has
    // gone meanwhile, nothing else of the domain will remove what is left.
    drop(domain);
    let removed = clean_if_gone(&domain_name);
    match ended? {
        Ended::Window => {
            println!(
                "rig inject: {} ({}) on domain {domain_name} ended after {:.3} s",
                fault.name,
                fault.kind.name(),
                t0.elapsed().as_secs_f64()
            );
            Ok(ExitCode::SUCCESS)
        }
        Ended::Interrupted => {
            println!("rig inject: interrupted: the fault was ended early");
            Ok(ExitCode::SUCCESS)
        }
        Ended::RigGone { at_s, why, started } => {
            println!(
                "rig inject: the rig on domain {domain_name} stopped at t = {at_s:.3} s: {why}. {} rig inject closed its endpoints and its node{}.",
                match (started, fault.kind) {
                    (true, FaultKind::Kill) => "The kill had been done.",
                    (true, _) => "The fault was ended early.",
                    (false, _) => "The fault never started.",
                },
                if removed > 0 {
                    format!(" and removed the {removed} files the domain had left")
                } else {
                    String::new()
                }
            );
            Ok(if started {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Ended::Lockstep => {
            let mut entry = toml::to_string(&fault).unwrap_or_default();
            entry = entry
                .lines()
                .map(|l| format!("  {l}\n"))
                .collect::<String>();
            eprintln!(
                "rig inject: the rig on domain {domain_name} runs in lock-step (its supervisor is the lock-step runner: {} has a writer), and rig inject applies faults in real time only: its windows are on CLOCK_MONOTONIC, the lock-step rig's frames and steps on simulated time, so the fault would never take effect. Put it in the scenario's [[faults]] instead (windows on simulated time since the run's start, exact and repeatable: docs/safety.md \"Fault injection\"), e.g.\n  [[faults]]\n{entry}or run the rig in real time (rig up --clock real-time).",
                rig_contract::STEP_REQUEST.spec.name
            );
            Ok(ExitCode::FAILURE)
        }
    }
}

/// The body of [`inject`] while its node on the domain is open.
fn inject_on(
    domain: &Domain,
    cfg: &RigConfig,
    fault: &FaultInjection,
    seed: u64,
    pids: &BTreeMap<ServiceId, i32>,
    supervisor: Option<i32>,
    interrupted: &AtomicBool,
) -> Result<Ended, SupervisorError> {
    if runs_lockstep(domain)? {
        return Ok(Ended::Lockstep);
    }
    let run = RunInfo {
        duration_s: None,
        services: pids.keys().copied().collect(),
    };
    let mut inj = Injector::new(domain, cfg, std::slice::from_ref(fault), seed, false, &run)?;
    let start = Instant::now();
    let tick = Duration::from_millis(1);
    let mut checked = Instant::now();
    // The tracer of a hang is this thread: every `at` and the `stop` below run here.
    let mut printed = 0;
    let mut print_new = |inj: &Injector| {
        for (name, action) in &inj.log[printed..] {
            println!("rig inject: {name}: {action}");
        }
        printed = inj.log.len();
    };
    let mut ended = Ended::Window;
    let mut result = Ok(());
    while !inj.finished() {
        if interrupted.load(Ordering::Acquire) {
            ended = Ended::Interrupted;
            break;
        }
        if checked.elapsed() >= RIG_CHECK_PERIOD {
            checked = Instant::now();
            if let Some(why) = rig_gone(domain.name(), supervisor) {
                ended = Ended::RigGone {
                    at_s: start.elapsed().as_secs_f64(),
                    why,
                    started: inj.started(),
                };
                break;
            }
        }
        let t = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        if let Err(e) = inj.at(t, pids) {
            result = Err(e);
            break;
        }
        print_new(&inj);
        std::thread::sleep(tick);
    }
    inj.stop();
    print_new(&inj);
    drop(inj);
    result?;
    Ok(ended)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use rig_config::{DEFAULT_SCENARIO, Scenario};
    use std::sync::atomic::AtomicU64;

    #[test]
    fn bus_faults_map_to_a_windowed_configuration() {
        let mut f = FaultInjection::new("d", FaultKind::Drop, 1.0, 1.5);
        f.probability = Some(0.25);
        f.ids = vec![0x183];
        let c = bus_config(&f, 7, 0);
        assert_eq!(c.drop_probability, 0.25);
        assert_eq!(c.target_ids, vec![0x183]);
        assert_eq!(c.window, Some((1_000_000_000, 1_500_000_000)));
        assert_eq!(c.seed, 7);
        c.validate().unwrap();
        let mut s = FaultInjection::new("s", FaultKind::Silence, 0.0, 1.0);
        s.node = Some(FaultNode::Motor);
        let c = bus_config(&s, 0, 10);
        assert_eq!(c.silenced_ids, vec![0x002, 0x182, 0x702]);
        assert_eq!(c.window, Some((10, 1_000_000_010)));
    }

    #[test]
    fn error_frames_report_the_controller_state_the_detector_reads() {
        let (on, off) = error_frames(FaultErrorClass::BusOff);
        let s = on.controller_state().unwrap();
        assert!(s.bus_off && !s.error_passive && !s.restarted);
        assert_eq!(on.kind(), FrameKind::Error(rig_can::error_class::BUSOFF));
        let s = off.controller_state().unwrap();
        assert!(s.restarted && !s.bus_off);
        let (on, off) = error_frames(FaultErrorClass::ErrorPassive);
        let s = on.controller_state().unwrap();
        assert!(s.error_passive && !s.bus_off && !s.error_active);
        let s = off.controller_state().unwrap();
        assert!(s.error_active && !s.error_passive && !s.restarted);
    }

    #[test]
    fn error_frames_are_refused_on_socketcan_and_socketcand_naming_the_bus() {
        let s = Scenario::shipped(DEFAULT_SCENARIO).unwrap();
        let mut cfg = s.rig_config(&s.name).unwrap();
        let mut f = FaultInjection::new("boff", FaultKind::ErrorFrame, 0.5, 0.7);
        f.error = Some(FaultErrorClass::BusOff);
        let faults = std::slice::from_ref(&f);
        refuse_unsupported("d", &cfg, faults, true).unwrap();
        cfg.bus = BusSection::Socketcan {
            interface: "can0".into(),
        };
        let e = refuse_unsupported("d", &cfg, faults, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"boff\"") && e.contains("error-frame"), "{e}");
        assert!(
            e.contains("socketcan:can0") && e.contains("come from the kernel"),
            "{e}"
        );
        cfg.bus = BusSection::Socketcand {
            host: "rig-pi".into(),
            port: 29536,
            bus: "can0".into(),
        };
        let e = refuse_unsupported("d", &cfg, faults, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("socketcand:rig-pi:29536/can0"), "{e}");
        // A hang needs no bus.
        let mut h = FaultInjection::new("h", FaultKind::Hang, 0.5, 0.7);
        h.service = Some("plant".into());
        refuse_unsupported("d", &cfg, &[h], true).unwrap();
    }

    #[test]
    fn a_refused_trace_names_the_cause() {
        let eperm = std::io::Error::from_raw_os_error(libc::EPERM);
        // A pid that is not traced (this process): the capability and the policy.
        let me = std::process::id() as i32;
        let m = ptrace_error("PTRACE_SEIZE", me, &eperm);
        assert!(
            m.contains("PTRACE_SEIZE") && m.contains("CAP_SYS_PTRACE"),
            "{m}"
        );
        assert!(m.contains("ptrace_scope") || m.contains("no Yama"), "{m}");
        let e = InjectError::Trace {
            fault: "h".into(),
            service: "plant".into(),
            pid: 4242,
            reason: m,
        };
        let text = e.to_string();
        assert!(text.contains("service plant (pid 4242)"), "{text}");
        // No such process.
        let err = Traced::stop_main_thread(i32::MAX).unwrap_err();
        assert!(
            err.contains("PTRACE_SEIZE") && err.contains("no such process"),
            "{err}"
        );
    }

    /// The child's counters, in memory shared with the test: [main thread, other thread].
    struct Counters(*mut AtomicU64);

    impl Counters {
        fn new() -> Self {
            // SAFETY: a fresh anonymous shared mapping of two u64 (zeroed by the kernel,
            // suitably aligned), shared with the forked child; never unmapped (test).
            let p = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    16,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED | libc::MAP_ANONYMOUS,
                    -1,
                    0,
                )
            };
            assert_ne!(p, libc::MAP_FAILED);
            Self(p.cast())
        }
        fn get(&self, i: usize) -> &AtomicU64 {
            // SAFETY: two AtomicU64 in the live mapping above.
            unsafe { &*self.0.add(i) }
        }
    }

    static CHILD_STOP: AtomicBool = AtomicBool::new(false);

    extern "C" fn child_on_sigterm(_: libc::c_int) {
        CHILD_STOP.store(true, Ordering::SeqCst);
    }

    extern "C" fn child_other_thread(arg: *mut libc::c_void) -> *mut libc::c_void {
        // SAFETY: `arg` is the second counter of the shared mapping.
        let c = unsafe { &*arg.cast::<AtomicU64>() };
        let ms = libc::timespec {
            tv_sec: 0,
            tv_nsec: 1_000_000,
        };
        loop {
            c.fetch_add(1, Ordering::SeqCst);
            // SAFETY: nanosleep(2) reads `ms`; the remainder pointer may be null.
            unsafe { libc::nanosleep(&ms, std::ptr::null_mut()) };
        }
    }

    /// The forked child: its main thread (tid = pid) and one other thread count every ms;
    /// SIGTERM sets a flag (in whichever thread the kernel picks) that the main thread
    /// checks: it exits with code 0 then.
    fn child_main(c: &Counters) -> ! {
        let ms = libc::timespec {
            tv_sec: 0,
            tv_nsec: 1_000_000,
        };
        // SAFETY: only async-signal-safe calls or raw system calls after fork(2) in a
        // multi-threaded process (sigaction, pthread_create — glibc resets its stack cache
        // in the child —, nanosleep, _exit); the handler only stores to an atomic.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = child_on_sigterm as extern "C" fn(libc::c_int) as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
            let mut t: libc::pthread_t = std::mem::zeroed();
            if libc::pthread_create(
                &mut t,
                std::ptr::null(),
                child_other_thread,
                c.0.add(1).cast(),
            ) != 0
            {
                libc::_exit(3);
            }
            loop {
                if CHILD_STOP.load(Ordering::SeqCst) {
                    libc::_exit(0);
                }
                c.get(0).fetch_add(1, Ordering::SeqCst);
                libc::nanosleep(&ms, std::ptr::null_mut());
            }
        }
    }

    /// Forks a child that runs [`child_main`] on `c`.
    fn fork_child(c: &Counters) -> i32 {
        // SAFETY: fork(2); the child runs only `child_main` (see there) and never returns.
        let pid = unsafe { libc::fork() };
        assert!(pid >= 0, "fork: {}", std::io::Error::last_os_error());
        if pid == 0 {
            child_main(c);
        }
        pid
    }

    /// Waits until `cond` holds; the bound only keeps a broken test from hanging (it is not
    /// a timing assertion).
    fn wait_until(what: &str, mut cond: impl FnMut() -> bool) {
        let start = Instant::now();
        while !cond() {
            assert!(start.elapsed() < Duration::from_secs(120), "never: {what}");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Kills and reaps the forked child when the test ends (also on a failed assertion).
    struct KillOnDrop(i32);

    impl Drop for KillOnDrop {
        fn drop(&mut self) {
            let mut status = 0;
            // SAFETY: kill(2) and waitpid(2) on our own forked child; if it was reaped
            // already, both fail harmlessly (no other process of ours has its pid yet:
            // the pid is not reused before the reap).
            unsafe {
                if libc::waitpid(self.0, &mut status, libc::WNOHANG | libc::__WALL) == 0 {
                    libc::kill(self.0, libc::SIGKILL);
                    libc::waitpid(self.0, &mut status, libc::__WALL);
                }
            }
        }
    }

    /// What `std::process::Child::try_wait` sees: `waitpid(pid, WNOHANG)`.
    fn try_wait(pid: i32) -> Option<i32> {
        let mut status = 0;
        // SAFETY: waitpid(2) writes one int into `status`.
        let r = unsafe { libc::waitpid(pid, &mut status, libc::WNOHANG) };
        assert!(r >= 0, "waitpid: {}", std::io::Error::last_os_error());
        (r == pid).then_some(status)
    }

    /// The state letter of the child's thread `tid` in /proc (`t`: tracing stop).
    fn thread_state(pid: i32, tid: i32) -> char {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/stat")).unwrap();
        let after = &stat[stat.rfind(')').unwrap() + 2..];
        after.chars().next().unwrap()
    }

    #[test]
    fn a_hang_stops_the_main_thread_only_and_the_child_still_exits_on_sigterm_after_the_detach() {
        let c = Counters::new();
        let pid = fork_child(&c);
        let _reap = KillOnDrop(pid);
        let (main, other) = (c.get(0), c.get(1));
        let n = |a: &AtomicU64| a.load(Ordering::SeqCst);
        wait_until("both threads count", || n(main) > 10 && n(other) > 10);

        // 1. Hang: the main thread stops, the other runs on; the parent's reaping sees
        // nothing (the ptrace-stop was consumed).
        let t = Traced::stop_main_thread(pid).unwrap();
        assert_eq!(try_wait(pid), None, "a hung child is not an exited one");
        assert!(
            t.describe_stop().contains("PTRACE_EVENT_STOP"),
            "{}",
            t.describe_stop()
        );
        assert_eq!(thread_state(pid, pid), 't', "main thread in a tracing stop");
        let m0 = n(main);
        let o0 = n(other);
        wait_until("the other thread counts on", || n(other) > o0 + 200);
        assert_eq!(n(main), m0, "the main thread did not run");
        assert_eq!(try_wait(pid), None, "a hung child is not an exited one");
        // A second tracer is refused, naming the first.
        let again = Traced::stop_main_thread(pid).unwrap_err();
        assert!(again.contains("already traced by pid"), "{again}");
        assert!(t.detach().unwrap(), "detached");
        wait_until("the main thread runs again", || n(main) > m0 + 10);

        // 2. Dropping the hang detaches too.
        let t = Traced::stop_main_thread(pid).unwrap();
        let m1 = n(main);
        let o1 = n(other);
        wait_until("the other thread counts on", || n(other) > o1 + 100);
        assert_eq!(n(main), m1);
        drop(t);
        wait_until("the main thread runs again after the drop", || {
            n(main) > m1 + 10
        });

        // 3. SIGTERM during a hang: the child does not exit while hung, and does after the
        // detach (its main thread saw the flag the handler set).
        let t = Traced::stop_main_thread(pid).unwrap();
        let m2 = n(main);
        // SAFETY: kill(2) on our own child, not yet reaped.
        unsafe { libc::kill(pid, libc::SIGTERM) };
        let o2 = n(other);
        wait_until("the other thread counts on", || n(other) > o2 + 200);
        assert_eq!(n(main), m2, "hung: the main thread did not run");
        assert_eq!(try_wait(pid), None, "still alive while hung");
        assert!(t.detach().unwrap(), "detached");
        let mut status = None;
        wait_until("the child exits after the detach", || {
            status = try_wait(pid);
            status.is_some()
        });
        let status = status.unwrap();
        assert!(
            libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
            "exited by its main thread on the SIGTERM flag, status {status:#x}"
        );
    }

    #[test]
    fn a_hung_child_that_is_killed_has_nothing_to_detach_and_its_exit_stays_its_parents() {
        let c = Counters::new();
        let pid = fork_child(&c);
        let _reap = KillOnDrop(pid);
        wait_until("the main thread counts", || {
            c.get(0).load(Ordering::SeqCst) > 10
        });
        let t = Traced::stop_main_thread(pid).unwrap();
        // SAFETY: kill(2) on our own child, not yet reaped.
        unsafe { libc::kill(pid, libc::SIGKILL) };
        wait_until("the child is a zombie", || !alive(pid));
        assert!(!t.detach().unwrap(), "nothing to detach");
        // The exit is still ours to reap (once every thread of it has gone).
        let mut status = None;
        wait_until("the parent reaps the killed child", || {
            status = try_wait(pid);
            status.is_some()
        });
        let status = status.unwrap();
        assert!(
            libc::WIFSIGNALED(status) && libc::WTERMSIG(status) == libc::SIGKILL,
            "{status:#x}"
        );
    }

    /// `rig inject`'s options as clap parses them.
    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: InjectArgs,
    }

    fn parse(args: &[&str]) -> Result<InjectArgs, String> {
        use clap::Parser;
        Cli::try_parse_from(std::iter::once("rig-inject").chain(args.iter().copied()))
            .map(|c| c.args)
            .map_err(|e| e.to_string())
    }

    fn problems(args: &[&str]) -> Vec<String> {
        parse(args).unwrap().problems()
    }

    #[test]
    fn negative_numbers_reach_the_check_which_names_the_option_and_its_range() {
        let cases: [(&[&str], &str); 6] = [
            (
                &["--kind", "drop", "--probability", "1", "--for", "-1"],
                "--for -1 is out of range: expected a positive, finite number of seconds",
            ),
            (
                &["--kind", "drop", "--probability", "1", "--after", "-5"],
                "--after -5 is out of range: expected seconds in [0, 86400]",
            ),
            (
                &["--kind", "babble", "--node", "grip", "--rate", "-5"],
                "--rate -5 is out of range: expected a rate per second in (0, 100000]",
            ),
            (
                &["--kind", "delay", "--delay", "-1"],
                "--delay -1 is out of range: expected seconds in (0, 60]",
            ),
            (
                &["--kind", "drop", "--probability", "-0.5"],
                "--probability -0.5 is out of range: expected a probability in [0, 1]",
            ),
            (
                &["--kind", "drop", "--probability", "1", "--for=-1"],
                "--for -1 is out of range: expected a positive, finite number of seconds",
            ),
        ];
        for (args, want) in cases {
            let p = problems(args);
            assert_eq!(p, vec![want.to_string()], "{args:?}");
        }
        // The options that the parser checks name themselves too.
        let e = parse(&["--kind", "corrupt", "--probability", "1", "--bits", "-1"]).unwrap_err();
        assert!(
            e.contains("--bits")
                && e.contains("-1 is out of range: expected an integer in [1, 64]"),
            "{e}"
        );
        let e = parse(&["--kind", "drop", "--probability", "1", "--id", "-1"]).unwrap_err();
        assert!(
            e.contains("--id") && e.contains("-1 is out of range"),
            "{e}"
        );
        // Valid options: nothing to say.
        assert!(problems(&["--kind", "drop", "--probability", "1", "--id", "0x183"]).is_empty());
    }

    #[test]
    fn option_problems_are_sentences_that_name_the_options() {
        let p = problems(&["--kind", "drop", "--node", "motor"]);
        assert_eq!(
            p,
            vec![
                "--node is not used by --kind drop (only by --kind silence, babble, bus-off)"
                    .to_string(),
                "--kind drop needs --probability (a probability in [0, 1])".to_string(),
            ]
        );
        let p = problems(&["--kind", "pause"]);
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(
            p[0].starts_with("--kind pause needs --service (one of rig-emu, sensors"),
            "{p:?}"
        );
        let p = problems(&["--kind", "stall", "--service", "sensors"]);
        assert_eq!(
            p,
            vec!["--service \"sensors\" is not valid: expected plant (the 1 kHz loop)".to_string()]
        );
        let p = problems(&[
            "--kind",
            "topic-value",
            "--topic",
            "impedance",
            "--field",
            "x",
            "--value",
            "-inf",
            "--frame-id",
            "0x100",
        ]);
        assert!(
            p.contains(
                &"--frame-id is not used by --kind topic-value (only by --kind babble)".to_string()
            ),
            "{p:?}"
        );
        assert!(
            p.iter().any(|l| l
                .starts_with("--field \"x\" is not valid: expected a field of topic impedance")),
            "{p:?}"
        );
        let p = problems(&["--kind", "kill", "--service", "plant", "--name", "Bad Name"]);
        assert_eq!(
            p,
            vec![
                "--name \"Bad Name\" is not valid: expected 1-64 characters of [a-z0-9_-]"
                    .to_string()
            ]
        );
        // No message mentions a scenario-file key.
        let all = problems(&[
            "--kind", "delay", "--node", "motor", "--bits", "3", "--for", "0",
        ]);
        assert_eq!(all.len(), 4, "{all:?}");
        for line in &all {
            assert!(!line.contains("faults["), "{line}");
            assert!(!line.contains("_s ") && !line.contains("rate_hz"), "{line}");
        }
    }

    #[test]
    fn can_ids_follow_one_rule_on_id_and_frame_id() {
        for id in ["0x183", "0x7FF", "0x9999", "0x1FFFFFFF"] {
            assert!(
                problems(&["--kind", "drop", "--probability", "1", "--id", id]).is_empty(),
                "--id {id}"
            );
            assert!(
                problems(&[
                    "--kind",
                    "babble",
                    "--node",
                    "grip",
                    "--rate",
                    "10",
                    "--frame-id",
                    id
                ])
                .is_empty(),
                "--frame-id {id}"
            );
        }
        let rule = "expected a standard id (at most 0x7FF) or an extended id (at most 0x1FFFFFFF)";
        assert_eq!(
            problems(&["--kind", "drop", "--probability", "1", "--id", "0x20000000"]),
            vec![format!("--id 0x20000000 is out of range: {rule}")]
        );
        assert_eq!(
            problems(&[
                "--kind",
                "babble",
                "--node",
                "grip",
                "--rate",
                "10",
                "--frame-id",
                "0x20000000"
            ]),
            vec![format!("--frame-id 0x20000000 is out of range: {rule}")]
        );
        // A babbled id above 0x7FF is an extended frame, up to 0x7FF a standard one.
        let mut f = FaultInjection::new("b", FaultKind::Babble, 0.0, 1.0);
        f.node = Some(FaultNode::Grip);
        f.frame_id = Some(0x9999);
        let frame = babble_frame(&f).unwrap();
        assert!(frame.is_extended() && frame.raw_id() == 0x9999, "{frame:?}");
        f.frame_id = Some(0x7FF);
        let frame = babble_frame(&f).unwrap();
        assert!(!frame.is_extended() && frame.raw_id() == 0x7FF, "{frame:?}");
        f.frame_id = None;
        assert_eq!(babble_frame(&f).unwrap().raw_id(), 0x704);
        f.frame_id = Some(0x2000_0000);
        assert!(babble_frame(&f).is_none());
        // Bus faults match by raw id: an extended id goes to the bus's fault block as is.
        let mut d = FaultInjection::new("d", FaultKind::Drop, 0.0, 1.0);
        d.probability = Some(1.0);
        d.ids = vec![0x9999];
        let c = bus_config(&d, 0, 0);
        assert_eq!(c.target_ids, vec![0x9999]);
        c.validate().unwrap();
    }

    #[test]
    fn faults_that_could_never_take_effect_are_refused_naming_the_fault_and_why() {
        let services = |extra: &[ServiceId]| -> Vec<ServiceId> {
            let mut v = vec![
                ServiceId::Emulator,
                ServiceId::Sensors,
                ServiceId::Plant,
                ServiceId::MotorDriver,
                ServiceId::Modulator,
            ];
            v.extend_from_slice(extra);
            v
        };
        let run = RunInfo {
            duration_s: Some(1.0),
            services: services(&[]),
        };
        let mut late = FaultInjection::new("late", FaultKind::Drop, 5.0, 6.0);
        late.probability = Some(1.0);
        let e = refuse_ineffective(std::slice::from_ref(&late), &run)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("fault \"late\" (kind drop) would never take effect")
                && e.contains("from_s = 5 s, at or after the end of the run (duration 1 s)"),
            "{e}"
        );
        // At the end exactly: never; just before: it does.
        late.from_s = 1.0;
        assert!(refuse_ineffective(std::slice::from_ref(&late), &run).is_err());
        late.from_s = 0.999;
        refuse_ineffective(std::slice::from_ref(&late), &run).unwrap();
        // Without a duration (real time until stopped, rig inject), any start.
        late.from_s = 5.0;
        let open = RunInfo {
            duration_s: None,
            services: services(&[]),
        };
        refuse_ineffective(std::slice::from_ref(&late), &open).unwrap();

        for kind in [FaultKind::Kill, FaultKind::Pause, FaultKind::Hang] {
            let mut f = FaultInjection::new("rec", kind, 0.5, 0.6);
            f.service = Some("recorder".into());
            let e = refuse_ineffective(std::slice::from_ref(&f), &run)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("fault \"rec\" (kind {})", kind.name()))
                    && e.contains("service recorder does not run")
                    && e.contains("rig up --record DIR"),
                "{e}"
            );
            let recorded = RunInfo {
                duration_s: Some(1.0),
                services: services(&[ServiceId::Recorder]),
            };
            refuse_ineffective(std::slice::from_ref(&f), &recorded).unwrap();
        }
        let mut emu = FaultInjection::new("emu", FaultKind::Pause, 0.5, 0.6);
        emu.service = Some("rig-emu".into());
        let hardware = RunInfo {
            duration_s: None,
            services: vec![ServiceId::Sensors, ServiceId::Plant],
        };
        let e = refuse_ineffective(&[emu], &hardware)
            .unwrap_err()
            .to_string();
        assert!(e.contains("rig-emu does not run with --hardware"), "{e}");
    }

    #[test]
    fn cli_values_parse() {
        assert_eq!(parse_id("0x183"), Ok(0x183));
        assert_eq!(parse_id("387"), Ok(387));
        assert!(parse_id("0xZZ").is_err());
        assert_eq!(parse_kind("topic-value"), Ok(FaultKind::TopicValue));
        assert!(parse_kind("explode").unwrap_err().contains("explode"));
        assert_eq!(parse_node("motor"), Ok(FaultNode::Motor));
        assert_eq!(parse_kind("error-frame"), Ok(FaultKind::ErrorFrame));
        assert_eq!(parse_kind("hang"), Ok(FaultKind::Hang));
        assert_eq!(parse_error_class("bus-off"), Ok(FaultErrorClass::BusOff));
        assert_eq!(
            parse_error_class("error-passive"),
            Ok(FaultErrorClass::ErrorPassive)
        );
        let e = parse_error_class("warning").unwrap_err();
        assert!(e.contains("warning") && e.contains("bus-off"), "{e}");
    }
}
