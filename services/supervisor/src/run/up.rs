//! `rig up`: the rig as separate processes.
//!
//! 1. Resolve the scenario and configuration exactly as every service will
//!    ([`rig_service::CommonArgs::resolve`]); refuse to start on a domain where a rig runs;
//!    remove what a crashed earlier run left in the domain.
//! 2. Open the supervisor's node (`rig`, its pid is how `rig down` finds it), the
//!    [`Monitor`]'s readers (before any service starts, so nothing is missed) and, in real
//!    time, the bus (to drive the safe state and watch the motor node).
//! 3. Start the services in phase order (`rig-emu` unless `--hardware`, `sensors`, `plant`,
//!    `motor-driver`, `modulator`), each in its own process group, and wait until every
//!    heartbeat says `Running`. A service that exits or stays silent is named, with its exit
//!    status, and the rig is stopped.
//! 4. Run:
//!    * *real time*: watch the children (`waitpid`) and their heartbeats every
//!      `host.supervisor.poll_period_s`, read the topics (and record them), print the status
//!      block; until the scenario's duration (or `--duration`; 0 = no limit) has passed,
//!      Ctrl-C/SIGTERM, or a service's death.
//!    * *lock-step*: be the [`LockstepRunner`]: every step of the scenario's duration (or
//!      `--duration`), all five phases in order, then the finish step (every service drives
//!      its part of the safe state and exits). A phase that times out means a service died
//!      or hangs: the supervisor names it.
//! 5. Stop: in real time the safe state first ([`drive_safe_state`]: `EStop_Host` frames
//!    until the motor node reports zero applied duty), then SIGTERM to every service, a
//!    bounded reap, SIGKILL for stragglers, and the domain's files are removed.

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rig_can::AnyBus;
use rig_config::host::SupervisorService;
use rig_config::{ClockMode, RigConfig};
use rig_contract::ServiceId;
use rig_contract::ipc::{Domain, LockstepRunner, Participant};
use rig_core::{Clock, MonotonicClock};
use rig_protocol::EStopReason;
use rig_service::{CommonArgs, Resolved, secs};

use crate::SupervisorError;
use crate::record::Recorder;
use crate::run::children::{ServiceChild, bin_dir, describe_status, find_binary, stop_all};
use crate::run::domain::{claim_domain, release_domain};
use crate::run::end::ServiceEnd;
use crate::run::safe_state::drive_safe_state;
use crate::run::status::Monitor;

/// The socketcand port `rig-emu` serves the virtual bus on by default.
pub const DEFAULT_SOCKETCAND_PORT: u16 = 29536;

/// `rig up`'s options.
#[derive(Debug, Clone, clap::Args)]
pub struct UpArgs {
    /// The options every service takes (handed on to each).
    #[command(flatten)]
    pub common: CommonArgs,
    /// Stop after this long: wall-clock seconds in real time (0: until Ctrl-C), simulated
    /// seconds in lock-step [default: the scenario's duration_s].
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Record the run into DIR: the `recorder` process writes every topic and the CAN
    /// traffic to DIR/run.rigrec; afterwards DIR gets one CSV per topic (rig_state.csv in the
    /// format of `rig sim --out`) and can.log (candump -L). See docs/data.md.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// With `--record DIR`: replace a recording (and its exports) already in DIR; without
    /// it, `rig up` refuses such a DIR before it starts anything.
    #[arg(long, requires = "record")]
    pub force: bool,
    /// TCP port (127.0.0.1) of the socketcand server that `rig-emu` runs on the virtual bus.
    #[arg(long, default_value_t = DEFAULT_SOCKETCAND_PORT)]
    pub socketcand_port: u16,
    /// Run `rig-emu` without its socketcand server.
    #[arg(long)]
    pub no_socketcand: bool,
    /// Print the status block every this many seconds, 0 = never [default:
    /// host.supervisor.status_period_s].
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub status_every: Option<f64>,
    /// Directory of the services' binaries [default: the directory of `rig`].
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
}

/// Why the run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum EndReason {
    /// SIGINT or SIGTERM to the supervisor.
    Signal,
    /// The run's duration (real time) elapsed.
    Duration,
    /// The lock-step run reached its last step.
    Completed,
    /// A service exited, or went silent.
    ServiceDied {
        /// The service (the supervisor itself when it failed).
        service: ServiceId,
        /// How it ended: its exit status, or how it hung.
        end: ServiceEnd,
    },
    /// The run went its length but could not do its job ([`Monitor::job_failures`]).
    JobFailed {
        /// What failed, one sentence each.
        failures: Vec<String>,
    },
}

impl EndReason {
    /// How the run ended, as the recording states it ([`rig_recorder::RunEnd`]).
    pub fn run_end(&self) -> rig_recorder::RunEnd {
        use rig_recorder::EndHow;
        let (how, detail) = match self {
            EndReason::Signal => (
                EndHow::Stopped,
                "stopped by SIGINT/SIGTERM (Ctrl-C or rig down)".to_string(),
            ),
            EndReason::Duration => (EndHow::Planned, "duration elapsed".to_string()),
            EndReason::Completed => (EndHow::Planned, "lock-step run completed".to_string()),
            EndReason::ServiceDied {
                service: ServiceId::Supervisor,
                end,
            } => (
                EndHow::SupervisorFailed,
                format!("the supervisor failed: {end}"),
            ),
            EndReason::ServiceDied { service, end } => (
                EndHow::ServiceEnded,
                format!("service {} {} ({end})", service.name(), end.died_or_hung()),
            ),
            EndReason::JobFailed { failures } => (
                EndHow::JobFailed,
                format!("the run could not do its job: {}", failures.join("; ")),
            ),
        };
        rig_recorder::RunEnd { how, detail }
    }
}

fn duration_arg(name: &'static str, v: f64) -> Result<Duration, SupervisorError> {
    let shown = rig_config::fmt_num(v);
    if !v.is_finite() || v < 0.0 {
        return Err(SupervisorError::Setup {
            what: format!("--{name} {shown}"),
            reason: "expected a non-negative, finite number of seconds".into(),
        });
    }
    if v > rig_config::MAX_RUN_S {
        return Err(SupervisorError::Setup {
            what: format!("--{name} {shown}"),
            reason: format!(
                "at most {} s (a day): {}",
                rig_config::fmt_num(rig_config::MAX_RUN_S),
                rig_config::RUN_TIME_SOURCE
            ),
        });
    }
    Duration::try_from_secs_f64(v).map_err(|e| SupervisorError::Setup {
        what: format!("--{name} {shown}"),
        reason: e.to_string(),
    })
}

/// Pins this process (and so every child it starts afterwards) to the CPU it runs on now;
/// returns that CPU. `host.supervisor.lockstep_one_cpu` says why.
fn pin_to_current_cpu() -> Result<usize, String> {
    // SAFETY: sched_getcpu has no preconditions.
    let cpu = unsafe { libc::sched_getcpu() };
    let cpu = usize::try_from(cpu).map_err(|_| std::io::Error::last_os_error().to_string())?;
    // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET writes inside it for
    // cpu < CPU_SETSIZE, which sched_getcpu's result is; sched_setaffinity reads
    // size_of::<cpu_set_t>() bytes of it.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error().to_string());
    }
    Ok(cpu)
}

/// The services of a run with their lock-step phase ([`rig_core::PHASES`]), in phase order
/// except that the recorder of a recorded run comes first: it runs before anything is
/// published.
pub fn services_of(hardware: bool, recorded: bool) -> Vec<Participant> {
    let mut v = rig_core::phase::participants(hardware, recorded);
    if let Some(i) = v.iter().position(|&(s, _)| s == ServiceId::Recorder) {
        let rec = v.remove(i);
        v.insert(0, rec);
    }
    v
}

/// A started rig: children, monitor, and what stops it.
struct Rig {
    resolved: Resolved,
    children: Vec<ServiceChild>,
    monitor: Monitor,
    recorder: Option<Recorder>,
    stop: Arc<AtomicBool>,
    status_every: Option<Duration>,
    last_status: Instant,
    /// The scenario's `[[faults]]` (none: `None`).
    injector: Option<crate::inject::Injector>,
    /// The writer of the supervisor's own faults (topic deadlines, a dead or hung service),
    /// open for the whole run: a writer opened only when a service has died would publish
    /// and vanish before the readers (recorder, monitor) ever connected to it.
    faults: Option<rig_contract::ipc::Writer<rig_contract::Fault>>,
    /// Lock-step: the simulated time of the last step run (the stamp of the supervisor's
    /// faults); `None` in real time.
    sim_t_ns: Option<u64>,
    /// The run's info ([`crate::info`]), published before any service started.
    info: Option<rig_contract::ipc::Writer<rig_contract::RigInfo>>,
    /// The supervisor's board ([`Rig::publish_board`]).
    board: Option<BoardWriter>,
}

/// The writer of the supervisor's board and what it published last.
struct BoardWriter {
    writer: rig_contract::ipc::Writer<rig_contract::SupervisorBoard>,
    last: Option<rig_contract::SupervisorBoard>,
    /// What the last board was built from (fault messages, safety states, ended services).
    last_inputs: (u64, u64, usize),
    last_at: Instant,
    every: Duration,
}

impl Rig {
    fn sup(&self) -> &SupervisorService {
        &self.resolved.config.host.supervisor
    }

    fn services(&self) -> Vec<ServiceId> {
        self.children.iter().map(|c| c.service).collect()
    }

    /// The first child that exited, with its status.
    fn dead_child(&mut self) -> Option<EndReason> {
        self.children.iter_mut().find_map(|c| {
            c.try_wait().map(|s| EndReason::ServiceDied {
                service: c.service,
                end: ServiceEnd::Exited(describe_status(&s)),
            })
        })
    }

    /// The first child whose heartbeat is older than `host.supervisor.heartbeat_silent_after_s`,
    /// or whose heartbeats have shown no main-loop iteration for that long, both at `now`:
    /// the start of the poll that just read the heartbeats (never a later time, so that a
    /// stall of the supervisor itself after that poll does not age its children).
    fn silent_child(&self, now: u64) -> Option<EndReason> {
        let limit = secs(self.sup().heartbeat_silent_after_s);
        self.children.iter().find_map(|c| {
            let b = self.monitor.beats.get(&c.service)?;
            let silent = Duration::from_nanos(now.saturating_sub(b.rx_ns));
            if silent > limit {
                return Some(EndReason::ServiceDied {
                    service: c.service,
                    end: ServiceEnd::HeartbeatSilent {
                        for_s: silent.as_secs_f64(),
                    },
                });
            }
            let stuck = b.stuck_for(now).filter(|d| *d > limit)?;
            Some(EndReason::ServiceDied {
                service: c.service,
                end: ServiceEnd::LoopStuck {
                    for_s: stuck.as_secs_f64(),
                    iterations: b.last.iterations,
                },
            })
        })
    }

    /// Real time: the topic deadlines' fault, published when the set of silent services
    /// changes.
    fn check_deadlines(&mut self, deadlines: &mut crate::run::safety::TopicDeadlines, now: u64) {
        let running = self.services();
        let receipts: Vec<_> = self
            .monitor
            .topic_receipts()
            .into_iter()
            .filter(|(s, _)| running.contains(s))
            .collect();
        let Some(w) = self.faults.as_mut() else {
            return;
        };
        if let Some(f) = deadlines.check(now, &receipts)
            && let Err(e) = w.publish(f)
        {
            tracing::warn!("rig: publishing the topic-deadline fault: {e}");
        }
        // Late readers (`rig status`) get the supervisor's faults at once.
        if let Err(e) = w.update_connections() {
            tracing::debug!("rig: {e}");
        }
    }

    fn poll(&mut self) -> Result<(), SupervisorError> {
        self.monitor.poll(self.recorder.as_mut())
    }

    /// Books a service that died or hung in the monitor (status block, board).
    fn mark_ended(&mut self, service: ServiceId, end: &ServiceEnd) {
        self.monitor
            .mark_ended(service, end.is_hang(), &end.to_string());
    }

    /// Publishes the supervisor's board when it changed, and at least every
    /// `host.supervisor.poll_period_s` (wall time); hands the run's info and the board to
    /// readers that joined since (`rig status`, `rig estop`, ...).
    fn publish_board(&mut self) {
        let Some(bw) = self.board.as_mut() else {
            return;
        };
        let due = bw.last_at.elapsed() >= bw.every;
        let m = &self.monitor;
        let inputs = (m.fault_board.seen, m.safety_states_seen, m.ended.len());
        if !due && bw.last.is_some() && inputs == bw.last_inputs {
            return;
        }
        bw.last_inputs = inputs;
        let services: Vec<ServiceId> = self.children.iter().map(|c| c.service).collect();
        let mut b = self.monitor.board(&services, rig_core::monotonic_ns());
        if !due && bw.last.is_some_and(|l| l == b) {
            return;
        }
        bw.last = Some(b);
        b.stamp.t_ns = self.sim_t_ns.unwrap_or_else(rig_core::monotonic_ns);
        if let Err(e) = bw.writer.publish(b) {
            tracing::warn!("rig: publishing the supervisor's board: {e}");
        }
        if due {
            bw.last_at = Instant::now();
            if let Err(e) = bw.writer.update_connections() {
                tracing::debug!("rig: {e}");
            }
            if let Some(w) = self.info.as_ref()
                && let Err(e) = w.update_connections()
            {
                tracing::debug!("rig: {e}");
            }
        }
    }

    /// Applies the scenario's faults due at `t_ns` since the start of the run.
    fn inject(&mut self, t_ns: u64) -> Result<(), SupervisorError> {
        let Some(inj) = self.injector.as_mut() else {
            return Ok(());
        };
        let pids = self
            .children
            .iter()
            .filter(|c| c.exited.is_none())
            .map(|c| (c.service, c.pid() as i32))
            .collect();
        inj.at(t_ns, &pids)?;
        Ok(())
    }

    fn maybe_status(&mut self) {
        if let Some(every) = self.status_every
            && self.last_status.elapsed() >= every
        {
            self.last_status = Instant::now();
            print!("rig: status\n{}", self.monitor.report(&self.services()));
        }
    }

    /// Waits until every child's heartbeat says `Running`.
    fn wait_running(&mut self) -> Result<(), SupervisorError> {
        let timeout = secs(self.sup().start_timeout_s);
        let start = Instant::now();
        loop {
            if let Some(EndReason::ServiceDied { service, end }) = self.dead_child() {
                return Err(SupervisorError::StartUp {
                    service: service.name(),
                    reason: format!("it exited during start-up ({end})"),
                });
            }
            self.monitor.poll_heartbeats()?;
            let waiting: Vec<&'static str> = self
                .children
                .iter()
                .filter(|c| {
                    self.monitor.beats.get(&c.service).is_none_or(|b| {
                        b.last.state != rig_contract::ServiceStateCode::Running as u8
                    })
                })
                .map(|c| c.service.name())
                .collect();
            if waiting.is_empty() {
                return Ok(());
            }
            if self.stop.load(Ordering::Acquire) {
                return Err(SupervisorError::StartUp {
                    service: waiting[0],
                    reason: "interrupted (SIGINT/SIGTERM) during start-up".into(),
                });
            }
            if start.elapsed() >= timeout {
                return Err(SupervisorError::StartUp {
                    service: waiting[0],
                    reason: format!(
                        "no `Running` heartbeat within host.supervisor.start_timeout_s = {} s (waiting for: {})",
                        self.sup().start_timeout_s,
                        waiting.join(", ")
                    ),
                });
            }
            self.monitor.wait_heartbeat(Duration::from_millis(50))?;
        }
    }

    fn run_real_time(&mut self, duration: Option<Duration>) -> Result<EndReason, SupervisorError> {
        let poll = secs(self.sup().poll_period_s);
        let start = Instant::now();
        let mut deadlines = crate::run::safety::TopicDeadlines::new(
            secs(self.sup().topic_deadline_s),
            rig_core::monotonic_ns(),
        );
        loop {
            if self.stop.load(Ordering::Acquire) {
                return Ok(EndReason::Signal);
            }
            if let Some(d) = duration
                && start.elapsed() >= d
            {
                return Ok(EndReason::Duration);
            }
            if let Some(dead) = self.dead_child() {
                return Ok(dead);
            }
            self.inject(u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX))?;
            // Silence is judged at the poll's start, and only after a poll that did not
            // stall: a supervisor stopped or descheduled during its poll (SIGSTOP, a VM stall)
            // would otherwise take its own pause for its children's silence. The next,
            // prompt poll judges.
            let polled = rig_core::monotonic_ns();
            self.poll()?;
            let prompt = rig_core::monotonic_ns().saturating_sub(polled) < poll.as_nanos() as u64;
            if prompt {
                if let Some(silent) = self.silent_child(polled) {
                    return Ok(silent);
                }
                self.check_deadlines(&mut deadlines, polled);
            }
            self.publish_board();
            self.maybe_status();
            std::thread::sleep(poll);
        }
    }

    fn run_lockstep(
        &mut self,
        runner: &mut LockstepRunner,
        steps: u64,
        step_ns: u64,
    ) -> Result<EndReason, SupervisorError> {
        let phase_timeout = secs(self.sup().lockstep_phase_timeout_s);
        runner
            .wait_connected(secs(self.sup().start_timeout_s))
            .map_err(|e| self.explain(e))?;
        let mut checked = Instant::now();
        let poll = secs(self.sup().poll_period_s);
        for step in 0..steps {
            if self.stop.load(Ordering::Acquire) {
                return Ok(EndReason::Signal);
            }
            self.inject(step * step_ns)?;
            self.sim_t_ns = Some(step * step_ns);
            // A participant that dies ends the step within a poll period (not the phase
            // timeout): `explain` then names it.
            let children = &mut self.children;
            let mut watch = || match children.iter_mut().find_map(|c| {
                c.try_wait()
                    .map(|s| format!("{} exited ({})", c.service.name(), describe_status(&s)))
            }) {
                Some(reason) => Err(reason),
                None => Ok(()),
            };
            runner
                .run_step_watched(step, step * step_ns, false, phase_timeout, poll, &mut watch)
                .map_err(|e| self.explain(e))?;
            self.poll()?;
            self.publish_board();
            if checked.elapsed() >= poll {
                checked = Instant::now();
                if let Some(dead) = self.dead_child() {
                    return Ok(dead);
                }
                self.maybe_status();
            }
        }
        // The finish step: every service drives its part of the safe state and exits.
        runner
            .run_step(steps, steps * step_ns, true, phase_timeout)
            .map_err(|e| self.explain(e))?;
        self.poll()?;
        Ok(EndReason::Completed)
    }

    /// Publishes the supervisor's fault for a service that died (`service-dead`) or hung
    /// (`service-hung`, [`ServiceEnd::is_hang`]), stamped with the run's clock (simulated
    /// time in lock-step); logs it, and a failure to publish.
    fn publish_service_fault(&mut self, service: ServiceId, end: &ServiceEnd) {
        use rig_contract::FaultCode;
        let code = if end.is_hang() {
            FaultCode::ServiceHung
        } else {
            FaultCode::ServiceDead
        };
        let t_ns = self.sim_t_ns.unwrap_or_else(rig_core::monotonic_ns);
        let f = rig_contract::safety::FaultTracker::new(ServiceId::Supervisor).fault(
            code,
            true,
            t_ns,
            service as u64,
            0.0,
            0.0,
        );
        let name = service.name();
        tracing::error!(fault = %f.describe(), "rig: service {name}: {end}");
        if let Some(w) = self.faults.as_mut()
            && let Err(e) = w.publish(f)
        {
            tracing::warn!("rig: publishing the fault of {name}: {e}");
        }
    }

    /// A lock-step failure, with the service that died if one did.
    fn explain(&mut self, e: rig_contract::ipc::IpcError) -> SupervisorError {
        // A dying process may need a moment to be reapable.
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(500) {
            if let Some(EndReason::ServiceDied { service, end }) = self.dead_child() {
                return SupervisorError::ServiceDied { service, end };
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        // Alive but silent in its phase: hung (a stopped or stuck process).
        if let rig_contract::ipc::IpcError::LockstepTimeout {
            step,
            timeout,
            missing,
            ..
        } = &e
            && let Some(service) = missing
                .first()
                .and_then(|m| ServiceId::ALL.into_iter().find(|s| s.name() == *m))
        {
            return SupervisorError::ServiceDied {
                service,
                end: ServiceEnd::NoLockstepAnswer {
                    step: *step,
                    timeout_s: timeout.as_secs_f64(),
                },
            };
        }
        e.into()
    }
}

/// Publishes the run's info ([`crate::info`]: bus, configuration, scenario, clock,
/// hardware, pid) and opens the board's writer, before any service starts.
fn open_run_topics(rig: &mut Rig, domain: &Domain, args: &UpArgs) -> Result<(), SupervisorError> {
    let info = crate::info::rig_info_of(
        &rig.resolved,
        args.common.scenario.as_deref(),
        args.common.config.as_deref(),
    )?;
    rig.info = Some(crate::info::publish(domain, info)?);
    rig.board = Some(BoardWriter {
        writer: domain.writer(rig_contract::SUPERVISOR_BOARD)?,
        last: None,
        last_inputs: (0, 0, 0),
        last_at: Instant::now(),
        every: secs(rig.sup().poll_period_s),
    });
    rig.publish_board();
    Ok(())
}

/// Installs the SIGINT/SIGTERM handler of the supervisor.
fn stop_flag() -> Result<Arc<AtomicBool>, SupervisorError> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Release)).map_err(|e| {
        SupervisorError::Setup {
            what: "installing the SIGINT/SIGTERM handler".into(),
            reason: e.to_string(),
        }
    })?;
    Ok(stop)
}

fn child_args(args: &UpArgs, resolved: &Resolved, service: ServiceId) -> Vec<OsString> {
    let mut v = args.common.to_args(resolved);
    if service == ServiceId::Emulator {
        if args.no_socketcand {
            v.push("--no-socketcand".into());
        } else {
            v.push("--socketcand-port".into());
            v.push(args.socketcand_port.to_string().into());
        }
        // The supervisor prints the status; rig-emu stays quiet.
        v.push("--status-every".into());
        v.push("0".into());
    }
    if service == ServiceId::Recorder
        && let Some(dir) = &args.record
    {
        v.extend(crate::offline::recording::child_args(dir));
    }
    v
}

/// Number of lock-step steps and the step length of a run.
fn lockstep_plan(resolved: &Resolved, seconds: f64) -> Result<(u64, u64), SupervisorError> {
    let hw = rig_emu::Hardware::new(
        &resolved.config,
        &rig_emu::DriverScenario::from_scenario(&resolved.scenario),
    )
    .map_err(|e| SupervisorError::Setup {
        what: "planning the lock-step run".into(),
        reason: e.to_string(),
    })?;
    let step_ns = hw.cycle_ns();
    let steps = (seconds * 1e9 / step_ns as f64).round() as u64;
    if steps == 0 {
        return Err(SupervisorError::Setup {
            what: format!("--duration {}", rig_config::fmt_num(seconds)),
            reason: format!(
                "shorter than one lock-step cycle (nodes.fast_cycle_s = {} s): the run would have no step",
                rig_config::fmt_num(rig_core::ns_to_secs(step_ns))
            ),
        });
    }
    Ok((steps, step_ns))
}

/// Before anything starts: the port `rig-emu`'s socketcand server will listen on
/// (127.0.0.1:`--socketcand-port`) must be free, or the emulator would fail after the rig's
/// domain and the first processes exist. Only where the server runs: the emulator in real
/// time (lock-step and `--hardware` runs have none), without `--no-socketcand`, and not on
/// port 0 (a free one is picked).
fn check_socketcand_port_free(args: &UpArgs, resolved: &Resolved) -> Result<(), SupervisorError> {
    if args.no_socketcand
        || args.socketcand_port == 0
        || resolved.hardware
        || resolved.clock == ClockMode::LockStep
    {
        return Ok(());
    }
    let addr = std::net::SocketAddr::from((std::net::Ipv4Addr::LOCALHOST, args.socketcand_port));
    match std::net::TcpListener::bind(addr) {
        Ok(probe) => {
            drop(probe);
            Ok(())
        }
        Err(e) => Err(SupervisorError::Setup {
            what: format!(
                "socketcand port {addr} (--socketcand-port {})",
                args.socketcand_port
            ),
            reason: format!(
                "cannot listen there ({e}), so rig-emu could not serve the virtual bus on it; \
                 stop what holds the port, pass --no-socketcand, or another port with \
                 --socketcand-port PORT (0 picks a free one). Nothing was started"
            ),
        }),
    }
}

/// `rig up`.
pub fn up(args: &UpArgs) -> Result<ExitCode, SupervisorError> {
    let resolved = args.common.resolve("rig")?;
    check_socketcand_port_free(args, &resolved)?;
    // Never over an earlier recording, and never a file: before anything starts.
    if let Some(dir) = &args.record {
        crate::offline::recording::prepare_record_dir(dir, args.force)?;
    }
    let seconds = args.duration.unwrap_or(resolved.scenario.duration_s);
    let duration = Some(duration_arg("duration", seconds)?).filter(|d| !d.is_zero());
    let status_every = match args.status_every {
        Some(s) => duration_arg("status-every", s)?,
        None => duration_arg(
            "status-every",
            resolved.config.host.supervisor.status_period_s,
        )?,
    };
    let status_every = (!status_every.is_zero()).then_some(status_every);
    let lockstep = resolved.clock == ClockMode::LockStep;
    if lockstep && resolved.hardware {
        return Err(SupervisorError::Setup {
            what: "--hardware with --clock lock-step".into(),
            reason: "lock-step runs need the emulated hardware on the virtual bus".into(),
        });
    }
    if lockstep && resolved.config.host.supervisor.lockstep_one_cpu {
        match pin_to_current_cpu() {
            Ok(cpu) => tracing::info!("rig: lock-step run pinned to CPU {cpu}"),
            Err(e) => tracing::warn!("rig: could not pin the lock-step run to one CPU: {e}"),
        }
    }
    let plan = if lockstep {
        if duration.is_none() {
            return Err(SupervisorError::Setup {
                what: format!("--duration {seconds}"),
                reason: "a lock-step run needs a positive duration".into(),
            });
        }
        Some(lockstep_plan(&resolved, seconds)?)
    } else {
        None
    };
    let dir = match &args.bin_dir {
        Some(d) => d.clone(),
        None => bin_dir()?,
    };
    let participants = services_of(resolved.hardware, args.record.is_some());
    let binaries: Vec<(ServiceId, PathBuf)> = participants
        .iter()
        .map(|&(s, _)| find_binary(&dir, s).map(|p| (s, p)))
        .collect::<Result<_, _>>()?;

    let domain_name = resolved.domain().to_string();
    claim_domain(&domain_name)?;
    let stop = stop_flag()?;
    let result = run_on_domain(
        args,
        &resolved,
        &domain_name,
        &participants,
        &binaries,
        stop,
        Settings {
            plan,
            duration,
            status_every,
        },
    );
    release_domain(&domain_name);
    match result? {
        EndReason::ServiceDied { service, end } => {
            eprintln!(
                "rig: service {} {} ({end}); the rig was stopped",
                service.name(),
                end.died_or_hung()
            );
            Ok(ExitCode::FAILURE)
        }
        EndReason::JobFailed { failures } => {
            eprintln!("rig: the run could not do its job: {}", failures.join("; "));
            Ok(ExitCode::FAILURE)
        }
        _ => Ok(ExitCode::SUCCESS),
    }
}

/// What `rig up` resolved from its options.
#[derive(Debug, Clone, Copy)]
struct Settings {
    plan: Option<(u64, u64)>,
    duration: Option<Duration>,
    status_every: Option<Duration>,
}

/// The run on a claimed domain: everything between claiming and releasing it.
fn run_on_domain(
    args: &UpArgs,
    resolved: &Resolved,
    domain_name: &str,
    participants: &[Participant],
    binaries: &[(ServiceId, PathBuf)],
    stop: Arc<AtomicBool>,
    settings: Settings,
) -> Result<EndReason, SupervisorError> {
    let Settings {
        plan,
        duration,
        status_every,
    } = settings;
    let lockstep = plan.is_some();
    let domain = Domain::open(domain_name, ServiceId::Supervisor.name())?;
    let mut monitor = Monitor::open(&domain)?;
    monitor.real_time = !lockstep;
    let mut runner = if lockstep {
        Some(LockstepRunner::new(&domain, participants)?)
    } else {
        None
    };
    let mut bus = if lockstep {
        None
    } else {
        Some(open_bus(&resolved.config)?)
    };
    // `--record`: the recorder process records; DIR's CSV files are exported from its
    // recording after the run (crate::offline::recording::after_run).
    let recorder: Option<Recorder> = None;
    let mut rig = Rig {
        resolved: resolved.clone(),
        children: Vec::new(),
        monitor,
        recorder,
        stop,
        status_every,
        last_status: Instant::now(),
        injector: if resolved.scenario.faults.is_empty() {
            None
        } else {
            Some(crate::inject::Injector::new(
                &domain,
                &resolved.config,
                &resolved.scenario.faults,
                resolved.scenario.seed,
                lockstep,
                &crate::inject::RunInfo {
                    duration_s: duration.map(|d| d.as_secs_f64()),
                    services: participants.iter().map(|&(s, _)| s).collect(),
                },
            )?)
        },
        faults: Some(domain.writer(rig_contract::FAULT)?),
        sim_t_ns: lockstep.then_some(0),
        info: None,
        board: None,
    };
    open_run_topics(&mut rig, &domain, args)?;
    println!(
        "rig: starting {} on domain {domain_name} ({}, {}, scenario {})",
        resolved.config.rig.name,
        rig_service::describe_bus(domain_name, &resolved.config.bus),
        if lockstep { "lock-step" } else { "real time" },
        resolved.scenario.name
    );
    let started = Instant::now();
    let outcome = start_and_run(&mut rig, args, binaries, runner.as_mut(), plan, duration);
    let ran_s = match rig.sim_t_ns {
        Some(t) => rig_core::ns_to_secs(t),
        None => started.elapsed().as_secs_f64(),
    };
    let mut end = match &outcome {
        Ok(end) => end.clone(),
        Err(SupervisorError::ServiceDied { service, end }) => EndReason::ServiceDied {
            service: *service,
            end: end.clone(),
        },
        Err(e) => EndReason::ServiceDied {
            service: ServiceId::Supervisor,
            end: ServiceEnd::SupervisorFailed(e.to_string()),
        },
    };
    // Faults end with the run (stopped services continued, babblers stopped).
    if let Some(inj) = rig.injector.as_mut() {
        inj.stop();
    }
    // Publish the fault (the motor driver latches, `rig status` shows it), then the safe
    // state.
    if let EndReason::ServiceDied { service, end } = &end {
        rig.publish_service_fault(*service, end);
        rig.mark_ended(*service, end);
        // On the board (`rig status`: the latch is unknown) before the safe state.
        rig.publish_board();
    }
    if let Some(bus) = bus.as_mut() {
        let (reason, detail) = match &end {
            EndReason::ServiceDied { service, .. } => (EStopReason::HeartbeatLost, *service as u8),
            _ => (EStopReason::SupervisorCommand, 0),
        };
        let sup = rig.sup().clone();
        let r = drive_safe_state(bus, &sup, reason, detail, || {
            if let Err(e) = rig.poll() {
                tracing::warn!("rig: reading the rig's topics during the safe state: {e}");
            }
            rig.publish_board();
        });
        match r.confirmed_after {
            Some(t) => println!(
                "rig: safe state: motor output zero {:.1} ms after the first of {} EStop_Host frames",
                t.as_secs_f64() * 1e3,
                r.estops_sent
            ),
            None => println!(
                "rig: safe state NOT confirmed: no MotorState with zero applied duty within host.supervisor.safe_state_timeout_s = {} s ({} EStop_Host frames sent)",
                rig.sup().safe_state_timeout_s,
                r.estops_sent
            ),
        }
    }
    let grace = secs(rig.sup().stop_grace_s);
    let killed = stop_all(&mut rig.children, grace);
    if !killed.is_empty() {
        println!(
            "rig: {} did not exit within host.supervisor.stop_grace_s = {} s and were killed",
            killed.join(", "),
            rig.sup().stop_grace_s
        );
    }
    for c in &mut rig.children {
        if let Some(s) = c.try_wait()
            && !s.success()
        {
            println!(
                "rig: {} ended with {}",
                c.service.name(),
                describe_status(&s)
            );
        }
    }
    let _ = rig.poll();
    if let Some(r) = rig.recorder.as_mut() {
        r.flush()?;
    }
    // A run that went its length must have done its job: every service published, and the
    // plant used the modulator's commands. Too short a run proves nothing either way.
    let min_s = rig
        .sup()
        .topic_deadline_s
        .max(2.0 * resolved.config.host.plant.impedance_stale_after_s);
    if matches!(
        end,
        EndReason::Duration | EndReason::Completed | EndReason::Signal
    ) && ran_s >= min_s
    {
        let failures = rig.monitor.job_failures(&rig.services());
        if !failures.is_empty() {
            end = EndReason::JobFailed { failures };
        }
    }
    print_summary(&mut rig, &end);
    if let Some(dir) = &args.record {
        let file = dir.join(rig_recorder::RECORDING_FILE);
        if file.exists()
            && let Err(e) = rig_recorder::RecordingWriter::append_run_end(&file, &end.run_end())
        {
            eprintln!("rig: the recording does not say how the run ended: {e}");
        }
    }
    drop(bus);
    drop(runner);
    if let Some(dir) = &args.record
        && let Err(e) = crate::offline::recording::after_run(dir)
    {
        if outcome.is_ok() {
            return Err(e);
        }
        eprintln!("{e}");
    }
    outcome.map(|_| end)
}

fn start_and_run(
    rig: &mut Rig,
    args: &UpArgs,
    binaries: &[(ServiceId, PathBuf)],
    runner: Option<&mut LockstepRunner>,
    plan: Option<(u64, u64)>,
    duration: Option<Duration>,
) -> Result<EndReason, SupervisorError> {
    for (service, path) in binaries {
        let child =
            ServiceChild::spawn(*service, path, &child_args(args, &rig.resolved, *service))?;
        tracing::info!("rig: started {} (pid {})", service.name(), child.pid());
        rig.children.push(child);
        if *service == ServiceId::Recorder {
            rig.wait_running()?;
        }
    }
    rig.wait_running()?;
    println!(
        "rig: running: {}",
        rig.children
            .iter()
            .map(|c| format!("{} (pid {})", c.service.name(), c.pid()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    match (runner, plan) {
        (Some(runner), Some((steps, step_ns))) => rig.run_lockstep(runner, steps, step_ns),
        _ => rig.run_real_time(duration),
    }
}

fn open_bus(cfg: &RigConfig) -> Result<AnyBus, SupervisorError> {
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock);
    AnyBus::open(&cfg.rig.domain, &cfg.bus, "rig", clock).map_err(|e| SupervisorError::Bus {
        bus: rig_service::describe_bus(&cfg.rig.domain, &cfg.bus),
        message: e.to_string(),
    })
}

fn print_summary(rig: &mut Rig, end: &EndReason) {
    if let EndReason::ServiceDied { service, end } = end {
        rig.mark_ended(*service, end);
    }
    let m = &rig.monitor;
    let (lost_states, lost_motor) = m.reader_losses();
    let why = match end {
        EndReason::Signal => "stopped by signal".to_string(),
        EndReason::Duration => "duration elapsed".to_string(),
        EndReason::Completed => "lock-step run completed".to_string(),
        EndReason::ServiceDied { service, end } => {
            format!("service {} {} ({end})", service.name(), end.died_or_hung())
        }
        EndReason::JobFailed { failures } => {
            for f in failures {
                println!("rig: fault: the run could not do its job: {f}");
            }
            "the run could not do its job".to_string()
        }
    };
    print!("rig: final status\n{}", m.report(&rig.services()));
    println!(
        "rig: stopped ({why}); rig states received {} (first seq {}), gaps {}, reader losses: rig state {lost_states}, motor status {lost_motor}",
        m.states_seen,
        m.first_state_seq.map_or("-".into(), |s| s.to_string()),
        m.state_gaps,
    );
}
