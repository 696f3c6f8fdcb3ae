//! The `motor-driver` service's step functions: the 1 kHz loop's [`MotorCommandRequest`]s in,
//! one E2E-protected `MotorCommand` CAN frame (0x202) per cycle out, with the host's own
//! duty limit, slew limit and stale-request safe state (independent of the motor node's
//! limits, docs/hardware.md); and the motor node's `MotorState` frames (0x182) in, the
//! [`MotorStatus`] message out.
//!
//! Pure: no IPC, no clock, no allocation per step. The process shell calls
//! [`MotorDriver::on_request`] for every request read from IPC, [`MotorDriver::on_frame`] for
//! every CAN frame received, and once per `host.motor_driver.command_period_s`
//! [`MotorDriver::step`], sending its frame on the bus and publishing its status. All times
//! are ns of the service's own clock (the one the bus stamps frames with).
//!
//! ```
//! use rig_config::RigConfig;
//! use rig_contract::{MotorCommandRequest, MotorModeCode};
//! use rig_motor_driver::MotorDriver;
//! use rig_protocol::{MotorCommand, MotorMode};
//!
//! let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
//! let mut driver = MotorDriver::new(&cfg);
//! // No request yet: the safe state (bridge off).
//! let out = driver.step(0);
//! let (cmd, _) = MotorCommand::decode(out.frame.id(), out.frame.data()).unwrap();
//! assert_eq!(cmd.mode, MotorMode::Disabled);
//! assert!(out.status.request_stale);
//!
//! let req = MotorCommandRequest { duty: 0.5, mode: MotorModeCode::Duty as u8, ..Default::default() };
//! driver.on_request(&req, 1_000_000).unwrap();
//! let out = driver.step(1_000_000);
//! let (cmd, _) = MotorCommand::decode(out.frame.id(), out.frame.data()).unwrap();
//! assert_eq!(cmd.mode, MotorMode::Duty);
//! assert!((cmd.duty - 0.1).abs() < 1e-12); // slew: 100 /s × 1 ms per step
//! assert!(out.status.limited);
//! ```

/// The driver's cycle, one wiring for its process and the in-process rig.
pub mod cycle;
/// The process shell (the service binary).
pub mod process;
/// The safe-state latch and the motor driver's own fault detection.
pub mod safety;

pub use cycle::MotorDriverPorts;
use rig_can::{CanFrame, FrameKind};
use rig_config::RigConfig;
use rig_contract::{
    Fault, InvalidMessage, MotorCommandRequest, MotorModeCode, MotorStatus, SafetyCommand,
    SafetyCommandCode, SafetyState, Stamp, StreamCounters,
};
use rig_core::secs_to_ns;
use rig_protocol::{
    Checker, CounterGen, EStop, Heartbeat, MotorCommand, MotorFaults, MotorMode, MotorState,
    NmtState, Node, RawFrame, Verdict, spec,
};

/// Resolution of the MotorCommand `Duty` signal (raw × 1e-4).
const DUTY_LSB: f64 = 1e-4;

/// A protocol frame as a bus frame stamped `t_ns`. Every frame of the protocol table
/// (standard id ≤ 0x7FF, DLC ≤ 8) is a valid CAN frame, so this is `None` only for a bug in
/// `rig-protocol`.
fn can_frame(raw: &RawFrame, t_ns: u64) -> Option<CanFrame> {
    CanFrame::standard(raw.raw_id(), raw.payload()).map(|f| f.with_timestamp(t_ns))
}

/// What [`MotorDriver::step`] produces each cycle.
///
/// The frames go on the bus in the order of [`MotorDriverOutput::frames`]: the
/// `EStop_Host` frame (0x001) when one is due, the MotorCommand (0x202, every cycle), the
/// `Heartbeat_Host` (0x701) when one is due. No allocation: at most three frames.
#[must_use = "the frames must be sent every cycle"]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorDriverOutput {
    /// `EStop_Host` (0x001, DLC 4), every `host.supervisor.estop_repeat_s` while latched.
    pub estop: Option<CanFrame>,
    /// The MotorCommand frame (0x202, DLC 4) to send this cycle, stamped with the step's
    /// `now_ns` (the bus stamps it again when it sends it).
    pub frame: CanFrame,
    /// `Heartbeat_Host` (0x701, DLC 7), every `nodes.heartbeat_cycle_s` from the first step.
    pub heartbeat: Option<CanFrame>,
    /// The status message to publish this cycle (`stamp.t_ns = now_ns`, `stamp.seq` left 0:
    /// the IPC writer numbers the messages).
    pub status: MotorStatus,
    /// [`SafetyState`] to publish this cycle (on a change of the latch or the node's
    /// safety bits, and every `host.motor_driver.safety_state_period_s`).
    pub safety_state: Option<SafetyState>,
}

impl MotorDriverOutput {
    /// The frames to send this cycle, in bus order (e-stop, command, heartbeat).
    pub fn frames(&self) -> impl Iterator<Item = &CanFrame> {
        self.estop
            .iter()
            .chain(std::iter::once(&self.frame))
            .chain(self.heartbeat.iter())
    }
}

/// The motor driver's own counters (the ones [`MotorStatus`] has no field for).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MotorDriverCounters {
    /// Requests that passed `MotorCommandRequest::validate`.
    pub requests_accepted: u64,
    /// Requests rejected by `validate` (never used).
    pub requests_rejected: u64,
    /// MotorCommand frames produced (one per [`MotorDriver::step`]).
    pub commands_sent: u64,
    /// `EStop_Host` frames produced (while latched).
    pub estop_frames_sent: u64,
    /// `Heartbeat_Host` frames produced.
    pub heartbeats_sent: u64,
}

/// The motor driver's state.
///
/// Rules of [`step`](Self::step), in order:
///
/// 1. **Stale request → safe state.** With no valid request yet, or when the latest valid
///    request was received (the `now_ns` given to [`on_request`](Self::on_request)) more than
///    `host.motor_driver.request_stale_after_s` before the step's `now_ns`, the frame says
///    `Disabled` with duty 0 (bridge off, motor coasting) and `request_stale` is set. The
///    age is taken from the receipt time, **not** from `req.stamp.t_ns`: the request's stamp
///    may be on another process's clock (or simulated time), the receipt time is on ours. A
///    request received "in the future" (receipt time after `now_ns`) counts as fresh.
/// 2. **Mode from the request.** `Duty`: see 3. `Brake` and `Disabled`: sent with duty 0.
///    `ClearFaults`: sent once per request that asks for it (the next step); after that, and
///    until the next request, the driver sends `Disabled` with duty 0 (the motor node itself
///    stays Disabled after clearing until it sees `Duty` again). A stale `ClearFaults`
///    request is not sent.
/// 3. **Duty limits.** The requested duty is clamped to ±`duty_limit`, then slew-limited on
///    the way *up* in magnitude: |duty| grows by at most
///    `duty_rate_limit_per_s × command_period_s` per step. A decrease of |duty| towards zero
///    is immediate. A sign change goes through zero immediately: from +0.5 a request of
///    −0.5 gives −step at once (as if the previous duty had been 0). After any step not in
///    `Duty` mode the slew starts again from 0. The result is rounded to the frame's
///    resolution (1e-4), never beyond the limited value. `limited` is set when the clamp or
///    the slew changed the requested value (rounding alone does not count).
/// 4. **Fresh alive counter every step**, so the motor node's watchdog sees a new command
///    every cycle (also in the safe state). A NaN or infinity never reaches the frame: such
///    requests are rejected by `validate`, and the limiter maps any non-finite value to 0.
///
/// MotorState frames (0x182) from the motor node are E2E-checked with one [`Checker`]
/// (`max_delta` = the MotorState staleness bound in fast cycles,
/// `round(motor_state_stale_after_s / nodes.fast_cycle_s)`, clamped to 1..=14), decoded, and
/// the latest usable one is mirrored in [`MotorStatus`]. Counting and resynchronisation after
/// a silence work as in the `sensors` service: every frame with id 0x182 lands in exactly one
/// of `ok` (usable and decoded; `lost` += n for `OkLost(n)`), `undecodable`, `repeated`,
/// `corrupt` (CRC error or misrouted), `wrong_sequence`; after a silence (no CRC-good frame)
/// longer than the staleness bound the checker is reset.
///
/// The driver does **not** itself disable the output when MotorState is stale: it reports
/// `motor_state_stale` and leaves the decision to the loop (which then requests `Disabled`);
/// the motor node's own watchdog covers a host that stops sending.
#[derive(Debug, Clone)]
pub struct MotorDriver {
    duty_limit: f64,
    duty_step: f64,
    request_stale_after_ns: u64,
    /// The latest valid request and its receipt time.
    request: Option<(MotorCommandRequest, u64)>,
    /// The latest request asked for ClearFaults and it has not been sent yet.
    clear_pending: bool,
    /// Duty of the last frame (0 unless it was a Duty frame).
    last_duty: f64,
    tx: CounterGen,
    motor_state: Stream,
    counters: MotorDriverCounters,
    safety: safety::SafetyLatch,
    /// A granted reset: one ClearFaults frame at the first step at or after this time
    /// (the e-stop quiet time after the driver's last EStop_Host frame).
    clear_at_ns: Option<u64>,
    estop_tx: CounterGen,
    estop_repeat_ns: u64,
    next_estop_ns: Option<u64>,
    last_estop_sent_ns: Option<u64>,
    heartbeat_period_ns: u64,
    /// The first step's time (uptime 0 of the host's heartbeat) and the next heartbeat's.
    heartbeat_at: Option<(u64, u64)>,
    /// Mode of the previous MotorCommand frame.
    last_mode: MotorMode,
    node: NodeReports,
    safety_state_period_ns: u64,
    last_safety_state: Option<(SafetyState, u64)>,
}

/// What the motor node reported about the commands it rejected, in this run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct NodeReports {
    crc_reports: u64,
    sequence_reports: u64,
    /// `ErrorCount` of the previous and the newest `Heartbeat_Motor`, its increase in this
    /// run (from the first heartbeat, across node reboots), and the node's NMT state.
    previous_error_count: Option<u64>,
    error_count: u64,
    errors_this_run: u64,
    nmt_state: u8,
}

impl MotorDriver {
    /// From the rig's configuration: `host.motor_driver` (limits, staleness bounds, command
    /// period) and `nodes.fast_cycle_s` (the MotorState cycle, for its checker's `max_delta`).
    /// Non-finite or negative limits (impossible in a validated config) are taken as 0: the
    /// driver then only ever sends duty 0.
    pub fn new(cfg: &RigConfig) -> Self {
        let m = &cfg.host.motor_driver;
        let duty_limit = finite_nonneg(m.duty_limit).min(1.0);
        let duty_step = finite_nonneg(m.duty_rate_limit_per_s * m.command_period_s);
        let cycles = m.motor_state_stale_after_s / cfg.nodes.fast_cycle_s;
        let max_delta = if cycles.is_finite() {
            cycles.round().clamp(1.0, 14.0) as u8
        } else {
            1
        };
        Self {
            duty_limit,
            duty_step,
            request_stale_after_ns: secs_to_ns(m.request_stale_after_s),
            request: None,
            clear_pending: false,
            last_duty: 0.0,
            tx: CounterGen::new(),
            motor_state: Stream::new(
                Checker::new(MotorState::SPEC.id, max_delta),
                secs_to_ns(m.motor_state_stale_after_s),
            ),
            counters: MotorDriverCounters::default(),
            safety: safety::SafetyLatch::new(cfg),
            clear_at_ns: None,
            estop_tx: CounterGen::new(),
            estop_repeat_ns: secs_to_ns(cfg.host.supervisor.estop_repeat_s).max(1),
            next_estop_ns: None,
            last_estop_sent_ns: None,
            heartbeat_period_ns: secs_to_ns(cfg.nodes.heartbeat_cycle_s).max(1),
            heartbeat_at: None,
            last_mode: MotorMode::Disabled,
            node: NodeReports::default(),
            safety_state_period_ns: secs_to_ns(m.safety_state_period_s).max(1),
            last_safety_state: None,
        }
    }

    /// A fault another service published (`rig/safety/fault`): a safety fault's onset
    /// sets the safe-state latch (see [`safety`]).
    pub fn on_fault(&mut self, f: &Fault) {
        self.safety.on_fault(f);
    }

    /// An operator's command (`rig reset`, `rig estop`) at `now_ns`. Unknown codes are
    /// ignored.
    pub fn on_safety_command(&mut self, c: &SafetyCommand, now_ns: u64) {
        match SafetyCommandCode::from_code(c.command) {
            Some(SafetyCommandCode::Reset) => {
                if self.safety.latched().is_some() && self.safety.reset(now_ns) {
                    // The node clears its e-stop only after ESTOP_QUIET_US without any
                    // e-stop frame: stop the EStop_Host frames, wait, then ClearFaults.
                    // The margin of one repeat period covers the frames' bus latency.
                    let quiet = u64::from(spec::ESTOP_QUIET_US) * 1_000 + self.estop_repeat_ns;
                    self.clear_at_ns = Some(
                        self.last_estop_sent_ns
                            .map_or(now_ns, |t| t.saturating_add(quiet).max(now_ns)),
                    );
                    self.next_estop_ns = None;
                    self.last_duty = 0.0;
                }
            }
            Some(SafetyCommandCode::EStop) => self.safety.estop_command(now_ns),
            None => tracing::warn!(code = c.command, "motor-driver: unknown safety command"),
        }
    }

    /// The fault that set the safe-state latch, while it is set.
    pub fn latched(&self) -> Option<Fault> {
        self.safety.latched()
    }

    /// Hands every fault detected (or latch change) since the last call to `sink`.
    pub fn drain_faults(&mut self, sink: impl FnMut(Fault)) {
        self.safety.drain(sink);
    }

    /// Takes a request from the loop, received at `now_ns` (our clock). It is checked with
    /// `req.validate()` (finite duty in [−1, 1], finite torque, known mode); a rejected
    /// request is counted and dropped — it never drives the motor and does not refresh the
    /// previous request's age, so a stream of invalid requests ends in the safe state. A
    /// valid one replaces the previous request.
    ///
    /// # Errors
    ///
    /// The request's [`InvalidMessage`] when `validate` rejects it.
    pub fn on_request(
        &mut self,
        req: &MotorCommandRequest,
        now_ns: u64,
    ) -> Result<(), InvalidMessage> {
        if let Err(e) = req.validate() {
            self.counters.requests_rejected = self.counters.requests_rejected.saturating_add(1);
            return Err(e);
        }
        self.counters.requests_accepted = self.counters.requests_accepted.saturating_add(1);
        self.request = Some((*req, now_ns));
        self.clear_pending = req.mode == MotorModeCode::ClearFaults as u8;
        Ok(())
    }

    /// Handles one received CAN frame: MotorState (0x182, standard id, data frame) is
    /// E2E-checked, decoded and, if usable, kept with `frame.timestamp_ns` as its receive
    /// time. Every other frame is ignored. Never panics.
    pub fn on_frame(&mut self, frame: &CanFrame) {
        if !frame.is_extended()
            && let Ok(id) = u16::try_from(frame.raw_id())
            && rig_protocol::spec::is_estop_id(id)
        {
            self.safety.on_estop_frame(id, frame.timestamp_ns);
            return;
        }
        if frame.is_extended() || frame.kind() != FrameKind::Data {
            return;
        }
        if frame.raw_id() == u32::from(spec::ids::HEARTBEAT_MOTOR) {
            if let Ok(hb) = Heartbeat::decode(frame.id(), frame.data()) {
                let count = u64::from(hb.error_count);
                let n = &mut self.node;
                let increase = match n.previous_error_count {
                    Some(p) if count >= p => count - p,
                    // Backwards: the node rebooted and counts from 0 again.
                    Some(_) => count,
                    None => 0,
                };
                n.previous_error_count = Some(count);
                n.error_count = count;
                n.errors_this_run = n.errors_this_run.saturating_add(increase);
                n.nmt_state = hb.state as u8;
            }
            return;
        }
        if frame.raw_id() != u32::from(MotorState::SPEC.id) {
            return;
        }
        if let Some(state) = self.motor_state.on_frame(frame) {
            let n = &mut self.node;
            if state.faults.crc_error_seen {
                n.crc_reports = n.crc_reports.saturating_add(1);
            }
            if state.faults.sequence_error_seen {
                n.sequence_reports = n.sequence_reports.saturating_add(1);
            }
        }
    }

    /// One command cycle at `now_ns`: the MotorCommand frame to send and the status to
    /// publish (rules in [`MotorDriver`]).
    pub fn step(&mut self, now_ns: u64) -> MotorDriverOutput {
        let fresh = self
            .request
            .filter(|(_, rx)| now_ns.saturating_sub(*rx) <= self.request_stale_after_ns)
            .map(|(req, _)| req);
        self.safety
            .check(now_ns, self.motor_state.latest, &self.motor_state.counters);
        let observation = self.node_observation(now_ns);
        self.safety.check_node(now_ns, &observation);
        let latched = self.safety.latched();
        if latched.is_some() {
            self.clear_at_ns = None;
        }
        let (mode, duty, limited) = match fresh {
            _ if latched.is_some() => {
                self.clear_pending = false;
                (MotorMode::Disabled, 0.0, false)
            }
            _ if self.clear_at_ns.is_some_and(|t| now_ns >= t) => {
                self.clear_at_ns = None;
                self.safety.clear_faults_sent(now_ns);
                (MotorMode::ClearFaults, 0.0, false)
            }
            // Waiting out the e-stop quiet time before the reset's ClearFaults.
            _ if self.clear_at_ns.is_some() => {
                self.clear_pending = false;
                (MotorMode::Disabled, 0.0, false)
            }
            None => {
                self.clear_pending = false;
                (MotorMode::Disabled, 0.0, false)
            }
            Some(req) => match MotorModeCode::from_code(req.mode) {
                Some(MotorModeCode::Duty) => {
                    let (duty, limited) = self.limit(req.duty);
                    (MotorMode::Duty, duty, limited)
                }
                Some(MotorModeCode::Brake) => (MotorMode::Brake, 0.0, false),
                Some(MotorModeCode::ClearFaults) if self.clear_pending => {
                    self.clear_pending = false;
                    (MotorMode::ClearFaults, 0.0, false)
                }
                // Disabled, a ClearFaults already sent, or (never: validated) an unknown code.
                Some(MotorModeCode::Disabled | MotorModeCode::ClearFaults) | None => {
                    (MotorMode::Disabled, 0.0, false)
                }
            },
        };
        // Belt and braces: nothing non-finite or beyond the limit reaches the frame.
        let duty = if duty.is_finite() {
            duty.clamp(-self.duty_limit, self.duty_limit)
        } else {
            0.0
        };
        self.last_duty = duty;
        self.last_mode = mode;

        let Some(frame) = can_frame(&MotorCommand { mode, duty }.encode(self.tx.tick()), now_ns)
        else {
            // MotorCommand is always id 0x202 with DLC 4, which CanFrame::standard accepts.
            unreachable!("MotorCommand frame 0x202/DLC 4 is a valid CAN frame")
        };
        self.counters.commands_sent = self.counters.commands_sent.saturating_add(1);
        let estop = latched.and_then(|cause| self.estop_frame(&cause, now_ns));
        let heartbeat = self.heartbeat_frame(now_ns);

        let (state, motor_rx_ns) = self.motor_state.latest.unwrap_or_default();
        let status = MotorStatus {
            stamp: Stamp {
                seq: 0,
                t_ns: now_ns,
            },
            motor_rx_ns,
            applied_duty: state.applied_duty,
            current_a: state.current_a,
            bus_voltage_v: state.bus_voltage_v,
            commanded_duty: duty,
            node_fault_bits: motor_fault_bits(&state.faults),
            node_mode: state.mode as u8,
            request_stale: fresh.is_none(),
            motor_state_stale: self.motor_state.is_stale(now_ns),
            limited,
            reserved: [0; 3],
            motor_state: self.motor_state.counters,
            commands_sent: self.counters.commands_sent,
        };
        let safety_state = self.safety_state(now_ns);
        MotorDriverOutput {
            estop,
            frame,
            heartbeat,
            status,
            safety_state,
        }
    }

    /// The node's behaviour this cycle, for the mismatch and rejection checks.
    fn node_observation(&self, now_ns: u64) -> safety::NodeObservation {
        let n = &self.node;
        let reports = n.crc_reports.saturating_add(n.sequence_reports);
        safety::NodeObservation {
            fresh: self
                .motor_state
                .latest
                .filter(|_| !self.motor_state.is_stale(now_ns))
                .map(|(s, _)| (s.mode, s.applied_duty)),
            commanded_off: self.last_mode != MotorMode::Duty || self.safety.latched().is_some(),
            rejections_total: reports.max(n.errors_this_run),
            rejection_bits: u64::from(n.crc_reports > 0)
                | u64::from(n.sequence_reports > 0) << 1
                | u64::from(n.errors_this_run > 0) << 2,
        }
    }

    /// The `EStop_Host` frame due at `now_ns` while latched by `cause`: at once when the
    /// latch is set, then every `estop_repeat_s` (docs/can-protocol.md).
    fn estop_frame(&mut self, cause: &Fault, now_ns: u64) -> Option<CanFrame> {
        if self.next_estop_ns.is_some_and(|t| now_ns < t) {
            return None;
        }
        let next = self
            .next_estop_ns
            .map_or(now_ns, |t| {
                t.max(now_ns.saturating_sub(self.estop_repeat_ns))
            })
            .saturating_add(self.estop_repeat_ns);
        self.next_estop_ns = Some(next.max(now_ns.saturating_add(1)));
        let (reason, detail) = safety::estop_reason(cause);
        let raw = EStop {
            source: Node::Host,
            reason,
            detail,
        }
        .encode(self.estop_tx.tick());
        self.last_estop_sent_ns = Some(now_ns);
        self.safety.estop_frame_sent();
        self.counters.estop_frames_sent = self.counters.estop_frames_sent.saturating_add(1);
        can_frame(&raw, now_ns)
    }

    /// The `Heartbeat_Host` frame due at `now_ns`: at the first step, then every
    /// `nodes.heartbeat_cycle_s` (on the first step's grid; a late step sends one and
    /// moves on, never a burst). State Operational, uptime from the first step.
    fn heartbeat_frame(&mut self, now_ns: u64) -> Option<CanFrame> {
        let (t0, next) = *self.heartbeat_at.get_or_insert((now_ns, now_ns));
        if now_ns < next {
            return None;
        }
        let periods = (now_ns - t0) / self.heartbeat_period_ns + 1;
        let following = t0.saturating_add(periods.saturating_mul(self.heartbeat_period_ns));
        self.heartbeat_at = Some((t0, following));
        let raw = Heartbeat {
            node: Node::Host,
            state: NmtState::Operational,
            uptime_ms: ((now_ns - t0) / 1_000_000) as u32,
            error_count: 0,
        }
        .encode();
        self.counters.heartbeats_sent = self.counters.heartbeats_sent.saturating_add(1);
        can_frame(&raw, now_ns)
    }

    /// The [`SafetyState`] now, and whether it is due (a change of the latch or the node's
    /// safety bits, or `safety_state_period_s` since the last one).
    fn safety_state(&mut self, now_ns: u64) -> Option<SafetyState> {
        let latched = self.safety.latched();
        let latest = self.motor_state.latest;
        let (state, _) = latest.unwrap_or_default();
        let n = &self.node;
        let s = SafetyState {
            stamp: Stamp {
                seq: 0,
                t_ns: now_ns,
            },
            latched: latched.is_some(),
            node_estop_latched: latest.is_some() && state.faults.estop_latched,
            node_state_fresh: latest.is_some() && !self.motor_state.is_stale(now_ns),
            cause_code: latched.map_or(0, |c| c.code),
            cause_source: latched.map_or(0, |c| c.source),
            node_mode: state.mode as u8,
            node_fault_bits: motor_fault_bits(&state.faults),
            node_nmt_state: n.nmt_state,
            latched_since_ns: latched.map_or(0, |c| c.stamp.t_ns),
            latch_count: self.safety.latch_count(),
            node_crc_error_reports: n.crc_reports,
            node_sequence_error_reports: n.sequence_reports,
            node_error_count: n.error_count,
            node_errors_this_run: n.errors_this_run,
            estop_frames_sent: self.counters.estop_frames_sent,
            host_heartbeats_sent: self.counters.heartbeats_sent,
        };
        // A change: the latch, its cause, the node's latched bits (not the one-frame event
        // bits nor the live chopper bit), its mode, freshness and NMT state.
        const LATCHED_BITS: u8 = 0b1100_1101;
        let key = |x: &SafetyState| {
            (
                x.latched,
                x.cause_code,
                x.cause_source,
                x.node_estop_latched,
                x.node_state_fresh,
                x.node_mode,
                x.node_fault_bits & LATCHED_BITS,
                x.node_nmt_state,
            )
        };
        let due = match &self.last_safety_state {
            None => true,
            Some((last, at)) => {
                key(last) != key(&s) || now_ns.saturating_sub(*at) >= self.safety_state_period_ns
            }
        };
        if due {
            self.last_safety_state = Some((s, now_ns));
            Some(s)
        } else {
            None
        }
    }

    /// The newest [`SafetyState`] produced (also when it was not due for publishing).
    pub fn last_safety_state(&self) -> Option<SafetyState> {
        self.last_safety_state.map(|(s, _)| s)
    }

    /// The driver's own counters.
    pub fn counters(&self) -> MotorDriverCounters {
        self.counters
    }

    /// The counters of the MotorState stream (as in [`MotorStatus::motor_state`]).
    pub fn motor_state_counts(&self) -> StreamCounters {
        self.motor_state.counters
    }

    /// The latest usable MotorState and its frame's timestamp, if any.
    pub fn latest_motor_state(&self) -> Option<(MotorState, u64)> {
        self.motor_state.latest
    }

    /// The duty of the last frame sent (0 before the first and after any non-Duty frame).
    pub fn last_duty(&self) -> f64 {
        self.last_duty
    }

    /// The largest |duty| change per step on the way up
    /// (`duty_rate_limit_per_s × command_period_s`).
    pub fn duty_step(&self) -> f64 {
        self.duty_step
    }

    /// The largest |duty| sent (`host.motor_driver.duty_limit`).
    pub fn duty_limit(&self) -> f64 {
        self.duty_limit
    }

    /// Clamp, then slew (up only; through zero on a sign change), then round to the frame's
    /// resolution without exceeding the limited value. Returns the duty and whether clamp or
    /// slew changed the request.
    fn limit(&self, requested: f64) -> (f64, bool) {
        let target = if requested.is_finite() {
            requested.clamp(-self.duty_limit, self.duty_limit)
        } else {
            0.0
        };
        // Moving in the previous duty's direction: slew from it; otherwise from zero.
        let base = if self.last_duty * target > 0.0 {
            self.last_duty
        } else {
            0.0
        };
        let out = if target.abs() <= base.abs() {
            target
        } else {
            base + (target - base).clamp(-self.duty_step, self.duty_step)
        };
        let limited = out != requested;
        (quantize_duty(out), limited)
    }
}

/// MotorFaults → `MotorStatus::node_fault_bits`: bit 0 watchdog tripped, 1 overcurrent,
/// 2 undervoltage, 3 e-stop latched, 4 CRC error seen, 5 sequence error seen,
/// 6 overtemperature, 7 bridge fault — the order of the struct, and of the MotorState
/// frame's bits 56..63.
pub fn motor_fault_bits(f: &MotorFaults) -> u8 {
    u8::from(f.watchdog_tripped)
        | u8::from(f.overcurrent) << 1
        | u8::from(f.undervoltage) << 2
        | u8::from(f.estop_latched) << 3
        | u8::from(f.crc_error_seen) << 4
        | u8::from(f.sequence_error_seen) << 5
        | u8::from(f.overtemperature) << 6
        | u8::from(f.bridge_fault) << 7
}

/// The inverse of [`motor_fault_bits`].
pub fn motor_faults_from_bits(bits: u8) -> MotorFaults {
    let bit = |k: u8| bits & (1 << k) != 0;
    MotorFaults {
        watchdog_tripped: bit(0),
        overcurrent: bit(1),
        undervoltage: bit(2),
        estop_latched: bit(3),
        crc_error_seen: bit(4),
        sequence_error_seen: bit(5),
        overtemperature: bit(6),
        bridge_fault: bit(7),
    }
}

/// The CAN protocol's mode for a contract mode code (the codes are the same).
pub fn motor_mode_from_code(code: MotorModeCode) -> MotorMode {
    match code {
        MotorModeCode::Disabled => MotorMode::Disabled,
        MotorModeCode::Duty => MotorMode::Duty,
        MotorModeCode::Brake => MotorMode::Brake,
        MotorModeCode::ClearFaults => MotorMode::ClearFaults,
    }
}

/// The contract's mode code for a CAN protocol mode (the codes are the same).
pub fn motor_mode_code(mode: MotorMode) -> MotorModeCode {
    match mode {
        MotorMode::Disabled => MotorModeCode::Disabled,
        MotorMode::Duty => MotorModeCode::Duty,
        MotorMode::Brake => MotorModeCode::Brake,
        MotorMode::ClearFaults => MotorModeCode::ClearFaults,
    }
}

/// Rounds a finite duty to the MotorCommand resolution the way the encoder does (nearest,
/// computed as `raw × 1e-4`, so the motor node decodes exactly this value), but never to a
/// larger magnitude than `d` (beyond floating-point noise): the limits hold on the wire.
fn quantize_duty(d: f64) -> f64 {
    let x = d / DUTY_LSB;
    let mut r = x.round();
    if r.abs() > x.abs() + 1e-6 {
        r -= r.signum();
    }
    r * DUTY_LSB
}

fn finite_nonneg(x: f64) -> f64 {
    if x.is_finite() && x > 0.0 { x } else { 0.0 }
}

/// The MotorState input stream (the same receiver as the `sensors` service's streams).
#[derive(Debug, Clone)]
struct Stream {
    checker: Checker,
    stale_after_ns: u64,
    /// The latest usable value and its frame's timestamp.
    latest: Option<(MotorState, u64)>,
    /// Timestamp of the last CRC-good frame (the checker's sequence reference).
    last_heard_ns: Option<u64>,
    counters: StreamCounters,
}

impl Stream {
    fn new(checker: Checker, stale_after_ns: u64) -> Self {
        Self {
            checker,
            stale_after_ns,
            latest: None,
            last_heard_ns: None,
            counters: StreamCounters::default(),
        }
    }

    /// Checks one MotorState frame; returns the state if it was usable and decoded.
    fn on_frame(&mut self, frame: &CanFrame) -> Option<MotorState> {
        let t = frame.timestamp_ns;
        if self
            .last_heard_ns
            .is_some_and(|heard| t.saturating_sub(heard) > self.stale_after_ns)
        {
            self.checker.reset();
        }
        let c = &mut self.counters;
        let mut usable = None;
        match self.checker.check(frame.data()) {
            Verdict::CrcError | Verdict::WrongId { .. } => {
                c.corrupt = c.corrupt.saturating_add(1);
                return None;
            }
            Verdict::Repeated => c.repeated = c.repeated.saturating_add(1),
            Verdict::WrongSequence => c.wrong_sequence = c.wrong_sequence.saturating_add(1),
            v @ (Verdict::Initial | Verdict::Ok | Verdict::OkLost(_)) => {
                if let Verdict::OkLost(n) = v {
                    c.lost = c.lost.saturating_add(u64::from(n));
                }
                match MotorState::decode(frame.id(), frame.data()) {
                    Ok((state, _counter)) => {
                        c.ok = c.ok.saturating_add(1);
                        self.latest = Some((state, t));
                        usable = Some(state);
                    }
                    Err(_) => c.undecodable = c.undecodable.saturating_add(1),
                }
            }
        }
        self.last_heard_ns = Some(self.last_heard_ns.map_or(t, |h| h.max(t)));
        usable
    }

    fn is_stale(&self, now_ns: u64) -> bool {
        match self.latest {
            None => true,
            Some((_, rx)) => now_ns.saturating_sub(rx) > self.stale_after_ns,
        }
    }
}
