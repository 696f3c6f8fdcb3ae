//! The NMPC impedance modulator's parameters (seed §2.3-2.5, Table 2.1 / 4.1), including the
//! cost weights of each sharing scheme, the input and slack penalties that make the KKT
//! system solvable, the chance-constraint level and the polynomial-chaos settings
//! (derivations in `docs/nmpc.md`).

use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// Which prediction model the modulator optimises over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NmpcVariant {
    /// Deterministic prediction with the driver's impedance at its estimate; `B_A`, `K_A`
    /// within `automation.min_*/max_*` by construction (seed Eq. 2.9, docs/nmpc.md §4).
    Nominal,
    /// Polynomial-chaos surrogate over the uncertainty of the driver's `(B_H, K_H)` (seed
    /// Eq. 2.13-2.14): expected cost, the lower bounds Cantelli-tightened.
    Pc,
}

/// The sharing scheme whose weights are in force (seed §2.4; chapter 3's schemes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SharingScheme {
    /// The automation yields to a capable driver (seed §2.4: w = (0.2, 0, 0.8)).
    Assistive,
    /// The automation regains authority from a weak driver (seed §2.4: w = (0, 0.8, 0.2)).
    ActiveSafety,
    /// The weights follow the driver's grip level (seed §3.2.4.3): a firm grip earns the
    /// driver authority, a loose one hands it to the automation (`[nmpc.schemes.adaptive]`).
    Adaptive,
}

/// Cost weights of seed Eq. 2.7, each term read as a weighted square `½ w e²`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SchemeWeights {
    /// w_1: tracking of the driver's intent, `½ w_1 (θ_S − θ_H)²`.
    pub track_driver: f64,
    /// w_2: tracking of the automation's intent, `½ w_2 (θ_S − θ_A)²`.
    pub track_automation: f64,
    /// w_3: differential (torque-sensor) torque, `½ w_3 τ_T²` (per (N·m)²).
    pub differential_torque: f64,
}

impl Validate for SchemeWeights {
    fn validate(&self, c: &mut Checker) {
        const W: &str =
            "§2.4: weights in [0, 1] that sum to 1; up to 1000 for other scalings of Eq. 2.7";
        c.range("track_driver", self.track_driver, 0.0, 1e3, W);
        c.range("track_automation", self.track_automation, 0.0, 1e3, W);
        c.range("differential_torque", self.differential_torque, 0.0, 1e3, W);
    }
}

/// The weights of every scheme.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schemes {
    /// `[nmpc.schemes.assistive]`.
    pub assistive: SchemeWeights,
    /// `[nmpc.schemes.active-safety]`.
    #[serde(rename = "active-safety")]
    pub active_safety: SchemeWeights,
    /// `[nmpc.schemes.adaptive]`.
    pub adaptive: AdaptiveWeights,
    /// Time constant of the first-order move of the weights when the scheme in force
    /// changes (s); 0: the weights step and the solver re-initialises, as seed §2.4's
    /// Fig. 2.9 switches. Above 0 the weights never step, so the continuation solver follows
    /// the switch without a restart (issue #15: "the scheme switch is smooth").
    #[serde(default)]
    pub switch_time_constant_s: f64,
}

impl Validate for Schemes {
    fn validate(&self, c: &mut Checker) {
        c.section("assistive", |c| self.assistive.validate(c));
        c.section("active-safety", |c| self.active_safety.validate(c));
        c.section("adaptive", |c| self.adaptive.validate(c));
        c.range(
            "switch_time_constant_s",
            self.switch_time_constant_s,
            0.0,
            10.0,
            "not in seed: 0 steps (Fig. 2.9); a study run takes 0.2 s, twenty modulator periods",
        );
    }
}

/// The adaptive scheme's weights (seed §3.2.4.3): one set per grip level of `[grip]` (in its
/// order, lowest grip first), followed smoothly when the level changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveWeights {
    /// Time constant of the first-order move from one level's weights to another's (s): the
    /// weights never step, so the continuation solver can follow them without a restart.
    pub transition_time_constant_s: f64,
    /// The weights per grip level.
    pub levels: Vec<SchemeWeights>,
}

impl Validate for AdaptiveWeights {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "transition_time_constant_s",
            self.transition_time_constant_s,
            1e-3,
            10.0,
            "not in seed: 0.2 s, twenty modulator periods; above one period so a level change is no step",
        );
        c.rule(
            !self.levels.is_empty() && self.levels.len() <= 16,
            "levels",
            self.levels.len(),
            "1 to 16 sets of weights",
            "§3.2.4.3: one per grip level of [grip]",
        );
        for (i, w) in self.levels.iter().enumerate() {
            c.section(&format!("levels[{i}]"), |c| w.validate(c));
        }
    }
}

impl Schemes {
    /// The weights of `scheme`; for [`SharingScheme::Adaptive`], those of the middle grip
    /// level (the weights it starts from before the first grip level is known).
    pub fn weights(&self, scheme: SharingScheme) -> &SchemeWeights {
        match scheme {
            SharingScheme::Assistive => &self.assistive,
            SharingScheme::ActiveSafety => &self.active_safety,
            SharingScheme::Adaptive => self
                .adaptive
                .levels
                .get(self.adaptive.levels.len() / 2)
                .unwrap_or(&self.assistive),
        }
    }

    /// The adaptive scheme's weights at grip level `level` (the highest level's beyond it).
    pub fn adaptive_weights(&self, level: usize) -> &SchemeWeights {
        let l = &self.adaptive.levels;
        l.get(level.min(l.len().saturating_sub(1)))
            .unwrap_or(&self.assistive)
    }
}

/// The NMPC impedance modulator (seed §2.3; Table 2.1 for chapter 2, Table 4.1 for
/// chapter 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Nmpc {
    /// N_p: prediction horizon in steps.
    pub horizon_steps: u64,
    /// N_c: control horizon in steps.
    pub control_horizon_steps: u64,
    /// T_s: the modulator's sample time (also its prediction step, seed Eq. 2.11-2.12).
    pub sample_time_s: f64,
    /// I_max: GMRES iteration budget per update (k_max).
    pub max_iterations: u64,
    /// δ: ‖F‖ below which the initial solve counts as converged.
    pub kkt_tolerance: f64,
    /// Prediction model: `nominal` or `pc` (polynomial chaos).
    pub variant: NmpcVariant,
    /// Total degree of the Hermite basis in the PC variant: 2 (6 terms, 3×3 Gauss-Hermite
    /// nodes) or 3 (10 terms, 4×4 nodes).
    pub pc_order: u64,
    /// The scheme whose weights are in force.
    pub scheme: SharingScheme,
    /// Weights per scheme.
    pub schemes: Schemes,
    /// R: input penalty `½ R (Γ_bA² + Γ_kA²)`. Not in the seed; its Eq. 2.7 has no input
    /// term, which leaves F_U singular (docs/nmpc.md).
    pub input_penalty: f64,
    /// The margin of the smooth saturation that keeps Z_A within `automation.min_*/max_*`
    /// (docs/nmpc.md §4), as a fraction of each bound's span: Eq. 2.3b's update passes
    /// unchanged farther than this from a bound and rounds off towards it within it.
    pub bound_margin: f64,
    /// p: required probability of `B_A ≥ 0` and `K_A ≥ 0` (seed 𝒰_C of Eq. 2.10); Cantelli's
    /// back-off is κ = sqrt(p / (1 − p)).
    pub chance_probability: f64,
    /// ε in σ = sqrt(Var + ε²), which keeps the tightened constraint differentiable at zero
    /// variance (same unit as B_A / K_A).
    pub chance_epsilon: f64,
    /// h: forward-difference step of C/GMRES (seed Eq. 2.23c).
    pub fd_step: f64,
    /// ζ: stabilisation of the continuation, A_s = −ζ I (seed Eq. 2.20); 1/T_s is a full
    /// Newton correction per sample.
    pub zeta_per_s: f64,
    /// Newton iterations allowed in the (re)initialisation solve (seed Alg. 2, line 3).
    pub init_max_newton: u64,
    /// ‖F‖ above which an update counts as diverging and the fallback impedance is applied
    /// at once.
    pub divergence_kkt_norm: f64,
    /// The divergence monitor's window, in updates: it counts the *troubled* updates among
    /// the last this many (‖F‖ above `kkt_tolerance`, or a solution that had to be put back
    /// on its bound parameterisation's branch).
    pub monitor_window_updates: u64,
    /// More troubled updates than this within the window: fall back and re-initialise.
    pub monitor_max_troubled: u64,
    /// On a fallback Z_A moves from where it is to `fallback_*` with this time constant
    /// (first order), not in one step.
    pub fallback_time_constant_s: f64,
    /// B_A applied when the solver fails or diverges.
    pub fallback_damping_nms_per_rad: f64,
    /// K_A applied when the solver fails or diverges.
    pub fallback_stiffness_nm_per_rad: f64,
}

impl Nmpc {
    /// Cantelli's back-off factor κ = sqrt(p / (1 − p)) (κ = 4.36 at p = 0.95).
    pub fn cantelli_kappa(&self) -> f64 {
        let p = self.chance_probability;
        (p / (1.0 - p)).sqrt()
    }

    /// The weights of the scheme in force.
    pub fn weights(&self) -> &SchemeWeights {
        self.schemes.weights(self.scheme)
    }
}

impl Validate for Nmpc {
    fn validate(&self, c: &mut Checker) {
        c.int_range(
            "horizon_steps",
            self.horizon_steps,
            1,
            1000,
            "Table 2.1: 10; Table 2.2 up to 30",
        );
        c.int_range(
            "control_horizon_steps",
            self.control_horizon_steps,
            1,
            self.horizon_steps.max(1),
            "Table 4.1: 2; at most horizon_steps",
        );
        c.range(
            "sample_time_s",
            self.sample_time_s,
            1e-4,
            1.0,
            "Table 2.1: 10 ms, Table 4.1: 2 ms",
        );
        c.int_range(
            "max_iterations",
            self.max_iterations,
            1,
            200,
            "Table 2.1: 12; Table 2.2 up to 20",
        );
        c.range(
            "kkt_tolerance",
            self.kkt_tolerance,
            1e-12,
            10.0,
            "Table 2.1: 0.05, Table 4.1: 0.01",
        );
        c.int_range(
            "pc_order",
            self.pc_order,
            2,
            3,
            "Hermite total degree 2 (6 terms) or 3 (10 terms), docs/nmpc.md",
        );
        c.section("schemes", |c| self.schemes.validate(c));
        c.range(
            "input_penalty",
            self.input_penalty,
            1e-9,
            1e3,
            "not in the seed (1e-3): > 0 keeps F_U non-singular (docs/nmpc.md)",
        );
        c.range(
            "bound_margin",
            self.bound_margin,
            1e-4,
            0.49,
            "not in the seed (0.001: 1e-3 N·m·s/rad and 5e-3 N·m/rad of the shipped spans); below half the span",
        );
        c.range(
            "chance_probability",
            self.chance_probability,
            0.5,
            0.9999,
            "not in the seed (0.95, Cantelli κ = 4.36); 0.5 gives κ = 1, 0.9999 κ = 100",
        );
        c.range(
            "chance_epsilon",
            self.chance_epsilon,
            1e-9,
            1.0,
            "not in the seed (1e-3), in the unit of B_A / K_A",
        );
        c.range(
            "fd_step",
            self.fd_step,
            1e-12,
            1e-2,
            "Eq. 2.23c: 1e-8, about the square root of f64's epsilon",
        );
        c.range(
            "zeta_per_s",
            self.zeta_per_s,
            1e-3,
            1e6,
            "Eq. 2.20: 1/T_s (100 /s at 10 ms, 500 /s at 2 ms)",
        );
        c.int_range(
            "init_max_newton",
            self.init_max_newton,
            1,
            1000,
            "Alg. 2, line 3: 50",
        );
        c.range(
            "divergence_kkt_norm",
            self.divergence_kkt_norm,
            1e-15,
            1e6,
            "not in the seed (1, 20 δ): ‖F‖ above it is a diverging update; below any reachable ‖F‖ every update falls back (a test's way to force it)",
        );
        c.int_range(
            "monitor_window_updates",
            self.monitor_window_updates,
            1,
            10_000,
            "not in the seed (20: 0.2 s at T_s = 10 ms); sized once at start",
        );
        c.int_range(
            "monitor_max_troubled",
            self.monitor_max_troubled,
            0,
            self.monitor_window_updates.saturating_sub(1),
            "not in the seed (5); below monitor_window_updates, 0 falls back on the first troubled update",
        );
        c.range(
            "fallback_time_constant_s",
            self.fallback_time_constant_s,
            0.0,
            10.0,
            "not in the seed (0.1 s, ten samples at 10 ms); 0 jumps to the fallback",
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
    }
}
