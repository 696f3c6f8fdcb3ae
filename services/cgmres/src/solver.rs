//! The continuation / forward-difference GMRES solver (seed §2.3.1-2.3.3, Eq. 2.20-2.23,
//! Alg. 1-2; Appendix Eq. 6.10-6.16).

use thiserror::Error;

use crate::gmres::{GmresReport, GmresWorkspace, norm};
use crate::problem::OcpProblem;

/// Prediction-horizon length as a function of the time elapsed since [`Cgmres::init`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Horizon {
    /// Constant length `T` (s).
    Fixed {
        /// Horizon length `T` (s), `> 0`.
        length: f64,
    },
    /// Smoothly growing `T(t) = T_f (1 − e^{−α (t − t_0)})`: starts at zero, where the KKT
    /// conditions decouple and the initial solve is easy, and approaches `T_f`.
    Growing {
        /// Final length `T_f` (s), `> 0`.
        final_length: f64,
        /// Growth rate `α` (1/s), `> 0`.
        rate: f64,
    },
}

impl Horizon {
    /// Horizon length after `elapsed` seconds (negative `elapsed` counts as zero).
    #[inline]
    pub fn length(&self, elapsed: f64) -> f64 {
        match *self {
            Horizon::Fixed { length } => length,
            Horizon::Growing { final_length, rate } => {
                final_length * (1.0 - (-rate * elapsed.max(0.0)).exp())
            }
        }
    }

    fn is_valid(&self) -> bool {
        match *self {
            Horizon::Fixed { length } => length.is_finite() && length > 0.0,
            Horizon::Growing { final_length, rate } => {
                final_length.is_finite() && final_length > 0.0 && rate.is_finite() && rate > 0.0
            }
        }
    }
}

/// Solver settings. Build with [`CgmresConfig::new`] and adjust the public fields.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CgmresConfig {
    /// Number of prediction stages `N` (seed `N_p`), `≥ 1`. Unknowns: `N·NU`.
    pub n_stages: usize,
    /// Horizon `T` or `T(t)`; the prediction step is `Δτ = T/N`.
    pub horizon: Horizon,
    /// GMRES iteration budget per update (seed `I_max`), `≥ 1`; clamped to `N·NU`.
    pub k_max: usize,
    /// Stabilisation `ζ` in `A_s = −ζ I` (seed Eq. 2.20), `> 0`. Default `1/T_s`.
    pub zeta: f64,
    /// Forward-difference step `h` (seed Eq. 2.23c), `> 0`. Default `1e-8` (f64).
    pub fd_step: f64,
    /// Relative GMRES tolerance; `0` (default) always runs the full `k_max` budget, which
    /// keeps the update time deterministic.
    pub gmres_tol: f64,
    /// `δ`: the initial Newton-GMRES solve stops once `‖F‖ ≤ δ` (seed Alg. 2, line 3).
    pub init_tol: f64,
    /// Newton iterations allowed in [`Cgmres::init`].
    pub init_max_newton: usize,
    /// GMRES budget per Newton step in [`Cgmres::init`]; `None` = `N·NU` (exact Newton step).
    pub init_k_max: Option<usize>,
    /// [`UpdateStatus::diverging`] is raised when `‖F‖` exceeds this.
    pub divergence_norm: f64,
}

impl CgmresConfig {
    /// Defaults for `n_stages` stages, horizon `horizon` and controller sampling period
    /// `sampling_period` (`ζ = 1/T_s`, `k_max = 10`, `h = 1e-8`, `δ = 1e-6`, 50 Newton steps,
    /// divergence at `‖F‖ > 1e6`).
    pub fn new(n_stages: usize, horizon: Horizon, sampling_period: f64) -> Self {
        Self {
            n_stages,
            horizon,
            k_max: 10,
            zeta: 1.0 / sampling_period,
            fd_step: 1e-8,
            gmres_tol: 0.0,
            init_tol: 1e-6,
            init_max_newton: 50,
            init_k_max: None,
            divergence_norm: 1e6,
        }
    }

    fn validate(&self) -> Result<(), CgmresError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.n_stages == 0 {
            return Err(CgmresError::InvalidConfig("n_stages must be >= 1"));
        }
        if self.k_max == 0 {
            return Err(CgmresError::InvalidConfig("k_max must be >= 1"));
        }
        if !self.horizon.is_valid() {
            return Err(CgmresError::InvalidConfig(
                "horizon lengths and rate must be finite and > 0",
            ));
        }
        if !pos(self.zeta) {
            return Err(CgmresError::InvalidConfig("zeta must be finite and > 0"));
        }
        if !pos(self.fd_step) {
            return Err(CgmresError::InvalidConfig("fd_step must be finite and > 0"));
        }
        if !(self.gmres_tol.is_finite() && self.gmres_tol >= 0.0) {
            return Err(CgmresError::InvalidConfig(
                "gmres_tol must be finite and >= 0",
            ));
        }
        if !pos(self.init_tol) {
            return Err(CgmresError::InvalidConfig(
                "init_tol must be finite and > 0",
            ));
        }
        if self.init_k_max == Some(0) {
            return Err(CgmresError::InvalidConfig("init_k_max must be >= 1"));
        }
        if self.divergence_norm.is_nan() || self.divergence_norm <= 0.0 {
            return Err(CgmresError::InvalidConfig("divergence_norm must be > 0"));
        }
        Ok(())
    }
}

/// Errors of the solver. After any error from [`Cgmres::update`] the solution `U` and its
/// rate `U̇` are exactly as before the call.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum CgmresError {
    /// A configuration value is out of range.
    #[error("invalid C/GMRES configuration: {0}")]
    InvalidConfig(&'static str),
    /// An argument (`t`, `x0`, `ẋ0`, `dt`) is NaN/infinite or `dt ≤ 0`.
    #[error("non-finite or out-of-range input: {0}")]
    NonFiniteInput(&'static str),
    /// The KKT residual, the GMRES solve or the updated solution became non-finite.
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
    /// [`Cgmres::update`] was called before [`Cgmres::init`].
    #[error("update called before init")]
    NotInitialised,
    /// The initial Newton-GMRES solve did not reach `‖F‖ ≤ δ`; the solver keeps its best
    /// iterate and is usable, at the caller's risk.
    #[error("initial Newton-GMRES stopped at ||F|| = {kkt_norm:e} after {iterations} iterations")]
    InitNotConverged {
        /// `‖F‖` at the last iterate.
        kkt_norm: f64,
        /// Newton iterations performed.
        iterations: usize,
    },
}

/// Result of [`Cgmres::init`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitReport {
    /// `‖F(U, x_0, t_0)‖` at the returned iterate (`≤ δ`).
    pub kkt_norm: f64,
    /// Newton iterations performed.
    pub newton_iterations: usize,
    /// Total GMRES iterations over all Newton steps.
    pub gmres_iterations: usize,
}

/// Status of one continuation update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateStatus {
    /// `‖F(U, x_0, t)‖` of the incoming solution at the current state (the optimality error
    /// the continuation drives to zero, computed for free inside the update).
    pub kkt_norm: f64,
    /// GMRES iterations used (≤ `k_max`).
    pub gmres_iterations: usize,
    /// `‖r_0‖` of the warm-started `U̇`.
    pub gmres_initial_residual: f64,
    /// Final GMRES residual estimate `ρ` (seed Alg. 1).
    pub gmres_residual: f64,
    /// Horizon length `T(t)` used in this update.
    pub horizon: f64,
    /// `true` when `kkt_norm` exceeds [`CgmresConfig::divergence_norm`].
    pub diverging: bool,
}

/// C/GMRES solver for an [`OcpProblem`] with `NX` states and `NU` stage unknowns, single
/// shooting: `U = [u_0; …; u_{N−1}] ∈ ℝ^{N·NU}`.
///
/// All workspaces are allocated in [`Cgmres::new`]; [`Cgmres::update`] and
/// [`Cgmres::update_with_state_derivative`] never allocate (checked by `tests/no_alloc.rs`).
/// One update costs `k_max + 3` evaluations of `F` plus the Arnoldi process.
#[derive(Debug, Clone)]
pub struct Cgmres<P: OcpProblem<NX, NU>, const NX: usize, const NU: usize> {
    problem: P,
    cfg: CgmresConfig,
    n: usize,
    t0: f64,
    initialised: bool,
    u: Vec<[f64; NU]>,
    du: Vec<f64>,
    du_new: Vec<f64>,
    u_tmp: Vec<[f64; NU]>,
    f0: Vec<f64>,
    f1: Vec<f64>,
    f2: Vec<f64>,
    r0: Vec<f64>,
    xs: Vec<[f64; NX]>,
    memo: Vec<P::StageMemo>,
    gmres: GmresWorkspace,
}

/// Evaluates the KKT vector `F(U, x_0, t)` (seed Eq. 6.8 / 2.17a) by a forward state rollout
/// (Eq. 6.2-6.3) and a backward costate rollout (Eq. 6.4-6.5, with `λ_{k+1}` in `H`).
///
/// Calls the `stage_*` methods; for the problem's caches to apply, `(t, dtau)` should be the
/// grid of the last [`OcpProblem::prepare_grid`] (every caller below prepares it).
#[inline]
#[allow(clippy::too_many_arguments)]
fn eval_kkt<P, const NX: usize, const NU: usize>(
    problem: &P,
    t: f64,
    dtau: f64,
    x0: &[f64; NX],
    u: &[[f64; NU]],
    xs: &mut [[f64; NX]],
    memo: &mut [P::StageMemo],
    out: &mut [f64],
) where
    P: OcpProblem<NX, NU>,
{
    let n_st = u.len();
    let (outs, _) = out.as_chunks_mut::<NU>();
    problem.forward_rollout(t, dtau, x0, u, xs, memo);
    let mut lmd = [0.0; NX];
    problem.stage_terminal_gradient(n_st, t + n_st as f64 * dtau, &xs[n_st], &mut lmd);
    let mut prev = [0.0; NX];
    for k in (1..n_st).rev() {
        let tk = t + k as f64 * dtau;
        prev.copy_from_slice(&lmd);
        problem.stage_backward(
            k,
            tk,
            dtau,
            &xs[k],
            &xs[k + 1],
            &memo[k],
            &u[k],
            &prev,
            &mut lmd,
            &mut outs[k],
        );
    }
    problem.stage_first_hu(t, &xs[0], &xs[1], &memo[0], &u[0], &lmd, &mut outs[0]);
}

#[inline]
fn perturb<const NU: usize>(u: &[[f64; NU]], h: f64, v: &[f64], out: &mut [[f64; NU]]) {
    for ((o, ui), vi) in out
        .as_flattened_mut()
        .iter_mut()
        .zip(u.as_flattened())
        .zip(v)
    {
        *o = ui + h * vi;
    }
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl<P, const NX: usize, const NU: usize> Cgmres<P, NX, NU>
where
    P: OcpProblem<NX, NU>,
{
    /// Validates `cfg` and allocates every workspace. The solution starts at zero; set a guess
    /// with [`Self::set_stage_guess`] or [`Self::solution_mut`], then call [`Self::init`].
    pub fn new(problem: P, cfg: CgmresConfig) -> Result<Self, CgmresError> {
        cfg.validate()?;
        if NU == 0 {
            return Err(CgmresError::InvalidConfig("NU must be >= 1"));
        }
        let n_st = cfg.n_stages;
        let n = n_st * NU;
        let k_cap = cfg.k_max.max(cfg.init_k_max.unwrap_or(n)).min(n);
        Ok(Self {
            problem,
            cfg,
            n,
            t0: 0.0,
            initialised: false,
            u: vec![[0.0; NU]; n_st],
            du: vec![0.0; n],
            du_new: vec![0.0; n],
            u_tmp: vec![[0.0; NU]; n_st],
            f0: vec![0.0; n],
            f1: vec![0.0; n],
            f2: vec![0.0; n],
            r0: vec![0.0; n],
            xs: vec![[0.0; NX]; n_st + 1],
            memo: vec![P::StageMemo::default(); n_st],
            gmres: GmresWorkspace::new(n, k_cap),
        })
    }

    /// The problem (parameters `p` of `f(x, u, p, t)` live here).
    pub fn problem(&self) -> &P {
        &self.problem
    }

    /// Mutable access to the problem, e.g. to update exogenous signals between updates.
    pub fn problem_mut(&mut self) -> &mut P {
        &mut self.problem
    }

    /// The configuration.
    pub fn config(&self) -> &CgmresConfig {
        &self.cfg
    }

    /// Number of unknowns `N·NU`.
    pub fn dim(&self) -> usize {
        self.n
    }

    /// Horizon length `T(t)` at absolute time `t` (growth counts from the `init` time).
    pub fn horizon_length(&self, t: f64) -> f64 {
        self.cfg.horizon.length(t - self.t0)
    }

    /// The stacked solution `U`, one `[f64; NU]` per stage.
    pub fn solution(&self) -> &[[f64; NU]] {
        &self.u
    }

    /// Mutable stacked solution (for initial guesses or shifting).
    pub fn solution_mut(&mut self) -> &mut [[f64; NU]] {
        &mut self.u
    }

    /// The current rate `U̇` (warm start of the next GMRES solve).
    pub fn solution_rate(&self) -> &[f64] {
        &self.du
    }

    /// Sets every stage of `U` to `guess` and clears `U̇`.
    pub fn set_stage_guess(&mut self, guess: &[f64; NU]) {
        self.u.fill(*guess);
        self.du.fill(0.0);
    }

    /// Zeroes the warm start `U̇`.
    pub fn reset_rate(&mut self) {
        self.du.fill(0.0);
    }

    /// The first stage of `U`, `u_0 = P_0 U` (seed Eq. 2.18-2.19): the input to apply now
    /// (includes slack and multiplier entries).
    pub fn control(&self) -> &[f64; NU] {
        &self.u[0]
    }

    /// States of the most recent rollout (after [`Self::evaluate_kkt`]: the nominal predicted
    /// trajectory `x_0 … x_N`; after an update: the last perturbed rollout).
    pub fn predicted_states(&self) -> &[[f64; NX]] {
        &self.xs
    }

    /// Evaluates `F(U, x_0, t)` at the current solution and returns it (length `N·NU`).
    pub fn evaluate_kkt(&mut self, t: f64, x0: &[f64; NX]) -> Result<&[f64], CgmresError> {
        if !t.is_finite() {
            return Err(CgmresError::NonFiniteInput("t"));
        }
        if !all_finite(x0) {
            return Err(CgmresError::NonFiniteInput("x0"));
        }
        let dtau = self.horizon_length(t) / self.cfg.n_stages as f64;
        self.problem.prepare_grid(t, dtau, self.cfg.n_stages);
        eval_kkt(
            &self.problem,
            t,
            dtau,
            x0,
            &self.u,
            &mut self.xs,
            &mut self.memo,
            &mut self.f0,
        );
        Ok(&self.f0)
    }

    /// Initial solve at `t0` (seed Alg. 2, line 3): Newton-GMRES on `F(U, x_0, t_0) = 0` with
    /// forward-difference Jacobian products and a halving line search, until `‖F‖ ≤ δ` or
    /// [`CgmresConfig::init_max_newton`] steps. Sets the horizon origin to `t0` and `U̇ = 0`.
    ///
    /// On [`CgmresError::InitNotConverged`] the solver is still initialised with the best
    /// iterate. Allocates nothing, but is not meant for the real-time path.
    pub fn init(&mut self, t0: f64, x0: &[f64; NX]) -> Result<InitReport, CgmresError> {
        if !t0.is_finite() {
            return Err(CgmresError::NonFiniteInput("t0"));
        }
        if !all_finite(x0) {
            return Err(CgmresError::NonFiniteInput("x0"));
        }
        self.t0 = t0;
        self.du.fill(0.0);
        let n = self.n;
        let h = self.cfg.fd_step;
        let k_init = self.cfg.init_k_max.unwrap_or(n);
        let dtau = self.cfg.horizon.length(0.0) / self.cfg.n_stages as f64;
        self.problem.prepare_grid(t0, dtau, self.cfg.n_stages);
        let Self {
            problem,
            cfg,
            u,
            du_new,
            u_tmp,
            f0,
            f1,
            r0,
            xs,
            memo,
            gmres,
            ..
        } = self;

        eval_kkt(problem, t0, dtau, x0, u, xs, memo, f0);
        let mut fnorm = norm(f0);
        let mut report = InitReport {
            kkt_norm: fnorm,
            newton_iterations: 0,
            gmres_iterations: 0,
        };
        if !fnorm.is_finite() {
            return Err(CgmresError::NonFinite("initial KKT residual"));
        }
        while fnorm > cfg.init_tol && report.newton_iterations < cfg.init_max_newton {
            for (r, f) in r0.iter_mut().zip(f0.iter()) {
                *r = -f;
            }
            du_new.fill(0.0);
            let base: &[f64] = f0;
            let g: GmresReport = gmres.solve_from_residual(du_new, r0, k_init, 1e-12, |v, out| {
                perturb(u, h, v, u_tmp);
                eval_kkt(problem, t0, dtau, x0, u_tmp, xs, memo, out);
                for (o, b) in out.iter_mut().zip(base) {
                    *o = (*o - b) / h;
                }
            });
            report.newton_iterations += 1;
            report.gmres_iterations += g.iterations;
            if !g.finite || !all_finite(du_new) {
                return Err(CgmresError::NonFinite("initial Newton-GMRES step"));
            }
            // Halving line search on ‖F‖.
            let mut alpha = 1.0;
            let mut best = f64::INFINITY;
            for _ in 0..12 {
                perturb(u, alpha, du_new, u_tmp);
                eval_kkt(problem, t0, dtau, x0, u_tmp, xs, memo, f1);
                best = norm(f1);
                if best.is_finite() && best < fnorm {
                    break;
                }
                alpha *= 0.5;
            }
            if !(best.is_finite() && best < fnorm) {
                break; // no descent: stop, report below
            }
            u.copy_from_slice(u_tmp);
            f0.copy_from_slice(f1);
            fnorm = best;
        }
        report.kkt_norm = fnorm;
        self.initialised = true;
        if fnorm <= self.cfg.init_tol {
            Ok(report)
        } else {
            Err(CgmresError::InitNotConverged {
                kkt_norm: fnorm,
                iterations: report.newton_iterations,
            })
        }
    }

    /// One continuation step at time `t` with measured state `x0` and controller period `dt`,
    /// taking `ẋ_0 = f(t, x_0, u_0)` from the model (as AutoGenU does). See
    /// [`Self::update_with_state_derivative`].
    pub fn update(&mut self, t: f64, x0: &[f64; NX], dt: f64) -> Result<UpdateStatus, CgmresError> {
        if !all_finite(x0) {
            return Err(CgmresError::NonFiniteInput("x0"));
        }
        let mut xdot = [0.0; NX];
        self.problem.dynamics(t, x0, &self.u[0], &mut xdot);
        if !all_finite(&xdot) {
            return Err(CgmresError::NonFinite("model state derivative"));
        }
        self.update_with_state_derivative(t, x0, &xdot, dt)
    }

    /// One continuation step (seed Alg. 2, lines 5-7, with Alg. 1 inside):
    ///
    /// 1. `b = A_s F − D_h F(x_0, U, t : ẋ_0, 0, 1)` with `A_s = −ζ I` (Eq. 2.23b);
    /// 2. `k_max` forward-difference GMRES iterations on `D_h F(x_0 + hẋ_0, U, t + h : 0, U̇, 0) = b`
    ///    (Eq. 2.23a), warm-started from the previous `U̇`;
    /// 3. `U ← U + Δt·U̇` (Alg. 2, line 7).
    ///
    /// `xdot` is `ẋ_0` (e.g. the measured `Δx/Δt` of Alg. 2, line 4). After `Ok`, read the
    /// input with [`Self::control`]. Errors leave `U` and `U̇` unchanged. Never allocates.
    pub fn update_with_state_derivative(
        &mut self,
        t: f64,
        x0: &[f64; NX],
        xdot: &[f64; NX],
        dt: f64,
    ) -> Result<UpdateStatus, CgmresError> {
        if !self.initialised {
            return Err(CgmresError::NotInitialised);
        }
        if !t.is_finite() {
            return Err(CgmresError::NonFiniteInput("t"));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(CgmresError::NonFiniteInput("dt"));
        }
        if !all_finite(x0) {
            return Err(CgmresError::NonFiniteInput("x0"));
        }
        if !all_finite(xdot) {
            return Err(CgmresError::NonFiniteInput("xdot"));
        }
        let h = self.cfg.fd_step;
        let inv_h = 1.0 / h;
        let zeta = self.cfg.zeta;
        let k_max = self.cfg.k_max;
        let tol = self.cfg.gmres_tol;
        let n_stages = self.cfg.n_stages;
        let n_st = n_stages as f64;
        let horizon = self.horizon_length(t);
        let dtau0 = horizon / n_st;
        let dtau1 = self.horizon_length(t + h) / n_st;
        let th = t + h;
        let mut x1 = *x0;
        for (xi, di) in x1.iter_mut().zip(xdot) {
            *xi += h * di;
        }
        let Self {
            problem,
            u,
            du,
            du_new,
            u_tmp,
            f0,
            f1,
            f2,
            r0,
            xs,
            memo,
            gmres,
            ..
        } = self;

        // F(U, x0, t), F(U, x0 + hẋ, t + h), F(U + hU̇, x0 + hẋ, t + h): seed Alg. 1, line 1.
        // The last two and every GMRES product share the grid at t + h.
        problem.prepare_grid(t, dtau0, n_stages);
        eval_kkt(problem, t, dtau0, x0, u, xs, memo, f0);
        let fnorm = norm(f0);
        if !fnorm.is_finite() {
            return Err(CgmresError::NonFinite("KKT residual"));
        }
        problem.prepare_grid(th, dtau1, n_stages);
        eval_kkt(problem, th, dtau1, &x1, u, xs, memo, f1);
        perturb(u, h, du, u_tmp);
        eval_kkt(problem, th, dtau1, &x1, u_tmp, xs, memo, f2);
        // r0 = b − D_hF(…: 0, U̇, 0) = (1/h − ζ) F0 − F2/h.
        let c0 = inv_h - zeta;
        for ((r, a), c) in r0.iter_mut().zip(f0.iter()).zip(f2.iter()) {
            *r = c0 * a - inv_h * c;
        }
        du_new.copy_from_slice(du);
        let base: &[f64] = f1;
        let g = gmres.solve_from_residual(du_new, r0, k_max, tol, |v, out| {
            perturb(u, h, v, u_tmp);
            eval_kkt(problem, th, dtau1, &x1, u_tmp, xs, memo, out);
            for (o, b) in out.iter_mut().zip(base) {
                *o = (*o - b) * inv_h;
            }
        });
        if !g.finite || !all_finite(du_new) {
            return Err(CgmresError::NonFinite("GMRES solution"));
        }
        // U ← U + Δt U̇ (Alg. 2, line 7).
        for (ui, di) in u.as_flattened_mut().iter_mut().zip(du_new.iter()) {
            *ui += dt * di;
        }
        std::mem::swap(du, du_new);
        Ok(UpdateStatus {
            kkt_norm: fnorm,
            gmres_iterations: g.iterations,
            gmres_initial_residual: g.initial_residual,
            gmres_residual: g.residual,
            horizon,
            diverging: fnorm > self.cfg.divergence_norm,
        })
    }
}
