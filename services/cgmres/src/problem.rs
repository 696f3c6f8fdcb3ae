//! The optimal-control problem interface the solver is generic over.
//!
//! # Discretisation and sign conventions
//!
//! A problem is a continuous-time OCP (seed Eq. 6.1)
//!
//! ```text
//! min  φ(t+T, x(t+T)) + ∫ L(τ, x, u) dτ     s.t.  ẋ = f(τ, x, u),  C(τ, x, u) = 0
//! ```
//!
//! discretised by forward Euler on the *prediction* grid `τ_k = t + k·Δτ`, `Δτ = T(t)/N`
//! (seed Eq. 6.2). With the Hamiltonian
//!
//! ```text
//! H(τ, x, u, λ) = L(τ, x, u) + λᵀ f(τ, x, u) + μᵀ C(τ, x, u)
//! ```
//!
//! where the stage vector `u ∈ ℝ^NU` stacks the real inputs, any slack / dummy inputs and the
//! equality multipliers `μ`, the solver evaluates the discrete KKT conditions (seed Eq. 6.2-6.8,
//! 2.16a-f) as
//!
//! ```text
//! x_0 = x(t),                 x_{k+1} = x_k + Δτ f(τ_k, x_k, u_k)            (forward rollout)
//! λ_N = ∂φ/∂x(τ_N, x_N),      λ_k = λ_{k+1} + Δτ ∂H/∂x(τ_k, x_k, u_k, λ_{k+1}) (backward rollout)
//! F_k = ∂H/∂u(τ_k, x_k, u_k, λ_{k+1}),  k = 0 … N−1,     F = [F_0; …; F_{N−1}]
//! ```
//!
//! Two places where this departs from the seed's printed text, on purpose:
//!
//! * Eq. 2.16c / 6.4 evaluate `∂H/∂x` with `λ^{(k)}`; the exact gradient of the Euler-discretised
//!   cost needs `λ^{(k+1)}` there (and in `∂H/∂u`), which is what AutoGenU does and what is used
//!   here. With it, for an unconstrained problem `F = (1/Δτ)·∇_U J` exactly (tested in
//!   `tests/kkt_gradient.rs`); with multipliers, `F = (1/Δτ)·∇_{(u,μ)} J_aug` where
//!   `J_aug = φ + Σ Δτ (L + μᵀC)`.
//! * Eq. 6.5 writes `λ_N = φ`; it is the *gradient* `∂φ/∂x`.
//!
//! The multiplier rows of `∂H/∂u` are just `C_k` (seed Eq. 2.16f), so equality constraints need
//! no separate callback. Slack inputs should carry a small linear cost (`−r·s`, the dummy-input
//! trick of the C/GMRES literature) so that `F_U` stays non-singular.
//!
//! Parameters `p` of `f(x, u, p, t)` (exogenous signals such as intents, the driver's
//! impedance, weights) live in the implementing type itself: mutate them between updates via
//! [`crate::Cgmres::problem_mut`]; time-varying references are functions of `t`.
//!
//! The forward-Euler prediction model must be stable at the prediction step `Δτ`: the seed's
//! full wheel-column model is not at `Δτ ≥ 1 ms` (see the crate README); supply a reduced
//! prediction model.

/// A discretisable optimal-control problem with `NX` states and `NU` stage unknowns
/// (inputs + slack/dummy inputs + equality multipliers), see the [module docs](crate::problem).
///
/// Implementations must not allocate, panic or block: they are called `(k_max + 3)·N` times per
/// update from the real-time path. Non-finite outputs are detected by the solver and reported as
/// [`crate::CgmresError::NonFinite`].
pub trait OcpProblem<const NX: usize, const NU: usize> {
    /// What one stage of the forward rollout hands to the same stage of the backward rollout
    /// ([`Self::stage_forward`] → [`Self::stage_backward`]); `()` when nothing is shared. The
    /// solver keeps one per stage, allocated once.
    type StageMemo: Copy + Default + core::fmt::Debug;

    /// Continuous-time dynamics `dx = f(t, x, u)` (seed Eq. 2.5a without the stray `x +`,
    /// Eq. 2.11 / 6.2 before discretisation). `u` is the full stage vector; ignore the
    /// slack and multiplier entries.
    fn dynamics(&self, t: f64, x: &[f64; NX], u: &[f64; NU], dx: &mut [f64; NX]);

    /// `∂H/∂x (t, x, u, λ)` for the costate recursion (seed Eq. 2.16c / 6.4); `lambda` is the
    /// costate of the *next* stage, `λ_{k+1}`.
    fn hx(&self, t: f64, x: &[f64; NX], u: &[f64; NU], lambda: &[f64; NX], hx: &mut [f64; NX]);

    /// `∂H/∂u (t, x, u, λ)` including slack terms and, in the multiplier rows, the equality
    /// constraints `C(t, x, u)` (seed Eq. 2.16e-f / 6.6-6.7).
    fn hu(&self, t: f64, x: &[f64; NX], u: &[f64; NU], lambda: &[f64; NX], hu: &mut [f64; NU]);

    /// Terminal-cost gradient `∂φ/∂x (t, x)` (seed Eq. 6.5, read as a gradient).
    fn terminal_gradient(&self, t: f64, x: &[f64; NX], phix: &mut [f64; NX]);

    /// Both `∂H/∂x` and `∂H/∂u` at the same point. The default calls [`Self::hx`] and
    /// [`Self::hu`]; override it to share sub-expressions (the backward rollout calls this for
    /// every stage `k ≥ 1`).
    fn hx_hu(
        &self,
        t: f64,
        x: &[f64; NX],
        u: &[f64; NU],
        lambda: &[f64; NX],
        hx: &mut [f64; NX],
        hu: &mut [f64; NU],
    ) {
        self.hx(t, x, u, lambda, hx);
        self.hu(t, x, u, lambda, hu);
    }

    /// Announces the prediction grid of the KKT evaluations that follow:
    /// `τ_k = t + k·Δτ` for `k = 0 … n_stages`, computed exactly so. The solver calls it
    /// before every series of evaluations on one grid (per update: once for `t`, once for
    /// `t + h`, which all `k_max` GMRES products share) and then calls the `stage_*`
    /// methods with the stage index `k` of `τ_k`.
    ///
    /// Override it to precompute what depends only on `τ_k` (exogenous tables, references),
    /// once per grid instead of once per evaluation. Must not allocate. Default: nothing.
    ///
    /// Contract: a `stage_*` method returns exactly what the plain method returns at the same
    /// `t`. The solver always passes `t = τ_k` of the last grid, but an implementation should
    /// not rely on it blindly: the problem may have been changed (or called by someone else)
    /// since; check `t` (e.g. bit-equality with the cached `τ_k`) and fall back.
    fn prepare_grid(&mut self, t: f64, dtau: f64, n_stages: usize) {
        let _ = (t, dtau, n_stages);
    }

    /// [`Self::dynamics`] at stage `k` of the last [`Self::prepare_grid`] (`t = τ_k`).
    #[inline]
    fn stage_dynamics(&self, k: usize, t: f64, x: &[f64; NX], u: &[f64; NU], dx: &mut [f64; NX]) {
        let _ = k;
        self.dynamics(t, x, u, dx);
    }

    /// [`Self::hx_hu`] at stage `k ≥ 1` of the last [`Self::prepare_grid`] (`t = τ_k`).
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn stage_hx_hu(
        &self,
        k: usize,
        t: f64,
        x: &[f64; NX],
        u: &[f64; NU],
        lambda: &[f64; NX],
        hx: &mut [f64; NX],
        hu: &mut [f64; NU],
    ) {
        let _ = k;
        self.hx_hu(t, x, u, lambda, hx, hu);
    }

    /// [`Self::hu`] at stage `k` (the solver calls it for `k = 0`) of the last
    /// [`Self::prepare_grid`] (`t = τ_k`).
    #[inline]
    fn stage_hu(
        &self,
        k: usize,
        t: f64,
        x: &[f64; NX],
        u: &[f64; NU],
        lambda: &[f64; NX],
        hu: &mut [f64; NU],
    ) {
        let _ = k;
        self.hu(t, x, u, lambda, hu);
    }

    /// [`Self::terminal_gradient`] at stage `k = N` of the last [`Self::prepare_grid`]
    /// (`t = τ_N`).
    #[inline]
    fn stage_terminal_gradient(&self, k: usize, t: f64, x: &[f64; NX], phix: &mut [f64; NX]) {
        let _ = k;
        self.terminal_gradient(t, x, phix);
    }

    /// One stage of the forward rollout: `x_{k+1} = x_k + Δτ f(τ_k, x_k, u_k)`, and whatever
    /// the backward step of the same stage reuses into `memo`.
    ///
    /// The default is exactly that Euler step on [`Self::stage_dynamics`]. A problem whose
    /// dynamics are a discrete map `Φ` handed over as `f = (Φ − x)/Δτ` (module docs) may
    /// return `Φ(x_k, u_k)` directly, which is the same in exact arithmetic and saves the
    /// round trip; contract: within rounding of the default.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn stage_forward(
        &self,
        k: usize,
        t: f64,
        dtau: f64,
        x: &[f64; NX],
        u: &[f64; NU],
        x_next: &mut [f64; NX],
        memo: &mut Self::StageMemo,
    ) {
        let _ = memo;
        let mut dx = [0.0; NX];
        self.stage_dynamics(k, t, x, u, &mut dx);
        for i in 0..NX {
            x_next[i] = x[i] + dtau * dx[i];
        }
    }

    /// The whole forward rollout on the last [`Self::prepare_grid`]: `xs[0] = x0`, then
    /// [`Self::stage_forward`] for `k = 0 … u.len() − 1` at `τ_k = t + k·Δτ` (the default,
    /// `xs.len() = memo.len() + 1 = u.len() + 1`).
    ///
    /// Override it to reorder the work across stages (e.g. to take a state-independent chain
    /// out of the sequential one); contract: the same values as the default, bit for bit.
    #[inline]
    fn forward_rollout(
        &self,
        t: f64,
        dtau: f64,
        x0: &[f64; NX],
        u: &[[f64; NU]],
        xs: &mut [[f64; NX]],
        memo: &mut [Self::StageMemo],
    ) {
        stage_by_stage_rollout(self, t, dtau, x0, u, xs, memo);
    }

    /// One stage `k ≥ 1` of the backward rollout: the costate `λ_k = λ_{k+1} + Δτ ∂H/∂x`
    /// and `F_k = ∂H/∂u`, both at `(τ_k, x_k, u_k, λ_{k+1})`, given the forward rollout's
    /// `x_{k+1}` and `memo` of the same stage.
    ///
    /// The default calls [`Self::stage_hx_hu`] (and ignores `x_next` and `memo`). Contract for
    /// an override: within rounding of the default.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn stage_backward(
        &self,
        k: usize,
        t: f64,
        dtau: f64,
        x: &[f64; NX],
        x_next: &[f64; NX],
        memo: &Self::StageMemo,
        u: &[f64; NU],
        lambda_next: &[f64; NX],
        lambda: &mut [f64; NX],
        hu: &mut [f64; NU],
    ) {
        let _ = (x_next, memo);
        let mut hx = [0.0; NX];
        self.stage_hx_hu(k, t, x, u, lambda_next, &mut hx, hu);
        for i in 0..NX {
            lambda[i] = lambda_next[i] + dtau * hx[i];
        }
    }

    /// `F_0 = ∂H/∂u` at stage 0, given the forward rollout's `x_1` and `memo` of stage 0.
    /// The default calls [`Self::stage_hu`].
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn stage_first_hu(
        &self,
        t: f64,
        x: &[f64; NX],
        x_next: &[f64; NX],
        memo: &Self::StageMemo,
        u: &[f64; NU],
        lambda_next: &[f64; NX],
        hu: &mut [f64; NU],
    ) {
        let _ = (x_next, memo);
        self.stage_hu(0, t, x, u, lambda_next, hu);
    }
}

/// The default [`OcpProblem::forward_rollout`]: `xs[0] = x0`, then
/// [`OcpProblem::stage_forward`] stage by stage (for an override that falls back to it).
#[inline]
pub fn stage_by_stage_rollout<P, const NX: usize, const NU: usize>(
    problem: &P,
    t: f64,
    dtau: f64,
    x0: &[f64; NX],
    u: &[[f64; NU]],
    xs: &mut [[f64; NX]],
    memo: &mut [P::StageMemo],
) where
    P: OcpProblem<NX, NU> + ?Sized,
{
    let n = u.len().min(memo.len()).min(xs.len().saturating_sub(1));
    if let Some(first) = xs.first_mut() {
        *first = *x0;
    }
    for k in 0..n {
        let (done, next) = xs.split_at_mut(k + 1);
        problem.stage_forward(
            k,
            t + k as f64 * dtau,
            dtau,
            &done[k],
            &u[k],
            &mut next[0],
            &mut memo[k],
        );
    }
}

/// Optional cost values of an [`OcpProblem`], for verification (finite-difference gradient
/// checks) and monitoring; the solver itself never calls these.
pub trait OcpCost<const NX: usize, const NU: usize>: OcpProblem<NX, NU> {
    /// Stage Lagrangian `L(t, x, u) + μᵀ C(t, x, u)` (multiplier rows of `u` times the
    /// constraints); for unconstrained problems just `L`.
    fn stage_lagrangian(&self, t: f64, x: &[f64; NX], u: &[f64; NU]) -> f64;
    /// Terminal cost `φ(t, x)`.
    fn terminal_cost(&self, t: f64, x: &[f64; NX]) -> f64;
}

/// The Euler-discretised augmented cost `J_aug(U) = φ(τ_N, x_N) + Σ_k Δτ (L + μᵀC)(τ_k, x_k, u_k)`
/// of seed Eq. 6.1 along the forward rollout from `x0` at time `t` with step `dtau`.
///
/// `u` is the stacked stage vector (length `N·NU`, any trailing partial stage is ignored).
/// Allocates nothing; verification helper, not used by the solver.
pub fn discretised_cost<P, const NX: usize, const NU: usize>(
    problem: &P,
    t: f64,
    dtau: f64,
    x0: &[f64; NX],
    u: &[f64],
) -> f64
where
    P: OcpCost<NX, NU> + ?Sized,
{
    let (stages, _) = u.as_chunks::<NU>();
    let mut x = *x0;
    let mut dx = [0.0; NX];
    let mut j = 0.0;
    for (k, uk) in stages.iter().enumerate() {
        let tk = t + k as f64 * dtau;
        j += dtau * problem.stage_lagrangian(tk, &x, uk);
        problem.dynamics(tk, &x, uk, &mut dx);
        for (xi, dxi) in x.iter_mut().zip(dx.iter()) {
            *xi += dtau * dxi;
        }
    }
    j + problem.terminal_cost(t + stages.len() as f64 * dtau, &x)
}
