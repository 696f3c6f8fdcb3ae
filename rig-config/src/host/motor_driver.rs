use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// The `motor-driver` service: motor request topic → MotorCommand frames at 1 kHz, with the
/// host's own limits (independent of the motor node's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorDriverService {
    /// |duty| sent to the motor node is at most this.
    pub duty_limit: f64,
    /// The sent duty changes by at most this per second (on the way up; zero is immediate).
    pub duty_rate_limit_per_s: f64,
    /// The request is stale after this long without a valid one: the driver commands zero.
    pub request_stale_after_s: f64,
    /// MotorState is stale after this long without a usable frame.
    pub motor_state_stale_after_s: f64,
    /// Period of the MotorCommand frames.
    pub command_period_s: f64,
    /// `SafetyState` (`rig/motor/safety`) is published on every change of the latch or the
    /// node's safety bits, and at least this often.
    pub safety_state_period_s: f64,
}

impl Validate for MotorDriverService {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "duty_limit",
            self.duty_limit,
            0.0,
            1.0,
            "a PWM duty is a fraction; at most nodes.motor_duty_limit",
        );
        c.range(
            "duty_rate_limit_per_s",
            self.duty_rate_limit_per_s,
            1e-3,
            1e4,
            "100 /s; at most nodes.motor_duty_rate_limit_per_s",
        );
        c.range(
            "request_stale_after_s",
            self.request_stale_after_s,
            1e-4,
            1.0,
            "3 ms: three loop cycles; at least one",
        );
        c.range(
            "motor_state_stale_after_s",
            self.motor_state_stale_after_s,
            1e-4,
            1.0,
            "5 ms: five MotorState frames",
        );
        c.range(
            "command_period_s",
            self.command_period_s,
            1e-4,
            0.1,
            "1 ms (docs/can-protocol.md); a whole number of nodes.fast_cycle_s",
        );
        c.range(
            "safety_state_period_s",
            self.safety_state_period_s,
            1e-3,
            10.0,
            "100 ms; a whole number of host.plant.period_s",
        );
    }
}
