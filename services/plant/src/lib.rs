//! The plant service's step function: the rig's 1 kHz loop logic.
//!
//! [`PlantLoop`] is pure: no IPC, no clock, no allocation per step. The process shell (an
//! absolute-deadline timer fed from iceoryx2) hands it every received message with its
//! receipt time (`on_sensor_sample`, `on_impedance`, `on_motor_status`), calls
//! [`PlantLoop::step`] once per cycle with the cycle's time, publishes the
//! [`PlantOutput`]'s `request` and `state`, and books its own timing measurements with
//! [`PlantLoop::record_timing`]. All rig processes stamp with the same clock
//! (CLOCK_MONOTONIC in real time, the shared simulated clock in lock-step), so `now_ns` and
//! the messages' stamps are comparable.
//!
//! # One cycle, in order
//!
//! 1. **Estimator** ([`estimator`], [`grip`]). θ_S and τ_T from the latest valid
//!    [`SensorSample`](rig_contract::SensorSample); θ̇_S, θ̈_S by differentiating θ_S over
//!    the cycle's actual dt (between consecutive `step` times) through a first-order
//!    low-pass at `host.plant.rate_filter_cutoff_hz`, discretised exactly (stable for any
//!    dt; dt = 0 holds). Grip: G_f,n of seed Eq. 3.3 with the participant's calibration,
//!    clamped to [0, 1], quantised into `grip.levels` → Ẑ_H = (B̂_H, K̂_H) of the level. An
//!    exact boundary value belongs to the **lower** level (G = 0.2 → "low"). A sample
//!    flagged `grip_stale` leaves the grip estimate as it was (the lowest level before the
//!    first reading).
//! 2. **Impedance in force.** The latest valid [`ImpedanceCommand`](rig_contract::ImpedanceCommand)
//!    received at most `host.plant.impedance_stale_after_s` ago: Z_A = [B_A, K_A] and
//!    θ_A extrapolated to now with a first-order hold,
//!    θ_A(now) = θ_A + θ̇_A·Δt, Δt = (now − stamp.t_ns) clamped to
//!    [0, `impedance_stale_after_s`] (a stamp "in the future" is not extrapolated
//!    backwards; a bogus old stamp cannot extrapolate further than a stale command would
//!    live); θ̇_A and θ̈_A are taken as sent. Stale or missing: the fallback gains
//!    `host.plant.fallback_*`, θ_A = θ_S and θ̇_A = θ̈_A = 0 (no pull; a non-zero fallback
//!    damping acts as a damper to ground), `impedance_stale = true`. A fresh command whose
//!    B_A or K_A lies outside `automation.min_*/max_*` is not applied (the same fallback) and
//!    raises `impedance-range` (SAFETY, [`impedance_violation`]): the plant checks the
//!    modulator's bounds on its own.
//! 3. **Impedance law** ([`impedance`]), seed Eq. 2.2b in column coordinates:
//!    τ_A = B_A(θ̇_A − θ̇_S) + K_A(θ_A − θ_S). Z_A acts on column angles and τ_A is a column
//!    torque; the motor torque is τ_A / n with n = `mechanics.belt_ratio` (the column torque
//!    is n times the motor torque).
//! 4. **Duty.** `impedance_output = "torque"`: i = τ_A/(n k_I) (clamped to the bridge's
//!    current limit), v = R i + k_b n θ̇_S, duty = v / V_supply clamped to [−1, 1].
//!    `"voltage-eq36"`: v_t = K_A(θ_A − θ_S) + B_A(θ̇_A − θ̇_S) + J_A(θ̈_A − θ̈_S) (seed
//!    Eq. 3.6), duty = v_t / V_supply clamped. Sensor sample missing, older than
//!    `host.plant.sensors_stale_after_s`, flagged `steering_stale`, or with the encoder-fault
//!    status bit ([`ENCODER_FAULT_BIT`]) set: zero torque, mode Disabled, duty 0,
//!    `sensors_stale = true` (and the rate estimator restarts when fresh samples return).
//!    Anything non-finite (possible only through an extrapolated θ_A overflowing):
//!    zero, mode Disabled, [`PlantOutput::non_finite`]. Otherwise mode Duty.
//! 5. **Vehicle** ([`vehicle`]): the linear bicycle model of seed Eq. 4.4-4.6 (row 2 of A_V
//!    corrected; see the module) driven by θ_S (B_V already contains 1/r_sw), sub-stepped
//!    RK4 over the actual dt; distance += v_x dt.
//! 6. **Outputs.** [`RigState`](rig_contract::RigState) completely filled (its `stamp.seq`
//!    is the cycle index), and [`MotorCommandRequest`](rig_contract::MotorCommandRequest)
//!    `{duty, column_torque_nm: τ_A, mode}` with `stamp.seq = 0` (the IPC writer numbers).
//!
//! Staleness is always measured from the receipt time the shell passed to `on_*`, never from
//! a message's own stamp. The motor status only feeds `RigState::motor_stale` (missing,
//! older than `host.motor_driver.motor_state_stale_after_s`, or flagged
//! `motor_state_stale`); the motor driver does its own protection.

pub mod cycle;
pub mod estimator;
pub mod grip;
pub mod impedance;
mod plant_loop;
/// The process shell (the service binary).
pub mod process;
pub mod safety;
pub mod vehicle;
pub mod world;

pub use cycle::PlantPorts;
pub use estimator::RateEstimator;
pub use grip::{GripEstimate, GripLevelGains, GripMap};
pub use impedance::{ImpedanceInForce, MotorModel};
pub use plant_loop::{
    ENCODER_FAULT_BIT, PlantLoop, PlantOutput, RejectCounts, impedance_violation,
};
pub use vehicle::{Bicycle, VehicleState};
pub use world::{NextObstacle, StudyWorld, StudyWorldError, WorldSample};

/// A configuration the loop cannot run with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantLoopError {
    /// A parameter is out of the range the loop needs.
    #[error("plant loop: {name} = {value} is invalid ({allowed})")]
    Invalid {
        /// The configuration key.
        name: &'static str,
        /// Its value (a count for list lengths).
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
}

impl PlantLoopError {
    pub(crate) fn invalid(name: &'static str, value: f64, allowed: &'static str) -> Self {
        Self::Invalid {
            name,
            value,
            allowed,
        }
    }
}
