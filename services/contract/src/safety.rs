//! The rig's safety contract: the [`Fault`] message every service publishes its detected
//! faults on (topic `rig/safety/fault`), the operator's [`SafetyCommand`] (`rig reset`,
//! `rig estop`; topic `rig/safety/command`), and the small detectors every service's step
//! function uses to turn a condition into edge-triggered faults ([`FaultTracker`],
//! [`RateWindow`], [`Persistence`]). Pure: no IPC, no clock. See `docs/safety.md`.

use crate::stamp::Stamp;
use iceoryx2::prelude::ZeroCopySend;
use rig_core::ServiceId;

/// How a fault is handled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum Severity {
    /// For the log and the status block only (a reset, a refused reset).
    Info = 0,
    /// A degraded mode the rig's logic covers (modulator fallback, grip lost): no latch.
    Warning = 1,
    /// The safe state: the motor driver latches zero output until `rig reset`.
    Safety = 2,
}

impl Severity {
    /// A short name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Info => "info",
            Self::Warning => "warning",
            Self::Safety => "SAFETY",
        }
    }
}

macro_rules! fault_codes {
    ($($(#[$m:meta])* $v:ident = $n:literal, $name:literal, $sev:ident;)*) => {
        /// What was detected ([`Fault::code`]). Each code has one severity.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        #[repr(u8)]
        pub enum FaultCode {
            $($(#[$m])* $v = $n,)*
        }

        impl FaultCode {
            /// Every code.
            pub const ALL: &'static [FaultCode] = &[$(FaultCode::$v),*];

            /// From a code; `None` if unknown.
            pub fn from_code(c: u8) -> Option<Self> {
                match c {
                    $($n => Some(Self::$v),)*
                    _ => None,
                }
            }

            /// A short name for logs and the status block.
            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$v => $name,)*
                }
            }

            /// How the rig reacts to it.
            pub fn severity(self) -> Severity {
                match self {
                    $(Self::$v => Severity::$sev,)*
                }
            }
        }
    };
}

fault_codes! {
    /// `sensors`: no usable SteeringState for longer than `host.safety.steering_timeout_s`.
    SteeringTimeout = 1, "steering-timeout", Safety;
    /// `sensors`: no usable GripForce for longer than `host.safety.grip_timeout_s` (the
    /// loop falls back to the lowest grip level).
    GripTimeout = 2, "grip-timeout", Warning;
    /// `sensors`: SteeringState E2E errors above the configured rate.
    SteeringE2eBurst = 3, "steering-e2e-burst", Safety;
    /// `sensors`: GripForce E2E errors above the configured rate.
    GripE2eBurst = 4, "grip-e2e-burst", Warning;
    /// `motor-driver`: MotorState E2E errors above the configured rate.
    MotorStateE2eBurst = 5, "motor-state-e2e-burst", Safety;
    /// `motor-driver`: no usable MotorState for longer than `host.safety.motor_state_timeout_s`.
    MotorStateTimeout = 6, "motor-state-timeout", Safety;
    /// `plant`: the 1 kHz loop overran its period `host.safety.overrun_fault_cycles` times in a row.
    LoopOverrun = 7, "loop-overrun", Safety;
    /// `plant`: one wake-up of the loop came later than `host.safety.stall_fault_after_s`.
    LoopStall = 8, "loop-stall", Safety;
    /// `plant`: |θ_S| above `host.safety.angle_limit_rad`.
    AngleRange = 9, "angle-range", Safety;
    /// `plant`: |θ̇_S| above `host.safety.rate_limit_rad_per_s`.
    RateRange = 10, "rate-range", Safety;
    /// `plant`: |τ_T| above `host.safety.sensor_torque_limit_nm`.
    TorqueRange = 11, "torque-range", Safety;
    /// `motor-driver`: |motor current| above `host.safety.current_limit_a`.
    CurrentRange = 12, "current-range", Safety;
    /// `motor-driver`: bus voltage outside `host.safety.bus_voltage_{min,max}_v`.
    BusVoltageRange = 13, "bus-voltage-range", Safety;
    /// `modulator`: in its fallback (detail: the `FallbackCode`); the plant uses the
    /// fallback impedance (degraded mode).
    ModulatorFallback = 14, "modulator-fallback", Warning;
    /// `motor-driver`: an e-stop frame on the bus, or the motor node reports its e-stop
    /// latched (detail: the sending node id, 0 = from the node's status).
    EStop = 15, "e-stop", Safety;
    /// `motor-driver`: the motor node reports a latched fault (detail: its fault bits).
    MotorNodeFault = 16, "motor-node-fault", Safety;
    /// supervisor: a service exited (detail: its `ServiceId`).
    ServiceDead = 17, "service-dead", Safety;
    /// supervisor: a service's heartbeat is silent (detail: its `ServiceId`).
    ServiceHung = 18, "service-hung", Safety;
    /// `motor-driver`: its safe-state latch is set (detail: the cause's code; value: the
    /// cause's source, a `ServiceId` code). Also the answer to every `rig estop`
    /// ([`SafetyCommandCode::EStop`]): when the latch was set already, the driver restates
    /// it (the same message, stamped with the latch's time). An answer's `limit` is the
    /// [`SafetyCommand::token`] of the command it answers; 0 when the latch was set by a
    /// fault, not by a command.
    Latched = 19, "latched", Info;
    /// `motor-driver`: the answer to a `rig reset` ([`SafetyCommandCode::Reset`]) that
    /// cleared the latch (detail: the code of the cause it cleared; 0 when nothing was
    /// latched). `limit`: the [`SafetyCommand::token`] of the command it answers.
    Reset = 20, "reset", Info;
    /// `motor-driver`: the answer to a `rig reset` that was refused (detail: the code of a
    /// cause still active; value: its source, a `ServiceId` code — except for `e-stop`,
    /// which only the motor driver raises: there the value is the CAN node id
    /// (`rig_protocol::spec::Node`) of the e-stop frame heard within the last
    /// `ESTOP_QUIET_US`). `limit`: the [`SafetyCommand::token`] of the command it answers.
    ResetRefused = 21, "reset-refused", Info;
    /// `sensors`: frames of one CAN id the 1 kHz loop depends on (SteeringState, MotorState,
    /// MotorCommand, the e-stops) above `host.safety.babble_rate_factor` × its nominal rate
    /// within `host.safety.babble_window_s` (detail: the id; value: frames in the window).
    BabbleLoopId = 22, "babble-loop-id", Safety;
    /// `sensors`: as [`FaultCode::BabbleLoopId`] for any other id (GripForce, heartbeats,
    /// and ids not in the protocol table, counted together at the fastest stream's rate).
    BabbleOtherId = 23, "babble-other-id", Warning;
    /// `sensors`: a SocketCAN error frame says the controller is bus-off (`CAN_ERR_BUSOFF`;
    /// detail: the class bits); ends with `CAN_ERR_RESTARTED`.
    BusOff = 24, "bus-off", Safety;
    /// `sensors`: the controller is error-passive (`CAN_ERR_CRTL`, RX or TX passive;
    /// detail: class bits << 8 | data\[1\]); ends back at error-active or with a restart.
    ErrorPassive = 25, "error-passive", Warning;
    /// supervisor, real time: a topic a service must publish (sensors: the sensor sample,
    /// plant: the rig state, motor-driver: the motor status, modulator: the impedance
    /// command) was silent for longer than `host.supervisor.topic_deadline_s` (detail: the
    /// silent services, bit `1 << ServiceId`; value: the longest silence, s; limit: the
    /// deadline, s). One fault for all of them: a new message whenever the set changes, the
    /// end when every watched topic flows again.
    TopicDeadline = 26, "topic-deadline", Safety;
    /// `motor-driver`: the motor node reported rejected commands (the larger of: MotorState
    /// frames with its `CrcErrorSeen` or `SequenceErrorSeen` bit; the increase of its
    /// heartbeat's `ErrorCount`) above `host.safety.node_rejections_max_per_window` within
    /// `host.safety.e2e_window_s` (detail: bit 0 CRC, bit 1 sequence, bit 2 error count;
    /// value: rejections in the window; limit: the threshold). A second sender on the bus,
    /// or a damaged command path.
    NodeRejections = 27, "node-rejections", Warning;
    /// `sensors`: a node's heartbeat (`Heartbeat_<Node>`, 0x700 + node id) missed for more
    /// than `host.safety.heartbeat_missed_max` heartbeat periods (`nodes.heartbeat_cycle_s`)
    /// (detail: the CAN node id, the lowest of the lost nodes at the onset; value: the
    /// silence, s; limit: the bound, s). Ends when the motor, steering and grip nodes are
    /// all heard again.
    NodeHeartbeatLost = 28, "node-heartbeat-lost", Safety;
    /// `motor-driver`: the motor node reports applied duty, or `Duty` mode, while the host
    /// commands `Disabled` or is latched, for longer than
    /// `host.safety.node_mismatch_cycles` cycles (detail: the node's mode code; value: its
    /// applied duty; limit: the cycles). The node is not doing what the host commands.
    MotorNodeMismatch = 29, "motor-node-mismatch", Safety;
    /// `plant`: an impedance command's B_A or K_A outside `automation.min_*/max_*` (the
    /// plant's own check of the modulator's bounds; the command is not applied) (detail: bit
    /// 0 damping, bit 1 stiffness; value: the first gain out of its range; limit: the bound
    /// it crossed). Ends with the next command inside the bounds.
    ImpedanceRange = 30, "impedance-range", Safety;
}

/// A detected fault, or the end of one (`active = false`). Published on `rig/safety/fault`
/// by the service that detected it; edge-triggered (one message when a condition starts,
/// one when it ends), so a reader can keep the set of active faults.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_contract::Fault")]
pub struct Fault {
    /// Sequence number and the time of detection (the detecting service's clock).
    pub stamp: Stamp,
    /// Which service detected it ([`ServiceId`] code).
    pub source: u8,
    /// What ([`FaultCode`]).
    pub code: u8,
    /// [`Severity`] of the code (redundant, for readers that do not know a newer code).
    pub severity: u8,
    /// The condition started (true) or ended (false).
    pub active: bool,
    /// Padding, zero.
    pub reserved: [u8; 4],
    /// Code-specific detail: a node id, a service id, fault bits, a count.
    pub detail: u64,
    /// The measured value that crossed the limit (0 when there is none).
    pub value: f64,
    /// The limit it crossed (0 when there is none).
    pub limit: f64,
}

fields!(Fault {
    stamp: stamp,
    source: u8,
    code: u8,
    severity: u8,
    active: bool,
    reserved: skip,
    detail: u64,
    value: f64,
    limit: f64,
});

impl Fault {
    /// The code, if known.
    pub fn fault_code(&self) -> Option<FaultCode> {
        FaultCode::from_code(self.code)
    }

    /// The source service, if known.
    pub fn source_service(&self) -> Option<ServiceId> {
        ServiceId::from_code(self.source)
    }

    /// A safety fault's start: the motor driver latches on it.
    pub fn is_safety_onset(&self) -> bool {
        self.active && self.severity >= Severity::Safety as u8
    }

    /// One line for logs and the status block.
    pub fn describe(&self) -> String {
        let source = self.source_service().map_or("?", ServiceId::name);
        let code = self.fault_code().map_or("unknown", FaultCode::name);
        let sev = match self.severity {
            0 => "info",
            1 => "warning",
            _ => "SAFETY",
        };
        format!(
            "t={:.3}s {sev} {code} from {source}{} detail {} value {} limit {}",
            self.stamp.t_ns as f64 * 1e-9,
            if self.active { "" } else { " (ended)" },
            self.detail,
            rig_core::fmt_num(self.value),
            rig_core::fmt_num(self.limit)
        )
    }
}

/// What the operator asks of the safety logic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum SafetyCommandCode {
    /// Clear the safe-state latch if every cause is gone (`rig reset`).
    Reset = 1,
    /// Latch the safe state (`rig estop`, besides its `EStop_Host` frames).
    EStop = 2,
}

impl SafetyCommandCode {
    /// From a code.
    pub fn from_code(c: u8) -> Option<Self> {
        match c {
            1 => Some(Self::Reset),
            2 => Some(Self::EStop),
            _ => None,
        }
    }
}

/// `rig reset` / `rig estop` → `motor-driver`.
///
/// Every command is answered on the fault topic by the motor driver (`reset` or
/// `reset-refused` for a reset, `latched` for an e-stop), and the answer carries the
/// command's [`token`](Self::token) in its `limit` field (a `Fault` field those three codes
/// do not otherwise use, so the `Fault` layout, the recorder's schema and the recordings
/// stay as they are). A requester takes as its answer only the message with its own token:
/// never an older answer from the topic's history, nor another requester's.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("rig_contract::SafetyCommand")]
pub struct SafetyCommand {
    /// Sequence number (the writer's) and the requester's time of the request
    /// (CLOCK_MONOTONIC, ns): with `requester_pid`, it identifies the request (the
    /// [`token`](Self::token)). Never used as a time by the receiver.
    pub stamp: Stamp,
    /// [`SafetyCommandCode`].
    pub command: u8,
    /// Padding, zero.
    pub reserved: [u8; 7],
    /// Process id of the requester (for the log, and part of the token).
    pub requester_pid: u64,
}

fields!(SafetyCommand {
    stamp: stamp,
    command: u8,
    reserved: skip,
    requester_pid: u64,
});

impl SafetyCommand {
    /// Tokens are below this (2^52), so an `f64` (the answer's `limit`) holds them exactly.
    pub const TOKEN_LIMIT: u64 = 1 << 52;

    /// The request token the motor driver's answer carries (as its `limit`): a hash of
    /// the requester's pid, the request's time (`stamp.t_ns`) and the command, in
    /// `1..TOKEN_LIMIT` (never 0, which marks a message that answers no command). Not
    /// `stamp.seq`: the IPC writer overwrites it. Two requests of one process never share a
    /// time, and two processes never share a pid at the same time, so distinct requests
    /// collide only by chance (2^-52 per pair).
    pub fn token(&self) -> u64 {
        let mut x = self
            .requester_pid
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .rotate_left(29)
            ^ self.stamp.t_ns
            ^ (u64::from(self.command) << 56);
        // splitmix64's finaliser.
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^= x >> 31;
        (x % (Self::TOKEN_LIMIT - 1)) + 1
    }

    /// The token as the answer's `limit` carries it ([`SafetyAnswer::limit_of`]).
    pub fn token_f64(&self) -> f64 {
        SafetyAnswer::limit_of(Some(self.token()))
    }

    /// Whether `f` is the motor driver's answer to this command: from the motor driver, an
    /// answer code of this command (`latched` for an e-stop; `reset` or `reset-refused` for
    /// a reset), and this command's token ([`SafetyAnswer::of`]).
    pub fn is_answered_by(&self, f: &Fault) -> bool {
        let Some(answer) = SafetyAnswer::of(f) else {
            return false;
        };
        let kind_fits = match SafetyCommandCode::from_code(self.command) {
            Some(SafetyCommandCode::EStop) => answer.kind == AnswerKind::Latched,
            Some(SafetyCommandCode::Reset) => {
                matches!(answer.kind, AnswerKind::Reset | AnswerKind::ResetRefused)
            }
            None => false,
        };
        kind_fits && answer.token == Some(self.token())
    }
}

/// What the motor driver's answer says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AnswerKind {
    /// The latch is set ([`FaultCode::Latched`]): the answer to an e-stop, or a latch set by
    /// a fault (then it answers no command).
    Latched,
    /// A reset cleared the latch, or found nothing latched ([`FaultCode::Reset`]).
    Reset,
    /// A reset was refused: a cause is still active ([`FaultCode::ResetRefused`]).
    ResetRefused,
}

/// The motor driver's answer to a [`SafetyCommand`], as a type. On the wire it is a [`Fault`]
/// on the fault topic (so the fault stream, the recorder's schema and the recordings stay as
/// they are): the code is the kind, `detail` the cause's code, `value` the cause's source and
/// `limit` the command's token (0: none). [`SafetyAnswer::of`] reads one, and
/// [`SafetyAnswer::limit_of`] is the one place that writes a token into a `limit`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyAnswer {
    /// What it says.
    pub kind: AnswerKind,
    /// The token of the command it answers ([`SafetyCommand::token`]); `None` for a latch set
    /// by a fault.
    pub token: Option<u64>,
    /// The cause's code ([`FaultCode`]; for `reset`, the cause cleared, 0 for none).
    pub cause_code: u64,
    /// The cause's source: a `ServiceId` code, or for a refused reset by a heard e-stop frame,
    /// its CAN node id.
    pub cause_source: f64,
    /// When (the motor driver's clock; for `latched`, the latch's time).
    pub t_ns: u64,
}

impl SafetyAnswer {
    /// The answer `f` carries, if it is one: from the motor driver, with an answer code.
    pub fn of(f: &Fault) -> Option<SafetyAnswer> {
        if f.source != ServiceId::MotorDriver as u8 {
            return None;
        }
        let kind = match f.fault_code()? {
            FaultCode::Latched => AnswerKind::Latched,
            FaultCode::Reset => AnswerKind::Reset,
            FaultCode::ResetRefused => AnswerKind::ResetRefused,
            _ => return None,
        };
        // Tokens are below 2^52, so an f64 holds them exactly; anything else answers none.
        let l = f.limit;
        let token = (l >= 1.0 && l < SafetyCommand::TOKEN_LIMIT as f64 && l.fract() == 0.0)
            .then_some(l as u64);
        Some(SafetyAnswer {
            kind,
            token,
            cause_code: f.detail,
            cause_source: f.value,
            t_ns: f.stamp.t_ns,
        })
    }

    /// The `limit` of an answer to the command with `token` (0: an answer to none).
    pub fn limit_of(token: Option<u64>) -> f64 {
        token.map_or(0.0, |t| t as f64)
    }
}

/// Turns per-cycle conditions into edge-triggered [`Fault`]s and remembers which are active.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FaultTracker {
    source: ServiceId,
    active: u64,
}

impl FaultTracker {
    /// A tracker for faults detected by `source`.
    pub fn new(source: ServiceId) -> Self {
        Self { source, active: 0 }
    }

    fn bit(code: FaultCode) -> u64 {
        1u64 << (code as u8 % 64)
    }

    /// The condition of `code` at `t_ns`: a [`Fault`] when it starts or ends, else `None`.
    pub fn update(
        &mut self,
        code: FaultCode,
        condition: bool,
        t_ns: u64,
        detail: u64,
        value: f64,
        limit: f64,
    ) -> Option<Fault> {
        let was = self.active & Self::bit(code) != 0;
        if was == condition {
            return None;
        }
        if condition {
            self.active |= Self::bit(code);
        } else {
            self.active &= !Self::bit(code);
        }
        let f = self.fault(code, condition, t_ns, detail, value, limit);
        if condition {
            tracing::warn!(fault = %f.describe(), "{}: fault", self.source.name());
        } else {
            tracing::info!(fault = %f.describe(), "{}: fault ended", self.source.name());
        }
        Some(f)
    }

    /// A one-off fault message (no state kept).
    pub fn fault(
        &self,
        code: FaultCode,
        active: bool,
        t_ns: u64,
        detail: u64,
        value: f64,
        limit: f64,
    ) -> Fault {
        Fault {
            stamp: Stamp { seq: 0, t_ns },
            source: self.source as u8,
            code: code as u8,
            severity: code.severity() as u8,
            active,
            reserved: [0; 4],
            detail,
            value: if value.is_finite() { value } else { f64::MAX },
            limit,
        }
    }

    /// Forgets that `code` is active (without a message): if the condition still holds at
    /// the next [`update`](Self::update), it starts again.
    pub fn forget(&mut self, code: FaultCode) {
        self.active &= !Self::bit(code);
    }

    /// Whether `code` is active.
    pub fn is_active(&self, code: FaultCode) -> bool {
        self.active & Self::bit(code) != 0
    }

    /// The first active code of severity [`Severity::Safety`], if any.
    pub fn active_safety(&self) -> Option<FaultCode> {
        FaultCode::ALL
            .iter()
            .copied()
            .find(|c| c.severity() == Severity::Safety && self.is_active(*c))
    }
}

/// Errors of a monotone counter within the last `cycles` cycles (a sliding window).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RateWindow {
    ring: Vec<u64>,
    idx: usize,
    sum: u64,
    last_total: Option<u64>,
}

impl RateWindow {
    /// A window of `cycles` cycles (at least 1).
    pub fn new(cycles: usize) -> Self {
        Self {
            ring: vec![0; cycles.max(1)],
            idx: 0,
            sum: 0,
            last_total: None,
        }
    }

    /// One cycle: the counter's total now. Returns the increase within the window.
    pub fn push_total(&mut self, total: u64) -> u64 {
        let delta = self.last_total.map_or(0, |last| total.saturating_sub(last));
        self.last_total = Some(total);
        self.sum = self.sum - self.ring[self.idx] + delta;
        self.ring[self.idx] = delta;
        self.idx = (self.idx + 1) % self.ring.len();
        self.sum
    }
}

/// Events (e.g. frames of one CAN id) within the last `cycles` whole cycles of simulated or
/// monotonic time: a sliding window of per-cycle buckets, advanced by the events' own
/// timestamps. An event stamped before the newest bucket counts in its own cycle's bucket
/// while that cycle is still in the window, and not at all once the window has passed it:
/// a reader that catches up on a backlog after a stall (its window already advanced to
/// "now" by [`EventWindow::count_at`]) must not pile the backlog into one bucket.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EventWindow {
    buckets: Vec<u64>,
    period_ns: u64,
    head: Option<u64>,
    sum: u64,
}

impl EventWindow {
    /// A window of `cycles` cycles (at least 1) of `period_ns` (at least 1 ns).
    pub fn new(cycles: usize, period_ns: u64) -> Self {
        Self {
            buckets: vec![0; cycles.max(1)],
            period_ns: period_ns.max(1),
            head: None,
            sum: 0,
        }
    }

    /// Advances the window to the cycle of `t_ns` if that is newer; returns the bucket of
    /// `t_ns`'s cycle, or `None` if it is older than the window.
    fn advance(&mut self, t_ns: u64) -> Option<usize> {
        let len = self.buckets.len() as u64;
        let cycle = t_ns / self.period_ns;
        let head = match self.head {
            None => cycle,
            Some(h) if cycle <= h => {
                return (h - cycle < len).then_some((cycle % len) as usize);
            }
            Some(h) => {
                for c in (h + 1)..=(h + (cycle - h).min(len)) {
                    let i = (c % len) as usize;
                    self.sum -= self.buckets[i];
                    self.buckets[i] = 0;
                }
                cycle
            }
        };
        self.head = Some(head);
        Some((head % len) as usize)
    }

    /// One event at `t_ns`; returns the events in the window (ending at the newest cycle
    /// seen, which is `t_ns`'s unless it came late).
    pub fn record(&mut self, t_ns: u64) -> u64 {
        if let Some(i) = self.advance(t_ns) {
            self.buckets[i] = self.buckets[i].saturating_add(1);
            self.sum = self.sum.saturating_add(1);
        }
        self.sum
    }

    /// The events in the window ending at the cycle of `t_ns`.
    pub fn count_at(&mut self, t_ns: u64) -> u64 {
        self.advance(t_ns);
        self.sum
    }
}

/// How many cycles in a row a condition has held.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Persistence(u64);

impl Persistence {
    /// One cycle; returns the number of consecutive cycles the condition has held.
    pub fn update(&mut self, condition: bool) -> u64 {
        self.0 = if condition {
            self.0.saturating_add(1)
        } else {
            0
        };
        self.0
    }
}

/// Seconds → whole cycles of `period_s` (rounded, at least 1).
pub fn cycles_of(seconds: f64, period_s: f64) -> u64 {
    let c = seconds / period_s;
    if c.is_finite() && c >= 1.0 {
        c.round() as u64
    } else {
        1
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn tracker_emits_edges_only() {
        let mut t = FaultTracker::new(ServiceId::Plant);
        assert!(
            t.update(FaultCode::AngleRange, false, 0, 0, 0.0, 1.0)
                .is_none()
        );
        let f = t
            .update(FaultCode::AngleRange, true, 1, 0, 2.0, 1.0)
            .unwrap();
        assert!(f.is_safety_onset());
        assert_eq!(f.source, ServiceId::Plant as u8);
        assert!(
            t.update(FaultCode::AngleRange, true, 2, 0, 2.0, 1.0)
                .is_none()
        );
        assert_eq!(t.active_safety(), Some(FaultCode::AngleRange));
        let f = t
            .update(FaultCode::AngleRange, false, 3, 0, 0.0, 1.0)
            .unwrap();
        assert!(!f.active);
        assert_eq!(t.active_safety(), None);
    }

    #[test]
    fn a_safety_command_is_answered_only_by_the_motor_drivers_answer_with_its_token() {
        let cmd = |pid, t_ns, code: SafetyCommandCode| SafetyCommand {
            stamp: Stamp { seq: 0, t_ns },
            command: code as u8,
            reserved: [0; 7],
            requester_pid: pid,
        };
        let reset = cmd(4242, 10_000_123_456_789, SafetyCommandCode::Reset);
        let token = reset.token();
        assert!((1..SafetyCommand::TOKEN_LIMIT).contains(&token));
        // The f64 carries it exactly.
        assert_eq!(reset.token_f64() as u64, token);
        // The writer's sequence number is not part of it.
        let mut renumbered = reset;
        renumbered.stamp.seq = 7;
        assert_eq!(renumbered.token(), token);
        // Another pid, another time (1 ns), another command: another token.
        let others = [
            cmd(4243, 10_000_123_456_789, SafetyCommandCode::Reset),
            cmd(4242, 10_000_123_456_790, SafetyCommandCode::Reset),
            cmd(4242, 10_000_123_456_789, SafetyCommandCode::EStop),
            SafetyCommand::default(),
        ];
        for o in others {
            assert_ne!(o.token(), token, "{o:?}");
            assert_ne!(o.token(), 0, "{o:?}");
        }
        let md = FaultTracker::new(ServiceId::MotorDriver);
        let answer = |code, limit| md.fault(code, true, 1, 0, 0.0, limit);
        assert!(reset.is_answered_by(&answer(FaultCode::Reset, reset.token_f64())));
        assert!(reset.is_answered_by(&answer(FaultCode::ResetRefused, reset.token_f64())));
        // An older answer (another token), or none (limit 0).
        assert!(!reset.is_answered_by(&answer(FaultCode::Reset, others[1].token_f64())));
        assert!(!reset.is_answered_by(&answer(FaultCode::Reset, 0.0)));
        // Not an answer to a reset, though with the token.
        assert!(!reset.is_answered_by(&answer(FaultCode::Latched, reset.token_f64())));
        // Not from the motor driver.
        let plant = FaultTracker::new(ServiceId::Plant);
        assert!(!reset.is_answered_by(&plant.fault(
            FaultCode::Reset,
            true,
            1,
            0,
            0.0,
            reset.token_f64()
        )));
        let estop = others[2];
        assert!(estop.is_answered_by(&answer(FaultCode::Latched, estop.token_f64())));
        assert!(!estop.is_answered_by(&answer(FaultCode::Reset, estop.token_f64())));
        // An unknown command has no answer.
        let unknown = SafetyCommand {
            command: 9,
            ..reset
        };
        assert!(!unknown.is_answered_by(&answer(FaultCode::Reset, unknown.token_f64())));
    }

    #[test]
    fn rate_window_counts_the_last_cycles() {
        let mut w = RateWindow::new(3);
        assert_eq!(w.push_total(10), 0); // first total is the reference
        assert_eq!(w.push_total(12), 2);
        assert_eq!(w.push_total(13), 3);
        assert_eq!(w.push_total(13), 3);
        assert_eq!(w.push_total(13), 1); // the +2 left the window
        assert_eq!(w.push_total(13), 0);
    }

    #[test]
    fn event_window_slides_with_the_timestamps() {
        let mut w = EventWindow::new(3, 10);
        assert_eq!(w.record(0), 1);
        assert_eq!(w.record(5), 2); // same cycle
        assert_eq!(w.record(12), 3);
        assert_eq!(w.count_at(29), 3); // cycles 0..=2
        assert_eq!(w.count_at(30), 1); // cycle 0 left
        assert_eq!(w.record(25), 2); // late (cycle 2 < head 3) but in the window
        assert_eq!(w.count_at(39), 2); // cycles 1..=3: the late one still counts
        assert_eq!(w.count_at(40), 1); // cycles 2..=4: cycle 1 left, the late one stays
        assert_eq!(w.count_at(50), 0); // cycles 3..=5: it left with its own cycle
        assert_eq!(w.record(3), 0); // older than the window: not counted
        assert_eq!(w.count_at(1_000), 0); // a long gap clears everything
        assert_eq!(w.record(u64::MAX), 1);
    }

    #[test]
    fn a_backlog_read_after_the_window_moved_on_is_not_a_burst() {
        // A reader stalled 1.2 s, advanced its window to "now", then reads the 1200 frames
        // of a 1 kHz id that queued meanwhile (stamped 1 ms apart): at most the window's
        // 100 cycles of them count, never the backlog piled up in the newest bucket.
        let ms = 1_000_000;
        let mut w = EventWindow::new(100, ms);
        assert_eq!(w.count_at(1_200 * ms), 0);
        let max = (0..1_200).map(|k| w.record(k * ms)).max().unwrap();
        assert!(max <= 100, "{max}");
        assert_eq!(w.count_at(1_200 * ms), 99); // cycles 1101..=1199 of 1101..=1200
    }

    #[test]
    fn codes_round_trip() {
        for c in FaultCode::ALL {
            assert_eq!(FaultCode::from_code(*c as u8), Some(*c));
            assert!((*c as u8) < 64);
        }
    }

    #[test]
    fn a_safety_answer_is_read_as_a_type_only_from_the_motor_drivers_answer_codes() {
        let cmd = SafetyCommand {
            command: SafetyCommandCode::Reset as u8,
            requester_pid: 4242,
            ..SafetyCommand::default()
        };
        let tracker = FaultTracker::new(ServiceId::MotorDriver);
        let refused = tracker.fault(FaultCode::ResetRefused, true, 7, 15, 3.0, cmd.token_f64());
        let a = SafetyAnswer::of(&refused).unwrap();
        assert_eq!(a.kind, AnswerKind::ResetRefused);
        assert_eq!(a.token, Some(cmd.token()));
        assert_eq!((a.cause_code, a.cause_source, a.t_ns), (15, 3.0, 7));
        // A latch set by a fault answers no command.
        let by_fault = tracker.fault(
            FaultCode::Latched,
            true,
            9,
            4,
            1.0,
            SafetyAnswer::limit_of(None),
        );
        assert_eq!(SafetyAnswer::of(&by_fault).unwrap().token, None);
        // Other codes, other sources and limits no token can be are no answers or no tokens.
        let other = tracker.fault(FaultCode::EStop, true, 9, 4, 1.0, cmd.token_f64());
        assert!(SafetyAnswer::of(&other).is_none());
        let mut forged = refused;
        forged.source = ServiceId::Plant as u8;
        assert!(SafetyAnswer::of(&forged).is_none());
        assert!(!cmd.is_answered_by(&forged));
        for l in [0.5, -3.0, f64::NAN, (1u64 << 53) as f64, 12.5] {
            let mut f = refused;
            f.limit = l;
            assert_eq!(SafetyAnswer::of(&f).unwrap().token, None, "{l}");
        }
    }
}
