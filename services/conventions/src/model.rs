//! The coupled steering + vehicle model of seed Eq. 4.7-4.8, and its exact zero-order-hold
//! discretisation (Eq. 4.9c).
//!
//! # State and inputs
//!
//! ```text
//! x = [θ_SW, θ̇_SW, θ_S, θ̇_S, v_y, ω, y_V, ψ, θ_H, θ_A]      u = [θ̇_H, θ̇_A]
//! ```
//!
//! The seed's inputs are `u_H = [θ_H, θ̇_H]`, `u_A = [θ_A, θ̇_A]`: an intent and its rate.
//! They are not independent, so here each agent's decision is its intent *rate*, held over a
//! step (zero-order hold), and the intents θ_H, θ_A are states that integrate it: the intent
//! is continuous, its rate is what Eq. 4.8b-c multiply by b_H and b_A, and the effort feature
//! ‖θ‖² of Eq. 4.9 is a state cost.
//!
//! # Equations (Eq. 4.8 with two corrections)
//!
//! ```text
//! (J_SW + J_H) θ̈_SW = k_H (θ_H − θ_SW) + b_H (θ̇_H − θ̇_SW) − K_T (θ_SW − θ_S) − c_T (θ̇_SW − θ̇_S)
//! (J_S + n² J_M) θ̈_S = n k_A (θ_A − n θ_S) + n b_A (θ̇_A − n θ̇_S) + K_T (θ_SW − θ_S) + c_T (θ̇_SW − θ̇_S)
//!                      − b_S θ̇_S − k_S θ_S + τ_V
//! ẋ_V = A_V x_V + B_V θ_S                                            (Eq. 4.4-4.6)
//! ```
//!
//! with `n = r_S / r_M`. Eq. 4.8a prints `−k_H − θ_SW`; it is `−k_H θ_SW` (the spring of
//! Eq. 4.1). A_V's second row has two sign errors in the seed; [`rig_config::Vehicle::
//! lateral_matrices`] has the corrected form (one definition with the plant). The torque
//! sensor's damping `c_T` and the column's `b_S`, `k_S` are not in Eq. 4.8; they come from
//! `[mechanics]` (0 in the seed's presets, so the seed's model). The road's aligning torque
//! τ_V is not modelled (§4.4 gives none): 0.
//!
//! # Discretisation
//!
//! The wheel-column mode sits near 426 rad/s (K_T = 1000 N·m/rad against 0.011 kg·m² on
//! each side): forward Euler at the seed's T_s = 2 ms has a spectral radius above 1 on it and
//! diverges. The model is linear for fixed impedances, so its zero-order-hold map
//! `x⁺ = Φ x + Γ u`, `[Φ Γ; 0 I] = exp([A B; 0 0]·h)`, is exact for piecewise-constant rates
//! and stable at any step whenever the continuous model is (tested against RK4 at a fine
//! step, and its spectral radius at 2 ms and at one move of 10 ms).

use nalgebra::{SMatrix, SVector};
use rig_config::{InteractionMode, Mechanics, RigConfig, Vehicle};

/// States of the coupled model.
pub const NX: usize = 10;
/// Inputs: both agents' intent rates.
pub const NU: usize = 2;

/// Index of θ_SW in the state.
pub const WHEEL: usize = 0;
/// Index of θ_S.
pub const COLUMN: usize = 2;
/// Index of the vehicle's lateral position y_V.
pub const LATERAL: usize = 6;
/// Index of the yaw angle ψ.
pub const YAW: usize = 7;
/// Index of the driver's intent θ_H.
pub const HUMAN_INTENT: usize = 8;
/// Index of the automation's intent θ_A.
pub const AUTOMATION_INTENT: usize = 9;

/// One agent's impedance `z = [b, k]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impedance {
    /// b (N·m·s/rad).
    pub damping_nms_per_rad: f64,
    /// k (N·m/rad).
    pub stiffness_nm_per_rad: f64,
}

impl Impedance {
    /// `factor · z`.
    pub fn scaled(self, factor: f64) -> Self {
        Self {
            damping_nms_per_rad: factor * self.damping_nms_per_rad,
            stiffness_nm_per_rad: factor * self.stiffness_nm_per_rad,
        }
    }
}

/// Why a model cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A parameter is out of its physical range.
    #[error("{name} = {value}: must be finite and {allowed}")]
    Parameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
    /// The matrix exponential produced non-finite entries.
    #[error("zero-order hold over {step_s} s is not finite")]
    NonFinite {
        /// The step.
        step_s: f64,
    },
}

/// The continuous-time model `ẋ = A x + B u`.
#[derive(Debug, Clone, PartialEq)]
pub struct CoupledModel {
    a: SMatrix<f64, NX, NX>,
    b: SMatrix<f64, NX, NU>,
    torque_sensor_stiffness_nm_per_rad: f64,
    speed_m_per_s: f64,
    human: Impedance,
    automation: Impedance,
    wheel_inertia_kg_m2: f64,
    belt_ratio: f64,
}

fn check(name: &'static str, value: f64, positive: bool) -> Result<f64, ModelError> {
    let ok = value.is_finite() && if positive { value > 0.0 } else { value >= 0.0 };
    if ok {
        Ok(value)
    } else {
        Err(ModelError::Parameter {
            name,
            value,
            allowed: if positive { "> 0" } else { ">= 0" },
        })
    }
}

impl CoupledModel {
    /// From the rig's mechanics, the driver's arm inertia J_H, the vehicle and both agents'
    /// impedances.
    pub fn new(
        mech: &Mechanics,
        arm_inertia_kg_m2: f64,
        vehicle: &Vehicle,
        human: Impedance,
        automation: Impedance,
    ) -> Result<Self, ModelError> {
        let j1 = check(
            "mechanics.wheel_inertia_kg_m2",
            mech.wheel_inertia_kg_m2,
            true,
        )? + check("driver.arm_inertia_kg_m2", arm_inertia_kg_m2, false)?;
        let n = check("mechanics.belt_ratio", mech.belt_ratio, true)?;
        let j2 = check(
            "mechanics.column_inertia_kg_m2",
            mech.column_inertia_kg_m2,
            true,
        )? + n
            * n
            * check(
                "mechanics.motor_inertia_kg_m2",
                mech.motor_inertia_kg_m2,
                false,
            )?;
        let kt = check(
            "mechanics.torque_sensor_stiffness_nm_per_rad",
            mech.torque_sensor_stiffness_nm_per_rad,
            true,
        )?;
        let ct = check(
            "mechanics.torque_sensor_damping_nms_per_rad",
            mech.torque_sensor_damping_nms_per_rad,
            false,
        )?;
        let bs = check(
            "mechanics.column_damping_nms_per_rad",
            mech.column_damping_nms_per_rad,
            false,
        )?;
        let ks = check(
            "mechanics.column_stiffness_nm_per_rad",
            mech.column_stiffness_nm_per_rad,
            false,
        )?;
        let bh = check("driver damping b_H", human.damping_nms_per_rad, false)?;
        let kh = check("driver stiffness k_H", human.stiffness_nm_per_rad, false)?;
        let ba = check(
            "automation damping b_A",
            automation.damping_nms_per_rad,
            false,
        )?;
        let ka = check(
            "automation stiffness k_A",
            automation.stiffness_nm_per_rad,
            false,
        )?;
        if let Some((name, value)) = vehicle.first_non_positive() {
            return Err(ModelError::Parameter {
                name,
                value,
                allowed: "> 0",
            });
        }
        let (av, bv) = vehicle.lateral_matrices();

        let mut a = SMatrix::<f64, NX, NX>::zeros();
        let mut b = SMatrix::<f64, NX, NU>::zeros();
        // Wheel.
        a[(0, 1)] = 1.0;
        a[(1, 0)] = (-kh - kt) / j1;
        a[(1, 1)] = (-bh - ct) / j1;
        a[(1, 2)] = kt / j1;
        a[(1, 3)] = ct / j1;
        a[(1, HUMAN_INTENT)] = kh / j1;
        b[(1, 0)] = bh / j1;
        // Column.
        a[(2, 3)] = 1.0;
        a[(3, 0)] = kt / j2;
        a[(3, 1)] = ct / j2;
        a[(3, 2)] = (-kt - n * n * ka - ks) / j2;
        a[(3, 3)] = (-ct - n * n * ba - bs) / j2;
        a[(3, AUTOMATION_INTENT)] = n * ka / j2;
        b[(3, 1)] = n * ba / j2;
        // Vehicle, driven by θ_S.
        for i in 0..4 {
            for j in 0..4 {
                a[(4 + i, 4 + j)] = av[i][j];
            }
            a[(4 + i, COLUMN)] = bv[i];
        }
        // Intents integrate their rates.
        b[(HUMAN_INTENT, 0)] = 1.0;
        b[(AUTOMATION_INTENT, 1)] = 1.0;
        Ok(Self {
            a,
            b,
            torque_sensor_stiffness_nm_per_rad: kt,
            speed_m_per_s: vehicle.speed_m_per_s,
            human,
            automation,
            wheel_inertia_kg_m2: j1,
            belt_ratio: n,
        })
    }

    /// The model of a rig configuration's `[conventions]` in `mode`: z_H from
    /// `driver_*`, z_A = the mode's ratio × z_H (§4.4), the rig's mechanics, J_H and vehicle.
    pub fn for_mode(cfg: &RigConfig, mode: InteractionMode) -> Result<Self, ModelError> {
        let c = &cfg.conventions;
        let z_h = Impedance {
            damping_nms_per_rad: c.driver_damping_nms_per_rad,
            stiffness_nm_per_rad: c.driver_stiffness_nm_per_rad,
        };
        Self::new(
            &cfg.mechanics,
            cfg.driver.arm_inertia_kg_m2,
            &cfg.vehicle,
            z_h,
            z_h.scaled(c.impedance_ratio(mode)),
        )
    }

    /// A.
    pub fn a(&self) -> &SMatrix<f64, NX, NX> {
        &self.a
    }

    /// B.
    pub fn b(&self) -> &SMatrix<f64, NX, NU> {
        &self.b
    }

    /// v_x.
    /// The driver's impedance z_H of the model.
    pub fn human_impedance(&self) -> Impedance {
        self.human
    }

    /// The automation's impedance z_A of the model (motor side: `n k_A (θ_A − n θ_S)`).
    pub fn automation_impedance(&self) -> Impedance {
        self.automation
    }

    /// J_SW + J_H.
    pub fn wheel_inertia_kg_m2(&self) -> f64 {
        self.wheel_inertia_kg_m2
    }

    /// n = r_S / r_M.
    pub fn belt_ratio(&self) -> f64 {
        self.belt_ratio
    }

    /// K_T.
    pub fn torque_sensor_stiffness_nm_per_rad(&self) -> f64 {
        self.torque_sensor_stiffness_nm_per_rad
    }

    pub fn speed_m_per_s(&self) -> f64 {
        self.speed_m_per_s
    }

    /// τ_T = K_T (θ_SW − θ_S) (Eq. 4.3).
    pub fn sensor_torque_nm(&self, x: &[f64; NX]) -> f64 {
        self.torque_sensor_stiffness_nm_per_rad * (x[WHEEL] - x[COLUMN])
    }

    /// ẋ = A x + B u.
    pub fn derivative(&self, x: &[f64; NX], u: &[f64; NU]) -> [f64; NX] {
        let dx = self.a * SVector::from(*x) + self.b * SVector::from(*u);
        dx.into()
    }

    /// The exact zero-order-hold map over `step_s`.
    pub fn discretise(&self, step_s: f64) -> Result<Discrete, ModelError> {
        check("step", step_s, true)?;
        let mut m = SMatrix::<f64, { NX + NU }, { NX + NU }>::zeros();
        m.fixed_view_mut::<NX, NX>(0, 0)
            .copy_from(&(self.a * step_s));
        m.fixed_view_mut::<NX, NU>(0, NX)
            .copy_from(&(self.b * step_s));
        let e = m.exp();
        if !e.iter().all(|v| v.is_finite()) {
            return Err(ModelError::NonFinite { step_s });
        }
        let mut phi = [[0.0; NX]; NX];
        let mut gamma = [[0.0; NU]; NX];
        for i in 0..NX {
            for j in 0..NX {
                phi[i][j] = e[(i, j)];
            }
            for j in 0..NU {
                gamma[i][j] = e[(i, NX + j)];
            }
        }
        Ok(Discrete { phi, gamma, step_s })
    }
}

/// `x⁺ = Φ x + Γ u` over one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Discrete {
    /// Φ.
    pub phi: [[f64; NX]; NX],
    /// Γ.
    pub gamma: [[f64; NU]; NX],
    /// The step (s).
    pub step_s: f64,
}

impl Discrete {
    /// One step.
    #[inline]
    pub fn step(&self, x: &[f64; NX], u: &[f64; NU]) -> [f64; NX] {
        let mut out = [0.0; NX];
        for (i, o) in out.iter_mut().enumerate() {
            let row = &self.phi[i];
            let mut s = 0.0;
            for j in 0..NX {
                s += row[j] * x[j];
            }
            *o = s + self.gamma[i][0] * u[0] + self.gamma[i][1] * u[1];
        }
        out
    }

    /// Largest |eigenvalue| of Φ.
    pub fn spectral_radius(&self) -> f64 {
        let m = SMatrix::<f64, NX, NX>::from_fn(|i, j| self.phi[i][j]);
        m.complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max)
    }
}
