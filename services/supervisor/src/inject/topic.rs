//! `topic-value`: the field a rogue writer sets in the newest valid message of a topic.

use rig_contract::{ImpedanceCommand, SensorSample};

pub(super) fn set_field_sample(s: &mut SensorSample, field: &str, v: f64) {
    match field {
        "column_angle_rad" => s.column_angle_rad = v,
        "sensor_torque_nm" => s.sensor_torque_nm = v,
        _ => s.grip_force_n = v,
    }
}

pub(super) fn set_field_impedance(c: &mut ImpedanceCommand, field: &str, v: f64) {
    match field {
        "damping_nms_per_rad" => c.damping_nms_per_rad = v,
        "stiffness_nm_per_rad" => c.stiffness_nm_per_rad = v,
        _ => c.intent_rad = v,
    }
}
