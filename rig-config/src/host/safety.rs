use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// The rig's safety thresholds (docs/safety.md): when a condition the services can see
/// becomes a fault, and the physical ranges outside of which the rig goes to its safe
/// state. Durations are given in seconds and turned into whole cycles of
/// `host.plant.period_s` (rounded, at least 1), so every bound is a number of 1 kHz cycles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyService {
    /// SteeringState stale (no usable frame) this long: safety fault (the loop already
    /// commands zero torque after `host.plant.sensors_stale_after_s`).
    pub steering_timeout_s: f64,
    /// GripForce stale this long: warning (the loop uses the lowest grip level).
    pub grip_timeout_s: f64,
    /// MotorState stale this long: safety fault.
    pub motor_state_timeout_s: f64,
    /// Sliding window of the E2E error rate.
    pub e2e_window_s: f64,
    /// E2E errors of one stream (lost + repeated + corrupt + wrong sequence + undecodable)
    /// within `e2e_window_s` above this: an E2E burst fault.
    pub e2e_max_errors_per_window: u64,
    /// The 1 kHz loop overran its period (compute time > period) this many cycles in a row:
    /// safety fault. Real time only: lock-step runs are immune.
    pub overrun_fault_cycles: u64,
    /// One wake-up of the loop later than this (lateness plus skipped periods): safety
    /// fault (real time only). On the real rig the motor node's watchdog
    /// (`nodes.motor_watchdog_cycles`) has zeroed the output by then anyway.
    pub stall_fault_after_s: f64,
    /// |θ_S| above this: safety fault (beyond the mechanical lock the encoder is wrong).
    pub angle_limit_rad: f64,
    /// |θ̇_S| above this: safety fault.
    pub rate_limit_rad_per_s: f64,
    /// |τ_T| above this: safety fault (below the sensor's range, so it is seen).
    pub sensor_torque_limit_nm: f64,
    /// |motor current| above this: safety fault.
    pub current_limit_a: f64,
    /// Bus voltage below this: safety fault.
    pub bus_voltage_min_v: f64,
    /// Bus voltage above this: safety fault.
    pub bus_voltage_max_v: f64,
    /// Sliding window of the babbling-node detector (frames per CAN id).
    pub babble_window_s: f64,
    /// Frames of one id within `babble_window_s` above this many times its nominal count
    /// (window / the id's cycle in the protocol table, rounded up): a babbling node
    /// (`babble-loop-id`, SAFETY, for the ids the loop depends on; `babble-other-id`,
    /// warning, for the rest).
    pub babble_rate_factor: f64,
    /// Commands the motor node reported rejecting (MotorState frames with `CrcErrorSeen`
    /// or `SequenceErrorSeen`, plus the increase of its heartbeat's `ErrorCount`) within
    /// `e2e_window_s` above this: the warning `node-rejections` (a second sender on the
    /// bus, or a damaged command path).
    pub node_rejections_max_per_window: u64,
    /// A node's heartbeat (`Heartbeat_<Node>`) missing for more than this many periods of
    /// `nodes.heartbeat_cycle_s`: the safety fault `node-heartbeat-lost` (sensors).
    pub heartbeat_missed_max: u64,
    /// The motor node reports applied duty ≠ 0 or `Duty` mode while the host commands
    /// `Disabled` or is latched, for more than this many cycles in a row: the safety fault
    /// `motor-node-mismatch` (the node reports a command one or two cycles late).
    pub node_mismatch_cycles: u64,
}

impl Validate for SafetyService {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "steering_timeout_s",
            self.steering_timeout_s,
            1e-3,
            1.0,
            "10 ms: ten cycles of the 1 kHz SteeringState (docs/safety.md)",
        );
        c.range(
            "grip_timeout_s",
            self.grip_timeout_s,
            1e-2,
            10.0,
            "0.2 s: 16 periods of the 80 Hz HX711",
        );
        c.range(
            "motor_state_timeout_s",
            self.motor_state_timeout_s,
            1e-3,
            1.0,
            "10 ms: ten cycles of the 1 kHz MotorState",
        );
        c.range(
            "e2e_window_s",
            self.e2e_window_s,
            1e-3,
            10.0,
            "0.1 s: a 100-cycle window",
        );
        c.int_range(
            "e2e_max_errors_per_window",
            self.e2e_max_errors_per_window,
            0,
            1_000_000,
            "10 (10 % of a 100-frame window); below the window's frame count",
        );
        c.int_range(
            "overrun_fault_cycles",
            self.overrun_fault_cycles,
            1,
            1_000_000,
            "5 overrunning cycles in a row",
        );
        c.range(
            "stall_fault_after_s",
            self.stall_fault_after_s,
            1e-3,
            60.0,
            "0.2 s on this VM (stalls of 20-130 ms), 5 ms on the rig (the motor node's watchdog)",
        );
        c.range(
            "angle_limit_rad",
            self.angle_limit_rad,
            1e-3,
            crate::WHEEL_ANGLE_MAX_RAD + 1.0,
            "8 rad: just beyond the ±7.85 rad lock; at most a radian beyond two turns",
        );
        c.range(
            "rate_limit_rad_per_s",
            self.rate_limit_rad_per_s,
            1e-3,
            100.0,
            "25 rad/s: faster than a driver turns a wheel (~15 rad/s at most)",
        );
        c.range(
            "sensor_torque_limit_nm",
            self.sensor_torque_limit_nm,
            1e-3,
            1e3,
            "40 N·m: below the TAT200's 50 N·m range, so it is seen",
        );
        c.range(
            "current_limit_a",
            self.current_limit_a,
            1e-3,
            200.0,
            "90 A (ideal actuator), 14 A on the rig: below motor.current_limit_a",
        );
        c.range(
            "bus_voltage_min_v",
            self.bus_voltage_min_v,
            0.0,
            60.0,
            "18 V: the 24 V supply −25 %; within the bridge's ≤ 60 V",
        );
        c.range(
            "bus_voltage_max_v",
            self.bus_voltage_max_v,
            0.0,
            60.0,
            "30 V: the 24 V supply +25 %; within the bridge's ≤ 60 V",
        );
        c.range(
            "babble_window_s",
            self.babble_window_s,
            1e-3,
            10.0,
            "0.1 s: 100 cycles, above this VM's 20-130 ms stalls",
        );
        c.range(
            "babble_rate_factor",
            self.babble_rate_factor,
            1.5,
            1e3,
            "3× an id's nominal frames per window",
        );
        c.int_range(
            "node_rejections_max_per_window",
            self.node_rejections_max_per_window,
            0,
            1_000_000,
            "10 rejected commands per e2e_window_s",
        );
        c.int_range(
            "heartbeat_missed_max",
            self.heartbeat_missed_max,
            1,
            100,
            "3 periods of nodes.heartbeat_cycle_s (300 ms)",
        );
        c.int_range(
            "node_mismatch_cycles",
            self.node_mismatch_cycles,
            2,
            1000,
            "3: the node reports a command one or two cycles late",
        );
        c.require(
            self.bus_voltage_min_v < self.bus_voltage_max_v,
            "bus_voltage_min_v",
            crate::validate::fmt_num(self.bus_voltage_min_v),
            &format!(
                "below host.safety.bus_voltage_max_v = {}",
                crate::validate::fmt_num(self.bus_voltage_max_v)
            ),
        );
    }
}
