//! The modulator's reduced prediction model and its discrete map (docs/nmpc.md §2).
//!
//! # Reduction
//!
//! The seed's full model (Eq. 2.6a, Eq. 2.5a without the stray `x +`) has a wheel-column
//! torsion mode at `√(K_T (1/J_w + 1/J_c)) ≈ 426 rad/s` (Table 2.1), far above the
//! impedance dynamics the modulator shapes. The reduced model treats the torque sensor
//! quasi-statically: wheel and column move as one inertia `J = J_w + J_c`
//! (`J_w = J_SW + J_H`, `J_c = J_S + n² J_M`, `n = r_S/r_M`), and the sensor torque is the
//! internal force of that rigid body:
//!
//! ```text
//! J θ̈ = τ_h + τ_c
//! τ_h = B_H (θ̇_H − θ̇) + K_H (θ_H − θ)                               (Eq. 2.2a, wheel side)
//! τ_c = n B_A (θ̇_A − n θ̇) + n K_A (θ_A − n θ) + τ_V − b_S θ̇ − k_S θ    (Eq. 2.2b, column side)
//! τ_T = (J_c τ_h − J_w τ_c) / J        (Eq. 2.1a: τ_T = τ_h − J_w θ̈, i.e. K_T (θ_SW − θ_S))
//! Ż_A = α_A Z_A + β_A Γ_A                                              (Eq. 2.3b)
//! ```
//!
//! # Discretisation
//!
//! The mechanical pair `(θ, θ̇)` is advanced by the trapezoidal rule (A-stable: stable for
//! every step when the total damping and stiffness are non-negative) with the impedances of
//! the start of the step and the exogenous signals at the mid-step; `Z_A` by its exact
//! zero-order-hold solution. [`ReducedModel::step_mech`] is the map, and
//! [`ReducedModel::adjoint_mech`] its transposed Jacobian applied to a costate.

use rig_config::RigConfig;

/// Parameters of the reduced model (SI units), built from a rig configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReducedModel {
    /// `J_w = J_SW + J_H`: wheel plus the driver's arm.
    pub j_wheel: f64,
    /// `J_c = J_S + n² J_M`: column plus the reflected rotor.
    pub j_column: f64,
    /// `n = r_S / r_M`.
    pub ratio: f64,
    /// `b_S`: column damping to ground (0 in chapter 2).
    pub column_damping: f64,
    /// `k_S`: column stiffness to ground (0 in chapter 2).
    pub column_stiffness: f64,
    /// `[α_bA, α_kA]` (Table 2.1: −1).
    pub alpha_a: [f64; 2],
    /// `[β_bA, β_kA]` (Table 2.1: 1 active safety, 0.1 assistive).
    pub beta_a: [f64; 2],
    /// `[α_bH, α_kH]` of the driver's mean impedance dynamics (Eq. 2.3a).
    pub alpha_h: [f64; 2],
    /// `[β_bH, β_kH]`.
    pub beta_h: [f64; 2],
    /// Prediction step `Δτ` (the modulator's `T_s`, seed Eq. 2.11).
    pub dt: f64,
    // Derived.
    j: f64,
    inv_j: f64,
    inv_dt: f64,
    za_decay: [f64; 2],
    za_gain: [f64; 2],
}

/// Exogenous signals at one instant, as the model sees them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Exo {
    /// `θ_H`, the driver's intent.
    pub theta_h: f64,
    /// `θ̇_H`.
    pub theta_h_rate: f64,
    /// `θ_A`, the automation's intent.
    pub theta_a: f64,
    /// `θ̇_A`.
    pub theta_a_rate: f64,
    /// `τ_V`, road torque on the column.
    pub tau_v: f64,
    /// `B_H` of the node (mean + σ ξ).
    pub b_h: f64,
    /// `K_H` of the node.
    pub k_h: f64,
}

/// Invalid model parameters.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("reduced model: {0}")]
pub struct ModelError(pub &'static str);

impl ReducedModel {
    /// Builds the model from its physical parameters; checks signs and finiteness.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        j_wheel: f64,
        j_column: f64,
        ratio: f64,
        column_damping: f64,
        column_stiffness: f64,
        alpha_a: [f64; 2],
        beta_a: [f64; 2],
        alpha_h: [f64; 2],
        beta_h: [f64; 2],
        dt: f64,
    ) -> Result<Self, ModelError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !(pos(j_wheel) && pos(j_column) && pos(ratio) && pos(dt)) {
            return Err(ModelError(
                "inertias, belt ratio and step must be finite and > 0",
            ));
        }
        let non_neg = |v: f64| v.is_finite() && v >= 0.0;
        if !(non_neg(column_damping) && non_neg(column_stiffness)) {
            return Err(ModelError(
                "column damping and stiffness must be finite and >= 0",
            ));
        }
        if !alpha_a
            .iter()
            .chain(alpha_h.iter())
            .all(|a| a.is_finite() && *a < 0.0)
        {
            return Err(ModelError("memory coefficients α must be finite and < 0"));
        }
        if !beta_a.iter().chain(beta_h.iter()).all(|b| b.is_finite()) || beta_a.contains(&0.0) {
            return Err(ModelError(
                "activation coefficients β must be finite, β_A ≠ 0",
            ));
        }
        let j = j_wheel + j_column;
        let mut za_decay = [0.0; 2];
        let mut za_gain = [0.0; 2];
        for i in 0..2 {
            za_decay[i] = (alpha_a[i] * dt).exp();
            za_gain[i] = (za_decay[i] - 1.0) / alpha_a[i] * beta_a[i];
        }
        Ok(Self {
            j_wheel,
            j_column,
            ratio,
            column_damping,
            column_stiffness,
            alpha_a,
            beta_a,
            alpha_h,
            beta_h,
            dt,
            j,
            inv_j: 1.0 / j,
            inv_dt: 1.0 / dt,
            za_decay,
            za_gain,
        })
    }

    /// From a (validated) configuration: `mechanics`, `driver` (J_H, α_H, β_H),
    /// `automation` (α_A, β_A) and `nmpc.sample_time_s` as the prediction step.
    pub fn from_config(cfg: &RigConfig) -> Result<Self, ModelError> {
        let m = &cfg.mechanics;
        let n = m.belt_ratio;
        Self::new(
            m.wheel_inertia_kg_m2 + cfg.driver.arm_inertia_kg_m2,
            m.column_inertia_kg_m2 + n * n * m.motor_inertia_kg_m2,
            n,
            m.column_damping_nms_per_rad,
            m.column_stiffness_nm_per_rad,
            [
                cfg.automation.alpha_damping_per_s,
                cfg.automation.alpha_stiffness_per_s,
            ],
            [cfg.automation.beta_damping, cfg.automation.beta_stiffness],
            [
                cfg.driver.alpha_damping_per_s,
                cfg.driver.alpha_stiffness_per_s,
            ],
            [cfg.driver.beta_damping, cfg.driver.beta_stiffness],
            cfg.nmpc.sample_time_s,
        )
    }

    /// The same model with another prediction step.
    pub fn with_step(&self, dt: f64) -> Result<Self, ModelError> {
        Self::new(
            self.j_wheel,
            self.j_column,
            self.ratio,
            self.column_damping,
            self.column_stiffness,
            self.alpha_a,
            self.beta_a,
            self.alpha_h,
            self.beta_h,
            dt,
        )
    }

    /// `J = J_w + J_c`.
    pub fn inertia(&self) -> f64 {
        self.j
    }

    /// `1/Δτ`.
    #[inline]
    pub fn inv_step(&self) -> f64 {
        self.inv_dt
    }

    /// Zero-order-hold map of Eq. 2.3b over one step: `Z⁺ = e^{αΔτ} Z + ((e^{αΔτ}−1)/α) β Γ`,
    /// returned as `(decay, input gain)` per channel.
    pub fn impedance_map(&self) -> ([f64; 2], [f64; 2]) {
        (self.za_decay, self.za_gain)
    }

    /// One step of Eq. 2.3b: `Z_A⁺` from `Z_A` and `Γ_A` (held over the step).
    #[inline]
    pub fn step_impedance(&self, z_a: [f64; 2], gamma: [f64; 2]) -> [f64; 2] {
        [
            self.za_decay[0] * z_a[0] + self.za_gain[0] * gamma[0],
            self.za_decay[1] * z_a[1] + self.za_gain[1] * gamma[1],
        ]
    }

    /// `Γ_A` that holds `Z_A` constant under Eq. 2.3b: `−α Z / β`.
    pub fn holding_input(&self, z_a: [f64; 2]) -> [f64; 2] {
        [
            -self.alpha_a[0] * z_a[0] / self.beta_a[0],
            -self.alpha_a[1] * z_a[1] / self.beta_a[1],
        ]
    }

    /// The driver-side and column-side torques `(τ_h, τ_c)` at `(θ, θ̇)`.
    #[inline]
    pub fn torques(&self, theta: f64, omega: f64, z_a: [f64; 2], e: &Exo) -> (f64, f64) {
        let n = self.ratio;
        let tau_h = e.b_h * (e.theta_h_rate - omega) + e.k_h * (e.theta_h - theta);
        let tau_c = n * z_a[0] * (e.theta_a_rate - n * omega)
            + n * z_a[1] * (e.theta_a - n * theta)
            + e.tau_v
            - self.column_damping * omega
            - self.column_stiffness * theta;
        (tau_h, tau_c)
    }

    /// Continuous-time `θ̈` of the reduced model.
    #[inline]
    pub fn acceleration(&self, theta: f64, omega: f64, z_a: [f64; 2], e: &Exo) -> f64 {
        let (h, c) = self.torques(theta, omega, z_a, e);
        (h + c) * self.inv_j
    }

    /// The quasi-static sensor torque `τ_T = (J_c τ_h − J_w τ_c)/J` (Eq. 2.2c's
    /// `K_T(θ_SW − θ_S)` of the rigid reduction) and its partials
    /// `(∂/∂θ, ∂/∂θ̇, ∂/∂B_A, ∂/∂K_A)`.
    #[inline]
    pub fn sensor_torque(&self, theta: f64, omega: f64, z_a: [f64; 2], e: &Exo) -> (f64, [f64; 4]) {
        let n = self.ratio;
        let (jw, jc, ij) = (self.j_wheel, self.j_column, self.inv_j);
        let (h, c) = self.torques(theta, omega, z_a, e);
        let tau = (jc * h - jw * c) * ij;
        let d_theta = (-jc * e.k_h + jw * (n * n * z_a[1] + self.column_stiffness)) * ij;
        let d_omega = (-jc * e.b_h + jw * (n * n * z_a[0] + self.column_damping)) * ij;
        let d_ba = -jw * n * (e.theta_a_rate - n * omega) * ij;
        let d_ka = -jw * n * (e.theta_a - n * theta) * ij;
        (tau, [d_theta, d_omega, d_ba, d_ka])
    }

    /// Total normalised damping and stiffness `(b, k) = (B/J, K/J)` of the mechanics.
    #[inline]
    fn bk(&self, z_a: [f64; 2], e: &Exo) -> (f64, f64) {
        let n2 = self.ratio * self.ratio;
        let b = (e.b_h + n2 * z_a[0] + self.column_damping) * self.inv_j;
        let k = (e.k_h + n2 * z_a[1] + self.column_stiffness) * self.inv_j;
        (b, k)
    }

    /// The coefficients of the trapezoidal step shared by [`Self::step_mech`] and
    /// [`Self::adjoint_mech`].
    #[inline]
    fn mech_coefficients(&self, z_a: [f64; 2], e: &Exo) -> MechCoefficients {
        let h = self.dt;
        let c = 0.5 * h;
        let (b, k) = self.bk(z_a, e);
        let inv_d = 1.0 / (1.0 + c * b + c * c * k);
        MechCoefficients { c, b, k, inv_d }
    }

    /// One trapezoidal step of the mechanics over `Δτ` with the exogenous signals `e` of
    /// the mid-step and `Z_A` of the start of the step:
    ///
    /// ```text
    /// M x⁺ = (I + ½Δτ A) x + Δτ [0, g/J],   M = I − ½Δτ A,   A = [[0, 1], [−k, −b]]
    /// g = B_H θ̇_H + K_H θ_H + n B_A θ̇_A + n K_A θ_A + τ_V
    /// ```
    #[inline]
    pub fn step_mech(&self, theta: f64, omega: f64, z_a: [f64; 2], e: &Exo) -> (f64, f64) {
        let m = self.mech_coefficients(z_a, e);
        self.step_mech_with(&m, theta, omega, z_a, e)
    }

    #[inline]
    fn step_mech_with(
        &self,
        m: &MechCoefficients,
        theta: f64,
        omega: f64,
        z_a: [f64; 2],
        e: &Exo,
    ) -> (f64, f64) {
        let h = self.dt;
        let MechCoefficients { c, b, k, inv_d } = *m;
        let n = self.ratio;
        let g = e.b_h * e.theta_h_rate
            + e.k_h * e.theta_h
            + n * z_a[0] * e.theta_a_rate
            + n * z_a[1] * e.theta_a
            + e.tau_v;
        let r1 = theta + c * omega;
        let r2 = omega - c * (k * theta + b * omega) + h * g * self.inv_j;
        (
            ((1.0 + c * b) * r1 + c * r2) * inv_d,
            (r2 - c * k * r1) * inv_d,
        )
    }

    /// Transposed Jacobian of [`Self::step_mech`] applied to the costate `(λ_θ, λ_θ̇)` of
    /// the next stage, given the step's result `(θ⁺, θ̇⁺)`. Returns
    /// `(∂/∂θ, ∂/∂θ̇, ∂/∂B_A, ∂/∂K_A)` of `λᵀ x⁺`.
    ///
    /// From `M x⁺ = r`: `∂x⁺/∂p = M⁻¹(∂r/∂p − ∂M/∂p x⁺)`, so with `ν = M⁻ᵀλ` the state part
    /// is `νᵀ(I + ½Δτ A)` and each impedance enters as `ν₂ (Δτ/J)` times its mean force
    /// over the step, e.g. `n(θ̇_A − n(θ̇ + θ̇⁺)/2)` for `B_A`.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn adjoint_mech(
        &self,
        theta: f64,
        omega: f64,
        theta_next: f64,
        omega_next: f64,
        z_a: [f64; 2],
        e: &Exo,
        lambda: [f64; 2],
    ) -> [f64; 4] {
        let m = self.mech_coefficients(z_a, e);
        self.adjoint_mech_with(&m, theta, omega, theta_next, omega_next, e, lambda)
    }

    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn adjoint_mech_with(
        &self,
        m: &MechCoefficients,
        theta: f64,
        omega: f64,
        theta_next: f64,
        omega_next: f64,
        e: &Exo,
        lambda: [f64; 2],
    ) -> [f64; 4] {
        let h = self.dt;
        let MechCoefficients { c, b, k, inv_d } = *m;
        let n = self.ratio;
        let nu1 = ((1.0 + c * b) * lambda[0] - c * k * lambda[1]) * inv_d;
        let nu2 = (c * lambda[0] + lambda[1]) * inv_d;
        let s = nu2 * h * self.inv_j;
        let w_mean = 0.5 * (omega + omega_next);
        let t_mean = 0.5 * (theta + theta_next);
        [
            nu1 - c * k * nu2,
            c * nu1 + (1.0 - c * b) * nu2,
            s * n * (e.theta_a_rate - n * w_mean),
            s * n * (e.theta_a - n * t_mean),
        ]
    }

    /// [`Self::step_mech`] and [`Self::adjoint_mech`] at the same point (what the costate
    /// recursion needs), sharing their coefficients: the same operations as the two calls.
    #[inline]
    pub fn step_and_adjoint_mech(
        &self,
        theta: f64,
        omega: f64,
        z_a: [f64; 2],
        e: &Exo,
        lambda: [f64; 2],
    ) -> ((f64, f64), [f64; 4]) {
        let m = self.mech_coefficients(z_a, e);
        let (th, om) = self.step_mech_with(&m, theta, omega, z_a, e);
        let a = self.adjoint_mech_with(&m, theta, omega, th, om, e, lambda);
        ((th, om), a)
    }
}

/// `½Δτ`, the normalised total damping and stiffness `b`, `k` and `1/det M` of one step.
#[derive(Debug, Clone, Copy)]
struct MechCoefficients {
    c: f64,
    b: f64,
    k: f64,
    inv_d: f64,
}
