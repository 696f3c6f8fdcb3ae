//! The vehicle: the linear bicycle model of seed Eq. 4.4-4.6 with Table 4.1's parameters.
//!
//! ```text
//! ẋ_V = A_V x_V + B_V θ_S,   x_V = [v_y, r, y, ψ]ᵀ                          (Eq. 4.4)
//!
//!        ⎡ −(C_f + C_r)/(m v_x)      (−l_f C_f + l_r C_r)/(m v_x) − v_x    0   0  ⎤
//! A_V =  ⎢ (−l_f C_f + l_r C_r)/(I_z v_x)   −(l_f² C_f + l_r² C_r)/(I_z v_x)  0   0  ⎥  (Eq. 4.5)
//!        ⎢ 1                          0                                  0   v_x⎥
//!        ⎣ 0                          1                                  0   0  ⎦
//!
//! B_V = [C_f/(m r_sw), l_f C_f/(I_z r_sw), 0, 0]ᵀ                               (Eq. 4.6)
//! ```
//!
//! # Checked against the seed
//!
//! * **Row 1** as printed, (−l_f C_f + l_r C_r − m v_x²)/(m v_x), is the textbook entry
//!   (−l_f C_f + l_r C_r)/(m v_x) − v_x: kept.
//! * **Row 2** as printed has two sign errors: (l_f C_f − l_r C_r)/(I_z v_x) and
//!   (−l_f² C_f + l_r² C_r)/(I_z v_x). From I_z ṙ = l_f F_yf − l_r F_yr with
//!   F_yf = C_f(δ − (v_y + l_f r)/v_x) and F_yr = −C_r(v_y − l_r r)/v_x the entries are
//!   (−l_f C_f + l_r C_r)/(I_z v_x) and −(l_f² C_f + l_r² C_r)/(I_z v_x). With Table 4.1's
//!   numbers the printed yaw-damping entry is +3.6 s⁻¹ at 20 m/s (an unstable vehicle that
//!   yaws away by itself); the corrected one is −8.7 s⁻¹. The corrected form is what gives
//!   the closed-form steady state r = v_x δ / (L + K_us v_x²) (tested).
//! * **Row 3** `[1 0 0 v_x]`: ẏ = v_y + v_x ψ (small-angle lateral position in the road
//!   frame); **row 4**: ψ̇ = r. Kept.
//! * **B_V** already divides by r_sw: it acts on the column angle θ_S, i.e. on the
//!   road-wheel angle δ = θ_S / r_sw with B = [C_f/m, l_f C_f/I_z, 0, 0]ᵀ. The model is
//!   driven with θ_S and B_V; r_sw is not divided a second time.
//! * Table 4.1 names the rear stiffness "C_t"; it is C_αr (`rear_cornering_stiffness`).
//!
//! # Integration
//!
//! Classical RK4 over each cycle's actual dt, with θ_S interpolated linearly between the
//! previous and the current cycle (first-order hold), in sub-steps of at most 1/‖A_V‖_∞
//! (|λ h| ≤ 1, well inside RK4's stability region |λ h| < 2.78 on the real axis) so the
//! integration is stable for any dt the loop sees; at most [`MAX_VEHICLE_SUBSTEPS`] per
//! cycle. The fixed point of RK4 on a linear system with a constant input is the exact
//! equilibrium, so the steady state is not biased by the step. The distance along the road
//! grows by v_x·dt (v_x is constant, §3.2.1: neither agent controls the speed).

use crate::PlantLoopError;
use rig_config::Vehicle;

/// Most RK4 sub-steps per cycle (a guard against a stalled loop's huge dt: with the presets
/// one sub-step covers 50 ms at 13 m/s and 2.3 ms at the slowest allowed 0.5 m/s).
pub const MAX_VEHICLE_SUBSTEPS: u32 = 1000;

/// The vehicle's states.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// v_y: lateral velocity.
    pub lateral_velocity_m_per_s: f64,
    /// r (the seed's ω): yaw rate.
    pub yaw_rate_rad_per_s: f64,
    /// y_V: lateral position.
    pub lateral_position_m: f64,
    /// ψ: yaw angle.
    pub yaw_rad: f64,
    /// Distance travelled along the road (∫ v_x dt).
    pub distance_m: f64,
}

/// The linear bicycle model (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Bicycle {
    a: [[f64; 4]; 4],
    b: [f64; 4],
    speed_m_per_s: f64,
    max_substep_s: f64,
    x: [f64; 4],
    distance_m: f64,
}

impl Bicycle {
    /// From the `[vehicle]` section (every parameter finite and > 0, checked here).
    pub fn from_config(v: &Vehicle) -> Result<Self, PlantLoopError> {
        if let Some((name, value)) = v.first_non_positive() {
            return Err(PlantLoopError::invalid(name, value, "finite and > 0"));
        }
        let (a, b) = v.lateral_matrices();
        let norm = a
            .iter()
            .map(|row| row.iter().map(|x| x.abs()).sum::<f64>())
            .fold(0.0, f64::max);
        let max_substep_s = if norm.is_finite() && norm > 0.0 {
            1.0 / norm
        } else {
            return Err(PlantLoopError::invalid(
                "vehicle",
                norm,
                "parameters giving a finite, non-zero A_V",
            ));
        };
        Ok(Self {
            a,
            b,
            speed_m_per_s: v.speed_m_per_s,
            max_substep_s,
            x: [0.0; 4],
            distance_m: 0.0,
        })
    }

    /// A_V of Eq. 4.5 (corrected row 2, see the module docs).
    pub fn a_matrix(&self) -> [[f64; 4]; 4] {
        self.a
    }

    /// B_V of Eq. 4.6 (per rad of column angle θ_S).
    pub fn b_vector(&self) -> [f64; 4] {
        self.b
    }

    /// Longest RK4 sub-step, 1/‖A_V‖_∞.
    pub fn max_substep_s(&self) -> f64 {
        self.max_substep_s
    }

    /// The state.
    pub fn state(&self) -> VehicleState {
        VehicleState {
            lateral_velocity_m_per_s: self.x[0],
            yaw_rate_rad_per_s: self.x[1],
            lateral_position_m: self.x[2],
            yaw_rad: self.x[3],
            distance_m: self.distance_m,
        }
    }

    /// Back to straight ahead on the centreline at distance 0.
    pub fn reset(&mut self) {
        self.x = [0.0; 4];
        self.distance_m = 0.0;
    }

    /// ẋ_V = A_V x + B_V θ_S (Eq. 4.4).
    pub fn derivative(&self, x: &[f64; 4], column_angle_rad: f64) -> [f64; 4] {
        let mut d = [0.0; 4];
        for (i, di) in d.iter_mut().enumerate() {
            *di = self.a[i][0] * x[0]
                + self.a[i][1] * x[1]
                + self.a[i][2] * x[2]
                + self.a[i][3] * x[3]
                + self.b[i] * column_angle_rad;
        }
        d
    }

    /// Advances by `dt_s` with the column angle moving linearly from `theta_s_start` to
    /// `theta_s_end`. A non-finite or non-positive `dt_s` does nothing; non-finite angles
    /// count as 0. A state that became non-finite (impossible with finite inputs) is reset.
    pub fn step(&mut self, dt_s: f64, theta_s_start: f64, theta_s_end: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let th0 = if theta_s_start.is_finite() {
            theta_s_start
        } else {
            0.0
        };
        let th1 = if theta_s_end.is_finite() {
            theta_s_end
        } else {
            0.0
        };
        let wanted = (dt_s / self.max_substep_s).ceil();
        let n = if wanted >= f64::from(MAX_VEHICLE_SUBSTEPS) {
            MAX_VEHICLE_SUBSTEPS
        } else {
            (wanted as u32).max(1)
        };
        // A stalled loop's dt beyond the cap is integrated at the longest stable sub-step.
        let h = (dt_s / f64::from(n)).min(self.max_substep_s);
        let span = h * f64::from(n);
        let input = |t: f64| th0 + (th1 - th0) * (t / span);
        let mut x = self.x;
        for k in 0..n {
            let t0 = f64::from(k) * h;
            let k1 = self.derivative(&x, input(t0));
            let k2 = self.derivative(&axpy(&x, 0.5 * h, &k1), input(t0 + 0.5 * h));
            let k3 = self.derivative(&axpy(&x, 0.5 * h, &k2), input(t0 + 0.5 * h));
            let k4 = self.derivative(&axpy(&x, h, &k3), input(t0 + h));
            for j in 0..4 {
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
        }
        let distance = self.distance_m + self.speed_m_per_s * dt_s;
        if x.iter().all(|v| v.is_finite()) && distance.is_finite() {
            self.x = x;
            self.distance_m = distance;
        } else {
            self.reset();
        }
    }
}

fn axpy(x: &[f64; 4], h: f64, d: &[f64; 4]) -> [f64; 4] {
    [
        x[0] + h * d[0],
        x[1] + h * d[1],
        x[2] + h * d[2],
        x[3] + h * d[3],
    ]
}
