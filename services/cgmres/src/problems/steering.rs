use crate::problem::{OcpCost, OcpProblem};

/// Stand-in of the rig's modulator problem, for benchmarks and tests (not the rig's model).
///
/// State `x = [θ_SW, θ̇_SW, θ_S, θ̇_S, B_H, K_H, B_A, K_A]` with the dynamics of seed Eq. 2.6a
/// (2.5a without the stray `x +`, intents and driver inputs held constant), stage unknowns
/// `u = [Γ_bA, Γ_kA, s_1, s_2, μ_1, μ_2]`. Cost (weighted squares, seed Eq. 2.7 with a named
/// input penalty `r` so `F_U` is non-singular, see the MISSION traps):
///
/// ```text
/// L = ½ w_1 (θ_S − θ_H)² + ½ w_2 (θ_S − θ_A)² + ½ w_3 τ_T² + ½ r (Γ_bA² + Γ_kA²) − r_s (s_1 + s_2)
/// C_i = Γ_i² + s_i² − Γ_max² = 0            (|Γ_i| ≤ Γ_max via slack, AutoGenU style)
/// φ = ½ w_f ((θ_S − θ_H)² + (θ_S − θ_A)²),   τ_T = K_T (θ_SW − θ_S)
/// ```
///
/// Default numbers are softened (`K_T = 5`, inertias 0.05) so that forward Euler is stable at
/// a 10 ms prediction step; the seed's `K_T = 1000` is not (MISSION traps).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteeringStandIn {
    /// Driver-side inertia `J_SW + J_H`.
    pub j_wheel: f64,
    /// Column-side inertia `J_S + (r_S/r_M)² J_M`.
    pub j_column: f64,
    /// Torsional stiffness `K_T`.
    pub k_t: f64,
    /// Belt ratio `r_S/r_M`.
    pub ratio: f64,
    /// Driver intent `θ_H` and its rate.
    pub theta_h: f64,
    /// `θ̇_H`.
    pub theta_h_rate: f64,
    /// Automation intent `θ_A`.
    pub theta_a: f64,
    /// `θ̇_A`.
    pub theta_a_rate: f64,
    /// Road torque `τ_V`.
    pub tau_v: f64,
    /// `[α_bH, α_kH, α_bA, α_kA]`.
    pub alpha: [f64; 4],
    /// `[β_bH, β_kH, β_bA, β_kA]`.
    pub beta: [f64; 4],
    /// Driver impedance commands `[Γ_bH, Γ_kH]`.
    pub gamma_h: [f64; 2],
    /// Weights `[w_1, w_2, w_3]`.
    pub w: [f64; 3],
    /// Terminal weight `w_f`.
    pub w_f: f64,
    /// Input penalty `r`.
    pub r: f64,
    /// Slack (dummy input) linear penalty `r_s`.
    pub r_s: f64,
    /// Input bound `Γ_max`.
    pub gamma_max: f64,
}

impl Default for SteeringStandIn {
    fn default() -> Self {
        Self {
            j_wheel: 0.05,
            j_column: 0.05,
            k_t: 5.0,
            ratio: 72.0 / 15.0,
            theta_h: 0.5,
            theta_h_rate: 0.0,
            theta_a: 0.45,
            theta_a_rate: 0.0,
            tau_v: 0.0,
            alpha: [-1.0, -1.0, -1.0, -1.0],
            beta: [1.0, 1.0, 1.0, 1.0],
            gamma_h: [0.5, 1.0],
            w: [0.2, 0.0, 0.8],
            w_f: 0.2,
            r: 0.05,
            r_s: 0.1,
            gamma_max: 2.0,
        }
    }
}

impl SteeringStandIn {
    /// A feasible first guess for every stage: zero inputs, slacks at `Γ_max`, and the
    /// multipliers that make the slack rows of `∂H/∂u` vanish.
    pub fn stage_guess(&self) -> [f64; 6] {
        let s = self.gamma_max;
        let mu = self.r_s / (2.0 * s);
        [0.0, 0.0, s, s, mu, mu]
    }
}

impl OcpProblem<8, 6> for SteeringStandIn {
    type StageMemo = ();

    #[inline]
    fn dynamics(&self, _t: f64, x: &[f64; 8], u: &[f64; 6], dx: &mut [f64; 8]) {
        let n = self.ratio;
        dx[0] = x[1];
        dx[1] = (x[4] * (self.theta_h_rate - x[1]) + x[5] * (self.theta_h - x[0])
            - self.k_t * (x[0] - x[2]))
            / self.j_wheel;
        dx[2] = x[3];
        dx[3] = (n * x[6] * (self.theta_a_rate - n * x[3])
            + n * x[7] * (self.theta_a - n * x[2])
            + self.k_t * (x[0] - x[2])
            + self.tau_v)
            / self.j_column;
        dx[4] = self.alpha[0] * x[4] + self.beta[0] * self.gamma_h[0];
        dx[5] = self.alpha[1] * x[5] + self.beta[1] * self.gamma_h[1];
        dx[6] = self.alpha[2] * x[6] + self.beta[2] * u[0];
        dx[7] = self.alpha[3] * x[7] + self.beta[3] * u[1];
    }

    #[inline]
    fn hx(&self, _t: f64, x: &[f64; 8], _u: &[f64; 6], l: &[f64; 8], hx: &mut [f64; 8]) {
        let n = self.ratio;
        let (jw, jc, kt) = (self.j_wheel, self.j_column, self.k_t);
        let tau = kt * (x[0] - x[2]);
        let e_h = x[2] - self.theta_h;
        let e_a = x[2] - self.theta_a;
        hx[0] = self.w[2] * tau * kt + l[1] * (-x[5] - kt) / jw + l[3] * kt / jc;
        hx[1] = l[0] - l[1] * x[4] / jw;
        hx[2] = self.w[0] * e_h + self.w[1] * e_a - self.w[2] * tau * kt
            + l[1] * kt / jw
            + l[3] * (-n * n * x[7] - kt) / jc;
        hx[3] = l[2] - l[3] * n * n * x[6] / jc;
        hx[4] = l[1] * (self.theta_h_rate - x[1]) / jw + l[4] * self.alpha[0];
        hx[5] = l[1] * (self.theta_h - x[0]) / jw + l[5] * self.alpha[1];
        hx[6] = l[3] * n * (self.theta_a_rate - n * x[3]) / jc + l[6] * self.alpha[2];
        hx[7] = l[3] * n * (self.theta_a - n * x[2]) / jc + l[7] * self.alpha[3];
    }

    #[inline]
    fn hu(&self, _t: f64, _x: &[f64; 8], u: &[f64; 6], l: &[f64; 8], hu: &mut [f64; 6]) {
        hu[0] = self.r * u[0] + l[6] * self.beta[2] + 2.0 * u[4] * u[0];
        hu[1] = self.r * u[1] + l[7] * self.beta[3] + 2.0 * u[5] * u[1];
        hu[2] = -self.r_s + 2.0 * u[4] * u[2];
        hu[3] = -self.r_s + 2.0 * u[5] * u[3];
        let g2 = self.gamma_max * self.gamma_max;
        hu[4] = u[0] * u[0] + u[2] * u[2] - g2;
        hu[5] = u[1] * u[1] + u[3] * u[3] - g2;
    }

    #[inline]
    fn terminal_gradient(&self, _t: f64, x: &[f64; 8], phix: &mut [f64; 8]) {
        *phix = [0.0; 8];
        phix[2] = self.w_f * ((x[2] - self.theta_h) + (x[2] - self.theta_a));
    }
}

impl OcpCost<8, 6> for SteeringStandIn {
    fn stage_lagrangian(&self, _t: f64, x: &[f64; 8], u: &[f64; 6]) -> f64 {
        let tau = self.k_t * (x[0] - x[2]);
        let e_h = x[2] - self.theta_h;
        let e_a = x[2] - self.theta_a;
        let g2 = self.gamma_max * self.gamma_max;
        0.5 * (self.w[0] * e_h * e_h + self.w[1] * e_a * e_a + self.w[2] * tau * tau)
            + 0.5 * self.r * (u[0] * u[0] + u[1] * u[1])
            - self.r_s * (u[2] + u[3])
            + u[4] * (u[0] * u[0] + u[2] * u[2] - g2)
            + u[5] * (u[1] * u[1] + u[3] * u[3] - g2)
    }

    fn terminal_cost(&self, _t: f64, x: &[f64; 8]) -> f64 {
        let e_h = x[2] - self.theta_h;
        let e_a = x[2] - self.theta_a;
        0.5 * self.w_f * (e_h * e_h + e_a * e_a)
    }
}
