//! The automation's low-level impedance law and how it becomes a PWM duty.
//!
//! # The law at the column (seed Eq. 2.2b)
//!
//! ```text
//! τ_A = B_A (θ̇_A − θ̇_S) + K_A (θ_A − θ_S)
//! ```
//!
//! Eq. 2.2b is printed in motor coordinates (θ_M = (r_S/r_M) θ_S, the ratio appearing inside
//! the brackets). **Decision:** the rig works in column coordinates throughout: θ_A is a
//! column (steering-wheel) angle like θ_H and θ_S, Z_A = [B_A, K_A] has the units and the
//! scale of the driver's Z_H (N·m·s/rad and N·m/rad at the column, so the seed's
//! non-adaptive baseline Z_A = Z̄_H means the same thing whatever the belt), and τ_A is a
//! column torque. The belt only enters the conversion to the motor: with n = r_S/r_M =
//! `mechanics.belt_ratio` the column torque is n times the motor torque (r_M τ_SM = r_S τ_MS,
//! seed §2.2.1), so the motor must produce τ_M = τ_A / n, i.e. a current
//! i = τ_A / (n k_I), and the motor turns at θ̇_M = n θ̇_S. (Table 2.1 and 4.1 use n = 1,
//! where the two readings coincide; the real rig's 72:15 belt has n = 4.8.)
//!
//! # Duty, `impedance_output = "torque"` (the default)
//!
//! ```text
//! i    = τ_A / (n k_I)                clamped to ± host.plant.command_current_limit_a
//! v    = R i + k_b n θ̇_S              (Eq. 3.5 at di/dt = 0, back-EMF compensated)
//! duty = v / V_supply                  clamped to [−1, 1]
//! ```
//!
//! With the emulator's sign conventions (positive duty → positive current → positive column
//! torque n k_I i) the current settles at i = τ_A/(n k_I) within L/R of a step (tested).
//! The inductance is not compensated (L/R = 1.4 ms with the presets' motor).
//!
//! # The command's current limit (both outputs)
//!
//! The law's current saturates at `host.plant.command_current_limit_a`, which the
//! configuration holds below `host.safety.current_limit_a`: a large impedance times a large
//! error (an uncooperative driver far from θ_A) gives a saturated torque, not an over-current
//! latch. The over-current fault stays for what the law did not ask for (a shorted bridge, a
//! motor node not obeying). In torque mode the current command itself is clamped; in the
//! Eq. 3.6 voltage mode the voltage is held within `k_b n θ̇_S ± R i_max`, the window whose
//! steady-state current stays within the limit. A cycle where either clamp acted is counted
//! ([`crate::PlantLoop::current_limited_cycles`]).
//!
//! # Duty, `impedance_output = "voltage-eq36"` (the seed's §3.2.3)
//!
//! ```text
//! v_t  = K_A (θ_A − θ_S) + B_A (θ̇_A − θ̇_S) + J_A (θ̈_A − θ̈_S)     (Eq. 3.6)
//! duty = v_t / V_supply                 clamped to [−1, 1]
//! ```
//!
//! exactly as printed, J_A = `automation.voltage_feedback_inertia`. It treats the impedance
//! gains as volts per radian: it neither compensates the back-EMF nor scales by R/(n k_I),
//! so the torque it produces is not τ_A (at stall it is n k_I v_t / R, ≈ 0.57 v_t N·m with
//! the presets' motor and n = 1). It is kept for reproducing the seed's rig; the request's
//! `column_torque_nm` still reports the impedance law's τ_A.

/// Z_A and θ_A as they are in force in one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImpedanceInForce {
    /// B_A.
    pub damping_nms_per_rad: f64,
    /// K_A.
    pub stiffness_nm_per_rad: f64,
    /// θ_A (extrapolated to the cycle's time).
    pub intent_rad: f64,
    /// θ̇_A.
    pub intent_rate_rad_per_s: f64,
    /// θ̈_A.
    pub intent_accel_rad_per_s2: f64,
}

/// τ_A = B_A(θ̇_A − θ̇_S) + K_A(θ_A − θ_S): seed Eq. 2.2b in column coordinates.
pub fn impedance_torque_nm(z: &ImpedanceInForce, theta_s_rad: f64, rate_s_rad_per_s: f64) -> f64 {
    z.damping_nms_per_rad * (z.intent_rate_rad_per_s - rate_s_rad_per_s)
        + z.stiffness_nm_per_rad * (z.intent_rad - theta_s_rad)
}

/// v_t of seed Eq. 3.6 (volts, taken literally).
pub fn voltage_eq36_v(
    z: &ImpedanceInForce,
    voltage_feedback_inertia: f64,
    theta_s_rad: f64,
    rate_s_rad_per_s: f64,
    accel_s_rad_per_s2: f64,
) -> f64 {
    z.stiffness_nm_per_rad * (z.intent_rad - theta_s_rad)
        + z.damping_nms_per_rad * (z.intent_rate_rad_per_s - rate_s_rad_per_s)
        + voltage_feedback_inertia * (z.intent_accel_rad_per_s2 - accel_s_rad_per_s2)
}

/// The motor and belt as the duty computation sees them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorModel {
    /// n = r_S/r_M.
    pub belt_ratio: f64,
    /// R.
    pub resistance_ohm: f64,
    /// k_I.
    pub torque_constant_nm_per_a: f64,
    /// k_b.
    pub back_emf_v_s_per_rad: f64,
    /// V_supply.
    pub supply_voltage_v: f64,
    /// The largest current the law commands (`host.plant.command_current_limit_a`).
    pub command_current_limit_a: f64,
}

impl MotorModel {
    /// Motor current for a column torque: τ_A / (n k_I), clamped to the command limit, and
    /// whether the clamp acted (NaN stays NaN: the caller checks).
    pub fn current_for_column_torque_a(&self, tau_a_nm: f64) -> (f64, bool) {
        let i = tau_a_nm / (self.belt_ratio * self.torque_constant_nm_per_a);
        let lim = self.command_current_limit_a;
        let c = i.clamp(-lim, lim);
        (c, c != i && !i.is_nan())
    }

    /// Duty for a column torque at column rate θ̇_S (torque mode, see the module docs),
    /// before the final clamp to [−1, 1], and whether the current was limited.
    pub fn torque_mode_duty_unclamped(&self, tau_a_nm: f64, rate_s_rad_per_s: f64) -> (f64, bool) {
        let (i, limited) = self.current_for_column_torque_a(tau_a_nm);
        let v = self.resistance_ohm * i
            + self.back_emf_v_s_per_rad * self.belt_ratio * rate_s_rad_per_s;
        (v / self.supply_voltage_v, limited)
    }

    /// A voltage duty held within the window `k_b n θ̇_S ± R i_max` (over `V_supply`) whose
    /// steady-state current stays within the command limit, and whether it was held.
    pub fn current_limited_duty(&self, duty: f64, rate_s_rad_per_s: f64) -> (f64, bool) {
        let v = self.supply_voltage_v;
        let emf = self.back_emf_v_s_per_rad * self.belt_ratio * rate_s_rad_per_s / v;
        let span = self.resistance_ohm * self.command_current_limit_a / v;
        let (lo, hi) = (emf - span, emf + span);
        if lo.is_nan() || hi.is_nan() {
            return (duty, false); // a non-finite rate: the caller's checks catch it
        }
        let c = duty.clamp(lo, hi);
        (c, c != duty && !duty.is_nan())
    }
}

/// Clamps a finite duty to [−1, 1]; a non-finite duty (NaN or ±∞) is `None`: the loop
/// then commands zero and flags the cycle.
pub fn clamp_duty(duty: f64) -> Option<f64> {
    duty.is_finite().then(|| duty.clamp(-1.0, 1.0))
}
