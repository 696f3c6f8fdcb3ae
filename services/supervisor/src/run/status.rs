//! What the supervisor knows about a running rig ([`Monitor`]), its status line, and the
//! one-shot `rig status`.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use rig_contract::ipc::{Domain, Reader};
use rig_contract::{
    BOARD_MAX_FAULTS, HealthCode, IMPEDANCE, ImpedanceCommand, LOOP_TIMING, LoopTiming,
    MOTOR_STATUS, MotorStatus, RIG_STATE, RigState, SAFETY_STATE, SENSOR_SAMPLE, SERVICE_STATUS,
    SUPERVISOR_BOARD, SafetyState, SensorSample, ServiceId, ServiceStateCode, ServiceStatus,
    SupervisorBoard,
};

use crate::run::safety::Latch;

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
        ServiceStateCode::from_code(self.last.state).map_or("unknown", ServiceStateCode::name)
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
            .filter(|d| *d > crate::run::status::HEARTBEAT_PERIOD_SLACK)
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
    safety: Reader<SafetyState>,
    /// The motor driver's newest safety state (the latch), its receipt (CLOCK_MONOTONIC)
    /// and how many were received.
    pub safety_state: Option<(SafetyState, u64)>,
    /// Safety states received.
    pub safety_states_seen: u64,
    /// The first safety state received may be the topic's history, of any age (`rig
    /// status`, which joins late): then only a second one shows the motor driver is live.
    pub safety_history_first: bool,
    /// A safety state older than this stands for nothing now: the latch is unknown.
    pub safety_stale_after: Duration,
    /// When the readers were opened (CLOCK_MONOTONIC).
    pub opened_ns: u64,
    /// What the fault topic said (active faults, the safe-state latch, last events).
    pub fault_board: crate::run::safety::FaultBoard,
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
    /// Rig states in which the plant used a fresh impedance command (not its fallback).
    pub states_with_impedance: u64,
    next_state_seq: Option<u64>,
    /// Services known to have died or hung: "DIED  killed by signal 9 (SIGKILL)", "HUNG  …"
    /// (the status block says so instead of what their last heartbeat said).
    pub died: BTreeMap<ServiceId, String>,
    /// The same, typed: [`HealthCode::Dead`] or [`HealthCode::Hung`].
    pub ended: BTreeMap<ServiceId, HealthCode>,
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
            safety: domain.reader(SAFETY_STATE)?,
            safety_state: None,
            safety_states_seen: 0,
            safety_history_first: false,
            safety_stale_after: HEARTBEAT_SILENT_AFTER,
            opened_ns: rig_core::monotonic_ns(),
            fault_board: crate::run::safety::FaultBoard::default(),
            beats: BTreeMap::new(),
            state: None,
            motor_status: None,
            loop_timing: None,
            sample: None,
            command: None,
            states_seen: 0,
            state_gaps: 0,
            first_state_seq: None,
            states_with_impedance: 0,
            next_state_seq: None,
            died: BTreeMap::new(),
            ended: BTreeMap::new(),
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
        let now = rig_core::monotonic_ns();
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
        let (seen, gaps, first, next, fresh) = (
            &mut self.states_seen,
            &mut self.state_gaps,
            &mut self.first_state_seq,
            &mut self.next_state_seq,
            &mut self.states_with_impedance,
        );
        let mut last = None;
        keep(
            self.states
                .drain(|s| {
                    *seen += 1;
                    *fresh += u64::from(!s.impedance_stale);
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
        let (mut last, mut n) = (None, 0u64);
        keep(
            self.safety
                .drain(|s| {
                    last = Some(s);
                    n += 1;
                })
                .map(|_| ())
                .map_err(SupervisorError::from),
        );
        if let Some(s) = last {
            self.safety_state = Some((s, rig_core::monotonic_ns()));
            self.safety_states_seen += n;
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

    /// Every reader's topic and the CLOCK_MONOTONIC of its last receipt (of the reader's
    /// creation before the first).
    fn receipts(&self) -> [(&'static str, u64); 8] {
        fn rx<T: rig_contract::ipc::Stamped>(r: &Reader<T>) -> (&'static str, u64) {
            (r.spec().name, r.last_receive_ns())
        }
        [
            rx(&self.status),
            rx(&self.states),
            rx(&self.motor),
            rx(&self.timing),
            rx(&self.samples),
            rx(&self.impedance),
            rx(&self.faults),
            rx(&self.safety),
        ]
    }

    /// The receipt time (CLOCK_MONOTONIC of the last message taken; the reader's creation
    /// before the first message) of every topic the registry watches ([`rig_contract::TopicRole::watched_owner`]), with the
    /// service that must publish it: sensors → `rig/sensors/sample`, motor-driver →
    /// `rig/motor/status`, plant → `rig/plant/state`, modulator → `rig/modulator/impedance`
    /// ([`crate::run::safety::TopicDeadlines`]).
    pub fn topic_receipts(&self) -> Vec<(ServiceId, u64)> {
        receipts_of(&self.receipts())
    }

    /// Why the run could not do its job, one sentence each (empty: it could), of the
    /// services `running` ([`job_failures_of`]).
    pub fn job_failures(&self, running: &[ServiceId]) -> Vec<String> {
        let counts = [
            (self.states.spec().name, self.states.received()),
            (self.motor.spec().name, self.motor.received()),
            (self.samples.spec().name, self.samples.received()),
            (self.impedance.spec().name, self.impedance.received()),
        ];
        let published: Vec<(ServiceId, &'static str, u64)> = rig_contract::watched_topics()
            .filter(|(owner, _)| running.contains(owner))
            .filter_map(|(owner, topic)| {
                let n = counts.iter().find(|(t, _)| *t == topic).map(|c| c.1)?;
                Some((owner, topic, n))
            })
            .collect();
        job_failures_of(
            &published,
            JobCounts {
                commands: self.impedance.received(),
                states: self.states_seen,
                states_with_impedance: self.states_with_impedance,
                plant_rejected: self
                    .beats
                    .get(&ServiceId::Plant)
                    .map_or(0, |b| b.last.rejected),
            },
        )
    }

    /// Readers' own loss counts (the topics' buffers overflowed): rig state, motor status.
    pub fn reader_losses(&self) -> (u64, u64) {
        (self.states.lost(), self.motor.lost())
    }

    /// The status block: one line per service, then the loop's timing, E2E counters and
    /// the rig's physical state.
    pub fn report(&self, services: &[ServiceId]) -> String {
        let now = rig_core::monotonic_ns();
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
        if let Some((st, _)) = &self.safety_state {
            out.push_str(&motor_node_line(st));
        }
        out.push_str(&self.fault_board.report(&self.latch(services, now)));
        out
    }

    /// Books a service that died or hung (`hung`), with its status for the status block.
    pub fn mark_ended(&mut self, service: ServiceId, hung: bool, status: &str) {
        let how = if hung { "HUNG" } else { "DIED" };
        self.died.insert(service, format!("{how:<5} {status}"));
        self.ended.insert(
            service,
            if hung {
                HealthCode::Hung
            } else {
                HealthCode::Dead
            },
        );
    }

    /// The health of `service` at `now_ns`, if it is one of the run's `services`.
    pub fn health(&self, service: ServiceId, services: &[ServiceId], now_ns: u64) -> HealthCode {
        if let Some(h) = self.ended.get(&service) {
            return *h;
        }
        if !services.contains(&service) {
            return HealthCode::NotInRun;
        }
        match self.beats.get(&service) {
            None => HealthCode::NoHeartbeat,
            Some(b) if b.alive(now_ns) => HealthCode::Alive,
            Some(_) => HealthCode::Silent,
        }
    }

    /// The safe-state latch as known now ([`Latch::of`]): from the newest safety state, if
    /// it is fresh, unless the motor driver died or hung.
    pub fn latch(&self, services: &[ServiceId], now_ns: u64) -> Latch {
        let driver = self.health(ServiceId::MotorDriver, services, now_ns);
        let (state, age_ns) = match &self.safety_state {
            Some((s, rx)) => (Some(s), now_ns.saturating_sub(*rx)),
            None => (None, 0),
        };
        let live = !(self.safety_history_first && self.safety_states_seen < 2);
        let fresh = live && age_ns <= self.safety_stale_after.as_nanos() as u64;
        // A history sample alone: its age is unknown, at least the time listened.
        let age_ns = if live {
            age_ns
        } else {
            now_ns.saturating_sub(self.opened_ns)
        };
        Latch::of(state, fresh, age_ns, driver)
    }

    /// The supervisor's board now: the latch, every service's health, the active faults.
    pub fn board(&self, services: &[ServiceId], now_ns: u64) -> SupervisorBoard {
        let mut health = [HealthCode::NotInRun as u8; rig_contract::BOARD_SERVICES];
        for s in ServiceId::ALL {
            if let Some(slot) = health.get_mut(s as usize) {
                *slot = self.health(s, services, now_ns) as u8;
            }
        }
        board_from(&self.fault_board, &self.latch(services, now_ns), health)
    }

    /// A board from a fault board and a fresh safety state alone (every service "not in
    /// this run"): for tests of what the board and `rig status` make of them.
    pub fn board_of(
        faults: &crate::run::safety::FaultBoard,
        safety: Option<&SafetyState>,
    ) -> SupervisorBoard {
        let latch = Latch::of(safety, true, 0, HealthCode::NotInRun);
        board_from(
            faults,
            &latch,
            [HealthCode::NotInRun as u8; rig_contract::BOARD_SERVICES],
        )
    }
}

/// A board of `faults`, `latch` and the services' health codes.
fn board_from(
    faults: &crate::run::safety::FaultBoard,
    latch: &Latch,
    services: [u8; rig_contract::BOARD_SERVICES],
) -> SupervisorBoard {
    let mut b = SupervisorBoard {
        latch: latch.code as u8,
        latch_cause_code: latch.cause_code,
        latch_cause_source: latch.cause_source,
        last_known_latched: latch.last_known_latched,
        latched_since_ns: latch.since_ns,
        latch_count: latch.count,
        services,
        active_total: faults.active.len() as u64,
        faults_seen: faults.seen,
        ..SupervisorBoard::default()
    };
    for (slot, f) in b.active.iter_mut().zip(faults.active.values()) {
        *slot = *f;
    }
    b.active_len = faults.active.len().min(BOARD_MAX_FAULTS) as u64;
    b
}

/// What `rig status` takes from the supervisor's board and the node list: the active
/// faults (the board keeps every fault of the run; without a board they are unknown), and
/// a motor driver that died or hung (the board says so, or its node is dead), which makes
/// the latch unknown.
pub fn apply_board(
    monitor: &mut Monitor,
    board: Option<&SupervisorBoard>,
    nodes: &[rig_contract::ipc::NodeInfo],
) {
    match board {
        Some(b) => {
            monitor.fault_board.take_active_from(b);
            for s in ServiceId::ALL {
                match b.health(s) {
                    Some(HealthCode::Dead) => {
                        monitor.mark_ended(s, false, "(the supervisor's board)")
                    }
                    Some(HealthCode::Hung) => {
                        monitor.mark_ended(s, true, "(the supervisor's board)")
                    }
                    _ => {}
                }
            }
        }
        None => {
            monitor.fault_board.active.clear();
            monitor.fault_board.active_unknown = true;
        }
    }
    let driver = ServiceId::MotorDriver.name();
    let dead = nodes.iter().any(|n| n.name == driver && !n.alive);
    let alive = nodes.iter().any(|n| n.name == driver && n.alive);
    if dead && !alive && !monitor.ended.contains_key(&ServiceId::MotorDriver) {
        monitor.mark_ended(ServiceId::MotorDriver, false, "its node is dead");
    }
}

/// `rig status`: the domain's nodes, the rig's run info, and the newest state, timing,
/// heartbeats, the latch (from the motor driver's safety state) and the supervisor's fault
/// board. Exit code 1 when no rig runs on the domain.
pub fn status(arg: &DomainArg) -> Result<ExitCode, SupervisorError> {
    let domain_name = arg.resolve()?;
    let nodes = Domain::list_nodes_in(&domain_name)?;
    let alive: Vec<_> = nodes.iter().filter(|n| n.alive).collect();
    if alive.is_empty() {
        println!(
            "rig status: no rig is running on domain {domain_name} ({} dead nodes)",
            nodes.len()
        );
        // Looking at a domain leaves iceoryx2's management file: nothing of the domain
        // runs, so nothing else would remove it (`rig up` does so when it claims one).
        crate::run::domain::release_domain(&domain_name);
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
    // What the rig runs on, as its supervisor published it: never guessed.
    match crate::info::read_info(&domain, crate::info::INFO_WAIT)? {
        Some(i) => match crate::info::parse(&domain_name, &i) {
            Ok(r) => println!("  rig: {}", crate::info::describe(&r)),
            Err(e) => println!("  rig: {e}"),
        },
        None => println!(
            "  rig: the rig on domain {domain_name} publishes no run info on {}: started by an older rig, or its supervisor is gone or hangs?",
            rig_contract::RIG_INFO.spec.name
        ),
    }
    let mut boards = domain.reader(SUPERVISOR_BOARD)?;
    let mut monitor = Monitor::open(&domain)?;
    // The safety state's history (one sample) may be of any age: a live motor driver shows
    // by a second one within the time listened.
    monitor.safety_history_first = true;
    // Every event the fault topic's history holds (up to 8 per publisher), not only the
    // last few the status block of `rig up` shows.
    monitor.fault_board = crate::run::safety::FaultBoard::keeping(
        rig_contract::FAULT.spec.history * rig_contract::FAULT.spec.max_publishers,
    );
    // Heartbeats come at 10 Hz and have no history: listen for a moment (long enough for
    // the iteration rates, which need 0.5 s, and for two of the motor driver's safety
    // states, every 0.1 s; the fault topic's history arrives within a cycle of each
    // service, the supervisor's board within its poll period).
    let listen = Duration::from_millis(650);
    let start = Instant::now();
    while start.elapsed() < listen {
        monitor.wait_heartbeat(listen.saturating_sub(start.elapsed()))?;
        monitor.poll(None)?;
    }
    monitor.poll(None)?;
    let mut board = None;
    boards.drain(|b| board = Some(b))?;
    // The recorder runs only with `--record`: listed when it is there.
    let services: Vec<ServiceId> = ServiceId::ALL
        .into_iter()
        .filter(|s| *s != ServiceId::Supervisor)
        .filter(|s| *s != ServiceId::Recorder || monitor.beats.contains_key(s))
        .collect();
    apply_board(&mut monitor, board.as_ref(), &nodes);
    print!("{}", monitor.report(&services));
    Ok(ExitCode::SUCCESS)
}

/// The status block's line on the motor node as the motor driver sees it (SafetyState):
/// its NMT state and mode, and the commands it rejected in this run (issue #11: a second
/// sender on the bus shows here and as `node-rejections`).
pub fn motor_node_line(st: &SafetyState) -> String {
    let nmt = match st.node_nmt_state {
        0 => "Boot".to_string(),
        4 => "Stopped".to_string(),
        5 => "Operational".to_string(),
        127 => "PreOperational".to_string(),
        n => format!("state {n}"),
    };
    let mode = rig_contract::MotorModeCode::from_code(st.node_mode)
        .map_or_else(|| format!("mode {}", st.node_mode), |m| format!("{m:?}"));
    format!(
        "  motor node: {nmt}, {mode}{}{}; rejected commands this run: {} bad CRC, {} out of sequence, error count +{} (now {}); host sent {} EStop_Host, {} Heartbeat_Host\n",
        if st.node_estop_latched {
            ", EStopLatched"
        } else {
            ""
        },
        if st.node_state_fresh {
            ""
        } else {
            " (last known: MotorState stale)"
        },
        st.node_crc_error_reports,
        st.node_sequence_error_reports,
        st.node_errors_this_run,
        st.node_error_count,
        st.estop_frames_sent,
        st.host_heartbeats_sent,
    )
}

/// `(owner, receipt)` of every watched topic of the registry, from the monitor's readers'
/// `(topic, receipt)`. A watched topic the monitor does not read counts as never received
/// (0: silent once the deadline has passed since the start), so a missing reader shows as a
/// `topic-deadline` fault, never as a topic nobody watches.
/// What a run's end check counts ([`job_failures_of`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct JobCounts {
    /// Impedance commands the supervisor received from the modulator.
    pub commands: u64,
    /// Rig states it received from the plant.
    pub states: u64,
    /// Of them, states in which the plant used a fresh command (not its fallback).
    pub states_with_impedance: u64,
    /// Inputs the plant says it rejected (its last heartbeat).
    pub plant_rejected: u64,
}

/// Why a run could not do its job, one sentence each: a watched service that published
/// nothing on its topic (`published`: owner, topic, messages received), and a plant that
/// used none of the modulator's impedance commands (it rejected them all, or they were all
/// stale), so Z_A was its fallback throughout.
pub fn job_failures_of(published: &[(ServiceId, &'static str, u64)], c: JobCounts) -> Vec<String> {
    let mut v: Vec<String> = published
        .iter()
        .filter(|(_, _, n)| *n == 0)
        .map(|(owner, topic, _)| {
            format!(
                "{} published nothing on {topic} for the whole run",
                owner.name()
            )
        })
        .collect();
    if c.commands > 0 && c.states > 0 && c.states_with_impedance == 0 {
        v.push(format!(
            "the plant used none of the modulator's {} impedance commands in {} rig states ({} inputs rejected): Z_A was the plant's fallback for the whole run",
            c.commands, c.states, c.plant_rejected
        ));
    }
    v
}

fn receipts_of(readers: &[(&'static str, u64)]) -> Vec<(ServiceId, u64)> {
    rig_contract::watched_topics()
        .map(|(owner, topic)| {
            let rx = readers.iter().find(|(t, _)| *t == topic).map_or(0, |r| r.1);
            (owner, rx)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_that_did_not_do_its_job_is_named() {
        let ok = JobCounts {
            commands: 100,
            states: 1000,
            states_with_impedance: 990,
            plant_rejected: 0,
        };
        let all = [
            (ServiceId::Plant, "rig/plant/state", 1000),
            (ServiceId::Modulator, "rig/modulator/impedance", 100),
        ];
        assert!(job_failures_of(&all, ok).is_empty());
        // The modulator silent for the whole run.
        let silent = [
            (ServiceId::Plant, "rig/plant/state", 1000),
            (ServiceId::Modulator, "rig/modulator/impedance", 0),
        ];
        let f = job_failures_of(&silent, JobCounts { commands: 0, ..ok });
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(f[0].contains("modulator published nothing on rig/modulator/impedance"));
        // Every command rejected: the plant never left its fallback.
        let f = job_failures_of(
            &all,
            JobCounts {
                states_with_impedance: 0,
                plant_rejected: 100,
                ..ok
            },
        );
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(f[0].contains("used none of the modulator's 100 impedance commands"));
        assert!(f[0].contains("100 inputs rejected"));
    }

    #[test]
    fn the_watched_topics_are_the_registry_s_and_their_receipts_are_the_readers_ones() {
        use rig_contract::{
            FAULT, IMPEDANCE, LOOP_TIMING, MOTOR_STATUS, RIG_STATE, SAFETY_STATE, SENSOR_SAMPLE,
            SERVICE_STATUS,
        };
        // The topics the monitor reads (Monitor::open), with distinct receipt times.
        let readers: Vec<(&'static str, u64)> = [
            SERVICE_STATUS.spec,
            RIG_STATE.spec,
            MOTOR_STATUS.spec,
            LOOP_TIMING.spec,
            SENSOR_SAMPLE.spec,
            IMPEDANCE.spec,
            FAULT.spec,
            SAFETY_STATE.spec,
        ]
        .iter()
        .enumerate()
        .map(|(i, s)| (s.name, 100 + i as u64))
        .collect();
        let mut got = receipts_of(&readers);
        got.sort();
        assert_eq!(
            got,
            [
                (ServiceId::Sensors, 104),
                (ServiceId::MotorDriver, 102),
                (ServiceId::Plant, 101),
                (ServiceId::Modulator, 105),
            ]
        );
        // A watched topic without a reader is never received.
        assert!(
            receipts_of(&readers[..2])
                .iter()
                .any(|(s, rx)| *s == ServiceId::Sensors && *rx == 0)
        );
    }

    #[test]
    fn a_heartbeat_s_state_is_named_by_its_code() {
        let beat = |state| Beat {
            last: ServiceStatus {
                state,
                ..ServiceStatus::default()
            },
            rx_ns: 0,
            count: 1,
            rate_hz: 0.0,
            progress_ns: 0,
            window: (0, 0),
        };
        let names: Vec<_> = (0..5).map(|c| beat(c).state()).collect();
        assert_eq!(
            names,
            ["starting", "running", "degraded", "stopping", "unknown"]
        );
    }

    #[test]
    fn the_motor_node_line_counts_the_nodes_rejections_and_says_when_it_is_stale() {
        let st = SafetyState {
            node_nmt_state: 5,
            node_mode: 0,
            node_estop_latched: true,
            node_state_fresh: true,
            node_crc_error_reports: 50,
            node_sequence_error_reports: 66,
            node_errors_this_run: 116,
            node_error_count: 120,
            estop_frames_sent: 7,
            host_heartbeats_sent: 3,
            ..Default::default()
        };
        let line = motor_node_line(&st);
        assert!(
            line.contains("Operational, Disabled, EStopLatched"),
            "{line}"
        );
        assert!(
            line.contains("50 bad CRC, 66 out of sequence, error count +116 (now 120)"),
            "{line}"
        );
        assert!(line.contains("7 EStop_Host, 3 Heartbeat_Host"), "{line}");
        assert!(!line.contains("stale"), "{line}");
        let stale = motor_node_line(&SafetyState {
            node_state_fresh: false,
            ..st
        });
        assert!(stale.contains("last known: MotorState stale"), "{stale}");
    }
}
