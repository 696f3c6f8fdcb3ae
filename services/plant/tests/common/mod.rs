//! Helpers shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use rig_config::RigConfig;
use rig_contract::{ImpedanceCommand, SensorSample, Stamp};

/// 1 ms in ns.
pub const MS: u64 = 1_000_000;

/// The default preset (Table 2.1 assistive, belt ratio 1).
pub fn cfg() -> RigConfig {
    RigConfig::preset("seed-ch2-assistive").unwrap()
}

/// A fresh, healthy sensor sample.
pub fn sample(seq: u64, t_ns: u64, theta_s: f64, tau_t: f64, grip_n: f64) -> SensorSample {
    SensorSample {
        stamp: Stamp { seq, t_ns },
        steering_rx_ns: t_ns,
        column_angle_rad: theta_s,
        sensor_torque_nm: tau_t,
        grip_rx_ns: t_ns,
        grip_force_n: grip_n,
        ..SensorSample::default()
    }
}

/// An impedance command valid from `t_ns`.
pub fn command(seq: u64, t_ns: u64, b: f64, k: f64, theta_a: f64, rate_a: f64) -> ImpedanceCommand {
    ImpedanceCommand {
        stamp: Stamp { seq, t_ns },
        damping_nms_per_rad: b,
        stiffness_nm_per_rad: k,
        intent_rad: theta_a,
        intent_rate_rad_per_s: rate_a,
        ..ImpedanceCommand::default()
    }
}
