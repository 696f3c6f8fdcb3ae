//! The NMPC impedance modulator's parameters (seed §2.3-2.5, Table 2.1 / 4.1).

use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// The NMPC impedance modulator (seed §2.3; Table 2.1 for chapter 2, Table 4.1 for
/// chapter 4). The solver issue extends this section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Nmpc {
    /// N_p: prediction horizon in steps.
    pub horizon_steps: u64,
    /// N_c: control horizon in steps.
    pub control_horizon_steps: u64,
    /// T_s: the modulator's sample time.
    pub sample_time_s: f64,
    /// I_max: GMRES iteration budget per update (k_max).
    pub max_iterations: u64,
    /// δ: ‖F‖ below which the initial solve counts as converged.
    pub kkt_tolerance: f64,
}

impl Validate for Nmpc {
    fn validate(&self, c: &mut Checker) {
        c.int_range("horizon_steps", self.horizon_steps, 1, 1000);
        c.int_range("control_horizon_steps", self.control_horizon_steps, 1, self.horizon_steps.max(1));
        c.range("sample_time_s", self.sample_time_s, 1e-4, 1.0);
        c.int_range("max_iterations", self.max_iterations, 1, 200);
        c.positive("kkt_tolerance", self.kkt_tolerance);
    }
}
