//! The solver's per-stage kernels (docs/nmpc.md §7): the discrete map `Φ` and its adjoint
//! with the state-independent parts of every force precomputed per grid instant and node,
//! and the forward rollout's coefficients handed to the backward one.
//!
//! The plain [`OcpProblem`](rig_cgmres::OcpProblem) methods of the parent module are the
//! reference (`f = (Φ − x)/Δτ`, `∂H/∂x`, `∂H/∂u` from the model's functions); these kernels
//! compute the same quantities, rearranged:
//!
//! ```text
//! forward   x_{k+1} = Φ(x_k, u_k)                      (not x_k + Δτ (Φ − x_k)/Δτ)
//! backward  λ_k = Δτ ∂ℓ/∂x + Φ_xᵀ λ_{k+1}              (not λ_{k+1} + Δτ (ℓ_x + (Φ_xᵀλ − λ)/Δτ))
//!           F_k = R v_k + Φ_vᵀ λ_{k+1} / Δτ
//! ```
//!
//! with the trapezoidal coefficients `(1 + ½Δτ b, ½Δτ k, 1/det M)` of each node and the
//! saturation's slope `S′` from the forward step (no division in the backward rollout), and
//! the forces split into what the grid fixes and what the state moves:
//!
//! ```text
//! b = b₀ + (n²/J) B_A,   k = k₀ + (n²/J) K_A,   g/J = g₀ + (n/J)(B_A θ̇_A + K_A θ_A)
//! τ_T = t₀ − (J_w n/J)(B_A θ̇_A + K_A θ_A) + (d_θ₀ + (J_w n²/J) K_A) θ + (d_ω₀ + (J_w n²/J) B_A) θ̇
//! ```
//!
//! `b₀ = (B_H + b_S)/J`, `k₀ = (K_H + k_S)/J`, `g₀ = (B_H θ̇_H + K_H θ_H + τ_V)/J` at the
//! mid-step, `t₀ = (J_c (B_H θ̇_H + K_H θ_H) − J_w τ_V)/J`, `d_θ₀ = (J_w k_S − J_c K_H)/J`,
//! `d_ω₀ = (J_w b_S − J_c B_H)/J` at the stage time. They agree with the reference to rounding
//! (tests/grid_cache.rs), not bit for bit. The node loops run over arrays of `Q` values, so
//! the compiler vectorises them for the PC problems without changing a result.

use super::{ImpedanceProblem, NU};

/// Model constants of the kernels, derived once from the [`crate::model::ReducedModel`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct KernelConsts {
    /// `½Δτ` (the model's step).
    c: f64,
    /// `Δτ`.
    h: f64,
    /// `1/Δτ`.
    ih: f64,
    /// `Δτ/J`.
    h_j: f64,
    /// `n`.
    n: f64,
    /// `n²/J`.
    n2_j: f64,
    /// `n/J`.
    n_j: f64,
    /// `J_w n/J`.
    wn: f64,
    /// `J_w n²/J`.
    wn2: f64,
}

impl KernelConsts {
    pub(super) fn new(m: &crate::model::ReducedModel) -> Self {
        let ij = 1.0 / m.inertia();
        let n = m.ratio;
        Self {
            c: 0.5 * m.dt,
            h: m.dt,
            ih: m.inv_step(),
            h_j: m.dt * ij,
            n,
            n2_j: n * n * ij,
            n_j: n * ij,
            wn: m.j_wheel * n * ij,
            wn2: m.j_wheel * n * n * ij,
        }
    }

    /// `1/Δτ` of the model.
    #[inline(always)]
    pub(super) fn inv_step(&self) -> f64 {
        self.ih
    }
}

/// What the mid-step fixes of a stage's mechanics, per node.
#[derive(Debug, Clone, Copy)]
pub(super) struct MechExo<const Q: usize> {
    theta_a: f64,
    theta_a_rate: f64,
    b0: [f64; Q],
    k0: [f64; Q],
    g0: [f64; Q],
}

/// What the stage time fixes of a stage's cost, per node.
#[derive(Debug, Clone, Copy)]
pub(super) struct CostExo<const Q: usize> {
    theta_h: f64,
    theta_a: f64,
    theta_a_rate: f64,
    t0: [f64; Q],
    d_theta0: [f64; Q],
    d_omega0: [f64; Q],
}

/// One grid instant: the mechanics at `τ_k + Δτ/2` and the cost at `τ_k`.
#[derive(Debug, Clone, Copy)]
pub(super) struct StageExo<const Q: usize> {
    pub(super) mech: MechExo<Q>,
    pub(super) cost: CostExo<Q>,
}

impl<const Q: usize> Default for StageExo<Q> {
    fn default() -> Self {
        Self {
            mech: MechExo {
                theta_a: 0.0,
                theta_a_rate: 0.0,
                b0: [0.0; Q],
                k0: [0.0; Q],
                g0: [0.0; Q],
            },
            cost: CostExo {
                theta_h: 0.0,
                theta_a: 0.0,
                theta_a_rate: 0.0,
                t0: [0.0; Q],
                d_theta0: [0.0; Q],
                d_omega0: [0.0; Q],
            },
        }
    }
}

/// What a forward stage hands to its backward step: per node the trapezoidal step as an
/// affine map `x⁺ = A x + b` (`A`'s entries, `b`, and `1/det M`), and the saturation's slope
/// `S′` per gain.
#[derive(Debug, Clone, Copy)]
pub struct StageMemo<const Q: usize> {
    a11: [f64; Q],
    a12: [f64; Q],
    a21: [f64; Q],
    a22: [f64; Q],
    b1: [f64; Q],
    b2: [f64; Q],
    inv_d: [f64; Q],
    slope: [f64; 2],
}

impl<const Q: usize> Default for StageMemo<Q> {
    fn default() -> Self {
        Self {
            a11: [0.0; Q],
            a12: [0.0; Q],
            a21: [0.0; Q],
            a22: [0.0; Q],
            b1: [0.0; Q],
            b2: [0.0; Q],
            inv_d: [0.0; Q],
            slope: [0.0; 2],
        }
    }
}

impl<const Q: usize, const NX: usize> ImpedanceProblem<Q, NX> {
    /// The grid instant at `t` (stage time `t`, mid-step `t + Δτ/2`), computed directly.
    pub(super) fn stage_exo(&self, t: f64) -> StageExo<Q> {
        let m = &self.model;
        let ij = 1.0 / m.inertia();
        let (jw, jc) = (m.j_wheel, m.j_column);
        let (bs, ks) = (m.column_damping, m.column_stiffness);
        let mut out = StageExo::<Q>::default();

        let (iv, ir, dv) = self.exo_parts(t + 0.5 * m.dt);
        out.mech.theta_a = iv[1];
        out.mech.theta_a_rate = ir[1];
        for q in 0..Q {
            let xi = self.rule.nodes[q];
            let (b_h, k_h) = (dv[0] + dv[2] * xi[0], dv[1] + dv[3] * xi[1]);
            out.mech.b0[q] = (b_h + bs) * ij;
            out.mech.k0[q] = (k_h + ks) * ij;
            out.mech.g0[q] = (b_h * ir[0] + k_h * iv[0] + iv[2]) * ij;
        }

        let (iv, ir, dv) = self.exo_parts(t);
        out.cost.theta_h = iv[0];
        out.cost.theta_a = iv[1];
        out.cost.theta_a_rate = ir[1];
        for q in 0..Q {
            let xi = self.rule.nodes[q];
            let (b_h, k_h) = (dv[0] + dv[2] * xi[0], dv[1] + dv[3] * xi[1]);
            out.cost.t0[q] = (jc * (b_h * ir[0] + k_h * iv[0]) - jw * iv[2]) * ij;
            out.cost.d_theta0[q] = (jw * ks - jc * k_h) * ij;
            out.cost.d_omega0[q] = (jw * bs - jc * b_h) * ij;
        }
        out
    }

    /// The cached instant of stage `k` when `t` is its cached time, else computed into
    /// `scratch`. (One call site per kernel: a closure called from both arms was not inlined.)
    #[inline(always)]
    pub(super) fn stage_exo_at<'a>(
        &'a self,
        k: usize,
        t: f64,
        scratch: &'a mut Option<StageExo<Q>>,
    ) -> &'a StageExo<Q> {
        match self.grid.get(k, t) {
            Some(e) => e,
            None => scratch.insert(self.stage_exo(t)),
        }
    }

    /// `ℓ(x)` and `∂ℓ/∂x` (into `grad`) at a stage time (the reference: `state_cost`).
    #[inline(always)]
    pub(super) fn cost_kernel(&self, e: &CostExo<Q>, x: &[f64; NX], grad: &mut [f64; NX]) -> f64 {
        let kc = &self.consts;
        let [w1, w2, w3] = self.w;
        let (b_a, k_a) = (x[2 * Q], x[2 * Q + 1]);
        let shared = kc.wn * (b_a * e.theta_a_rate + k_a * e.theta_a);
        let (dth_z, dom_z) = (kc.wn2 * k_a, kc.wn2 * b_a);
        let mut tau = [0.0; Q];
        let mut d_theta = [0.0; Q];
        let mut d_omega = [0.0; Q];
        let mut d_ba = [0.0; Q];
        let mut d_ka = [0.0; Q];
        for q in 0..Q {
            let (th, om) = (x[q], x[Q + q]);
            d_theta[q] = e.d_theta0[q] + dth_z;
            d_omega[q] = e.d_omega0[q] + dom_z;
            tau[q] = e.t0[q] - shared + d_theta[q] * th + d_omega[q] * om;
            d_ba[q] = -kc.wn * (e.theta_a_rate - kc.n * om);
            d_ka[q] = -kc.wn * (e.theta_a - kc.n * th);
        }
        let (th_h, th_a) = (e.theta_h, e.theta_a);
        let lin = w1 * th_h + w2 * th_a;
        let w12 = w1 + w2;
        let constant = w1 * th_h * th_h + w2 * th_a * th_a;
        let g = &self.rule.gram;
        let qw = &self.rule.weights;
        if Q == 1 {
            // One node (the nominal problem): no products to sum.
            let (gth, gtau) = (g[0][0] * x[0], g[0][0] * tau[0]);
            let y = w3 * gtau;
            grad[0] = w12 * gth - lin * qw[0] + y * d_theta[0];
            grad[1] = y * d_omega[0];
            grad[2] = y * d_ba[0];
            grad[3] = y * d_ka[0];
            return 0.5
                * (w12 * x[0] * gth - 2.0 * lin * qw[0] * x[0] + constant + w3 * tau[0] * gtau);
        }
        let mut gth = [0.0; Q];
        let mut gtau = [0.0; Q];
        for a in 0..Q {
            for b in 0..Q {
                gth[b] += g[a][b] * x[a];
                gtau[b] += g[a][b] * tau[a];
            }
        }
        let (mut val_th, mut val_tau, mut lin_th) = (0.0, 0.0, 0.0);
        let (mut g_ba, mut g_ka) = (0.0, 0.0);
        for a in 0..Q {
            val_th += x[a] * gth[a];
            val_tau += tau[a] * gtau[a];
            lin_th += qw[a] * x[a];
            let y = w3 * gtau[a];
            grad[a] = w12 * gth[a] - lin * qw[a] + y * d_theta[a];
            grad[Q + a] = y * d_omega[a];
            g_ba += y * d_ba[a];
            g_ka += y * d_ka[a];
        }
        grad[2 * Q] = g_ba;
        grad[2 * Q + 1] = g_ka;
        0.5 * (w12 * val_th - 2.0 * lin * lin_th + constant + w3 * val_tau)
    }

    /// The trapezoidal step of every node for the impedance `z` as the affine map
    /// `x⁺ = A x + b` into `memo`. From `M x⁺ = (I + ½Δτ A_c) x + Δτ [0, g/J]` with
    /// `A_c = [[0, 1], [−k, −b]]`, `c = ½Δτ`, `d = det M = 1 + cb + c²k`:
    ///
    /// ```text
    /// A = (1/d) [[1 + cb − c²k, 2c], [−2ck, 1 − cb − c²k]],   b = (Δτ g/J / d) [c, 1]
    /// ```
    #[inline(always)]
    fn coefficients(&self, e: &MechExo<Q>, z: [f64; 2], memo: &mut StageMemo<Q>) {
        let kc = &self.consts;
        let (c, h) = (kc.c, kc.h);
        let (bz, kz) = (kc.n2_j * z[0], kc.n2_j * z[1]);
        let gz = kc.n_j * (z[0] * e.theta_a_rate + z[1] * e.theta_a);
        for q in 0..Q {
            let cb = c * (e.b0[q] + bz);
            let ck = c * (e.k0[q] + kz);
            let cck = c * ck;
            let inv_d = 1.0 / ((1.0 + cb) + cck);
            let hg = h * (e.g0[q] + gz) * inv_d;
            memo.a11[q] = (1.0 + cb - cck) * inv_d;
            memo.a12[q] = 2.0 * c * inv_d;
            memo.a21[q] = -2.0 * ck * inv_d;
            memo.a22[q] = (1.0 - cb - cck) * inv_d;
            memo.b1[q] = c * hg;
            memo.b2[q] = hg;
            memo.inv_d[q] = inv_d;
        }
    }

    /// The mechanics' step of every node, `x⁺ = A x + b`, from `x` into `next`.
    #[inline(always)]
    fn mech_step(x: &[f64; NX], memo: &StageMemo<Q>, next: &mut [f64; NX]) {
        for q in 0..Q {
            let (th, om) = (x[q], x[Q + q]);
            next[q] = memo.a11[q] * th + memo.a12[q] * om + memo.b1[q];
            next[Q + q] = memo.a21[q] * th + memo.a22[q] * om + memo.b2[q];
        }
    }

    /// `Z_A⁺ = S(e^{αΔτ} Z_A + g v)` per gain and its slope `S′` into `memo`.
    #[inline(always)]
    fn impedance_step(&self, z: [f64; 2], u: &[f64; NU], memo: &mut StageMemo<Q>) -> [f64; 2] {
        let (decay, gain) = self.model.impedance_map();
        let mut out = [0.0; 2];
        for i in 0..2 {
            let (zi, s) = self.bounds.saturate(i, decay[i] * z[i] + gain[i] * u[i]);
            out[i] = zi;
            memo.slope[i] = s;
        }
        out
    }

    /// `x_{k+1} = Φ(x, u)` into `next`, the coefficients into `memo` (module docs).
    #[inline(always)]
    pub(super) fn forward_kernel(
        &self,
        e: &MechExo<Q>,
        x: &[f64; NX],
        u: &[f64; NU],
        next: &mut [f64; NX],
        memo: &mut StageMemo<Q>,
    ) {
        let z = [x[2 * Q], x[2 * Q + 1]];
        self.coefficients(e, z, memo);
        Self::mech_step(x, memo, next);
        let zn = self.impedance_step(z, u, memo);
        next[2 * Q] = zn[0];
        next[2 * Q + 1] = zn[1];
    }

    /// The forward rollout at the model's step, [`Self::forward_kernel`]'s values stage by
    /// stage, in three sweeps: the `Z_A` chain (which the mechanics do not enter), every
    /// stage's coefficients (independent of one another: the divisions overlap), then the
    /// mechanics' chain, which is left with multiplications and additions.
    pub(super) fn forward_rollout_kernel(
        &self,
        t: f64,
        dtau: f64,
        x0: &[f64; NX],
        u: &[[f64; NU]],
        xs: &mut [[f64; NX]],
        memo: &mut [StageMemo<Q>],
    ) {
        let n = u.len().min(memo.len()).min(xs.len().saturating_sub(1));
        if let Some(first) = xs.first_mut() {
            *first = *x0;
        }
        let mut z = [x0[2 * Q], x0[2 * Q + 1]];
        for k in 0..n {
            z = self.impedance_step(z, &u[k], &mut memo[k]);
            xs[k + 1][2 * Q] = z[0];
            xs[k + 1][2 * Q + 1] = z[1];
        }
        for k in 0..n {
            let mut scratch = None;
            let e = self.stage_exo_at(k, t + k as f64 * dtau, &mut scratch);
            self.coefficients(&e.mech, [xs[k][2 * Q], xs[k][2 * Q + 1]], &mut memo[k]);
        }
        let mut x = *x0;
        for k in 0..n {
            let mut next = [0.0; NX];
            Self::mech_step(&x, &memo[k], &mut next);
            next[2 * Q] = xs[k + 1][2 * Q];
            next[2 * Q + 1] = xs[k + 1][2 * Q + 1];
            xs[k + 1] = next;
            x = next;
        }
    }

    /// `λ_k` into `lambda` and `F_k` into `hu` from `λ_{k+1}` (module docs), with the
    /// cost's gradient at the stage time.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn backward_kernel(
        &self,
        e: &StageExo<Q>,
        dtau: f64,
        x: &[f64; NX],
        next: &[f64; NX],
        memo: &StageMemo<Q>,
        u: &[f64; NU],
        lambda_next: &[f64; NX],
        lambda: &mut [f64; NX],
        hu: &mut [f64; NU],
    ) {
        let kc = &self.consts;
        let c = kc.c;
        let mut grad = [0.0; NX];
        self.cost_kernel(&e.cost, x, &mut grad);
        // Φ_xᵀλ of the trapezoidal step per node, and the impedances' share:
        // ∂x⁺/∂Z_A = M⁻¹ (∂r/∂Z_A − ∂M/∂Z_A x⁺), the force's mean over the step times
        // ν₂ Δτ/J with ν = M⁻ᵀλ (model.rs, adjoint_mech). Summed over the nodes,
        // Σ s_q (θ̇_A − n ω̄_q) = θ̇_A Σ s_q − (n/2) Σ s_q (ω_q + ω⁺_q), likewise for K_A: three
        // sums instead of two arrays.
        let mut adj_th = [0.0; Q];
        let mut adj_om = [0.0; Q];
        let (mut s_sum, mut s_w, mut s_t) = (0.0, 0.0, 0.0);
        for q in 0..Q {
            let (lt, lw) = (lambda_next[q], lambda_next[Q + q]);
            adj_th[q] = memo.a11[q] * lt + memo.a21[q] * lw;
            adj_om[q] = memo.a12[q] * lt + memo.a22[q] * lw;
            let s = (c * lt + lw) * memo.inv_d[q];
            s_sum += s;
            s_w += s * (x[Q + q] + next[Q + q]);
            s_t += s * (x[q] + next[q]);
        }
        let hn = kc.h_j * kc.n;
        let half_n = 0.5 * kc.n;
        let s_b = hn * (e.mech.theta_a_rate * s_sum - half_n * s_w);
        let s_k = hn * (e.mech.theta_a * s_sum - half_n * s_t);
        let r = dtau * kc.ih;
        if r == 1.0 {
            for q in 0..Q {
                lambda[q] = dtau * grad[q] + adj_th[q];
                lambda[Q + q] = dtau * grad[Q + q] + adj_om[q];
            }
        } else {
            for q in 0..Q {
                lambda[q] = lambda_next[q] + dtau * grad[q] + r * (adj_th[q] - lambda_next[q]);
                lambda[Q + q] =
                    lambda_next[Q + q] + dtau * grad[Q + q] + r * (adj_om[q] - lambda_next[Q + q]);
            }
        }
        let (decay, gain) = self.model.impedance_map();
        let s_z = [s_b, s_k];
        for i in 0..2 {
            let lz = lambda_next[2 * Q + i];
            let adj = lz * memo.slope[i] * decay[i] + s_z[i];
            lambda[2 * Q + i] = if r == 1.0 {
                dtau * grad[2 * Q + i] + adj
            } else {
                lz + dtau * grad[2 * Q + i] + r * (adj - lz)
            };
            hu[i] = self.r * u[i] + lz * kc.ih * memo.slope[i] * gain[i];
        }
    }

    /// `F_0 = R v_0 + Φ_vᵀ λ_1 / Δτ` with the slope of the forward step.
    #[inline(always)]
    pub(super) fn first_hu_kernel(
        &self,
        memo: &StageMemo<Q>,
        u: &[f64; NU],
        lambda_next: &[f64; NX],
        hu: &mut [f64; NU],
    ) {
        let ih = self.consts.ih;
        let (_, gain) = self.model.impedance_map();
        for i in 0..2 {
            hu[i] = self.r * u[i] + lambda_next[2 * Q + i] * ih * memo.slope[i] * gain[i];
        }
    }
}
