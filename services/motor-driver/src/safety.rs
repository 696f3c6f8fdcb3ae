//! The motor driver's safety logic: the host's **safe-state latch** and the faults the motor
//! driver detects itself (docs/safety.md).
//!
//! * *Latch*: a [`Fault`] of severity Safety from any service (read from `rig/safety/fault`),
//!   one the driver detects itself, or a `rig estop` command sets it. While it is set every
//!   MotorCommand frame says `Disabled` with duty 0, whatever the loop requests. It stays set
//!   until a `rig reset` ([`SafetyCommandCode::Reset`]) finds every cause gone: no safety
//!   fault active in any service (the faults are edge-triggered, so the driver keeps the set
//!   of active ones per source), and no e-stop frame on the bus for
//!   `rig_protocol::spec::ESTOP_QUIET_US`, measured on the driver's own clock: from the
//!   cycle in which it read the last e-stop frame, never from the frame's timestamp (the
//!   sender's clock: `rig estop` stamps CLOCK_MONOTONIC, a lock-step rig runs on simulated
//!   time). A reset sends one `ClearFaults` frame (which clears the motor node's own
//!   latches); the duty then slews up again from 0.
//! * *Answers*: every operator command read by the service is answered on the fault topic
//!   ([`MotorDriver::answer_safety_command`]): a reset with `reset` or `reset-refused`, an
//!   e-stop with `latched` (restated when the latch was set already), each carrying the
//!   command's [`SafetyCommand::token`] in its `limit`, so `rig reset` / `rig estop` take
//!   the answer to their own command and nothing else.
//! * *Own detection*, each cycle: MotorState missing for `host.safety.motor_state_timeout_s`,
//!   MotorState E2E errors above `host.safety.e2e_max_errors_per_window` in
//!   `e2e_window_s`, |current| above `current_limit_a`, bus voltage outside
//!   `[bus_voltage_min_v, bus_voltage_max_v]`, an e-stop frame on the bus or the node's
//!   `EStopLatched` bit, and the node's latched faults (watchdog, overtemperature, bridge;
//!   not its current chopper, which is the node's protection acting).

use crate::MotorDriver;
use rig_config::RigConfig;
use rig_contract::safety::{FaultTracker, RateWindow, cycles_of};
use rig_contract::{
    Fault, FaultCode, SafetyAnswer, SafetyCommand, SafetyCommandCode, ServiceId, Severity,
    StreamCounters,
};
use rig_protocol::{EStopReason, MotorState, spec};

/// Sources whose active faults are tracked (every `ServiceId` code is below this).
const SOURCES: usize = 8;

/// The latch and the motor driver's own detectors.
#[derive(Debug, Clone)]
pub struct SafetyLatch {
    tracker: FaultTracker,
    /// Active safety faults per source, one bit per code.
    active: [u64; SOURCES],
    latched: Option<Fault>,
    e2e: RateWindow,
    e2e_max: u64,
    motor_state_timeout_ns: u64,
    current_limit_a: f64,
    bus_voltage_min_v: f64,
    bus_voltage_max_v: f64,
    /// The time (our clock) of the last cycle in which an e-stop frame was read.
    last_estop_ns: Option<u64>,
    /// An e-stop frame was read since the last [`check`](Self::check): the cycle's check
    /// books it at its own time.
    estop_heard: bool,
    estop_node: u8,
    /// The token of the command being answered (0: none), the `limit` of the answers.
    answering: u64,
    first_step_ns: Option<u64>,
    /// MotorState frames up to this time predate the reset's ClearFaults: their node
    /// latches are not new.
    node_latch_ignored_until_ns: u64,
    cycle_ns: u64,
    /// `rig estop` was commanded: the `e-stop` condition holds until a granted reset.
    operator_estop: bool,
    /// The driver sent `EStop_Host` frames since its last `ClearFaults`: the node's
    /// `EStopLatched` is then the driver's own doing, not a new e-stop.
    own_estop_since_clear: bool,
    /// Consecutive cycles in which the node did not do what the host commanded.
    mismatch_run: u64,
    mismatch_cycles: u64,
    rejections: RateWindow,
    rejections_max: u64,
    latch_count: u64,
    out: Vec<Fault>,
}

/// What the motor driver knows of the motor node's behaviour in one cycle, for
/// [`SafetyLatch::check_node`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NodeObservation {
    /// The newest MotorState is fresh (within `motor_state_timeout_s`): its mode and duty.
    pub fresh: Option<(rig_protocol::MotorMode, f64)>,
    /// The host commanded a non-Duty mode in its previous frame, or is latched.
    pub commanded_off: bool,
    /// Rejections the node reported in this run (monotone): the larger of the MotorState
    /// event-bit reports and the heartbeat's `ErrorCount` increase.
    pub rejections_total: u64,
    /// Which reports contributed (bit 0 CRC, bit 1 sequence, bit 2 error count).
    pub rejection_bits: u64,
}

fn secs_ns(s: f64) -> u64 {
    rig_core::secs_to_ns(s)
}

impl SafetyLatch {
    /// From `host.safety` and `host.plant.period_s` (the cycle of the E2E window).
    pub fn new(cfg: &RigConfig) -> Self {
        let s = &cfg.host.safety;
        Self {
            tracker: FaultTracker::new(ServiceId::MotorDriver),
            active: [0; SOURCES],
            latched: None,
            e2e: RateWindow::new(cycles_of(s.e2e_window_s, cfg.host.plant.period_s) as usize),
            e2e_max: s.e2e_max_errors_per_window,
            motor_state_timeout_ns: secs_ns(s.motor_state_timeout_s),
            current_limit_a: s.current_limit_a,
            bus_voltage_min_v: s.bus_voltage_min_v,
            bus_voltage_max_v: s.bus_voltage_max_v,
            last_estop_ns: None,
            estop_heard: false,
            estop_node: 0,
            answering: 0,
            first_step_ns: None,
            node_latch_ignored_until_ns: 0,
            cycle_ns: secs_ns(cfg.nodes.fast_cycle_s),
            operator_estop: false,
            own_estop_since_clear: false,
            mismatch_run: 0,
            mismatch_cycles: s.node_mismatch_cycles,
            rejections: RateWindow::new(cycles_of(s.e2e_window_s, cfg.host.plant.period_s) as usize),
            rejections_max: s.node_rejections_max_per_window,
            latch_count: 0,
            out: Vec::with_capacity(32),
        }
    }

    /// The fault that set the latch, while it is set.
    pub fn latched(&self) -> Option<Fault> {
        self.latched
    }

    /// The `latched` message of the latch set by `cause` (limit: the token of the command
    /// being answered, 0 for none).
    fn latched_message(&self, cause: &Fault) -> Fault {
        self.tracker.fault(
            FaultCode::Latched,
            true,
            cause.stamp.t_ns,
            u64::from(cause.code),
            f64::from(cause.source),
            self.answer_limit(),
        )
    }

    fn answer_limit(&self) -> f64 {
        SafetyAnswer::limit_of((self.answering != 0).then_some(self.answering))
    }

    fn latch(&mut self, cause: Fault) {
        if self.latched.is_none() {
            self.latched = Some(cause);
            self.latch_count = self.latch_count.saturating_add(1);
            let f = self.latched_message(&cause);
            tracing::error!(
                cause = %cause.describe(),
                "motor-driver: SAFE STATE latched: motor output zero until `rig reset`"
            );
            self.out.push(f);
        }
    }

    fn emit(&mut self, f: Option<Fault>) {
        if let Some(f) = f {
            self.record(&f);
            self.out.push(f);
        }
    }

    /// Books a fault (own or another service's): keeps the active set, latches on a
    /// safety onset.
    fn record(&mut self, f: &Fault) {
        let src = usize::from(f.source) % SOURCES;
        let bit = 1u64 << (f.code % 64);
        if f.severity >= Severity::Safety as u8 {
            if f.active {
                self.active[src] |= bit;
            } else {
                self.active[src] &= !bit;
            }
        }
        if f.is_safety_onset() {
            self.latch(*f);
        }
    }

    /// A fault another service published.
    pub fn on_fault(&mut self, f: &Fault) {
        if f.source == ServiceId::MotorDriver as u8 {
            return; // our own, already booked
        }
        self.record(f);
    }

    /// An e-stop frame (any id 0x001..0x004) read from the bus. `_frame_t_ns`, the frame's
    /// timestamp, is on the sender's clock (CLOCK_MONOTONIC for `rig estop`, simulated time
    /// for a lock-step node, a kernel's for SocketCAN) and is not used: the e-stop's quiet
    /// time is measured from the cycle that reads it, at the time of that cycle's
    /// [`check`](Self::check) (a [`reset`](Self::reset) before it in the same cycle counts
    /// the frame as just heard).
    pub fn on_estop_frame(&mut self, id: u16, _frame_t_ns: u64) {
        self.estop_heard = true;
        self.estop_node = (id & 0x7f) as u8;
    }

    /// `rig estop` at `t_ns`: the `e-stop` fault (from the host node) and the latch. The
    /// `latched` message is always sent, as the command's answer: restated (the same
    /// message as when the latch was set, with the cause's time) if it was set already.
    ///
    /// The `e-stop` fault is edge-triggered like every other: its onset only when it is not
    /// active already (a repeated `rig estop` gets its `latched` answer, no second onset),
    /// and it stays active until a granted `rig reset` publishes its end.
    pub fn estop_command(&mut self, t_ns: u64) {
        self.operator_estop = true;
        let was_latched = self.latched;
        let f = self.tracker.update(
            FaultCode::EStop,
            true,
            t_ns,
            u64::from(spec::Node::Host as u8),
            0.0,
            0.0,
        );
        if let Some(f) = f {
            // The onset first, then (recording it) the latch and its `latched` answer.
            self.out.push(f);
            self.record(&f);
        }
        match was_latched {
            Some(cause) => {
                let again = self.latched_message(&cause);
                tracing::warn!(
                    cause = %cause.describe(),
                    "motor-driver: rig estop: the safe state is latched already"
                );
                self.out.push(again);
            }
            None if self.latched.is_some() => {} // latched just now, answered
            None => {
                // Not latched, e-stop active already (frames or the node's bit without a
                // latch cannot happen: every safety onset latches); latch on the command.
                let cause = self.tracker.fault(
                    FaultCode::EStop,
                    true,
                    t_ns,
                    u64::from(spec::Node::Host as u8),
                    0.0,
                    0.0,
                );
                self.latch(cause);
            }
        }
    }

    /// Whether an e-stop frame was read less than `ESTOP_QUIET_US` before `t_ns` (our
    /// clock), or since the last check.
    fn estop_recent(&self, t_ns: u64) -> bool {
        self.estop_heard
            || self
                .last_estop_ns
                .is_some_and(|t| t_ns.saturating_sub(t) < u64::from(spec::ESTOP_QUIET_US) * 1_000)
    }

    /// The answer to a `rig reset` that found nothing latched (`reset`, detail 0: no cause
    /// cleared, no ClearFaults sent).
    pub fn nothing_to_reset(&mut self, t_ns: u64) {
        let f = self
            .tracker
            .fault(FaultCode::Reset, true, t_ns, 0, 0.0, self.answer_limit());
        tracing::info!("motor-driver: rig reset: nothing is latched");
        self.out.push(f);
    }

    /// `rig reset` at `t_ns`: clears the latch when every cause is gone. Returns whether
    /// the latch was cleared (then the driver sends one ClearFaults frame).
    pub fn reset(&mut self, t_ns: u64) -> bool {
        // The motor node's own latches (its EStopLatched bit, watchdog, overcurrent, ...)
        // are cleared by the reset's ClearFaults frame: they are not a reason to refuse. If
        // the node's cause persists it latches again, and so does the driver (a new onset).
        let own = ServiceId::MotorDriver as usize;
        let node_bits =
            1u64 << (FaultCode::EStop as u8) | 1u64 << (FaultCode::MotorNodeFault as u8);
        let mut active = self.active;
        active[own] &= !node_bits;
        let still = active.iter().enumerate().find_map(|(src, bits)| {
            (*bits != 0).then(|| (src as u64, bits.trailing_zeros() as u64))
        });
        let refused = match (still, self.estop_recent(t_ns)) {
            // value: the source service's code.
            (Some((src, code)), _) => Some((code, src as f64)),
            // value: the e-stop frame's CAN node id (see FaultCode::ResetRefused).
            (None, true) => Some((FaultCode::EStop as u64, f64::from(self.estop_node))),
            (None, false) => None,
        };
        if let Some((code, value)) = refused {
            let f = self.tracker.fault(
                FaultCode::ResetRefused,
                true,
                t_ns,
                code,
                value,
                self.answer_limit(),
            );
            tracing::warn!(
                "motor-driver: rig reset refused: {} is still active",
                refused_cause(&f)
            );
            self.out.push(f);
            return false;
        }
        let cause = self.latched.take();
        self.operator_estop = false;
        // Every onset gets an end: the node's latches this reset clears (e-stop,
        // motor-node-fault) and the latch itself.
        for code in [FaultCode::EStop, FaultCode::MotorNodeFault] {
            let f = self.tracker.update(code, false, t_ns, 0, 0.0, 0.0);
            if let Some(f) = f {
                self.record(&f);
                self.out.push(f);
            }
        }
        self.active[own] &= !node_bits;
        if let Some(c) = cause {
            let end = self.tracker.fault(
                FaultCode::Latched,
                false,
                t_ns,
                u64::from(c.code),
                f64::from(c.source),
                0.0,
            );
            self.out.push(end);
        }
        // The node's latches are not new until its answer to the ClearFaults frame, which
        // the driver sends after the e-stop quiet time ([`SafetyLatch::clear_faults_sent`]).
        self.node_latch_ignored_until_ns = u64::MAX;
        let f = self.tracker.fault(
            FaultCode::Reset,
            true,
            t_ns,
            cause.map_or(0, |c| u64::from(c.code)),
            0.0,
            self.answer_limit(),
        );
        tracing::info!(
            "motor-driver: rig reset: latch cleared, ClearFaults sent to the motor node"
        );
        self.out.push(f);
        true
    }

    /// The driver's own checks at `now_ns`, with the newest MotorState (and its receive
    /// time) and the MotorState stream's counters.
    pub fn check(
        &mut self,
        now_ns: u64,
        latest: Option<(MotorState, u64)>,
        counters: &StreamCounters,
    ) {
        let first = *self.first_step_ns.get_or_insert(now_ns);
        if std::mem::take(&mut self.estop_heard) {
            self.last_estop_ns = Some(self.last_estop_ns.map_or(now_ns, |t| t.max(now_ns)));
        }
        // Missing: measured from the newest frame, or from the first step before any.
        let since = latest.map_or(first, |(_, rx)| rx.max(first));
        let age = now_ns.saturating_sub(since);
        let f = self.tracker.update(
            FaultCode::MotorStateTimeout,
            age > self.motor_state_timeout_ns,
            now_ns,
            0,
            age as f64 * 1e-9,
            self.motor_state_timeout_ns as f64 * 1e-9,
        );
        self.emit(f);
        let errors = counters.lost
            + counters.repeated
            + counters.corrupt
            + counters.wrong_sequence
            + counters.undecodable;
        let in_window = self.e2e.push_total(errors);
        let f = self.tracker.update(
            FaultCode::MotorStateE2eBurst,
            in_window > self.e2e_max,
            now_ns,
            in_window,
            in_window as f64,
            self.e2e_max as f64,
        );
        self.emit(f);
        let estop_active = self.estop_recent(now_ns);
        let fresh = latest.filter(|_| age <= self.motor_state_timeout_ns);
        let node_latches = latest.filter(|(_, rx)| *rx > self.node_latch_ignored_until_ns);
        // The node's EStopLatched starts an `e-stop` only when the driver has not sent
        // EStop_Host frames itself since its last ClearFaults (while latched it keeps the
        // node latched); an `e-stop` already active lasts as long as the node's latch.
        let node_estop = fresh.is_some()
            && (!self.own_estop_since_clear || self.tracker.is_active(FaultCode::EStop))
            && node_latches.is_some_and(|(s, _)| s.faults.estop_latched);
        let f = self.tracker.update(
            FaultCode::EStop,
            estop_active || node_estop || self.operator_estop,
            now_ns,
            u64::from(if estop_active { self.estop_node } else { 0 }),
            0.0,
            0.0,
        );
        self.emit(f);
        let (current, voltage) =
            fresh.map_or((0.0, f64::NAN), |(s, _)| (s.current_a, s.bus_voltage_v));
        let node_faults = fresh.is_some()
            && node_latches.is_some_and(|(s, _)| {
                // Not `overcurrent`: the node's chopper limiting the current is its own
                // protection acting (the emulator reports it live); the host's own
                // current range (CurrentRange) is the fault.
                s.faults.watchdog_tripped || s.faults.overtemperature || s.faults.bridge_fault
            });
        let f = self.tracker.update(
            FaultCode::CurrentRange,
            current.is_nan() || current.abs() > self.current_limit_a,
            now_ns,
            0,
            current,
            self.current_limit_a,
        );
        self.emit(f);
        let bad_voltage = voltage.is_finite()
            && !(self.bus_voltage_min_v..=self.bus_voltage_max_v).contains(&voltage);
        let f = self.tracker.update(
            FaultCode::BusVoltageRange,
            bad_voltage,
            now_ns,
            0,
            voltage,
            if voltage < self.bus_voltage_min_v {
                self.bus_voltage_min_v
            } else {
                self.bus_voltage_max_v
            },
        );
        self.emit(f);
        let bits = fresh.map_or(0, |(s, _)| crate::motor_fault_bits(&s.faults));
        let f = self.tracker.update(
            FaultCode::MotorNodeFault,
            node_faults,
            now_ns,
            u64::from(bits),
            0.0,
            0.0,
        );
        self.emit(f);
    }

    /// The driver's checks of the node's behaviour at `now_ns` (after [`check`](Self::check)):
    ///
    /// * `motor-node-mismatch` (SAFETY): the node reports applied duty ≠ 0 or `Duty` mode
    ///   while the host commanded a non-Duty mode in its previous frame or is latched, for
    ///   more than `host.safety.node_mismatch_cycles` cycles in a row (detail: the node's
    ///   mode code; value: its applied duty; limit: the cycles). Ends at the first cycle
    ///   that matches.
    /// * `node-rejections` (warning): the rejections the node reported within
    ///   `e2e_window_s` above `host.safety.node_rejections_max_per_window` (detail: the
    ///   reports that contributed, bit 0 CRC, bit 1 sequence, bit 2 error count; value: the
    ///   rejections in the window; limit: the threshold).
    pub fn check_node(&mut self, now_ns: u64, node: &NodeObservation) {
        let mismatch = match node.fresh {
            Some((mode, duty)) => {
                node.commanded_off && (mode == rig_protocol::MotorMode::Duty || duty != 0.0)
            }
            None => false,
        };
        self.mismatch_run = if mismatch {
            self.mismatch_run.saturating_add(1)
        } else {
            0
        };
        let (mode, duty) = node
            .fresh
            .map_or((0, 0.0), |(m, d)| (u64::from(m as u8), d));
        let f = self.tracker.update(
            FaultCode::MotorNodeMismatch,
            self.mismatch_run > self.mismatch_cycles,
            now_ns,
            mode,
            duty,
            self.mismatch_cycles as f64,
        );
        self.emit(f);
        let n = self.rejections.push_total(node.rejections_total);
        let f = self.tracker.update(
            FaultCode::NodeRejections,
            n > self.rejections_max,
            now_ns,
            node.rejection_bits,
            n as f64,
            self.rejections_max as f64,
        );
        self.emit(f);
    }

    /// The driver sent an `EStop_Host` frame: the node's `EStopLatched` is its own doing
    /// until the next `ClearFaults`.
    pub fn estop_frame_sent(&mut self) {
        self.own_estop_since_clear = true;
    }

    /// The driver sent the reset's `ClearFaults` frame at `t_ns`: MotorState frames from
    /// the next two cycles may still show the node's old latches (the frame reaches the
    /// node within a cycle, its answer comes a cycle later); after that a latch is new.
    pub fn clear_faults_sent(&mut self, t_ns: u64) {
        self.own_estop_since_clear = false;
        self.node_latch_ignored_until_ns = t_ns.saturating_add(2 * self.cycle_ns);
    }

    /// Times the latch was set in this run.
    pub fn latch_count(&self) -> u64 {
        self.latch_count
    }

    /// Hands every fault produced since the last call to `sink` (to publish).
    pub fn drain(&mut self, mut sink: impl FnMut(Fault)) {
        for f in self.out.drain(..) {
            sink(f);
        }
    }
}

/// What a `reset-refused` answer names as the cause still active: the fault's code and its
/// source service, or for `e-stop` the node whose e-stop frames the driver heard within
/// `ESTOP_QUIET_US` by its protocol name (`rig_protocol::spec::Node`) and the frame's
/// name, e.g. `e-stop (EStop_Steering frames from node STEERING)`.
fn refused_cause(f: &Fault) -> String {
    let code = FaultCode::from_code(f.detail as u8);
    let name = code.map_or("?", FaultCode::name);
    // `value` is a small integer (a ServiceId code or a node id) carried as an f64.
    let v = if f.value.is_finite() && (0.0..=255.0).contains(&f.value) {
        Some(f.value as u8)
    } else {
        None
    };
    if code == Some(FaultCode::EStop) {
        match v.and_then(spec::Node::from_node_id) {
            Some(node) => format!(
                "{name} ({} frames from node {})",
                spec::estop_spec(node).name,
                node.dbc_name()
            ),
            None => format!("{name} (e-stop frames from node id {})", f.value),
        }
    } else {
        let source = v
            .and_then(ServiceId::from_code)
            .map_or("?", ServiceId::name);
        format!("{name} (from {source})")
    }
}

impl MotorDriver {
    /// An operator's command (`rig reset`, `rig estop`) read at `now_ns`, acted on as
    /// [`MotorDriver::on_safety_command`] does and **answered**: exactly one answer per
    /// known command, carrying `c`'s [`SafetyCommand::token`] as its `limit` —
    /// `reset` (detail: the cause cleared; 0 when nothing was latched) or `reset-refused`
    /// (the cause still active) for a reset, `latched` for an e-stop (restated when the
    /// latch was set already). The service's process shell calls this for every command it
    /// reads; `rig reset` and `rig estop` wait for the answer with their token.
    pub fn answer_safety_command(&mut self, c: &SafetyCommand, now_ns: u64) {
        let code = SafetyCommandCode::from_code(c.command);
        tracing::info!(
            command = c.command,
            requester_pid = c.requester_pid,
            token = c.token(),
            "motor-driver: safety command"
        );
        self.safety.answering = c.token();
        let was_latched = self.safety.latched().is_some();
        self.on_safety_command(c, now_ns);
        if code == Some(SafetyCommandCode::Reset) && !was_latched {
            self.safety.nothing_to_reset(now_ns);
        }
        self.safety.answering = 0;
    }
}

/// The `Reason` and `Detail` of the `EStop_Host` frames the driver sends while latched by
/// `cause` (docs/can-protocol.md, "The host's e-stop"):
///
/// | cause | Reason | Detail |
/// |---|---|---|
/// | `e-stop` from `rig estop` (detail = HOST) | SupervisorCommand | 0 |
/// | `e-stop` heard from another node, or the node's own `EStopLatched` | Unspecified | the node id (0: from the node's status) |
/// | `node-heartbeat-lost` | HeartbeatLost | the lost node's id |
/// | `steering-timeout` / `motor-state-timeout` | StreamTimeout | 3 (STEERING) / 2 (MOTOR) |
/// | `steering-e2e-burst` / `motor-state-e2e-burst` | E2eErrors | 3 / 2 |
/// | `current-range` | Overcurrent | the fault code (12) |
/// | `torque-range` | TorqueLimit | the fault code (11) |
/// | `angle-range` | AngleLimit | the fault code (9) |
/// | anything else (loop stall, topic deadline, a dead service, babble, bus-off, rate or voltage range, motor-node fault or mismatch, ...) | SupervisorCommand | the fault code |
pub fn estop_reason(cause: &Fault) -> (EStopReason, u8) {
    let detail = u8::try_from(cause.detail).unwrap_or(0);
    match FaultCode::from_code(cause.code) {
        Some(FaultCode::EStop) if detail == spec::Node::Host as u8 => {
            (EStopReason::SupervisorCommand, 0)
        }
        Some(FaultCode::EStop) => (EStopReason::Unspecified, detail),
        Some(FaultCode::NodeHeartbeatLost) => (EStopReason::HeartbeatLost, detail),
        Some(FaultCode::SteeringTimeout) => {
            (EStopReason::StreamTimeout, spec::Node::Steering as u8)
        }
        Some(FaultCode::MotorStateTimeout) => (EStopReason::StreamTimeout, spec::Node::Motor as u8),
        Some(FaultCode::SteeringE2eBurst) => (EStopReason::E2eErrors, spec::Node::Steering as u8),
        Some(FaultCode::MotorStateE2eBurst) => (EStopReason::E2eErrors, spec::Node::Motor as u8),
        Some(FaultCode::CurrentRange) => (EStopReason::Overcurrent, cause.code),
        Some(FaultCode::TorqueRange) => (EStopReason::TorqueLimit, cause.code),
        Some(FaultCode::AngleRange) => (EStopReason::AngleLimit, cause.code),
        _ => (EStopReason::SupervisorCommand, cause.code),
    }
}
