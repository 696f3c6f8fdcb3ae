//! The impedance-modulation OCP of seed Eq. 2.7-2.19 as an [`OcpProblem`] for rig-cgmres
//! (docs/nmpc.md §3-6).
//!
//! One type covers both variants: [`ImpedanceProblem<Q, NX>`] carries `Q` copies of the
//! reduced mechanics, one per Gauss-Hermite node of the driver's `(B_H, K_H)`, and one shared
//! `Z_A` (which the uncertainty does not reach: Eq. 2.3b has no `Z_H` in it). `NX = 2Q + 2`:
//!
//! ```text
//! x = [θ_1 … θ_Q, θ̇_1 … θ̇_Q, B_A, K_A],    u = [v_b, v_k]
//! ```
//!
//! * [`NominalProblem`] (`Q = 1`, the node `ξ = 0`): the deterministic problem.
//! * [`PcProblem2`] (`Q = 9`) and [`PcProblem3`] (`Q = 16`): the polynomial-chaos surrogate
//!   of order 2 and 3 (seed Eq. 2.13-2.14).
//!
//! # Z_A bounded by construction (docs/nmpc.md §4)
//!
//! The stage unknown `v` of each gain is the *commanded* `Γ_A`. The impedance after the stage is
//! Eq. 2.3b's exact zero-order-hold update passed through a smooth saturation `S` onto the
//! bounds `[lo, hi]`, and the applied `Γ_A` is the one that reaches it:
//!
//! ```text
//! ζ     = e^{αΔτ} Z_A + g v,   g = ((e^{αΔτ} − 1)/α) β          (Eq. 2.3b, exact ZOH)
//! Z_A⁺  = S(ζ) ∈ [lo, hi]: S(ζ) = ζ on [lo + m, hi − m], lo + m/(1 + x) below (x = (lo + m − ζ)/m),
//!         hi − m/(1 + x) above (x = (ζ − hi + m)/m); C¹, increasing, m = bound_margin · (hi − lo)
//! Γ_A   = (Z_A⁺ − e^{αΔτ} Z_A) / g                              (= v inside the margins)
//! ```
//!
//! so every `Z_A` the solver predicts, and the one it publishes, is inside the bounds whatever
//! the iterate. The input penalty acts on the commanded `v`: `½ R v²`. It keeps `F_U`'s input
//! block `R·I` (diagonal, as with the seed's `Γ_A` unknowns), and it keeps a saturated `v` finite:
//! deep in a saturation `F ≈ R v`, so there is no stationary point there. PC variant: `lo` is
//! raised by the Cantelli back-off `κ√(Var[Z_A⁺] + ε²) = κε` (Var[Z_A] = 0, §4).
//!
//! Stage cost (Eq. 2.7 with `‖·‖_w` read as `½ w (·)²`, expectations by PC, `G = PᵀP`):
//!
//! ```text
//! ℓ(x, t) = ½ w_1 E[(θ − θ_H)²] + ½ w_2 E[(θ − θ_A)²] + ½ w_3 E[τ_T²]
//!         = ½ w_1 e_Hᵀ G e_H + ½ w_2 e_Aᵀ G e_A + ½ w_3 τᵀ G τ        (node vectors)
//! L = ℓ + ½ R (v_b² + v_k²),     φ(x_N) = Δτ ℓ(x_N, t_N)
//! ```
//!
//! so that the costs run over `x_1 … x_N` (seed Eq. 2.12's `j = 1 … N_p`, plus the constant
//! `ℓ(x_0)`). There is no equality constraint: `F = (1/Δτ) ∇_U J` exactly (tests/kkt_gradient.rs).
//! Dynamics are the discrete map of [`crate::model`], handed to the solver as
//! `f = (Φ(x, u) − x)/Δτ` so that its forward-Euler rollout reproduces `Φ` exactly;
//! `∂H/∂x = L_x + (Φ_xᵀλ − λ)/Δτ` is the exact discrete adjoint. This requires the solver's
//! `Δτ = T/N` to equal the model's step: use a fixed horizon `T = N·T_s` (the
//! [`crate::Modulator`] does).

use rig_cgmres::{OcpCost, OcpProblem};
use rig_config::{RigConfig, SchemeWeights};

mod stage;

use crate::NmpcError;
use crate::model::{Exo, ReducedModel};
use crate::pc::PcRule;
use crate::preview::Table;
pub use stage::StageMemo;
use stage::{KernelConsts, StageExo};

/// Stage unknowns per stage: `[v_b, v_k]`, the commanded `Γ_A` (module docs).
pub const NU: usize = 2;

/// The deterministic problem (one node at `ξ = 0`).
pub type NominalProblem = ImpedanceProblem<1, 4>;
/// The PC problem of order 2 (3×3 Gauss-Hermite nodes, 6 Hermite terms).
pub type PcProblem2 = ImpedanceProblem<9, 20>;
/// The PC problem of order 3 (4×4 nodes, 10 terms).
pub type PcProblem3 = ImpedanceProblem<16, 34>;

/// What the modulator measures (or estimates) at each update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// θ_SW.
    pub wheel_angle_rad: f64,
    /// θ̇_SW.
    pub wheel_rate_rad_per_s: f64,
    /// θ_S.
    pub column_angle_rad: f64,
    /// θ̇_S.
    pub column_rate_rad_per_s: f64,
    /// Current `[B_A, K_A]`.
    pub z_a: [f64; 2],
}

impl Measurement {
    /// A measurement of a rigid wheel-column (θ_SW = θ_S).
    pub fn rigid(theta: f64, omega: f64, z_a: [f64; 2]) -> Self {
        Self {
            wheel_angle_rad: theta,
            wheel_rate_rad_per_s: omega,
            column_angle_rad: theta,
            column_rate_rad_per_s: omega,
            z_a,
        }
    }

    fn is_finite(&self) -> bool {
        [
            self.wheel_angle_rad,
            self.wheel_rate_rad_per_s,
            self.column_angle_rad,
            self.column_rate_rad_per_s,
            self.z_a[0],
            self.z_a[1],
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// Weights and penalties of the problem (named fields of `[nmpc]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProblemSettings {
    /// `[w_1, w_2, w_3]`.
    pub weights: [f64; 3],
    /// `R`, the input penalty.
    pub input_penalty: f64,
    /// The saturation's margin as a fraction of each bound's span (`nmpc.bound_margin`).
    pub bound_margin: f64,
    /// Cantelli `κ = √(p/(1−p))`; used only by the PC variant.
    pub kappa: f64,
    /// `ε` of `√(Var + ε²)`.
    pub epsilon: f64,
    /// Prediction stages `N` (sizes the parameter tables).
    pub horizon_steps: usize,
    /// `[B_A, K_A]` lower bounds (`automation.min_*`; the PC variant adds its back-off).
    pub impedance_min: [f64; 2],
    /// `[B_A, K_A]` upper bounds (`automation.max_*`).
    pub impedance_max: [f64; 2],
}

impl ProblemSettings {
    /// From `[nmpc]` of a (validated) configuration, with the weights of the scheme in force.
    pub fn from_config(cfg: &RigConfig) -> Self {
        let n = &cfg.nmpc;
        let w = n.weights();
        Self {
            weights: [w.track_driver, w.track_automation, w.differential_torque],
            input_penalty: n.input_penalty,
            bound_margin: n.bound_margin,
            kappa: n.cantelli_kappa(),
            epsilon: n.chance_epsilon,
            horizon_steps: usize::try_from(n.horizon_steps).unwrap_or(usize::MAX),
            impedance_min: cfg.automation.impedance_min(),
            impedance_max: cfg.automation.impedance_max(),
        }
    }
}

/// The impedance-modulation problem with `Q` PC nodes and `NX = 2Q + 2` states (module
/// docs). Parameters (intents, driver impedance, weights) are set between updates.
#[derive(Debug, Clone, PartialEq)]
pub struct ImpedanceProblem<const Q: usize, const NX: usize> {
    model: ReducedModel,
    rule: PcRule<Q>,
    w: [f64; 3],
    r: f64,
    kappa: f64,
    epsilon: f64,
    /// The bounded parameterisation of `Z_A⁺` (module docs).
    bounds: BoundMap,
    /// `1/g` of Eq. 2.3b's input gain per channel.
    inv_gain: [f64; 2],
    /// `[θ_H, θ_A, τ_V]` over the horizon.
    intents: Table<3>,
    /// `[B̄_H, K̄_H, σ_B, σ_K]` over the horizon.
    driver: Table<4>,
    /// The tables' values on the solver's current prediction grid.
    grid: GridCache<Q>,
    /// Model constants of the stage kernels.
    consts: KernelConsts,
}

/// The smooth saturation `S` onto `[lo, hi]` per channel (module docs): the identity on
/// `[lo + m, hi − m]`, rational tails within the margins `m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundMap {
    /// Lower bounds `[B_A, K_A]` (with the PC back-off).
    pub lo: [f64; 2],
    /// Upper bounds.
    pub hi: [f64; 2],
    /// Margins `m = bound_margin · (hi − lo)`.
    pub m: [f64; 2],
}

impl BoundMap {
    /// The map of `[lo, hi]` per channel with margins `margin · (hi − lo)`; `None` unless
    /// `lo < hi`, both finite, and `0 < margin < 0.5`.
    pub fn new(lo: [f64; 2], hi: [f64; 2], margin: f64) -> Option<Self> {
        let ordered = (0..2).all(|i| lo[i].is_finite() && hi[i].is_finite() && lo[i] < hi[i]);
        if !(ordered && margin > 0.0 && margin < 0.5) {
            return None;
        }
        Some(Self {
            lo,
            hi,
            m: [margin * (hi[0] - lo[0]), margin * (hi[1] - lo[1])],
        })
    }

    /// `(S(ζ), S′(ζ))` of channel `i`: in `[lo, hi]` for every `ζ` (±∞ included), NaN stays NaN.
    #[inline(always)]
    pub fn saturate(&self, i: usize, zeta: f64) -> (f64, f64) {
        let (lo, hi, m) = (self.lo[i], self.hi[i], self.m[i]);
        if zeta < lo + m {
            let q = 1.0 / (1.0 + (lo + m - zeta) / m);
            (lo + m * q, q * q)
        } else if zeta > hi - m {
            let q = 1.0 / (1.0 + (zeta - (hi - m)) / m);
            (hi - m * q, q * q)
        } else {
            (zeta, 1.0)
        }
    }

    /// `true` if `ζ` lies beyond a bound itself (`S′ < 1/4`: deep in a margin, the commanded
    /// input saturated).
    #[inline]
    pub fn saturated(&self, i: usize, zeta: f64) -> bool {
        zeta < self.lo[i] || zeta > self.hi[i]
    }
}

/// Table values at one instant: intents `[θ_H, θ_A, τ_V]`, their rates, and the driver's
/// `[B̄_H, K̄_H, σ_B, σ_K]`.
type ExoParts = ([f64; 3], [f64; 3], [f64; 4]);

/// The kernels' grid instants ([`StageExo`]) at the stage times `τ_k` of the grid last
/// announced by [`OcpProblem::prepare_grid`]: the tables are interpolated `2(N + 1)` times per
/// grid instead of twice per stage and KKT evaluation (`k_max + 2` evaluations share the grid
/// at `t + h`). A stage call whose `t` is not bit-equal to the cached `τ_k` (or whose `k` is
/// out of range) computes the instant directly, so results never depend on the cache.
#[derive(Debug, Clone)]
struct GridCache<const Q: usize> {
    /// `τ_k` as the solver computes them, `t + k·Δτ`.
    times: Vec<f64>,
    stage: Vec<StageExo<Q>>,
    /// Valid entries (0 after a parameter change).
    len: usize,
}

impl<const Q: usize> GridCache<Q> {
    fn with_capacity(stages: usize) -> Self {
        let n = stages + 1;
        Self {
            times: vec![0.0; n],
            stage: vec![StageExo::default(); n],
            len: 0,
        }
    }

    /// The cached instant when `t` is the cached `τ_k`.
    #[inline]
    fn get(&self, k: usize, t: f64) -> Option<&StageExo<Q>> {
        if k < self.len && self.times[k].to_bits() == t.to_bits() {
            Some(&self.stage[k])
        } else {
            None
        }
    }
}

/// Derived data: two problems with the same parameters are equal whatever their caches hold.
impl<const Q: usize> PartialEq for GridCache<Q> {
    fn eq(&self, _other: &Self) -> bool {
        true
    }
}

impl<const Q: usize, const NX: usize> ImpedanceProblem<Q, NX> {
    /// Builds the problem. `Q` must be 1, 9 or 16 and `NX = 2Q + 2`; weights and penalties
    /// finite, weights `≥ 0`, penalties `> 0`, horizon `≥ 1`.
    pub fn new(model: ReducedModel, s: ProblemSettings) -> Result<Self, NmpcError> {
        if NX != 2 * Q + 2 {
            return Err(NmpcError::InvalidConfig("NX must equal 2Q + 2"));
        }
        let rule = PcRule::<Q>::new().ok_or(NmpcError::InvalidConfig("Q must be 1, 9 or 16"))?;
        Self::check_weights(s.weights)?;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !(pos(s.input_penalty) && pos(s.epsilon)) {
            return Err(NmpcError::InvalidConfig(
                "input penalty and ε must be finite and > 0",
            ));
        }
        if !(s.bound_margin.is_finite() && s.bound_margin > 0.0 && s.bound_margin < 0.5) {
            return Err(NmpcError::InvalidConfig("bound_margin must be in (0, 0.5)"));
        }
        if !(s.kappa.is_finite() && s.kappa >= 0.0) {
            return Err(NmpcError::InvalidConfig("κ must be finite and >= 0"));
        }
        if s.horizon_steps == 0 || s.horizon_steps > 100_000 {
            return Err(NmpcError::InvalidConfig(
                "horizon_steps must be in [1, 100000]",
            ));
        }
        let cap = s.horizon_steps + 2;
        let backoff = if Q == 1 { 0.0 } else { s.kappa * s.epsilon };
        let lo = [s.impedance_min[0] + backoff, s.impedance_min[1] + backoff];
        let bounds =
            BoundMap::new(lo, s.impedance_max, s.bound_margin).ok_or(NmpcError::InvalidConfig(
                "impedance bounds must be finite with min (+ the PC back-off κε) < max",
            ))?;
        let (_, gain) = model.impedance_map();
        if !gain.iter().all(|g| g.is_finite() && *g != 0.0) {
            return Err(NmpcError::InvalidConfig(
                "Eq. 2.3b's input gain must be finite and non-zero",
            ));
        }
        Ok(Self {
            model,
            rule,
            w: s.weights,
            r: s.input_penalty,
            kappa: s.kappa,
            epsilon: s.epsilon,
            bounds,
            inv_gain: [1.0 / gain[0], 1.0 / gain[1]],
            intents: Table::new(cap, model.dt, [0.0; 3]),
            driver: Table::new(cap, model.dt, [0.0; 4]),
            grid: GridCache::with_capacity(s.horizon_steps),
            consts: KernelConsts::new(&model),
        })
    }

    /// From a (validated) configuration: the reduced model, `[nmpc]`'s settings, and the
    /// driver's configured mean and σ as the initial impedance estimate (held constant).
    pub fn from_config(cfg: &RigConfig) -> Result<Self, NmpcError> {
        let model = ReducedModel::from_config(cfg)?;
        let mut p = Self::new(model, ProblemSettings::from_config(cfg))?;
        let d = &cfg.driver;
        p.set_driver_impedance(
            0.0,
            [d.mean_damping_nms_per_rad, d.mean_stiffness_nm_per_rad],
            [d.damping_sigma_nms_per_rad, d.stiffness_sigma_nm_per_rad],
            None,
        )?;
        Ok(p)
    }

    fn check_weights(w: [f64; 3]) -> Result<(), NmpcError> {
        if w.iter().all(|v| v.is_finite() && *v >= 0.0) {
            Ok(())
        } else {
            Err(NmpcError::InvalidConfig("weights must be finite and >= 0"))
        }
    }

    /// The Cantelli back-off `κ √(Var[Z_A⁺] + ε²)` of the PC variant; 0 for the nominal
    /// problem. `Var[Z_A⁺] = 0`: `Z_A` obeys Eq. 2.3b, which the uncertain `Z_H` does not
    /// enter, and `Γ_A` is one open-loop sequence for all realisations (docs/nmpc.md §4).
    pub fn chance_backoff(&self) -> f64 {
        if Q == 1 {
            0.0
        } else {
            let var_za = 0.0;
            self.kappa * (var_za + self.epsilon * self.epsilon).sqrt()
        }
    }

    /// The reduced model.
    pub fn model(&self) -> &ReducedModel {
        &self.model
    }

    /// The PC rule (nodes, weights, projection).
    pub fn rule(&self) -> &PcRule<Q> {
        &self.rule
    }

    /// `[w_1, w_2, w_3]` in force.
    pub fn weights(&self) -> [f64; 3] {
        self.w
    }

    /// Sets the weights in force (e.g. on a change of scheme).
    pub fn set_weights(&mut self, w: &SchemeWeights) -> Result<(), NmpcError> {
        let w = [w.track_driver, w.track_automation, w.differential_torque];
        Self::check_weights(w)?;
        self.w = w;
        Ok(())
    }

    /// Predicted intents as samples at `t0 + j·T_s` (`θ_H`, `θ_A`; a shorter slice is held
    /// at its last value) and a constant road torque `τ_V`. Rates are the slopes between
    /// samples. Non-finite or empty input is rejected and leaves the parameters unchanged.
    pub fn set_intents(
        &mut self,
        t0: f64,
        theta_h: &[f64],
        theta_a: &[f64],
        tau_v: f64,
    ) -> Result<(), NmpcError> {
        let tv = [tau_v];
        self.grid.len = 0;
        if self.intents.fill_from(t0, [theta_h, theta_a, &tv]) {
            Ok(())
        } else {
            Err(NmpcError::NonFiniteInput("intents"))
        }
    }

    /// Predicted `[θ_H, θ_A, τ_V]` from a function of time, sampled at `t0 + j·T_s`.
    pub fn set_intents_with(
        &mut self,
        t0: f64,
        f: impl FnMut(f64) -> [f64; 3],
    ) -> Result<(), NmpcError> {
        self.grid.len = 0;
        if self.intents.fill_with(t0, f) {
            Ok(())
        } else {
            Err(NmpcError::NonFiniteInput("intents"))
        }
    }

    /// The driver's impedance estimate at `t0`: mean `[B̄_H, K̄_H]`, standard deviations
    /// `[σ_B, σ_K]`, and the driver's command `Γ_H` (`None`: the estimate is held). Over the
    /// horizon the mean follows Eq. 2.3a without noise, `Z̄(t) = Z_∞ + (Z̄ − Z_∞) e^{α(t−t0)}`
    /// with `Z_∞ = −β Γ_H / α`, and σ decays as `e^{α(t−t0)}` (initial-value uncertainty).
    pub fn set_driver_impedance(
        &mut self,
        t0: f64,
        mean: [f64; 2],
        sigma: [f64; 2],
        gamma_h: Option<[f64; 2]>,
    ) -> Result<(), NmpcError> {
        if !(mean.iter().all(|v| v.is_finite())
            && sigma.iter().all(|v| v.is_finite() && *v >= 0.0)
            && gamma_h.is_none_or(|g| g.iter().all(|v| v.is_finite())))
        {
            return Err(NmpcError::NonFiniteInput("driver impedance"));
        }
        let (a, b) = (self.model.alpha_h, self.model.beta_h);
        let z_inf = match gamma_h {
            None => mean,
            Some(g) => [-b[0] * g[0] / a[0], -b[1] * g[1] / a[1]],
        };
        self.grid.len = 0;
        let ok = self.driver.fill_with(t0, |t| {
            let dt = t - t0;
            let (e0, e1) = ((a[0] * dt).exp(), (a[1] * dt).exp());
            [
                z_inf[0] + (mean[0] - z_inf[0]) * e0,
                z_inf[1] + (mean[1] - z_inf[1]) * e1,
                sigma[0] * e0,
                sigma[1] * e1,
            ]
        });
        if ok {
            Ok(())
        } else {
            Err(NmpcError::NonFiniteInput("driver impedance"))
        }
    }

    /// The driver's predicted mean `[B̄_H, K̄_H]` and σ `[σ_B, σ_K]` at time `t` (as
    /// interpolated from the table set by [`Self::set_driver_impedance`]).
    pub fn driver_impedance_at(&self, t: f64) -> ([f64; 2], [f64; 2]) {
        let dv = self.driver.values_at(t);
        ([dv[0], dv[1]], [dv[2], dv[3]])
    }

    /// The exogenous signals of node `q` at time `t`.
    #[inline]
    pub fn node_exo(&self, t: f64, q: usize) -> Exo {
        let (iv, ir) = self.intents.at(t);
        let dv = self.driver.values_at(t);
        let xi = self.rule.nodes[q.min(Q - 1)];
        Exo {
            theta_h: iv[0],
            theta_h_rate: ir[0],
            theta_a: iv[1],
            theta_a_rate: ir[1],
            tau_v: iv[2],
            b_h: dv[0] + dv[2] * xi[0],
            k_h: dv[1] + dv[3] * xi[1],
        }
    }

    #[inline]
    fn exo_parts(&self, t: f64) -> ExoParts {
        let (iv, ir) = self.intents.at(t);
        (iv, ir, self.driver.values_at(t))
    }

    #[inline]
    fn exo_of(&self, iv: &[f64; 3], ir: &[f64; 3], dv: &[f64; 4], q: usize) -> Exo {
        let xi = self.rule.nodes[q];
        Exo {
            theta_h: iv[0],
            theta_h_rate: ir[0],
            theta_a: iv[1],
            theta_a_rate: ir[1],
            tau_v: iv[2],
            b_h: dv[0] + dv[2] * xi[0],
            k_h: dv[1] + dv[3] * xi[1],
        }
    }

    /// The problem state for a measurement: every node starts at the inertia-weighted
    /// angle and rate `(J_w θ_SW + J_c θ_S)/J` (the rigid-body coordinate of the reduction;
    /// the torsion mode is orthogonal to it). `None` if the measurement is not finite.
    pub fn state_from(&self, m: &Measurement) -> Option<[f64; NX]> {
        if !m.is_finite() {
            return None;
        }
        let (jw, jc) = (self.model.j_wheel, self.model.j_column);
        let ij = 1.0 / self.model.inertia();
        let theta = (jw * m.wheel_angle_rad + jc * m.column_angle_rad) * ij;
        let omega = (jw * m.wheel_rate_rad_per_s + jc * m.column_rate_rad_per_s) * ij;
        let mut x = [0.0; NX];
        for q in 0..Q {
            x[q] = theta;
            x[Q + q] = omega;
        }
        x[2 * Q] = m.z_a[0];
        x[2 * Q + 1] = m.z_a[1];
        Some(x)
    }

    /// Continuous-time derivative of the state (the reduced model's ODE), for
    /// `Cgmres::update_with_state_derivative` (seed Alg. 2's `ẋ`).
    pub fn state_derivative(&self, t: f64, x: &[f64; NX], u: &[f64; NU]) -> [f64; NX] {
        let (iv, ir, dv) = self.exo_parts(t);
        let z_a = [x[2 * Q], x[2 * Q + 1]];
        let mut d = [0.0; NX];
        for q in 0..Q {
            let e = self.exo_of(&iv, &ir, &dv, q);
            d[q] = x[Q + q];
            d[Q + q] = self.model.acceleration(x[q], x[Q + q], z_a, &e);
        }
        let (a, b) = (self.model.alpha_a, self.model.beta_a);
        let gamma = self.input_of(z_a, u);
        d[2 * Q] = a[0] * z_a[0] + b[0] * gamma[0];
        d[2 * Q + 1] = a[1] * z_a[1] + b[1] * gamma[1];
        d
    }

    /// The saturation onto Z_A's bounds (with the PC back-off).
    pub fn bounds(&self) -> &BoundMap {
        &self.bounds
    }

    /// `Z_A⁺ = S(e^{αΔτ} Z_A + g v)` per gain, with `S′`: always within [`Self::bounds`].
    #[inline(always)]
    fn impedance_and_slope(&self, z_a: [f64; 2], u: &[f64; NU]) -> ([f64; 2], [f64; 2]) {
        let (decay, gain) = self.model.impedance_map();
        let (z0, s0) = self.bounds.saturate(0, decay[0] * z_a[0] + gain[0] * u[0]);
        let (z1, s1) = self.bounds.saturate(1, decay[1] * z_a[1] + gain[1] * u[1]);
        ([z0, z1], [s0, s1])
    }

    /// `Z_A⁺ = [B_A⁺, K_A⁺]` after a stage from `z_a` with the commanded input `u`: always
    /// within [`Self::bounds`].
    #[inline]
    pub fn impedance_after(&self, z_a: [f64; 2], u: &[f64; NU]) -> [f64; 2] {
        self.impedance_and_slope(z_a, u).0
    }

    /// The applied `Γ_A`: the input that takes `z_a` to [`Self::impedance_after`] under
    /// Eq. 2.3b (the commanded `u` itself while `ζ` stays inside the margins).
    #[inline]
    pub fn input_of(&self, z_a: [f64; 2], u: &[f64; NU]) -> [f64; 2] {
        let (decay, _) = self.model.impedance_map();
        let z = self.impedance_after(z_a, u);
        [
            (z[0] - decay[0] * z_a[0]) * self.inv_gain[0],
            (z[1] - decay[1] * z_a[1]) * self.inv_gain[1],
        ]
    }

    /// Which gains' commanded `ζ = e^{αΔτ} Z_A + g v` lies beyond a bound (saturated).
    pub fn saturated(&self, z_a: [f64; 2], u: &[f64; NU]) -> [bool; 2] {
        let (decay, gain) = self.model.impedance_map();
        [
            self.bounds.saturated(0, decay[0] * z_a[0] + gain[0] * u[0]),
            self.bounds.saturated(1, decay[1] * z_a[1] + gain[1] * u[1]),
        ]
    }

    /// One step of the discrete prediction map `x⁺ = Φ(t, x, u)`.
    pub fn step(&self, t: f64, x: &[f64; NX], u: &[f64; NU]) -> [f64; NX] {
        let mut out = *x;
        let (iv, ir, dv) = self.exo_parts(t + 0.5 * self.model.dt);
        let z_a = [x[2 * Q], x[2 * Q + 1]];
        for q in 0..Q {
            let e = self.exo_of(&iv, &ir, &dv, q);
            let (th, om) = self.model.step_mech(x[q], x[Q + q], z_a, &e);
            out[q] = th;
            out[Q + q] = om;
        }
        let z = self.impedance_after(z_a, u);
        out[2 * Q] = z[0];
        out[2 * Q + 1] = z[1];
        out
    }

    /// PC mean and variance of the predicted angle θ (`c_0`, `Σ_{k≥1} c_k²`).
    pub fn angle_moments(&self, x: &[f64; NX]) -> (f64, f64) {
        let mut th = [0.0; Q];
        th.copy_from_slice(&x[..Q]);
        self.rule.moments(&th)
    }

    /// PC mean and variance of the quasi-static sensor torque τ_T at `(t, x)`.
    pub fn torque_moments(&self, t: f64, x: &[f64; NX]) -> (f64, f64) {
        let (iv, ir, dv) = self.exo_parts(t);
        let z_a = [x[2 * Q], x[2 * Q + 1]];
        let mut tau = [0.0; Q];
        for (q, tq) in tau.iter_mut().enumerate() {
            let e = self.exo_of(&iv, &ir, &dv, q);
            *tq = self.model.sensor_torque(x[q], x[Q + q], z_a, &e).0;
        }
        self.rule.moments(&tau)
    }

    /// A stage guess that holds `Z_A`: `Γ_A = −αZ_A/β` (exact under the ZOH, inside the
    /// margins).
    pub fn stage_guess(&self, z_a: [f64; 2]) -> [f64; NU] {
        self.model.holding_input(z_a)
    }

    /// State part of the stage cost `ℓ(x, t)` and its gradient.
    #[inline]
    fn state_cost(&self, t: f64, x: &[f64; NX], grad: &mut [f64; NX]) -> f64 {
        self.state_cost_with(&self.exo_parts(t), x, grad)
    }

    /// [`Self::state_cost`] with the table values at `t` given.
    #[inline(always)]
    fn state_cost_with(&self, at: &ExoParts, x: &[f64; NX], grad: &mut [f64; NX]) -> f64 {
        let (iv, ir, dv) = at;
        let [w1, w2, w3] = self.w;
        let z_a = [x[2 * Q], x[2 * Q + 1]];
        let mut tau = [0.0; Q];
        let mut dtau = [[0.0; 4]; Q];
        for q in 0..Q {
            let e = self.exo_of(iv, ir, dv, q);
            let (v, d) = self.model.sensor_torque(x[q], x[Q + q], z_a, &e);
            tau[q] = v;
            dtau[q] = d;
        }
        let g = &self.rule.gram;
        let qw = &self.rule.weights;
        let (th_h, th_a) = (iv[0], iv[1]);
        let lin = w1 * th_h + w2 * th_a;
        let mut val_th = 0.0;
        let mut val_tau = 0.0;
        let mut lin_th = 0.0;
        let (mut g_ba, mut g_ka) = (0.0, 0.0);
        for a in 0..Q {
            let (mut gth, mut gtau) = (0.0, 0.0);
            for b in 0..Q {
                gth += g[a][b] * x[b];
                gtau += g[a][b] * tau[b];
            }
            val_th += x[a] * gth;
            val_tau += tau[a] * gtau;
            lin_th += qw[a] * x[a];
            let y = w3 * gtau;
            grad[a] = (w1 + w2) * gth - lin * qw[a] + y * dtau[a][0];
            grad[Q + a] = y * dtau[a][1];
            g_ba += y * dtau[a][2];
            g_ka += y * dtau[a][3];
        }
        grad[2 * Q] = g_ba;
        grad[2 * Q + 1] = g_ka;
        0.5 * ((w1 + w2) * val_th - 2.0 * lin * lin_th
            + w1 * th_h * th_h
            + w2 * th_a * th_a
            + w3 * val_tau)
    }

    /// [`OcpProblem::dynamics`] with the table values of the mid-step given.
    #[inline(always)]
    fn dynamics_with(&self, mid: &ExoParts, x: &[f64; NX], u: &[f64; NU], dx: &mut [f64; NX]) {
        let ih = self.model.inv_step();
        let (iv, ir, dv) = mid;
        let z_a = [x[2 * Q], x[2 * Q + 1]];
        for q in 0..Q {
            let e = self.exo_of(iv, ir, dv, q);
            let (th, om) = self.model.step_mech(x[q], x[Q + q], z_a, &e);
            dx[q] = (th - x[q]) * ih;
            dx[Q + q] = (om - x[Q + q]) * ih;
        }
        let z = self.impedance_after(z_a, u);
        dx[2 * Q] = (z[0] - z_a[0]) * ih;
        dx[2 * Q + 1] = (z[1] - z_a[1]) * ih;
    }

    /// [`OcpProblem::hx_hu`] with the table values at `t` (`at`) and at the mid-step
    /// (`mid`) given.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn hx_hu_with(
        &self,
        at: &ExoParts,
        mid: &ExoParts,
        x: &[f64; NX],
        u: &[f64; NU],
        lambda: &[f64; NX],
        hx: &mut [f64; NX],
        hu: &mut [f64; NU],
    ) {
        let ih = self.model.inv_step();
        self.state_cost_with(at, x, hx);
        let (iv, ir, dv) = mid;
        let z_a = [x[2 * Q], x[2 * Q + 1]];
        let (mut s_ba, mut s_ka) = (0.0, 0.0);
        for q in 0..Q {
            let e = self.exo_of(iv, ir, dv, q);
            let (_, a) = self.model.step_and_adjoint_mech(
                x[q],
                x[Q + q],
                z_a,
                &e,
                [lambda[q], lambda[Q + q]],
            );
            hx[q] += (a[0] - lambda[q]) * ih;
            hx[Q + q] += (a[1] - lambda[Q + q]) * ih;
            s_ba += a[2];
            s_ka += a[3];
        }
        // Z⁺ = S(e^{αΔτ} Z_A + g v): ∂Z⁺/∂Z_A = S′ e^{αΔτ}, ∂Z⁺/∂v = S′ g.
        let (decay, gain) = self.model.impedance_map();
        let (_, slope) = self.impedance_and_slope(z_a, u);
        let s_z = [s_ba, s_ka];
        for i in 0..2 {
            let lz = lambda[2 * Q + i];
            hx[2 * Q + i] += (lz * slope[i] * decay[i] + s_z[i] - lz) * ih;
            hu[i] = self.r * u[i] + lz * ih * slope[i] * gain[i];
        }
    }

    /// [`OcpProblem::hu`], which does not depend on `t`: `∂H/∂v = R v + λ_Z S′ g / Δτ`.
    #[inline(always)]
    fn hu_at(&self, x: &[f64; NX], u: &[f64; NU], lambda: &[f64; NX], hu: &mut [f64; NU]) {
        let ih = self.model.inv_step();
        let (_, gain) = self.model.impedance_map();
        let (_, slope) = self.impedance_and_slope([x[2 * Q], x[2 * Q + 1]], u);
        for i in 0..2 {
            hu[i] = self.r * u[i] + lambda[2 * Q + i] * ih * slope[i] * gain[i];
        }
    }

    /// [`OcpProblem::terminal_gradient`] with the table values at `t` given.
    #[inline(always)]
    fn terminal_gradient_with(&self, at: &ExoParts, x: &[f64; NX], phix: &mut [f64; NX]) {
        self.state_cost_with(at, x, phix);
        let h = self.model.dt;
        for v in phix.iter_mut() {
            *v *= h;
        }
    }
}

impl<const Q: usize, const NX: usize> OcpProblem<NX, NU> for ImpedanceProblem<Q, NX> {
    type StageMemo = StageMemo<Q>;

    #[inline]
    fn dynamics(&self, t: f64, x: &[f64; NX], u: &[f64; NU], dx: &mut [f64; NX]) {
        self.dynamics_with(&self.exo_parts(t + 0.5 * self.model.dt), x, u, dx);
    }

    fn hx(&self, t: f64, x: &[f64; NX], u: &[f64; NU], lambda: &[f64; NX], hx: &mut [f64; NX]) {
        let mut hu = [0.0; NU];
        self.hx_hu(t, x, u, lambda, hx, &mut hu);
    }

    fn hu(&self, _t: f64, x: &[f64; NX], u: &[f64; NU], lambda: &[f64; NX], hu: &mut [f64; NU]) {
        self.hu_at(x, u, lambda, hu);
    }

    #[inline]
    fn hx_hu(
        &self,
        t: f64,
        x: &[f64; NX],
        u: &[f64; NU],
        lambda: &[f64; NX],
        hx: &mut [f64; NX],
        hu: &mut [f64; NU],
    ) {
        let at = self.exo_parts(t);
        let mid = self.exo_parts(t + 0.5 * self.model.dt);
        self.hx_hu_with(&at, &mid, x, u, lambda, hx, hu);
    }

    fn terminal_gradient(&self, t: f64, x: &[f64; NX], phix: &mut [f64; NX]) {
        self.terminal_gradient_with(&self.exo_parts(t), x, phix);
    }

    /// Fills the [`GridCache`]: the instants at `τ_k`, `k = 0 … N` (as many as the capacity
    /// sized by `horizon_steps` holds).
    fn prepare_grid(&mut self, t: f64, dtau: f64, n_stages: usize) {
        let n = n_stages.saturating_add(1).min(self.grid.times.len());
        for k in 0..n {
            let tk = t + k as f64 * dtau;
            self.grid.times[k] = tk;
            self.grid.stage[k] = self.stage_exo(tk);
        }
        self.grid.len = n;
    }

    #[inline(always)]
    fn stage_terminal_gradient(&self, k: usize, t: f64, x: &[f64; NX], phix: &mut [f64; NX]) {
        let mut scratch = None;
        let e = self.stage_exo_at(k, t, &mut scratch);
        self.cost_kernel(&e.cost, x, phix);
        let h = self.model.dt;
        for v in phix.iter_mut() {
            *v *= h;
        }
    }

    #[inline(always)]
    fn stage_forward(
        &self,
        k: usize,
        t: f64,
        dtau: f64,
        x: &[f64; NX],
        u: &[f64; NU],
        x_next: &mut [f64; NX],
        memo: &mut StageMemo<Q>,
    ) {
        let mut scratch = None;
        let e = self.stage_exo_at(k, t, &mut scratch);
        self.forward_kernel(&e.mech, x, u, x_next, memo);
        let r = dtau * self.consts.inv_step();
        if r != 1.0 {
            // The solver's step is not the model's: its Euler step on f = (Φ − x)/T_s.
            for i in 0..NX {
                x_next[i] = x[i] + r * (x_next[i] - x[i]);
            }
        }
    }

    /// Three sweeps at the model's step (bit for bit the stage-by-stage rollout, see
    /// `forward_rollout_kernel`); the default's loop otherwise.
    #[inline(always)]
    fn forward_rollout(
        &self,
        t: f64,
        dtau: f64,
        x0: &[f64; NX],
        u: &[[f64; NU]],
        xs: &mut [[f64; NX]],
        memo: &mut [StageMemo<Q>],
    ) {
        if dtau * self.consts.inv_step() == 1.0 {
            self.forward_rollout_kernel(t, dtau, x0, u, xs, memo);
        } else {
            rig_cgmres::stage_by_stage_rollout(self, t, dtau, x0, u, xs, memo);
        }
    }

    #[inline(always)]
    fn stage_backward(
        &self,
        k: usize,
        t: f64,
        dtau: f64,
        x: &[f64; NX],
        x_next: &[f64; NX],
        memo: &StageMemo<Q>,
        u: &[f64; NU],
        lambda_next: &[f64; NX],
        lambda: &mut [f64; NX],
        hu: &mut [f64; NU],
    ) {
        let mut scratch = None;
        let e = self.stage_exo_at(k, t, &mut scratch);
        if dtau * self.consts.inv_step() == 1.0 {
            self.backward_kernel(e, dtau, x, x_next, memo, u, lambda_next, lambda, hu);
        } else {
            // With a foreign step the forward's x_next is the Euler point, not Φ: recompute Φ.
            let (mut phi, mut m) = ([0.0; NX], StageMemo::default());
            self.forward_kernel(&e.mech, x, u, &mut phi, &mut m);
            self.backward_kernel(e, dtau, x, &phi, &m, u, lambda_next, lambda, hu);
        }
    }

    #[inline(always)]
    fn stage_first_hu(
        &self,
        _t: f64,
        _x: &[f64; NX],
        _x_next: &[f64; NX],
        memo: &StageMemo<Q>,
        u: &[f64; NU],
        lambda_next: &[f64; NX],
        hu: &mut [f64; NU],
    ) {
        self.first_hu_kernel(memo, u, lambda_next, hu);
    }
}

impl<const Q: usize, const NX: usize> OcpCost<NX, NU> for ImpedanceProblem<Q, NX> {
    fn stage_lagrangian(&self, t: f64, x: &[f64; NX], u: &[f64; NU]) -> f64 {
        let mut grad = [0.0; NX];
        self.state_cost(t, x, &mut grad) + 0.5 * self.r * (u[0] * u[0] + u[1] * u[1])
    }

    fn terminal_cost(&self, t: f64, x: &[f64; NX]) -> f64 {
        let mut grad = [0.0; NX];
        self.model.dt * self.state_cost(t, x, &mut grad)
    }
}
