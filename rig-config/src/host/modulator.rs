use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// Which impedance policy the modulator runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModulatorPolicy {
    /// The seed's non-adaptive baseline: Z_A fixed at `automation.initial_*`.
    Fixed,
    /// The NMPC of seed §2.3 (nominal or PC as `[nmpc]` says).
    Nmpc,
}

/// The `modulator` service.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModulatorService {
    /// Which policy.
    pub policy: ModulatorPolicy,
    /// Period of the modulator's updates (seed: 10 ms in chapter 2, 2 ms in chapter 4).
    pub period_s: f64,
    /// The rig state is stale after this long: the modulator publishes its fallback.
    pub rig_state_stale_after_s: f64,
}

impl Validate for ModulatorService {
    fn validate(&self, c: &mut Checker) {
        c.range("period_s", self.period_s, 1e-4, 1.0);
        c.range(
            "rig_state_stale_after_s",
            self.rig_state_stale_after_s,
            1e-4,
            10.0,
        );
    }
}
