//! What the supervisor knows about a running rig ([`Monitor`]), its status line, and the
//! one-shot `rig status`.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use rig_contract::ipc::{Domain, Reader};
use rig_contract::{
    IMPEDANCE, ImpedanceCommand, LOOP_TIMING, LoopTiming, MOTOR_STATUS, MotorStatus, RIG_STATE,
    RigState, SENSOR_SAMPLE, SERVICE_STATUS, SensorSample, ServiceId, ServiceStateCode,
    ServiceStatus,
};

use crate::record::Recorder;
use crate::{DomainArg, SupervisorError};

/// A heartbeat older than this (wall time) means the service is not alive.
pub const HEARTBEAT_SILENT_AFTER: Duration = Duration::from_secs(1);

/// What the heartbeats of one service said.
#[derive(Debug, Clone, Copy)]
pub struct Beat {
    /// The last heartbeat.
    pub last: ServiceStatus,
    /// CLOCK_MONOTONIC of its receipt.
    pub rx_ns: u64,
    /// Heartbeats received.
    pub count: u64,
    /// Main-loop iterations per second (over the last ≥ 0.5 s).
    pub rate_hz: f64,
    /// CLOCK_MONOTONIC of the receipt of the first heartbeat that showed the current
    /// `iterations` count (the last sign of the main loop's progress).
    pub progress_ns: u64,
    window: (u64, u64),
}

impl Beat {
    /// The service's state code.
    pub fn state(&self) -> &'static str {
        match self.last.state {
            s if s == ServiceStateCode::Starting as u8 => "starting",
            s if s == ServiceStateCode::Running as u8 => "running",
            s if s == ServiceStateCode::Degraded as u8 => "degraded",
            s if s == ServiceStateCode::Stopping as u8 => "stopping",
            _ => "unknown",
        }
    }
    /// Heard from within [`HEARTBEAT_SILENT_AFTER`].
    pub fn alive(&self, now_ns: u64) -> bool {
        now_ns.saturating_sub(self.rx_ns) <= HEARTBEAT_SILENT_AFTER.as_nanos() as u64
    }

    /// How long the heartbeats have shown the same `iterations` count while the service
    /// says `Running`: a main loop that hangs while its heartbeat thread lives (`None`: it
    /// progressed at the last heartbeat, or it is not running).
    pub fn stuck_for(&self, now_ns: u64) -> Option<Duration> {
        (self.last.state == ServiceStateCode::Running as u8)
            .then(|| Duration::from_nanos(now_ns.saturating_sub(self.progress_ns)))
            .filter(|d| *d > crate::status::HEARTBEAT_PERIOD_SLACK)
    }
}

/// Heartbeats come every 100 ms; a count unchanged for less than this is not yet a sign of
/// anything.
pub const HEARTBEAT_PERIOD_SLACK: Duration = Duration::from_millis(250);

/// The supervisor's readers of a rig and the newest of everything they read.
pub struct Monitor {
    status: Reader<ServiceStatus>,
    states: Reader<RigState>,
    motor: Reader<MotorStatus>,
    timing: Reader<LoopTiming>,
    samples: Reader<SensorSample>,
    impedance: Reader<ImpedanceCommand>,
    faults: Reader<rig_contract::Fault>,
    /// What the fault topic said (active faults, the safe-state latch, last events).
    pub fault_board: crate::safety::FaultBoard,
    /// Heartbeats per service.
    pub beats: BTreeMap<ServiceId, Beat>,
    /// The newest rig state.
    pub state: Option<RigState>,
    /// The newest motor status.
    pub motor_status: Option<MotorStatus>,
    /// The newest loop timing.
    pub loop_timing: Option<LoopTiming>,
    /// The newest sensor sample.
    pub sample: Option<SensorSample>,
    /// The newest impedance command.
    pub command: Option<ImpedanceCommand>,
    /// Rig states received.
    pub states_seen: u64,
    /// Rig states missing between received ones (sequence gaps).
    pub state_gaps: u64,
    /// The first rig state's sequence number.
    pub first_state_seq: Option<u64>,
    next_state_seq: Option<u64>,
    /// Services known to have died or hung: "DIED  killed by signal 9 (SIGKILL)", "HUNG  …"
    /// (the status block says so instead of what their last heartbeat said).
    pub died: BTreeMap<ServiceId, String>,
    /// `false` in a lock-step run: iterations then stand still whenever the runner waits,
    /// so a still count means nothing and the status block does not flag it.
    pub real_time: bool,
}

impl std::fmt::Debug for Monitor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Monitor")
            .field("states_seen", &self.states_seen)
            .field("state_gaps", &self.state_gaps)
            .finish_non_exhaustive()
    }
}

impl Monitor {
    /// Opens the readers (before the services start, so nothing is missed).
    pub fn open(domain: &Domain) -> Result<Self, SupervisorError> {
        Ok(Self {
            status: domain.reader(SERVICE_STATUS)?,
            states: domain.reader(RIG_STATE)?,
            motor: domain.reader(MOTOR_STATUS)?,
            timing: domain.reader(LOOP_TIMING)?,
            samples: domain.reader(SENSOR_SAMPLE)?,
            impedance: domain.reader(IMPEDANCE)?,
            faults: domain.reader(rig_contract::FAULT)?,
            fault_board: crate::safety::FaultBoard::default(),
            beats: BTreeMap::new(),
            state: None,
            motor_status: None,
            loop_timing: None,
            sample: None,
            command: None,
            states_seen: 0,
            state_gaps: 0,
            first_state_seq: None,
            next_state_seq: None,
            died: BTreeMap::new(),
            real_time: true,
        })
    }

    /// Sleeps until a heartbeat arrives or `timeout` passed (event-woken).
    pub fn wait_heartbeat(&mut self, timeout: Duration) -> Result<(), SupervisorError> {
        self.status.wait(timeout)?;
        Ok(())
    }

    /// Takes the heartbeats.
    pub fn poll_heartbeats(&mut self) -> Result<(), SupervisorError> {
        let now = rig_can::monotonic_ns();
        let beats = &mut self.beats;
        self.status.drain(|s| {
            let Some(id) = ServiceId::from_code(s.service) else {
                return;
            };
            let b = beats.entry(id).or_insert(Beat {
                last: s,
                rx_ns: now,
                count: 0,
                rate_hz: 0.0,
                progress_ns: now,
                window: (s.iterations, now),
            });
            // Progress is a new iteration count, or a new state (a service that starts
            // running begins its loop now).
            if s.iterations != b.last.iterations || s.state != b.last.state {
                b.progress_ns = now;
            }
            b.last = s;
            b.rx_ns = now;
            b.count += 1;
            let (it0, t0) = b.window;
            let dt = now.saturating_sub(t0);
            if dt >= 500_000_000 {
                b.rate_hz = s.iterations.saturating_sub(it0) as f64 / (dt as f64 * 1e-9);
                b.window = (s.iterations, now);
            }
        })?;
        Ok(())
    }

    /// Takes everything that arrived; rig states and motor statuses go to `recorder`. Every
    /// reader is drained even if one fails (a topic whose writer died may report an error):
    /// the first error is returned afterwards, so the fault topic is never skipped.
    pub fn poll(&mut self, mut recorder: Option<&mut Recorder>) -> Result<(), SupervisorError> {
        let mut first_err: Option<SupervisorError> = None;
        let mut keep = |r: Result<(), SupervisorError>| {
            if let Err(e) = r {
                first_err.get_or_insert(e);
            }
        };
        keep(self.poll_heartbeats());
        let mut record_err = None;
        let (seen, gaps, first, next) = (
            &mut self.states_seen,
            &mut self.state_gaps,
            &mut self.first_state_seq,
            &mut self.next_state_seq,
        );
        let mut last = None;
        keep(
            self.states
                .drain(|s| {
                    *seen += 1;
                    first.get_or_insert(s.stamp.seq);
                    if let Some(n) = *next
                        && s.stamp.seq > n
                    {
                        *gaps += s.stamp.seq - n;
                    }
                    *next = Some(s.stamp.seq + 1);
                    if let Some(r) = recorder.as_deref_mut()
                        && let Err(e) = r.state(&s)
                    {
                        record_err.get_or_insert(e);
                    }
                    last = Some(s);
                })
                .map(|_| ())
                .map_err(SupervisorError::from),
        );
        if last.is_some() {
            self.state = last;
        }
        let mut last = None;
        keep(
            self.motor
                .drain(|m| {
                    if let Some(r) = recorder.as_deref_mut()
                        && let Err(e) = r.motor(&m)
                    {
                        record_err.get_or_insert(e);
                    }
                    last = Some(m);
                })
                .map(|_| ())
                .map_err(SupervisorError::from),
        );
        if last.is_some() {
            self.motor_status = last;
        }
        match self.timing.latest() {
            Ok(Some(t)) => self.loop_timing = Some(t),
            Ok(None) => {}
            Err(e) => keep(Err(e.into())),
        }
        match self.samples.latest() {
            Ok(Some(x)) => self.sample = Some(x),
            Ok(None) => {}
            Err(e) => keep(Err(e.into())),
        }
        match self.impedance.latest() {
            Ok(Some(c)) => self.command = Some(c),
            Ok(None) => {}
            Err(e) => keep(Err(e.into())),
        }
        let board = &mut self.fault_board;
        keep(
            self.faults
                .drain(|f| board.on_fault(&f))
                .map(|_| ())
                .map_err(SupervisorError::from),
        );
        if let Some(e) = record_err {
            keep(Err(e.into()));
        }
        match first_err {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// When the topic each watched service must publish was last received (CLOCK_MONOTONIC;
    /// the reader's creation before the first message): sensors → `rig/sensors/sample`,
    /// plant → `rig/plant/state`, motor-driver → `rig/motor/status`, modulator →
    /// `rig/modulator/impedance` ([`crate::safety::TopicDeadlines`]).
    pub fn topic_receipts(&self) -> [(ServiceId, u64); 4] {
        [
            (ServiceId::Sensors, self.samples.last_receive_ns()),
            (ServiceId::Plant, self.states.last_receive_ns()),
            (ServiceId::MotorDriver, self.motor.last_receive_ns()),
            (ServiceId::Modulator, self.impedance.last_receive_ns()),
        ]
    }

    /// Readers' own loss counts (the topics' buffers overflowed): rig state, motor status.
    pub fn reader_losses(&self) -> (u64, u64) {
        (self.states.lost(), self.motor.lost())
    }

    /// The status block: one line per service, then the loop's timing, E2E counters and
    /// the rig's physical state.
    pub fn report(&self, services: &[ServiceId]) -> String {
        let now = rig_can::monotonic_ns();
        let mut out = String::new();
        for &s in services {
            if let Some(how) = self.died.get(&s) {
                out.push_str(&format!("  {:<12} {how}\n", s.name()));
                continue;
            }
            let line = match self.beats.get(&s) {
                Some(b) => format!(
                    "  {:<12} {:<5} {:<8} pid {:<7} {:>7.1} it/s  published {:<8} rejected {}{}",
                    s.name(),
                    if b.alive(now) { "alive" } else { "SILENT" },
                    if b.alive(now) {
                        b.state().to_string()
                    } else {
                        // What it said last, not what it is now.
                        format!("(was {})", b.state())
                    },
                    b.last.pid,
                    b.rate_hz,
                    b.last.published,
                    b.last.rejected,
                    match b.stuck_for(now) {
                        Some(d) if b.alive(now) && self.real_time => format!(
                            "  LOOP STUCK for {:.1} s at {} iterations",
                            d.as_secs_f64(),
                            b.last.iterations
                        ),
                        _ => String::new(),
                    }
                ),
                None => format!("  {:<12} no heartbeat", s.name()),
            };
            out.push_str(&line);
            out.push('\n');
        }
        if let Some(t) = &self.loop_timing {
            let q = |h, q| LoopTiming::quantile_us(h, q);
            out.push_str(&format!(
                "  loop: {} cycles, {} skipped, {} overruns; lateness p50<{} p99<{} p99.9<{} max {} µs; compute p50<{} p99<{} max {} µs\n",
                t.cycles,
                t.skipped,
                t.overruns,
                q(&t.lateness_us_log2, 0.5),
                q(&t.lateness_us_log2, 0.99),
                q(&t.lateness_us_log2, 0.999),
                t.max_lateness_ns / 1000,
                q(&t.compute_us_log2, 0.5),
                q(&t.compute_us_log2, 0.99),
                t.max_compute_ns / 1000
            ));
        }
        if let Some(s) = &self.sample {
            let (a, g) = (&s.steering, &s.grip);
            out.push_str(&format!(
                "  E2E: SteeringState ok {} lost {} repeated {} corrupt {} wrong-seq {} undecodable {}{} | GripForce ok {} lost {} corrupt {} wrong-seq {}{}\n",
                a.ok,
                a.lost,
                a.repeated,
                a.corrupt,
                a.wrong_sequence,
                a.undecodable,
                if s.steering_stale { " STALE" } else { "" },
                g.ok,
                g.lost,
                g.corrupt,
                g.wrong_sequence,
                if s.grip_stale { " STALE" } else { "" },
            ));
        }
        if let Some(r) = &self.state {
            let applied = self.motor_status.map_or(f64::NAN, |m| m.applied_duty);
            out.push_str(&format!(
                "  t={:.3}s θ_S={:+.4} rad τ_T={:+.3} τ_A={:+.3} N·m Z_A=[{:.2} N·m·s/rad, {:.2} N·m/rad] Z_H=[{:.2}, {:.2}] duty req {:+.4} applied {:+.4}{}{}{}\n",
                r.stamp.t_ns as f64 * 1e-9,
                r.column_angle_rad,
                r.sensor_torque_nm,
                r.automation_torque_nm,
                r.automation_damping_nms_per_rad,
                r.automation_stiffness_nm_per_rad,
                r.driver_damping_nms_per_rad,
                r.driver_stiffness_nm_per_rad,
                r.duty,
                applied,
                if r.sensors_stale { " sensors-stale" } else { "" },
                if r.impedance_stale { " impedance-stale" } else { "" },
                if r.motor_stale { " motor-stale" } else { "" },
            ));
        }
        out.push_str(&self.fault_board.report());
        out
    }
}

/// `rig status`: the domain's nodes and the newest state, timing and heartbeats. Exit code 1
/// when no rig runs on the domain.
pub fn status(arg: &DomainArg) -> Result<ExitCode, SupervisorError> {
    let domain_name = arg.resolve()?;
    let nodes = Domain::list_nodes_in(&domain_name)?;
    let alive: Vec<_> = nodes.iter().filter(|n| n.alive).collect();
    if alive.is_empty() {
        println!(
            "rig status: no rig is running on domain {domain_name} ({} dead nodes)",
            nodes.len()
        );
        return Ok(ExitCode::FAILURE);
    }
    println!("rig status: domain {domain_name}");
    let mut names: Vec<String> = nodes
        .iter()
        .map(|n| {
            format!(
                "  node {:<14} pid {:<7} {}",
                n.name,
                n.pid.map_or("?".into(), |p| p.to_string()),
                if n.alive { "alive" } else { "DEAD" }
            )
        })
        .collect();
    names.sort();
    names.dedup();
    for n in &names {
        println!("{n}");
    }
    let domain = Domain::open(&domain_name, "rig-status")?;
    let mut monitor = Monitor::open(&domain)?;
    // Every event the fault topic's history holds (up to 8 per publisher), not only the
    // last few the status block of `rig up` shows.
    monitor.fault_board = crate::safety::FaultBoard::keeping(
        rig_contract::FAULT.spec.history * rig_contract::FAULT.spec.max_publishers,
    );
    // Heartbeats come at 10 Hz and have no history: listen for a moment (long enough for
    // the iteration rates, which need 0.5 s; the fault topic's history arrives within a
    // cycle of each service, the supervisor's within its poll period).
    let listen = Duration::from_millis(650);
    let start = Instant::now();
    while start.elapsed() < listen {
        monitor.wait_heartbeat(listen.saturating_sub(start.elapsed()))?;
        monitor.poll(None)?;
    }
    monitor.poll(None)?;
    // The recorder runs only with `--record`: listed when it is there.
    let services: Vec<ServiceId> = ServiceId::ALL
        .into_iter()
        .filter(|s| *s != ServiceId::Supervisor)
        .filter(|s| *s != ServiceId::Recorder || monitor.beats.contains_key(s))
        .collect();
    print!("{}", monitor.report(&services));
    Ok(ExitCode::SUCCESS)
}
