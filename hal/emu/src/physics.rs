//! The plant of the emulated rig: steering wheel, torque sensor, steering column, belt,
//! DC motor and its H-bridge (seed Eq. 2.1a-2.2c, 3.4-3.5, Table 2.1).
//!
//! # Model
//!
//! Let `n = r_S/r_M` (the belt ratio), so θ_M = n·θ_S (the belt is rigid; seed §2.2.1's
//! kinematic and kinetic constraints r_M θ_M = r_S θ_S and r_M τ_SM = r_S τ_MS).
//! With J_w = J_SW + J_H (Eq. 2.2a's −J_H θ̈_SW moved to the left of Eq. 2.1a) and
//! J_c = J_S + n²·J_M (Eq. 2.1b and 2.1c combined through the belt):
//!
//! ```text
//! J_w θ̈_SW = B_H(θ̇_H − θ̇_SW) + K_H(θ_H − θ_SW) − τ_T − c_T(θ̇_SW − θ̇_S) + τ_stop
//! J_c θ̈_S  = τ_T + c_T(θ̇_SW − θ̇_S) + τ_V − b_S θ̇_S − k_S θ_S − n² b_M θ̇_S + n k_I i
//! L di/dt  = v − R i − k_b n θ̇_S                     (Eq. 3.5, with θ̇_M for θ_M: see below)
//! τ_T      = K_T (θ_SW − θ_S)                         (Eq. 2.2c)
//! ```
//!
//! * τ_A, the motor torque at the column, is n·k_I·i (Eq. 3.4's k_I I_M through the belt).
//! * Eq. 3.5 as printed has `k_b θ_M`; a back-EMF is proportional to speed, so this is read
//!   as `k_b θ̇_M` (a typo in the seed).
//! * Eq. 3.4's motor stiffness k_M is not modelled separately: the column's centring
//!   stiffness k_S (seed §3.2.3's load M_1) is the only stiffness to ground.
//! * c_T is an optional structural damping of the torque sensor (0 in the seed's presets).
//! * **End stops** act on the wheel beyond ±`wheel_angle_limit_rad`: a one-sided spring
//!   `k_stop` with damper `c_stop`, `τ_stop = −(k_stop·δ + c_stop·θ̇_SW)` with δ the
//!   penetration, limited so that the stop only ever pushes the wheel back (it never pulls,
//!   so the wheel leaves the stop cleanly). A penalty stop rather than a clamp keeps the
//!   state continuous, the energy ledger exact and the integrator unchanged. `k_stop = 0`
//!   disables the stops.
//! * **H-bridge.** [`BridgeCommand::Duty`] applies the average voltage `duty·V_supply`
//!   (PWM ripple at 3 kHz is averaged out: its mean torque is zero). `duty = 0` shorts the
//!   motor through the low sides (back-EMF braking). [`BridgeCommand::Coast`] opens the
//!   bridge: the current is zero (its magnetic energy is returned to the supply at once;
//!   conduction of the freewheeling diodes above `V_supply` of back-EMF is not modelled).
//!   **Current limit:** the bridge is a current-limited voltage source, the average model of
//!   a chopping current limiter. While |i| is at the limit and the commanded voltage would
//!   drive it further, the bridge lowers its average voltage to `R i + k_b θ̇_M`, so
//!   `di/dt = 0`; any overshoot inside a sub-step is projected back onto the limit and the
//!   removed magnetic energy is booked to the supply.
//!
//! # Integrator
//!
//! Classical fourth-order Runge-Kutta on the five states (plus four energy integrals), with
//! the 1 ms cycle split into sub-steps of at most `nodes.fast_cycle_s /
//! nodes.emulator_substeps` (50 µs in the presets). Why: with Table 2.1's numbers the
//! wheel-column torsion mode is at √(K_T(1/J_w + 1/J_c)) ≈ 426 rad/s and the electrical pole
//! at R/L = 700 s⁻¹. Explicit Euler's growth factor on the undamped mode at 1 ms is
//! |1 + 0.426i| ≈ 1.087 per step (divergent, see the tests); RK4's stability region reaches
//! |λh| ≈ 2.8 on the imaginary axis and its amplitude error is ≈ (λh)⁶/72 per step, i.e.
//! ≈ 1e-12 at λh ≈ 0.02. RK4 (unlike an exact discretisation of the linear part) handles the
//! non-linear stops and current limit and the driver's time-varying B_H, K_H without
//! re-factorising anything. As a guard against stiff inputs (a large K_H or B_H), each call
//! also bounds the spectral radius ρ of the plant at the given inputs and uses enough
//! sub-steps that ρ·h ≤ [`MAX_RHO_H`].
//!
//! Within one call of [`Plant::step`] the inputs are held except the intent, which moves at
//! the given rate: θ_H(t_k + s) = θ_H + θ̇_H·s (a first-order hold consistent with θ̇_H).
//!
//! No allocation, no wall clock: everything is a function of the state, the inputs and dt.

use rig_config::RigConfig;

/// Largest spectral-radius × sub-step product the integrator accepts (numerical, not
/// physical: RK4 is stable up to ≈ 2.8; 1.0 keeps its per-step error small).
pub const MAX_RHO_H: f64 = 1.0;

/// Hard cap on RK4 sub-steps within one call of [`Plant::step`] (numerical guard so a
/// pathological input can never stall the 1 kHz loop; reported in
/// [`PlantOutputs::substeps`]).
pub const MAX_SUBSTEPS_PER_CALL: u32 = 10_000;

/// A parameter of [`PlantParams`] is out of its physical range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// The named parameter must be finite and strictly positive.
    #[error("plant parameter {name} = {value} must be finite and > 0")]
    NotPositive {
        /// Field name in [`PlantParams`].
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// The named parameter must be finite and non-negative.
    #[error("plant parameter {name} = {value} must be finite and >= 0")]
    Negative {
        /// Field name in [`PlantParams`].
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
}

/// Physical parameters of the plant, in SI units (names say which). Built from the
/// configuration by [`PlantParams::from_config`]; fields are public so tests and studies can
/// vary one of them.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantParams {
    /// J_SW (`mechanics.wheel_inertia_kg_m2`).
    pub wheel_inertia_kg_m2: f64,
    /// J_H, the driver's arm inertia, which moves with the wheel (`driver.arm_inertia_kg_m2`).
    pub arm_inertia_kg_m2: f64,
    /// J_S (`mechanics.column_inertia_kg_m2`).
    pub column_inertia_kg_m2: f64,
    /// J_M on the motor side (`mechanics.motor_inertia_kg_m2`).
    pub motor_inertia_kg_m2: f64,
    /// K_T (`mechanics.torque_sensor_stiffness_nm_per_rad`).
    pub torque_sensor_stiffness_nm_per_rad: f64,
    /// c_T (`mechanics.torque_sensor_damping_nms_per_rad`).
    pub torque_sensor_damping_nms_per_rad: f64,
    /// b_S (`mechanics.column_damping_nms_per_rad`).
    pub column_damping_nms_per_rad: f64,
    /// k_S (`mechanics.column_stiffness_nm_per_rad`).
    pub column_stiffness_nm_per_rad: f64,
    /// n = r_S/r_M (`mechanics.belt_ratio`).
    pub belt_ratio: f64,
    /// End stops at ± this wheel angle (`mechanics.wheel_angle_limit_rad`).
    pub wheel_angle_limit_rad: f64,
    /// k_stop (`mechanics.end_stop_stiffness_nm_per_rad`); 0 disables the stops.
    pub end_stop_stiffness_nm_per_rad: f64,
    /// c_stop (`mechanics.end_stop_damping_nms_per_rad`).
    pub end_stop_damping_nms_per_rad: f64,
    /// R (`motor.resistance_ohm`).
    pub resistance_ohm: f64,
    /// L (`motor.inductance_h`).
    pub inductance_h: f64,
    /// k_I (`motor.torque_constant_nm_per_a`).
    pub torque_constant_nm_per_a: f64,
    /// k_b (`motor.back_emf_v_s_per_rad`).
    pub back_emf_v_s_per_rad: f64,
    /// b_M on the motor shaft (`motor.viscous_friction_nms_per_rad`).
    pub motor_friction_nms_per_rad: f64,
    /// V_supply (`motor.supply_voltage_v`).
    pub supply_voltage_v: f64,
    /// Bridge current limit (`motor.current_limit_a`).
    pub current_limit_a: f64,
    /// Longest RK4 sub-step (`nodes.fast_cycle_s / nodes.emulator_substeps`).
    pub max_substep_s: f64,
}

impl PlantParams {
    /// The plant's parameters from a (validated) rig configuration: sections `mechanics`,
    /// `motor`, `driver.arm_inertia_kg_m2` and `nodes` (sub-step length).
    pub fn from_config(cfg: &RigConfig) -> Self {
        let m = &cfg.mechanics;
        let e = &cfg.motor;
        Self {
            wheel_inertia_kg_m2: m.wheel_inertia_kg_m2,
            arm_inertia_kg_m2: cfg.driver.arm_inertia_kg_m2,
            column_inertia_kg_m2: m.column_inertia_kg_m2,
            motor_inertia_kg_m2: m.motor_inertia_kg_m2,
            torque_sensor_stiffness_nm_per_rad: m.torque_sensor_stiffness_nm_per_rad,
            torque_sensor_damping_nms_per_rad: m.torque_sensor_damping_nms_per_rad,
            column_damping_nms_per_rad: m.column_damping_nms_per_rad,
            column_stiffness_nm_per_rad: m.column_stiffness_nm_per_rad,
            belt_ratio: m.belt_ratio,
            wheel_angle_limit_rad: m.wheel_angle_limit_rad,
            end_stop_stiffness_nm_per_rad: m.end_stop_stiffness_nm_per_rad,
            end_stop_damping_nms_per_rad: m.end_stop_damping_nms_per_rad,
            resistance_ohm: e.resistance_ohm,
            inductance_h: e.inductance_h,
            torque_constant_nm_per_a: e.torque_constant_nm_per_a,
            back_emf_v_s_per_rad: e.back_emf_v_s_per_rad,
            motor_friction_nms_per_rad: e.viscous_friction_nms_per_rad,
            supply_voltage_v: e.supply_voltage_v,
            current_limit_a: e.current_limit_a,
            max_substep_s: cfg.nodes.fast_cycle_s / cfg.nodes.emulator_substeps.max(1) as f64,
        }
    }

    /// Checks every parameter's sign (the config's validation checks its ranges).
    pub fn validate(&self) -> Result<(), PlantError> {
        let positive = [
            ("wheel_inertia_kg_m2", self.wheel_inertia_kg_m2),
            ("column_inertia_kg_m2", self.column_inertia_kg_m2),
            (
                "torque_sensor_stiffness_nm_per_rad",
                self.torque_sensor_stiffness_nm_per_rad,
            ),
            ("belt_ratio", self.belt_ratio),
            ("wheel_angle_limit_rad", self.wheel_angle_limit_rad),
            ("resistance_ohm", self.resistance_ohm),
            ("inductance_h", self.inductance_h),
            ("torque_constant_nm_per_a", self.torque_constant_nm_per_a),
            ("back_emf_v_s_per_rad", self.back_emf_v_s_per_rad),
            ("supply_voltage_v", self.supply_voltage_v),
            ("current_limit_a", self.current_limit_a),
            ("max_substep_s", self.max_substep_s),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlantError::NotPositive { name, value });
            }
        }
        let non_negative = [
            ("arm_inertia_kg_m2", self.arm_inertia_kg_m2),
            ("motor_inertia_kg_m2", self.motor_inertia_kg_m2),
            (
                "torque_sensor_damping_nms_per_rad",
                self.torque_sensor_damping_nms_per_rad,
            ),
            (
                "column_damping_nms_per_rad",
                self.column_damping_nms_per_rad,
            ),
            (
                "column_stiffness_nm_per_rad",
                self.column_stiffness_nm_per_rad,
            ),
            (
                "end_stop_stiffness_nm_per_rad",
                self.end_stop_stiffness_nm_per_rad,
            ),
            (
                "end_stop_damping_nms_per_rad",
                self.end_stop_damping_nms_per_rad,
            ),
            (
                "motor_friction_nms_per_rad",
                self.motor_friction_nms_per_rad,
            ),
        ];
        for (name, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PlantError::Negative { name, value });
            }
        }
        Ok(())
    }

    /// J_w = J_SW + J_H: the inertia the wheel's equation sees (Eq. 2.1a with 2.2a).
    pub fn wheel_side_inertia_kg_m2(&self) -> f64 {
        self.wheel_inertia_kg_m2 + self.arm_inertia_kg_m2
    }

    /// J_c = J_S + n²·J_M: column plus motor rotor reflected through the belt (Eq. 2.1b-c).
    pub fn column_side_inertia_kg_m2(&self) -> f64 {
        self.column_inertia_kg_m2 + self.belt_ratio * self.belt_ratio * self.motor_inertia_kg_m2
    }

    /// Natural frequency of the free wheel-column torsion mode, √(K_T(1/J_w + 1/J_c)).
    pub fn torsion_mode_rad_per_s(&self) -> f64 {
        (self.torque_sensor_stiffness_nm_per_rad
            * (1.0 / self.wheel_side_inertia_kg_m2() + 1.0 / self.column_side_inertia_kg_m2()))
        .sqrt()
    }
}

/// The five states of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantState {
    /// θ_SW: steering-wheel angle.
    pub wheel_angle_rad: f64,
    /// θ̇_SW.
    pub wheel_rate_rad_per_s: f64,
    /// θ_S: steering-column angle (θ_M = n·θ_S).
    pub column_angle_rad: f64,
    /// θ̇_S.
    pub column_rate_rad_per_s: f64,
    /// i_M: armature current (positive current gives positive column torque).
    pub current_a: f64,
}

/// What the H-bridge is told to do (the motor node's output stage).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BridgeCommand {
    /// PWM duty in [-1, 1]; average voltage `duty·V_supply`. 0 shorts the motor (braking).
    /// Values outside [-1, 1] are clamped; a non-finite value counts as 0.
    Duty(f64),
    /// Average terminal voltage, clamped to ±V_supply; a non-finite value counts as 0.
    Voltage(f64),
    /// Bridge disabled (outputs high-impedance): no current.
    Coast,
}

impl Default for BridgeCommand {
    fn default() -> Self {
        BridgeCommand::Duty(0.0)
    }
}

/// Inputs of one call of [`Plant::step`], valid at the start of the interval.
/// Non-finite values count as 0; negative arm damping or stiffness counts as 0.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantInputs {
    /// The H-bridge command.
    pub bridge: BridgeCommand,
    /// θ_H: the driver's intent (the motion source behind the arm, Eq. 2.2a).
    pub intent_rad: f64,
    /// θ̇_H; the intent moves at this rate during the interval.
    pub intent_rate_rad_per_s: f64,
    /// B_H: arm damping (Eq. 2.2a).
    pub arm_damping_nms_per_rad: f64,
    /// K_H: arm stiffness (Eq. 2.2a).
    pub arm_stiffness_nm_per_rad: f64,
    /// τ_V: external (road) torque on the column (Eq. 2.1b); 0 in the seed's §2.4.
    pub road_torque_nm: f64,
}

/// Energy stored in the plant (the driver's own arm spring is not part of it).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EnergyTerms {
    /// ½ J_w θ̇_SW² (wheel and the driver's arm inertia).
    pub wheel_kinetic_j: f64,
    /// ½ J_c θ̇_S² (column and the reflected motor rotor).
    pub column_kinetic_j: f64,
    /// ½ K_T (θ_SW − θ_S)².
    pub torque_sensor_spring_j: f64,
    /// ½ k_S θ_S².
    pub column_spring_j: f64,
    /// ½ k_stop δ² (δ: penetration into an end stop).
    pub end_stop_spring_j: f64,
    /// ½ L i².
    pub magnetic_j: f64,
}

impl EnergyTerms {
    /// Kinetic + spring + magnetic energy.
    pub fn total_j(&self) -> f64 {
        self.wheel_kinetic_j
            + self.column_kinetic_j
            + self.torque_sensor_spring_j
            + self.column_spring_j
            + self.end_stop_spring_j
            + self.magnetic_j
    }
}

/// Energy that crossed the plant's boundary since construction (or the last
/// [`Plant::set_state`]), integrated by the same RK4 as the states. For every run,
/// `E(t) − E(0) = supplied + driver_work + road_work − dissipated` up to the integrator's
/// error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EnergyLedger {
    /// ∫ v_bridge·i dt (negative when the motor regenerates or coasting returns ½Li²).
    pub supplied_j: f64,
    /// ∫ [B_H(θ̇_H − θ̇_SW) + K_H(θ_H − θ_SW)]·θ̇_SW dt: work of the driver's arm on the wheel.
    pub driver_work_j: f64,
    /// ∫ τ_V θ̇_S dt.
    pub road_work_j: f64,
    /// ∫ (c_T Δθ̇² + b_S θ̇_S² + n² b_M θ̇_S² + R i² + end-stop damping
    ///   + (k_b − k_I)·n·i·θ̇_S) dt; the last term is zero when k_b = k_I (SI-consistent motor).
    pub dissipated_j: f64,
}

impl EnergyLedger {
    /// supplied + driver + road − dissipated: the expected change of the stored energy.
    pub fn net_inflow_j(&self) -> f64 {
        self.supplied_j + self.driver_work_j + self.road_work_j - self.dissipated_j
    }
}

/// Everything the plant reports after one call of [`Plant::step`], at the end of the interval.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantOutputs {
    /// Simulated time of the plant (sum of the dt of all steps).
    pub time_s: f64,
    /// θ_SW, θ̇_SW, θ_S, θ̇_S, i_M.
    pub state: PlantState,
    /// θ_M = n·θ_S.
    pub motor_angle_rad: f64,
    /// θ̇_M = n·θ̇_S.
    pub motor_rate_rad_per_s: f64,
    /// θ̈_SW at the end of the interval.
    pub wheel_accel_rad_per_s2: f64,
    /// τ_T = K_T(θ_SW − θ_S) (Eq. 2.2c): the torsion of the sensor's spring.
    pub sensor_torque_nm: f64,
    /// Torque the sensor actually transmits: τ_T + c_T(θ̇_SW − θ̇_S) (= τ_T when c_T = 0).
    pub transmitted_torque_nm: f64,
    /// τ_H of Eq. 2.2a, including −J_H θ̈_SW: the torque the hand applies to the rim.
    pub driver_torque_nm: f64,
    /// k_I·i on the motor shaft (Eq. 3.4).
    pub motor_torque_nm: f64,
    /// τ_A at the column: n·k_I·i.
    pub column_motor_torque_nm: f64,
    /// Torque of the end stop on the wheel (0 off the stops).
    pub end_stop_torque_nm: f64,
    /// Average voltage the bridge applied at the end of the interval (0 when coasting).
    pub bridge_voltage_v: f64,
    /// `true` if the bridge's current limit was holding the current at the end.
    pub current_limited: bool,
    /// Stored energy at the end of the interval.
    pub energy: EnergyTerms,
    /// Cumulative boundary energy (see [`EnergyLedger`]).
    pub ledger: EnergyLedger,
    /// RK4 sub-steps used for this interval.
    pub substeps: u32,
}

/// Number of integrated quantities: 5 states and 4 ledger integrals.
const NX: usize = 9;
type Aug = [f64; NX];

/// Sanitised inputs at one instant.
#[derive(Debug, Clone, Copy)]
struct Excitation {
    /// `Some(v)`: bridge driving average voltage v; `None`: open (coast).
    voltage_v: Option<f64>,
    intent_rad: f64,
    intent_rate_rad_per_s: f64,
    damping: f64,
    stiffness: f64,
    road_torque_nm: f64,
}

/// Right-hand side and auxiliary torques at one instant.
#[derive(Debug, Clone, Copy)]
struct Eval {
    d: Aug,
    tau_t: f64,
    tau_td: f64,
    tau_h_spring_damper: f64,
    tau_stop: f64,
    v_eff: f64,
    limited: bool,
}

/// Products and sums of the parameters that the right-hand side uses on every evaluation,
/// computed once (each is the same operation on the same operands as the inline expression
/// it replaces, so the bits are the same).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Coeffs {
    /// J_w = J_SW + J_H.
    jw: f64,
    /// J_c = J_S + n²·J_M.
    jc: f64,
    /// b_S + n²·b_M.
    b_col: f64,
    /// n·k_I (left-associated as in `n * k_I * i`).
    n_ki: f64,
    /// k_b − k_I.
    kb_minus_ki: f64,
}

impl Coeffs {
    fn of(p: &PlantParams) -> Self {
        let n = p.belt_ratio;
        Self {
            jw: p.wheel_side_inertia_kg_m2(),
            jc: p.column_side_inertia_kg_m2(),
            b_col: p.column_damping_nms_per_rad + n * n * p.motor_friction_nms_per_rad,
            n_ki: n * p.torque_constant_nm_per_a,
            kb_minus_ki: p.back_emf_v_s_per_rad - p.torque_constant_nm_per_a,
        }
    }
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

/// The emulated plant. Owns its state; [`Plant::step`] advances it.
#[derive(Debug, Clone, PartialEq)]
pub struct Plant {
    p: PlantParams,
    c: Coeffs,
    x: PlantState,
    ledger: EnergyLedger,
    time_s: f64,
}

impl Plant {
    /// A plant at rest at zero angle with zero current.
    pub fn new(params: PlantParams) -> Result<Self, PlantError> {
        params.validate()?;
        Ok(Self {
            c: Coeffs::of(&params),
            p: params,
            x: PlantState::default(),
            ledger: EnergyLedger::default(),
            time_s: 0.0,
        })
    }

    /// [`Plant::new`] with [`PlantParams::from_config`].
    pub fn from_config(cfg: &RigConfig) -> Result<Self, PlantError> {
        Self::new(PlantParams::from_config(cfg))
    }

    /// The parameters.
    pub fn params(&self) -> &PlantParams {
        &self.p
    }

    /// The current state.
    pub fn state(&self) -> PlantState {
        self.x
    }

    /// Simulated time (sum of the dt of all steps).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The cumulative energy ledger.
    pub fn ledger(&self) -> EnergyLedger {
        self.ledger
    }

    /// Replaces the state (non-finite entries become 0; the current is clamped to the
    /// bridge's limit) and clears the energy ledger. Time is kept.
    pub fn set_state(&mut self, s: PlantState) {
        let lim = self.p.current_limit_a;
        self.x = PlantState {
            wheel_angle_rad: finite_or_zero(s.wheel_angle_rad),
            wheel_rate_rad_per_s: finite_or_zero(s.wheel_rate_rad_per_s),
            column_angle_rad: finite_or_zero(s.column_angle_rad),
            column_rate_rad_per_s: finite_or_zero(s.column_rate_rad_per_s),
            current_a: finite_or_zero(s.current_a).clamp(-lim, lim),
        };
        self.ledger = EnergyLedger::default();
    }

    /// Stored energy of a state: kinetic + spring + magnetic.
    pub fn energy_of(&self, s: &PlantState) -> EnergyTerms {
        let p = &self.p;
        let dth = s.wheel_angle_rad - s.column_angle_rad;
        let pen = self.stop_penetration(s.wheel_angle_rad);
        EnergyTerms {
            wheel_kinetic_j: 0.5 * p.wheel_side_inertia_kg_m2() * s.wheel_rate_rad_per_s.powi(2),
            column_kinetic_j: 0.5 * p.column_side_inertia_kg_m2() * s.column_rate_rad_per_s.powi(2),
            torque_sensor_spring_j: 0.5 * p.torque_sensor_stiffness_nm_per_rad * dth * dth,
            column_spring_j: 0.5 * p.column_stiffness_nm_per_rad * s.column_angle_rad.powi(2),
            end_stop_spring_j: 0.5 * p.end_stop_stiffness_nm_per_rad * pen * pen,
            magnetic_j: 0.5 * p.inductance_h * s.current_a * s.current_a,
        }
    }

    /// Stored energy of the current state.
    pub fn energy(&self) -> EnergyTerms {
        self.energy_of(&self.x)
    }

    /// Time derivative of the state at `s` under `u` (intent taken as `u.intent_rad`). The
    /// right-hand side the integrator uses; exposed for linearisation and model-agreement
    /// tests.
    pub fn derivative(&self, s: &PlantState, u: &PlantInputs) -> PlantState {
        let e = self.excitation(u);
        let d = self.eval(&to_aug(s), &e).d;
        from_aug(&d)
    }

    /// Advances the plant by `dt_s` (normally `nodes.fast_cycle_s`) under `u`, with RK4
    /// sub-steps (see the module docs), and reports the end of the interval. A non-finite or
    /// non-positive `dt_s` leaves the plant unchanged.
    pub fn step(&mut self, dt_s: f64, u: &PlantInputs) -> PlantOutputs {
        let mut e = self.excitation(u);
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return self.outputs(&e, 0);
        }
        if e.voltage_v.is_none() && self.x.current_a != 0.0 {
            // Opening the bridge: the current stops and its energy goes back to the supply.
            self.ledger.supplied_j -= 0.5 * self.p.inductance_h * self.x.current_a.powi(2);
            self.x.current_a = 0.0;
        }
        let n = self.substeps_for(dt_s, &e);
        let h = dt_s / f64::from(n);
        let theta_h0 = e.intent_rad;
        let mut x = to_aug(&self.x);
        x[5] = self.ledger.supplied_j;
        x[6] = self.ledger.driver_work_j;
        x[7] = self.ledger.road_work_j;
        x[8] = self.ledger.dissipated_j;
        for k in 0..n {
            let t0 = f64::from(k) * h;
            x = self.rk4(&x, &e, theta_h0, t0, h);
            // Project an overshoot of the current limit back; book the removed energy.
            let lim = self.p.current_limit_a;
            let i = x[4];
            if i.abs() > lim {
                let ic = i.clamp(-lim, lim);
                x[5] += 0.5 * self.p.inductance_h * (ic * ic - i * i);
                x[4] = ic;
            }
        }
        self.x = from_aug(&x);
        self.ledger = EnergyLedger {
            supplied_j: x[5],
            driver_work_j: x[6],
            road_work_j: x[7],
            dissipated_j: x[8],
        };
        self.time_s += dt_s;
        e.intent_rad = theta_h0 + e.intent_rate_rad_per_s * dt_s;
        self.outputs(&e, n)
    }

    /// One RK4 step of length `h` starting at `t0` within the interval; the intent moves
    /// linearly from `theta_h0` (each stage's intent is passed to [`Plant::rhs`] by value, not
    /// written into `e`). The same operations in the same order as evaluating
    /// [`Plant::eval`] four times on full augmented states (the ledger entries of a stage's
    /// input are never read, so they are not formed).
    #[inline(always)]
    fn rk4(&self, x: &Aug, e: &Excitation, theta_h0: f64, t0: f64, h: f64) -> Aug {
        let rate = e.intent_rate_rad_per_s;
        let half = 0.5 * h;
        let k1 = self.rhs(&[x[0], x[1], x[2], x[3], x[4]], e, theta_h0 + rate * t0);
        let mid = theta_h0 + rate * (t0 + half);
        let k2 = self.rhs(&stage(x, half, &k1), e, mid);
        let k3 = self.rhs(&stage(x, half, &k2), e, mid);
        let k4 = self.rhs(&stage(x, h, &k3), e, theta_h0 + rate * (t0 + h));
        let h6 = h / 6.0;
        let mut out = *x;
        for (j, o) in out.iter_mut().enumerate() {
            *o += h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
        out
    }

    /// The right-hand side `d` of [`Plant::eval`] alone, from the five states, with the
    /// parameter products of [`Coeffs`] and the intent `intent_rad` in place of
    /// `e.intent_rad`: bit for bit the same values (tested).
    #[inline(always)]
    fn rhs(&self, x: &[f64; 5], e: &Excitation, intent_rad: f64) -> Aug {
        let p = &self.p;
        let c = &self.c;
        let [th_w, om_w, th_s, om_s, i] = *x;
        let n = p.belt_ratio;
        let dth = th_w - th_s;
        let dom = om_w - om_s;
        let tau_t = p.torque_sensor_stiffness_nm_per_rad * dth;
        let tau_td = p.torque_sensor_damping_nms_per_rad * dom;
        let tau_h =
            e.damping * (e.intent_rate_rad_per_s - om_w) + e.stiffness * (intent_rad - th_w);

        let pen = self.stop_penetration(th_w);
        let k_stop = p.end_stop_stiffness_nm_per_rad;
        let raw = -(k_stop * pen + p.end_stop_damping_nms_per_rad * om_w);
        let tau_stop = if pen > 0.0 {
            raw.min(0.0)
        } else if pen < 0.0 {
            raw.max(0.0)
        } else {
            0.0
        };

        let om_m = n * om_s;
        let emf = p.back_emf_v_s_per_rad * om_m;
        let (di, v_eff, i_eff) = match e.voltage_v {
            None => (0.0, 0.0, 0.0),
            Some(v) => {
                let di = (v - p.resistance_ohm * i - emf) / p.inductance_h;
                let lim = p.current_limit_a;
                if (i >= lim && di > 0.0) || (i <= -lim && di < 0.0) {
                    (0.0, p.resistance_ohm * i + emf, i)
                } else {
                    (di, v, i)
                }
            }
        };
        let tau_motor_col = c.n_ki * i_eff;
        let b_col_om_s = c.b_col * om_s;

        let acc_w = (tau_h - tau_t - tau_td + tau_stop) / c.jw;
        let acc_s =
            (tau_t + tau_td + e.road_torque_nm - b_col_om_s - p.column_stiffness_nm_per_rad * th_s
                + tau_motor_col)
                / c.jc;

        let p_supply = v_eff * i_eff;
        let p_driver = tau_h * om_w;
        let p_road = e.road_torque_nm * om_s;
        let p_diss = tau_td * dom + b_col_om_s * om_s + p.resistance_ohm * i_eff * i_eff
            - (tau_stop + k_stop * pen) * om_w
            + c.kb_minus_ki * i_eff * om_m;

        [
            om_w, acc_w, om_s, acc_s, di, p_supply, p_driver, p_road, p_diss,
        ]
    }

    /// Sub-steps for an interval: at least ⌈dt / max_substep⌉, and enough for ρ·h ≤
    /// [`MAX_RHO_H`], at most [`MAX_SUBSTEPS_PER_CALL`].
    fn substeps_for(&self, dt_s: f64, e: &Excitation) -> u32 {
        let nominal = ceil_tolerant(dt_s / self.p.max_substep_s);
        let stiff = ceil_tolerant(dt_s * self.spectral_radius_bound(e) / MAX_RHO_H);
        let n = nominal.max(stiff).max(1.0);
        if n >= f64::from(MAX_SUBSTEPS_PER_CALL) {
            MAX_SUBSTEPS_PER_CALL
        } else {
            n as u32
        }
    }

    /// A conservative bound on the magnitude of the plant's fastest eigenvalue at these
    /// inputs (end stops counted as engaged): damping rate + √(Gershgorin bound of M⁻¹K)
    /// + R/L + the electromechanical coupling √(n² k_I k_b / (L J_c)).
    pub fn spectral_radius_bound_at(&self, u: &PlantInputs) -> f64 {
        self.spectral_radius_bound(&self.excitation(u))
    }

    fn spectral_radius_bound(&self, e: &Excitation) -> f64 {
        let p = &self.p;
        let jw = p.wheel_side_inertia_kg_m2();
        let jc = p.column_side_inertia_kg_m2();
        let n2 = p.belt_ratio * p.belt_ratio;
        let kt = p.torque_sensor_stiffness_nm_per_rad;
        let ct = p.torque_sensor_damping_nms_per_rad;
        let stiff_w = (e.stiffness + 2.0 * kt + p.end_stop_stiffness_nm_per_rad) / jw;
        let stiff_c = (2.0 * kt + p.column_stiffness_nm_per_rad) / jc;
        let damp_w = (e.damping + 2.0 * ct + p.end_stop_damping_nms_per_rad) / jw;
        let damp_c =
            (2.0 * ct + p.column_damping_nms_per_rad + n2 * p.motor_friction_nms_per_rad) / jc;
        let coupling = (n2 * p.torque_constant_nm_per_a * p.back_emf_v_s_per_rad
            / (p.inductance_h * jc))
            .sqrt();
        damp_w.max(damp_c)
            + stiff_w.max(stiff_c).sqrt()
            + p.resistance_ohm / p.inductance_h
            + coupling
    }

    fn excitation(&self, u: &PlantInputs) -> Excitation {
        let vs = self.p.supply_voltage_v;
        let voltage_v = match u.bridge {
            BridgeCommand::Duty(d) => Some(finite_or_zero(d).clamp(-1.0, 1.0) * vs),
            BridgeCommand::Voltage(v) => Some(finite_or_zero(v).clamp(-vs, vs)),
            BridgeCommand::Coast => None,
        };
        Excitation {
            voltage_v,
            intent_rad: finite_or_zero(u.intent_rad),
            intent_rate_rad_per_s: finite_or_zero(u.intent_rate_rad_per_s),
            damping: finite_or_zero(u.arm_damping_nms_per_rad).max(0.0),
            stiffness: finite_or_zero(u.arm_stiffness_nm_per_rad).max(0.0),
            road_torque_nm: finite_or_zero(u.road_torque_nm),
        }
    }

    /// Penetration into an end stop (signed: positive beyond +limit, negative beyond −limit),
    /// 0 off the stops or with the stops disabled.
    fn stop_penetration(&self, wheel_angle_rad: f64) -> f64 {
        let lim = self.p.wheel_angle_limit_rad;
        if self.p.end_stop_stiffness_nm_per_rad <= 0.0 {
            0.0
        } else if wheel_angle_rad > lim {
            wheel_angle_rad - lim
        } else if wheel_angle_rad < -lim {
            wheel_angle_rad + lim
        } else {
            0.0
        }
    }

    fn eval(&self, x: &Aug, e: &Excitation) -> Eval {
        let p = &self.p;
        let (th_w, om_w, th_s, om_s, i) = (x[0], x[1], x[2], x[3], x[4]);
        let n = p.belt_ratio;
        let dth = th_w - th_s;
        let dom = om_w - om_s;
        let tau_t = p.torque_sensor_stiffness_nm_per_rad * dth;
        let tau_td = p.torque_sensor_damping_nms_per_rad * dom;
        let tau_h =
            e.damping * (e.intent_rate_rad_per_s - om_w) + e.stiffness * (e.intent_rad - th_w);

        // End stop: one-sided, pushes only.
        let pen = self.stop_penetration(th_w);
        let k_stop = p.end_stop_stiffness_nm_per_rad;
        let raw = -(k_stop * pen + p.end_stop_damping_nms_per_rad * om_w);
        let tau_stop = if pen > 0.0 {
            raw.min(0.0)
        } else if pen < 0.0 {
            raw.max(0.0)
        } else {
            0.0
        };

        // Electrical (Eq. 3.5 with θ̇_M) and the bridge's current limit.
        let om_m = n * om_s;
        let emf = p.back_emf_v_s_per_rad * om_m;
        let (di, v_eff, limited) = match e.voltage_v {
            None => (0.0, 0.0, false),
            Some(v) => {
                let di = (v - p.resistance_ohm * i - emf) / p.inductance_h;
                let lim = p.current_limit_a;
                if (i >= lim && di > 0.0) || (i <= -lim && di < 0.0) {
                    (0.0, p.resistance_ohm * i + emf, true)
                } else {
                    (di, v, false)
                }
            }
        };
        let i_eff = if e.voltage_v.is_some() { i } else { 0.0 };
        let tau_motor_col = n * p.torque_constant_nm_per_a * i_eff;
        let b_col = p.column_damping_nms_per_rad + n * n * p.motor_friction_nms_per_rad;

        let acc_w = (tau_h - tau_t - tau_td + tau_stop) / p.wheel_side_inertia_kg_m2();
        let acc_s = (tau_t + tau_td + e.road_torque_nm
            - b_col * om_s
            - p.column_stiffness_nm_per_rad * th_s
            + tau_motor_col)
            / p.column_side_inertia_kg_m2();

        let p_supply = v_eff * i_eff;
        let p_driver = tau_h * om_w;
        let p_road = e.road_torque_nm * om_s;
        let p_diss = p.torque_sensor_damping_nms_per_rad * dom * dom
            + b_col * om_s * om_s
            + p.resistance_ohm * i_eff * i_eff
            - (tau_stop + k_stop * pen) * om_w
            + (p.back_emf_v_s_per_rad - p.torque_constant_nm_per_a) * i_eff * om_m;

        Eval {
            d: [
                om_w, acc_w, om_s, acc_s, di, p_supply, p_driver, p_road, p_diss,
            ],
            tau_t,
            tau_td,
            tau_h_spring_damper: tau_h,
            tau_stop,
            v_eff,
            limited,
        }
    }

    fn outputs(&self, e: &Excitation, substeps: u32) -> PlantOutputs {
        let p = &self.p;
        let s = self.x;
        let ev = self.eval(&to_aug(&s), e);
        let n = p.belt_ratio;
        let i = if e.voltage_v.is_some() {
            s.current_a
        } else {
            0.0
        };
        PlantOutputs {
            time_s: self.time_s,
            state: s,
            motor_angle_rad: n * s.column_angle_rad,
            motor_rate_rad_per_s: n * s.column_rate_rad_per_s,
            wheel_accel_rad_per_s2: ev.d[1],
            sensor_torque_nm: ev.tau_t,
            transmitted_torque_nm: ev.tau_t + ev.tau_td,
            driver_torque_nm: ev.tau_h_spring_damper - p.arm_inertia_kg_m2 * ev.d[1],
            motor_torque_nm: p.torque_constant_nm_per_a * i,
            column_motor_torque_nm: n * p.torque_constant_nm_per_a * i,
            end_stop_torque_nm: ev.tau_stop,
            bridge_voltage_v: ev.v_eff,
            current_limited: ev.limited,
            energy: self.energy_of(&s),
            ledger: self.ledger,
            substeps,
        }
    }
}

/// ⌈x⌉, but a value within a relative 1e-9 of an integer rounds to that integer (so that
/// 1 ms / 50 µs gives 20, not 21).
fn ceil_tolerant(x: f64) -> f64 {
    if !x.is_finite() {
        return f64::from(MAX_SUBSTEPS_PER_CALL);
    }
    let r = x.round();
    if (x - r).abs() <= 1e-9 * r.abs().max(1.0) {
        r
    } else {
        x.ceil()
    }
}

fn to_aug(s: &PlantState) -> Aug {
    [
        s.wheel_angle_rad,
        s.wheel_rate_rad_per_s,
        s.column_angle_rad,
        s.column_rate_rad_per_s,
        s.current_a,
        0.0,
        0.0,
        0.0,
        0.0,
    ]
}

fn from_aug(x: &Aug) -> PlantState {
    PlantState {
        wheel_angle_rad: x[0],
        wheel_rate_rad_per_s: x[1],
        column_angle_rad: x[2],
        column_rate_rad_per_s: x[3],
        current_a: x[4],
    }
}

/// The five states of a stage's input, `x + a·k` (RK4's `axpy` on the states only: a
/// stage never reads the ledger entries).
#[inline(always)]
fn stage(x: &Aug, a: f64, k: &Aug) -> [f64; 5] {
    let mut out = [x[0], x[1], x[2], x[3], x[4]];
    for (o, kk) in out.iter_mut().zip(k.iter()) {
        *o += a * kk;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Rng;

    /// The integrator's right-hand side is bit for bit [`Plant::eval`]'s, in every branch
    /// (stops, current limit, coasting).
    #[test]
    fn rhs_is_eval_bit_for_bit() {
        let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
        let plant = Plant::from_config(&cfg).unwrap();
        let lim = plant.p.current_limit_a;
        let stop = plant.p.wheel_angle_limit_rad;
        let mut rng = Rng::new(7);
        for k in 0..20_000 {
            let mut u = |s: f64| (rng.uniform() * 2.0 - 1.0) * s;
            let x: Aug = [
                u(1.5 * stop),
                u(20.0),
                u(1.5 * stop),
                u(20.0),
                if k % 4 == 0 {
                    lim * u(1.0).signum()
                } else {
                    u(1.2 * lim)
                },
                u(1.0),
                u(1.0),
                u(1.0),
                u(1.0),
            ];
            let bridge = match k % 3 {
                0 => BridgeCommand::Coast,
                1 => BridgeCommand::Duty(u(1.2)),
                _ => BridgeCommand::Voltage(u(30.0)),
            };
            let inputs = PlantInputs {
                bridge,
                intent_rad: u(1.0),
                intent_rate_rad_per_s: u(5.0),
                arm_damping_nms_per_rad: u(2.0).abs(),
                arm_stiffness_nm_per_rad: u(50.0).abs(),
                road_torque_nm: u(1.0),
            };
            let e = plant.excitation(&inputs);
            let want = plant.eval(&x, &e).d;
            let got = plant.rhs(&[x[0], x[1], x[2], x[3], x[4]], &e, e.intent_rad);
            assert_eq!(
                want.map(f64::to_bits),
                got.map(f64::to_bits),
                "x = {x:?}, e = {e:?}"
            );
        }
    }
}
