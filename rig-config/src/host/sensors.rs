use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// The `sensors` service: CAN steering-state and grip frames → the sensor sample topic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsService {
    /// SteeringState is stale after this long without a usable frame.
    pub steering_stale_after_s: f64,
    /// GripForce is stale after this long without a usable frame (the HX711 sends every
    /// 12.5 ms).
    pub grip_stale_after_s: f64,
    /// Largest alive-counter jump still accepted as "frames lost" (beyond it: wrong sequence).
    pub max_counter_delta: u64,
}

impl Validate for SensorsService {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "steering_stale_after_s",
            self.steering_stale_after_s,
            1e-4,
            1.0,
            "3 ms: three cycles of the 1 kHz SteeringState",
        );
        c.range(
            "grip_stale_after_s",
            self.grip_stale_after_s,
            1e-3,
            10.0,
            "50 ms: four periods of the 80 Hz HX711; at least one period of sensors.grip_rate_hz",
        );
        c.int_range(
            "max_counter_delta",
            self.max_counter_delta,
            1,
            14,
            "5; the E2E counter is 4 bits (docs/can-protocol.md), a delta of 15 would wrap",
        );
    }
}
