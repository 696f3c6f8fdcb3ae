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
    /// Seed chapter 4's automation: its intent θ_A from the open-loop Nash game of
    /// Eq. 4.9-4.13 re-solved every update on the rig's measured state, w_A re-weighted by
    /// `conventions.online.policy`, Z_A the mode's (`[conventions.online]`).
    Conventions,
}

/// Where the NMPC policy's model of the driver (θ_H over the horizon, Z̄_H and its σ) comes
/// from: the automation's higher level of seed Fig. 2.4 ("intent detection", "biomechanics
/// identification").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriverModelSource {
    /// The scenario's driver part (seed §2.4: the higher level knows both): θ_H previewed
    /// from the scenario's intent profile; Z̄_H from its impedance schedule, relaxed towards
    /// each new segment by Eq. 2.3a with `driver.alpha_*` (as the emulated driver does), σ
    /// from `driver.*_sigma_*`. The draw of the run's true Z_H stays unknown to the policy.
    Scenario,
    /// The rig's own measurements (no scenario knowledge): Ẑ_H is the grip estimate in the
    /// rig state (§3.2.3), σ from `driver.*_sigma_*`; θ_H is estimated quasi-statically from
    /// the arm's spring, θ̂_H = θ_SW + τ_T / max(K̂_H, `intent_estimate_min_stiffness_nm_per_rad`),
    /// and held over the horizon.
    Measured,
}

/// The `modulator` service.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModulatorService {
    /// Which policy.
    pub policy: ModulatorPolicy,
    /// Period of the modulator's updates (seed: 10 ms in chapter 2, 2 ms in chapter 4).
    /// With the NMPC policy it must equal `nmpc.sample_time_s` (the prediction step).
    pub period_s: f64,
    /// The rig state is stale after this long: the modulator publishes its fallback.
    pub rig_state_stale_after_s: f64,
    /// Where the NMPC policy's driver model comes from.
    pub driver_model: DriverModelSource,
    /// Floor on K̂_H in the `measured` intent estimate θ̂_H = θ_SW + τ_T / K̂_H (a weak grip
    /// would otherwise turn sensor noise into huge intents).
    pub intent_estimate_min_stiffness_nm_per_rad: f64,
}

impl Validate for ModulatorService {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "period_s",
            self.period_s,
            1e-4,
            1.0,
            "Table 2.1: 10 ms, Table 4.1: 2 ms; a whole number of host.plant.period_s",
        );
        c.range(
            "rig_state_stale_after_s",
            self.rig_state_stale_after_s,
            1e-4,
            10.0,
            "one modulator period (10 ms); at least one loop period",
        );
        c.range(
            "intent_estimate_min_stiffness_nm_per_rad",
            self.intent_estimate_min_stiffness_nm_per_rad,
            1e-3,
            crate::STIFFNESS_MAX_NM_PER_RAD,
            "0.05: a floor on K̂_H (the lowest grip level's 0.02 turns noise into large intents)",
        );
    }
}
