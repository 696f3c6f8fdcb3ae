//! The firmware behaviour of the rig's three CAN nodes, frame for frame
//! (docs/can-protocol.md, docs/hardware.md). Each node is a step function over simulated
//! time: it never reads a clock and never touches a bus; [`crate::Hardware`] wires them to
//! the physics and a process shell wires that to a bus.

use crate::rng::Rng;
use crate::sensors::{Encoder, GripAdc, TorqueSensor};
use rig_config::RigConfig;
use rig_core::{ns_to_secs, secs_to_ns};
use rig_protocol::{
    Checker, CounterGen, EStop, GripForce, GripStatus, Heartbeat, MotorCommand, MotorFaults,
    MotorMode, MotorState, NmtState, Node, RawFrame, SteeringState, SteeringStatus, Verdict,
    VerdictCounts, spec,
};

/// Nanoseconds per microsecond.
const NS_PER_US: u64 = 1_000;

/// Heartbeat schedule and uptime shared by every node.
#[derive(Debug, Clone)]
struct HeartbeatTimer {
    node: Node,
    period_ns: u64,
    next_ns: u64,
}

impl HeartbeatTimer {
    /// Nodes stagger their heartbeats by 1 ms per node id so they never collide.
    fn new(node: Node, period_ns: u64) -> Self {
        Self {
            node,
            period_ns,
            next_ns: u64::from(node.node_id()) * 1_000_000,
        }
    }

    fn poll(&mut self, t_ns: u64, state: NmtState, errors: u16) -> Option<RawFrame> {
        if t_ns < self.next_ns {
            return None;
        }
        self.next_ns = self.next_ns.saturating_add(self.period_ns).max(t_ns + 1);
        Some(
            Heartbeat {
                node: self.node,
                state,
                uptime_ms: (t_ns / 1_000_000) as u32,
                error_count: errors,
            }
            .encode(),
        )
    }
}

/// Steering node: quadrature encoder on the column (θ_S) and the differential torque sensor
/// (τ_T), one SteeringState frame per fast cycle.
#[derive(Debug, Clone)]
pub struct SteeringNode {
    encoder: Encoder,
    torque: TorqueSensor,
    counter: CounterGen,
    heartbeat: HeartbeatTimer,
    rng: Rng,
}

impl SteeringNode {
    /// From the rig's sensor and node configuration; `rng` drives the sensor noise.
    pub fn new(cfg: &RigConfig, rng: Rng) -> Self {
        Self {
            encoder: Encoder::from_config(&cfg.sensors),
            torque: TorqueSensor::from_config(&cfg.sensors),
            counter: CounterGen::new(),
            heartbeat: HeartbeatTimer::new(Node::Steering, secs_to_ns(cfg.nodes.heartbeat_cycle_s)),
            rng,
        }
    }

    /// The frames of one fast cycle at `t_ns`, sampling the true column angle and sensor
    /// torque.
    pub fn tick(
        &mut self,
        t_ns: u64,
        column_angle_rad: f64,
        sensor_torque_nm: f64,
        out: &mut impl FnMut(RawFrame),
    ) {
        let reading = self.torque.read(sensor_torque_nm, &mut self.rng);
        let count = self.encoder.count(column_angle_rad);
        let frame = SteeringState {
            encoder_count: count.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32,
            torque_nm: reading.torque_nm,
            status: SteeringStatus {
                torque_overrange: reading.saturated,
                ..SteeringStatus::default()
            },
        };
        out(frame.encode(self.counter.tick()));
        if let Some(hb) = self.heartbeat.poll(t_ns, NmtState::Operational, 0) {
            out(hb);
        }
    }

    /// Counts per revolution of the encoder (for decoding the frames).
    pub fn counts_per_rev(&self) -> u64 {
        self.encoder.counts_per_rev()
    }
}

/// Grip node: the HX711 load-cell channel; one GripForce frame per conversion (80 Hz).
#[derive(Debug, Clone)]
pub struct GripNode {
    adc: GripAdc,
    counter: CounterGen,
    heartbeat: HeartbeatTimer,
    rng: Rng,
}

impl GripNode {
    /// From the rig's sensor and node configuration; `rng` drives the ADC noise.
    pub fn new(cfg: &RigConfig, rng: Rng) -> Self {
        Self {
            adc: GripAdc::from_config(&cfg.sensors),
            counter: CounterGen::new(),
            heartbeat: HeartbeatTimer::new(Node::Grip, secs_to_ns(cfg.nodes.heartbeat_cycle_s)),
            rng,
        }
    }

    /// Polls the ADC at `t_ns` with the true grip force; sends a frame when a new conversion
    /// is ready.
    pub fn tick(&mut self, t_ns: u64, grip_force_n: f64, out: &mut impl FnMut(RawFrame)) {
        let s = self.adc.poll(ns_to_secs(t_ns), grip_force_n, &mut self.rng);
        if s.new_data {
            let frame = GripForce {
                raw_count: s.count,
                force_n: s.force_n,
                status: GripStatus {
                    adc_saturated: s.saturated,
                    ..GripStatus::default()
                },
            };
            out(frame.encode(self.counter.tick()));
        }
        if let Some(hb) = self.heartbeat.poll(t_ns, NmtState::Operational, 0) {
            out(hb);
        }
    }
}

/// What the motor node tells its H-bridge for the next cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BridgeOutput {
    /// Bridge disabled (coasting): no torque.
    Off,
    /// Both low sides on: the motor is shorted (zero duty, back-EMF braking).
    Brake,
    /// PWM at this duty, already limited.
    Duty(f64),
}

impl BridgeOutput {
    /// The duty the bridge applies (0 when off or braking).
    pub fn duty(self) -> f64 {
        match self {
            BridgeOutput::Duty(d) => d,
            _ => 0.0,
        }
    }
}

/// Counters of the motor node's command input.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MotorNodeCounters {
    /// Motor commands accepted.
    pub accepted: u64,
    /// Motor commands rejected (CRC, sequence, repeated, undecodable).
    pub rejected: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
    /// E-stop frames seen.
    pub estop_frames: u64,
    /// Command checker restarts: a MotorCommand arrived after more than the node's staleness
    /// bound without a CRC-good one (see [`MotorNode`]), so the checker was reset first.
    pub checker_restarts: u64,
    /// `Heartbeat_Host` frames in Operational received.
    pub host_heartbeats: u64,
    /// Times the host was declared lost (no `Heartbeat_Host` in Operational for
    /// `nodes.host_heartbeat_missed_max` periods while Operational).
    pub host_losses: u64,
}

/// Motor node: accepts E2E-protected MotorCommand frames, enforces its own duty and slew
/// limits and its command watchdog, latches e-stops, drives the H-bridge and reports
/// MotorState every fast cycle.
///
/// Command E2E: one [`Checker`] with `max_delta` = `nodes.motor_watchdog_cycles` clamped to
/// 1..=14. Its staleness bound is the same number of fast cycles: a MotorCommand that
/// arrives after more than `max_delta` cycles without a CRC-good one (a gap of at least
/// `max_delta` lost frames, so one that trips an armed watchdog when `motor_watchdog_cycles`
/// ≤ 14) first resets the checker, and is judged as a restart ([`Verdict::Initial`]),
/// never by its counter's jump modulo 15. Repeated frames are CRC-good and keep the stream
/// fresh, so a sender stuck on one frame is never restarted into acceptance.
///
/// Fault bits: the latched ones stay until ClearFaults; the event bits (CrcErrorSeen,
/// SequenceErrorSeen) are set by a rejected command and cleared once a MotorState has
/// reported them.
///
/// NMT (docs/can-protocol.md, "Node state machine"): the node starts PreOperational
/// (bridge off, MotorState and heartbeats still sent) and enters Operational at the first
/// cycle after it received a `Heartbeat_Host` (0x701) in Operational. When, while
/// Operational, no such heartbeat arrived for more than `nodes.host_heartbeat_missed_max`
/// heartbeat periods, the host is lost: the node goes back to PreOperational, turns the
/// bridge off and latches `WatchdogTripped` (the host sees `motor-node-fault`); it is
/// Operational again at the next host heartbeat, and drives the bridge again only after a
/// `ClearFaults` and a `Duty` command. The heartbeat's `ErrorCount` counts rejected
/// commands, watchdog trips and host losses since power-on (saturating at 65535).
#[derive(Debug, Clone)]
pub struct MotorNode {
    checker: Checker,
    /// Cycles without a CRC-good command after which the checker is reset (= its max_delta).
    command_stale_cycles: u64,
    /// Ticks since the last CRC-good command; `None` before the first one or after a reset.
    cycles_since_heard: Option<u64>,
    counter: CounterGen,
    heartbeat: HeartbeatTimer,
    // Limits (the node's own, independent of the host's).
    duty_limit: f64,
    duty_step_per_cycle: f64,
    watchdog_cycles: u64,
    supply_voltage_v: f64,
    // State.
    mode: MotorMode,
    target_duty: f64,
    applied: BridgeOutput,
    /// Cycles since the last usable command; `None` while not armed.
    cycles_since_command: Option<u64>,
    /// The watchdog is armed (the last command asked for an active output).
    armed: bool,
    command_this_cycle: bool,
    watchdog_tripped: bool,
    estop_latched: bool,
    last_estop_ns: Option<u64>,
    crc_error_seen: bool,
    sequence_error_seen: bool,
    powered_down: bool,
    /// Operational (else PreOperational): the host's heartbeat was seen.
    operational: bool,
    /// When the newest `Heartbeat_Host` in Operational was received.
    host_heartbeat_ns: Option<u64>,
    host_lost_after_ns: u64,
    counters: MotorNodeCounters,
    now_ns: u64,
}

impl MotorNode {
    /// From the rig's motor and node configuration.
    pub fn new(cfg: &RigConfig) -> Self {
        let n = &cfg.nodes;
        let max_delta = n.motor_watchdog_cycles.clamp(1, 14) as u8;
        Self {
            checker: Checker::new(MotorCommand::SPEC.id, max_delta),
            command_stale_cycles: u64::from(max_delta),
            cycles_since_heard: None,
            counter: CounterGen::new(),
            heartbeat: HeartbeatTimer::new(Node::Motor, secs_to_ns(n.heartbeat_cycle_s)),
            duty_limit: n.motor_duty_limit,
            duty_step_per_cycle: n.motor_duty_rate_limit_per_s * n.fast_cycle_s,
            watchdog_cycles: n.motor_watchdog_cycles,
            supply_voltage_v: cfg.motor.supply_voltage_v,
            mode: MotorMode::Disabled,
            target_duty: 0.0,
            applied: BridgeOutput::Off,
            cycles_since_command: None,
            armed: false,
            command_this_cycle: false,
            watchdog_tripped: false,
            estop_latched: false,
            last_estop_ns: None,
            crc_error_seen: false,
            sequence_error_seen: false,
            powered_down: false,
            operational: false,
            host_heartbeat_ns: None,
            host_lost_after_ns: secs_to_ns(n.heartbeat_cycle_s)
                .saturating_mul(n.host_heartbeat_missed_max),
            counters: MotorNodeCounters::default(),
            now_ns: 0,
        }
    }

    /// Handles one received frame at `t_ns`. Frames not for the motor node are ignored.
    pub fn receive(&mut self, t_ns: u64, id: u16, data: &[u8]) {
        self.now_ns = self.now_ns.max(t_ns);
        if spec::is_estop_id(id) {
            // Fail-safe: any frame with an e-stop id latches, whatever its content.
            self.estop_latched = true;
            self.last_estop_ns = Some(t_ns);
            self.counters.estop_frames += 1;
            self.target_duty = 0.0;
            return;
        }
        if id == spec::ids::HEARTBEAT_HOST {
            if let Ok(hb) = Heartbeat::decode(spec::HEARTBEAT_HOST.standard_id(), data)
                && hb.node == Node::Host
                && hb.state == NmtState::Operational
            {
                self.host_heartbeat_ns = Some(t_ns);
                self.counters.host_heartbeats += 1;
            }
            return;
        }
        if id != MotorCommand::SPEC.id {
            return;
        }
        if self
            .cycles_since_heard
            .is_some_and(|c| c > self.command_stale_cycles)
        {
            // Silent for longer than the counter can tell: the next good frame is a restart.
            self.checker.reset();
            self.cycles_since_heard = None;
            self.counters.checker_restarts += 1;
        }
        let verdict = self.checker.check(data);
        match verdict {
            Verdict::CrcError | Verdict::WrongId { .. } => self.crc_error_seen = true,
            Verdict::WrongSequence | Verdict::Repeated => self.sequence_error_seen = true,
            _ => {}
        }
        if !matches!(verdict, Verdict::CrcError | Verdict::WrongId { .. }) {
            self.cycles_since_heard = Some(0);
        }
        if !verdict.is_usable() {
            self.counters.rejected += 1;
            return;
        }
        let Ok((cmd, _)) = MotorCommand::decode(MotorCommand::SPEC.standard_id(), data) else {
            self.counters.rejected += 1;
            return;
        };
        self.counters.accepted += 1;
        self.command_this_cycle = true;
        match cmd.mode {
            MotorMode::ClearFaults => {
                let quiet = self.last_estop_ns.is_none_or(|t| {
                    t_ns.saturating_sub(t) >= u64::from(spec::ESTOP_QUIET_US) * NS_PER_US
                });
                if quiet {
                    // The latched bits only: an event bit is cleared by being reported.
                    self.estop_latched = false;
                    self.watchdog_tripped = false;
                }
                self.mode = MotorMode::Disabled;
                self.target_duty = 0.0;
            }
            mode => {
                self.mode = mode;
                self.target_duty = if mode == MotorMode::Duty {
                    cmd.duty
                } else {
                    0.0
                };
            }
        }
        // The watchdog guards an active output only: Duty and Brake arm it, Disabled and
        // ClearFaults disarm it (the output is off then anyway).
        self.armed = matches!(self.mode, MotorMode::Duty | MotorMode::Brake);
    }

    /// One fast cycle at `t_ns`: runs the watchdog, applies limits and slew, returns what
    /// the bridge does during the coming cycle, and emits MotorState (and the heartbeat)
    /// with the measured `current_a` of the cycle that just ended.
    pub fn tick(
        &mut self,
        t_ns: u64,
        current_a: f64,
        overcurrent: bool,
        out: &mut impl FnMut(RawFrame),
    ) -> BridgeOutput {
        self.now_ns = self.now_ns.max(t_ns);
        // Watchdog: counts cycles without a usable command while armed.
        if !self.armed {
            self.cycles_since_command = None;
        } else if self.command_this_cycle {
            self.cycles_since_command = Some(0);
        } else if let Some(c) = self.cycles_since_command.as_mut() {
            *c += 1;
            if *c >= self.watchdog_cycles && !self.watchdog_tripped {
                self.watchdog_tripped = true;
                self.counters.watchdog_trips += 1;
            }
        }
        self.command_this_cycle = false;
        if let Some(c) = self.cycles_since_heard.as_mut() {
            *c = c.saturating_add(1);
        }
        // NMT: Operational while the host's heartbeat is heard.
        let host_alive = self
            .host_heartbeat_ns
            .is_some_and(|h| t_ns.saturating_sub(h) <= self.host_lost_after_ns);
        if self.operational && !host_alive {
            self.operational = false;
            self.watchdog_tripped = true;
            self.counters.host_losses += 1;
            self.target_duty = 0.0;
        } else if !self.operational && host_alive {
            self.operational = true;
        }

        let inhibited =
            self.watchdog_tripped || self.estop_latched || self.powered_down || !self.operational;
        let previous = self.applied.duty();
        self.applied = if inhibited {
            // The safe state: no torque, immediately (no slew on the way down to zero).
            BridgeOutput::Off
        } else {
            match self.mode {
                MotorMode::Disabled | MotorMode::ClearFaults => BridgeOutput::Off,
                MotorMode::Brake => BridgeOutput::Brake,
                MotorMode::Duty => {
                    let target = if self.target_duty.is_finite() {
                        self.target_duty.clamp(-self.duty_limit, self.duty_limit)
                    } else {
                        0.0
                    };
                    let step = self.duty_step_per_cycle;
                    BridgeOutput::Duty(previous + (target - previous).clamp(-step, step))
                }
            }
        };

        let state = MotorState {
            mode: if inhibited {
                MotorMode::Disabled
            } else {
                self.mode
            },
            applied_duty: self.applied.duty(),
            current_a,
            bus_voltage_v: self.supply_voltage_v,
            faults: MotorFaults {
                watchdog_tripped: self.watchdog_tripped,
                overcurrent,
                estop_latched: self.estop_latched,
                crc_error_seen: self.crc_error_seen,
                sequence_error_seen: self.sequence_error_seen,
                ..MotorFaults::default()
            },
        };
        out(state.encode(self.counter.tick()));
        // Reported: the event bits start again for the next MotorState.
        self.crc_error_seen = false;
        self.sequence_error_seen = false;
        let c = &self.counters;
        let errors = c
            .rejected
            .saturating_add(c.watchdog_trips)
            .saturating_add(c.host_losses)
            .min(u64::from(u16::MAX)) as u16;
        let nmt = if !self.operational {
            NmtState::PreOperational
        } else if inhibited {
            NmtState::Stopped
        } else {
            NmtState::Operational
        };
        if let Some(hb) = self.heartbeat.poll(t_ns, nmt, errors) {
            out(hb);
        }
        self.applied
    }

    /// Powers the node down: from the next cycle on the bridge is off (no torque) for good,
    /// whatever the commands say, and the heartbeat reports Stopped.
    pub fn power_down(&mut self) {
        self.powered_down = true;
        self.target_duty = 0.0;
    }

    /// What the bridge does now.
    pub fn output(&self) -> BridgeOutput {
        self.applied
    }

    /// `true` while the watchdog trip is latched.
    pub fn watchdog_tripped(&self) -> bool {
        self.watchdog_tripped
    }

    /// `true` while an e-stop is latched.
    pub fn estop_latched(&self) -> bool {
        self.estop_latched
    }

    /// `true` while Operational (the host's heartbeat is heard).
    pub fn operational(&self) -> bool {
        self.operational
    }

    /// The node's counters.
    pub fn counters(&self) -> MotorNodeCounters {
        self.counters
    }

    /// How often its command checker gave each E2E verdict (every MotorCommand frame).
    pub fn command_verdicts(&self) -> VerdictCounts {
        *self.checker.counts()
    }

    /// An e-stop frame as this node would send it (for host-side tests and tools).
    pub fn estop_frame(reason: rig_protocol::EStopReason, counter: &mut CounterGen) -> RawFrame {
        EStop {
            source: Node::Motor,
            reason,
            detail: 0,
        }
        .encode(counter.tick())
    }
}
