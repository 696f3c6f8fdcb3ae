use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// How the plant turns the impedance law into a duty.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImpedanceOutput {
    /// τ_A of Eq. 2.2b at the column → motor torque through the belt → current through k_I
    /// → voltage through the motor model (R·i + k_b·ω_M) → duty = v / V_supply.
    Torque,
    /// The seed's Eq. 3.6: v_t = K_A(θ_A − θ_S) + B_A(θ̇_A − θ̇_S) + J_A(θ̈_A − θ̈_S) taken as a
    /// voltage directly → duty = v_t / V_supply.
    VoltageEq36,
}

/// The `plant` service: the 1 kHz loop (estimator, vehicle model, impedance law).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantService {
    /// Period of the loop.
    pub period_s: f64,
    /// Cut-off of the first-order filter on the differentiated encoder angle (θ̇_S, θ̈_S).
    pub rate_filter_cutoff_hz: f64,
    /// How the impedance law becomes a duty.
    pub impedance_output: ImpedanceOutput,
    /// An impedance command older than this is stale: the loop uses the fallback Z_A.
    pub impedance_stale_after_s: f64,
    /// A sensor sample older than this is stale: the loop commands zero torque.
    pub sensors_stale_after_s: f64,
    /// Fallback B_A while no (fresh) impedance command is there.
    pub fallback_damping_nms_per_rad: f64,
    /// Fallback K_A.
    pub fallback_stiffness_nm_per_rad: f64,
    /// The largest motor current the impedance law commands (A): the law's torque saturates
    /// there, below `host.safety.current_limit_a`, so that a large impedance times a large
    /// error is a saturated torque, not an over-current fault.
    pub command_current_limit_a: f64,
    /// Cycles whose compute time exceeds the period count as overruns; the loop publishes
    /// its timing every this many cycles.
    pub timing_publish_every_cycles: u64,
}

impl Validate for PlantService {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "period_s",
            self.period_s,
            1e-4,
            0.1,
            "1 ms, the 1 kHz loop; equal to nodes.fast_cycle_s",
        );
        c.range(
            "rate_filter_cutoff_hz",
            self.rate_filter_cutoff_hz,
            0.1,
            10_000.0,
            "50 Hz; below the loop's Nyquist frequency (500 Hz at 1 kHz)",
        );
        c.range(
            "impedance_stale_after_s",
            self.impedance_stale_after_s,
            1e-3,
            10.0,
            "50 ms: five periods of the chapter-2 modulator",
        );
        c.range(
            "sensors_stale_after_s",
            self.sensors_stale_after_s,
            1e-4,
            1.0,
            "3 ms: three SteeringState frames",
        );
        c.range(
            "fallback_damping_nms_per_rad",
            self.fallback_damping_nms_per_rad,
            0.0,
            crate::DAMPING_MAX_NMS_PER_RAD,
            crate::IMPEDANCE_SOURCE,
        );
        c.range(
            "fallback_stiffness_nm_per_rad",
            self.fallback_stiffness_nm_per_rad,
            0.0,
            crate::STIFFNESS_MAX_NM_PER_RAD,
            crate::IMPEDANCE_SOURCE,
        );
        c.range(
            "command_current_limit_a",
            self.command_current_limit_a,
            1e-3,
            1000.0,
            "88 A (ideal actuator), 13.5 A on the rig: below host.safety.current_limit_a",
        );
        c.int_range(
            "timing_publish_every_cycles",
            self.timing_publish_every_cycles,
            1,
            1_000_000,
            "100 cycles (10 Hz); at most once per 1000 s at 1 kHz",
        );
    }
}
