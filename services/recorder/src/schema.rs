//! The recorded messages, field by field: every contract message as a flat list of named,
//! typed fields ([`Fields`]), so a recording is self-describing (its header lists every
//! stream's fields and kinds), exports need no Rust types, and a divergence names its field.
//!
//! Floats are carried as their IEEE-754 bits: a value read back is bit-identical to the one
//! recorded (NaN payloads and signed zeros included).

use rig_contract::{
    Fault, ImpedanceCommand, LoopTiming, MotorCommandRequest, MotorStatus, RigState, SafetyCommand,
    SafetyState, SensorSample, ServiceStatus, StepDone, StepRequest,
};
use serde::{Deserialize, Serialize};

/// The type of one field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Kind {
    /// `u64`.
    U64,
    /// `i64`.
    I64,
    /// `u32`.
    U32,
    /// `u8`.
    U8,
    /// `bool`.
    Bool,
    /// `f64`.
    F64,
}

impl Kind {
    /// A short name (`u64`, `f64`, ...), as in docs/data.md and the MCAP schemas.
    pub fn name(self) -> &'static str {
        match self {
            Kind::U64 => "u64",
            Kind::I64 => "i64",
            Kind::U32 => "u32",
            Kind::U8 => "u8",
            Kind::Bool => "bool",
            Kind::F64 => "f64",
        }
    }
}

/// One field's value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Value {
    /// `u64`.
    U64(u64),
    /// `i64`.
    I64(i64),
    /// `u32`.
    U32(u32),
    /// `u8`.
    U8(u8),
    /// `bool`.
    Bool(bool),
    /// `f64`, as its bits.
    F64(u64),
}

impl Value {
    /// Its kind.
    pub fn kind(self) -> Kind {
        match self {
            Value::U64(_) => Kind::U64,
            Value::I64(_) => Kind::I64,
            Value::U32(_) => Kind::U32,
            Value::U8(_) => Kind::U8,
            Value::Bool(_) => Kind::Bool,
            Value::F64(_) => Kind::F64,
        }
    }

    /// Bit-exact equality (for floats: the same bits, so NaN equals the same NaN).
    pub fn bits_eq(self, other: Value) -> bool {
        self == other
    }

    /// The value as a number (u64 beyond 2^53 and floats' NaN as f64 can lose precision:
    /// for plots only).
    pub fn as_f64(self) -> f64 {
        match self {
            Value::U64(v) => v as f64,
            Value::I64(v) => v as f64,
            Value::U32(v) => f64::from(v),
            Value::U8(v) => f64::from(v),
            Value::Bool(v) => f64::from(u8::from(v)),
            Value::F64(b) => f64::from_bits(b),
        }
    }

    /// The value as CSV text: integers in decimal, booleans as 0/1, floats in Rust's
    /// shortest round-trip form (parsing it gives the same bits; NaN/inf as `NaN`, `inf`).
    pub fn write_csv(self, out: &mut String) {
        use std::fmt::Write as _;
        let _ = match self {
            Value::U64(v) => write!(out, "{v}"),
            Value::I64(v) => write!(out, "{v}"),
            Value::U32(v) => write!(out, "{v}"),
            Value::U8(v) => write!(out, "{v}"),
            Value::Bool(v) => write!(out, "{}", u8::from(v)),
            Value::F64(b) => write!(out, "{}", f64::from_bits(b)),
        };
    }
}

/// Conversion of a field to and from a [`Value`].
pub trait FieldValue: Sized {
    /// The kind.
    const KIND: Kind;
    /// To a value.
    fn to_value(&self) -> Value;
    /// From a value of the right kind.
    fn from_value(v: Value) -> Option<Self>;
}

macro_rules! field_value {
    ($t:ty, $k:ident, |$x:ident| $to:expr, |$y:ident| $from:expr) => {
        impl FieldValue for $t {
            const KIND: Kind = Kind::$k;
            fn to_value(&self) -> Value {
                let $x = *self;
                Value::$k($to)
            }
            fn from_value(v: Value) -> Option<Self> {
                match v {
                    Value::$k($y) => Some($from),
                    _ => None,
                }
            }
        }
    };
}

field_value!(u64, U64, |x| x, |y| y);
field_value!(i64, I64, |x| x, |y| y);
field_value!(u32, U32, |x| x, |y| y);
field_value!(u8, U8, |x| x, |y| y);
field_value!(bool, Bool, |x| x, |y| y);
field_value!(f64, F64, |x| x.to_bits(), |y| f64::from_bits(y));

/// A message recorded field by field.
pub trait Fields: Sized + Copy + Default {
    /// The message type's name (`RigState`).
    const TYPE_NAME: &'static str;
    /// Every field's name (dotted for nested fields, `gamma[0]` for array elements) and
    /// kind, in recording order.
    fn schema() -> Vec<(&'static str, Kind)>;
    /// Appends every field's value, in [`Fields::schema`] order.
    fn values(&self, out: &mut Vec<Value>);
    /// The message from values in schema order; `Err(i)`: value `i` is missing or of the
    /// wrong kind.
    fn from_values(values: &[Value]) -> Result<Self, usize>;
}

macro_rules! fields {
    ($t:ty, $name:literal, $m:ident, [$($fname:literal : $ft:ty => $place:expr),* $(,)?]) => {
        impl Fields for $t {
            const TYPE_NAME: &'static str = $name;
            fn schema() -> Vec<(&'static str, Kind)> {
                vec![$(($fname, <$ft as FieldValue>::KIND)),*]
            }
            fn values(&self, out: &mut Vec<Value>) {
                let $m = self;
                $(out.push(FieldValue::to_value(&$place));)*
            }
            #[allow(unused_assignments)]
            fn from_values(values: &[Value]) -> Result<Self, usize> {
                let mut msg = <$t>::default();
                let $m = &mut msg;
                let mut i = 0usize;
                $(
                    $place = values
                        .get(i)
                        .copied()
                        .and_then(<$ft as FieldValue>::from_value)
                        .ok_or(i)?;
                    i += 1;
                )*
                Ok(msg)
            }
        }
    };
}

fields!(SensorSample, "SensorSample", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "steering_rx_ns": u64 => m.steering_rx_ns,
    "column_angle_rad": f64 => m.column_angle_rad,
    "encoder_count": i64 => m.encoder_count,
    "sensor_torque_nm": f64 => m.sensor_torque_nm,
    "steering_status_bits": u8 => m.steering_status_bits,
    "steering_stale": bool => m.steering_stale,
    "grip_status_bits": u8 => m.grip_status_bits,
    "grip_stale": bool => m.grip_stale,
    "grip_rx_ns": u64 => m.grip_rx_ns,
    "grip_force_n": f64 => m.grip_force_n,
    "grip_raw_count": i64 => m.grip_raw_count,
    "steering.ok": u64 => m.steering.ok,
    "steering.lost": u64 => m.steering.lost,
    "steering.repeated": u64 => m.steering.repeated,
    "steering.corrupt": u64 => m.steering.corrupt,
    "steering.wrong_sequence": u64 => m.steering.wrong_sequence,
    "steering.undecodable": u64 => m.steering.undecodable,
    "grip.ok": u64 => m.grip.ok,
    "grip.lost": u64 => m.grip.lost,
    "grip.repeated": u64 => m.grip.repeated,
    "grip.corrupt": u64 => m.grip.corrupt,
    "grip.wrong_sequence": u64 => m.grip.wrong_sequence,
    "grip.undecodable": u64 => m.grip.undecodable,
]);

fields!(MotorCommandRequest, "MotorCommandRequest", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "duty": f64 => m.duty,
    "column_torque_nm": f64 => m.column_torque_nm,
    "mode": u8 => m.mode,
]);

fields!(MotorStatus, "MotorStatus", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "motor_rx_ns": u64 => m.motor_rx_ns,
    "applied_duty": f64 => m.applied_duty,
    "current_a": f64 => m.current_a,
    "bus_voltage_v": f64 => m.bus_voltage_v,
    "commanded_duty": f64 => m.commanded_duty,
    "node_fault_bits": u8 => m.node_fault_bits,
    "node_mode": u8 => m.node_mode,
    "request_stale": bool => m.request_stale,
    "motor_state_stale": bool => m.motor_state_stale,
    "limited": bool => m.limited,
    "motor_state.ok": u64 => m.motor_state.ok,
    "motor_state.lost": u64 => m.motor_state.lost,
    "motor_state.repeated": u64 => m.motor_state.repeated,
    "motor_state.corrupt": u64 => m.motor_state.corrupt,
    "motor_state.wrong_sequence": u64 => m.motor_state.wrong_sequence,
    "motor_state.undecodable": u64 => m.motor_state.undecodable,
    "commands_sent": u64 => m.commands_sent,
]);

fields!(ImpedanceCommand, "ImpedanceCommand", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "damping_nms_per_rad": f64 => m.damping_nms_per_rad,
    "stiffness_nm_per_rad": f64 => m.stiffness_nm_per_rad,
    "intent_rad": f64 => m.intent_rad,
    "intent_rate_rad_per_s": f64 => m.intent_rate_rad_per_s,
    "intent_accel_rad_per_s2": f64 => m.intent_accel_rad_per_s2,
    "gamma[0]": f64 => m.gamma[0],
    "gamma[1]": f64 => m.gamma[1],
    "kkt_norm": f64 => m.kkt_norm,
    "solve_ns": u64 => m.solve_ns,
    "iterations": u32 => m.iterations,
    "policy": u8 => m.policy,
    "fallback": u8 => m.fallback,
]);

fields!(RigState, "RigState", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "column_angle_rad": f64 => m.column_angle_rad,
    "column_rate_rad_per_s": f64 => m.column_rate_rad_per_s,
    "column_accel_rad_per_s2": f64 => m.column_accel_rad_per_s2,
    "sensor_torque_nm": f64 => m.sensor_torque_nm,
    "grip_normalised": f64 => m.grip_normalised,
    "driver_damping_nms_per_rad": f64 => m.driver_damping_nms_per_rad,
    "driver_stiffness_nm_per_rad": f64 => m.driver_stiffness_nm_per_rad,
    "automation_damping_nms_per_rad": f64 => m.automation_damping_nms_per_rad,
    "automation_stiffness_nm_per_rad": f64 => m.automation_stiffness_nm_per_rad,
    "automation_intent_rad": f64 => m.automation_intent_rad,
    "automation_intent_rate_rad_per_s": f64 => m.automation_intent_rate_rad_per_s,
    "automation_torque_nm": f64 => m.automation_torque_nm,
    "duty": f64 => m.duty,
    "vehicle_lateral_velocity_m_per_s": f64 => m.vehicle_lateral_velocity_m_per_s,
    "vehicle_yaw_rate_rad_per_s": f64 => m.vehicle_yaw_rate_rad_per_s,
    "vehicle_lateral_position_m": f64 => m.vehicle_lateral_position_m,
    "vehicle_yaw_rad": f64 => m.vehicle_yaw_rad,
    "vehicle_distance_m": f64 => m.vehicle_distance_m,
    "grip_level": u8 => m.grip_level,
    "sensors_stale": bool => m.sensors_stale,
    "impedance_stale": bool => m.impedance_stale,
    "motor_stale": bool => m.motor_stale,
    "sensor_seq": u64 => m.sensor_seq,
    "impedance_seq": u64 => m.impedance_seq,
]);

fields!(LoopTiming, "LoopTiming", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "cycles": u64 => m.cycles,
    "skipped": u64 => m.skipped,
    "overruns": u64 => m.overruns,
    "max_lateness_ns": u64 => m.max_lateness_ns,
    "max_compute_ns": u64 => m.max_compute_ns,
    "lateness_us_log2[0]": u64 => m.lateness_us_log2[0],
    "lateness_us_log2[1]": u64 => m.lateness_us_log2[1],
    "lateness_us_log2[2]": u64 => m.lateness_us_log2[2],
    "lateness_us_log2[3]": u64 => m.lateness_us_log2[3],
    "lateness_us_log2[4]": u64 => m.lateness_us_log2[4],
    "lateness_us_log2[5]": u64 => m.lateness_us_log2[5],
    "lateness_us_log2[6]": u64 => m.lateness_us_log2[6],
    "lateness_us_log2[7]": u64 => m.lateness_us_log2[7],
    "lateness_us_log2[8]": u64 => m.lateness_us_log2[8],
    "lateness_us_log2[9]": u64 => m.lateness_us_log2[9],
    "lateness_us_log2[10]": u64 => m.lateness_us_log2[10],
    "lateness_us_log2[11]": u64 => m.lateness_us_log2[11],
    "lateness_us_log2[12]": u64 => m.lateness_us_log2[12],
    "lateness_us_log2[13]": u64 => m.lateness_us_log2[13],
    "lateness_us_log2[14]": u64 => m.lateness_us_log2[14],
    "lateness_us_log2[15]": u64 => m.lateness_us_log2[15],
    "lateness_us_log2[16]": u64 => m.lateness_us_log2[16],
    "lateness_us_log2[17]": u64 => m.lateness_us_log2[17],
    "lateness_us_log2[18]": u64 => m.lateness_us_log2[18],
    "lateness_us_log2[19]": u64 => m.lateness_us_log2[19],
    "lateness_us_log2[20]": u64 => m.lateness_us_log2[20],
    "lateness_us_log2[21]": u64 => m.lateness_us_log2[21],
    "lateness_us_log2[22]": u64 => m.lateness_us_log2[22],
    "lateness_us_log2[23]": u64 => m.lateness_us_log2[23],
    "compute_us_log2[0]": u64 => m.compute_us_log2[0],
    "compute_us_log2[1]": u64 => m.compute_us_log2[1],
    "compute_us_log2[2]": u64 => m.compute_us_log2[2],
    "compute_us_log2[3]": u64 => m.compute_us_log2[3],
    "compute_us_log2[4]": u64 => m.compute_us_log2[4],
    "compute_us_log2[5]": u64 => m.compute_us_log2[5],
    "compute_us_log2[6]": u64 => m.compute_us_log2[6],
    "compute_us_log2[7]": u64 => m.compute_us_log2[7],
    "compute_us_log2[8]": u64 => m.compute_us_log2[8],
    "compute_us_log2[9]": u64 => m.compute_us_log2[9],
    "compute_us_log2[10]": u64 => m.compute_us_log2[10],
    "compute_us_log2[11]": u64 => m.compute_us_log2[11],
    "compute_us_log2[12]": u64 => m.compute_us_log2[12],
    "compute_us_log2[13]": u64 => m.compute_us_log2[13],
    "compute_us_log2[14]": u64 => m.compute_us_log2[14],
    "compute_us_log2[15]": u64 => m.compute_us_log2[15],
    "compute_us_log2[16]": u64 => m.compute_us_log2[16],
    "compute_us_log2[17]": u64 => m.compute_us_log2[17],
    "compute_us_log2[18]": u64 => m.compute_us_log2[18],
    "compute_us_log2[19]": u64 => m.compute_us_log2[19],
    "compute_us_log2[20]": u64 => m.compute_us_log2[20],
    "compute_us_log2[21]": u64 => m.compute_us_log2[21],
    "compute_us_log2[22]": u64 => m.compute_us_log2[22],
    "compute_us_log2[23]": u64 => m.compute_us_log2[23],
]);

fields!(ServiceStatus, "ServiceStatus", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "service": u8 => m.service,
    "state": u8 => m.state,
    "iterations": u64 => m.iterations,
    "published": u64 => m.published,
    "rejected": u64 => m.rejected,
    "pid": u64 => m.pid,
]);

fields!(StepRequest, "StepRequest", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "phase": u8 => m.phase,
    "last": bool => m.last,
]);

fields!(StepDone, "StepDone", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "step": u64 => m.step,
    "phase": u8 => m.phase,
    "service": u8 => m.service,
]);

fields!(Fault, "Fault", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "source": u8 => m.source,
    "code": u8 => m.code,
    "severity": u8 => m.severity,
    "active": bool => m.active,
    "detail": u64 => m.detail,
    "value": f64 => m.value,
    "limit": f64 => m.limit,
]);

fields!(SafetyCommand, "SafetyCommand", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "command": u8 => m.command,
    "requester_pid": u64 => m.requester_pid,
]);

fields!(SafetyState, "SafetyState", m, [
    "seq": u64 => m.stamp.seq,
    "t_ns": u64 => m.stamp.t_ns,
    "latched": bool => m.latched,
    "node_estop_latched": bool => m.node_estop_latched,
    "node_state_fresh": bool => m.node_state_fresh,
    "cause_code": u8 => m.cause_code,
    "cause_source": u8 => m.cause_source,
    "node_mode": u8 => m.node_mode,
    "node_fault_bits": u8 => m.node_fault_bits,
    "latched_since_ns": u64 => m.latched_since_ns,
    "latch_count": u64 => m.latch_count,
    "node_crc_error_reports": u64 => m.node_crc_error_reports,
    "node_sequence_error_reports": u64 => m.node_sequence_error_reports,
    "node_error_count": u64 => m.node_error_count,
    "node_errors_this_run": u64 => m.node_errors_this_run,
    "estop_frames_sent": u64 => m.estop_frames_sent,
    "host_heartbeats_sent": u64 => m.host_heartbeats_sent,
]);

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip<T: Fields + std::fmt::Debug>(m: T) {
        let mut v = Vec::new();
        m.values(&mut v);
        assert_eq!(v.len(), T::schema().len(), "{}", T::TYPE_NAME);
        for (val, (_, k)) in v.iter().zip(T::schema()) {
            assert_eq!(val.kind(), k);
        }
        // Compared by the values (bits): NaN != NaN as f64.
        let back = T::from_values(&v).expect("decodes");
        let mut v2 = Vec::new();
        back.values(&mut v2);
        assert_eq!(v, v2, "{}", T::TYPE_NAME);
        let _ = m;
        assert_eq!(T::from_values(&v[..v.len() - 1]).err(), Some(v.len() - 1));
    }

    #[test]
    fn every_message_round_trips_through_its_fields() {
        roundtrip(RigState {
            column_angle_rad: -0.0,
            duty: f64::NAN,
            motor_stale: true,
            impedance_seq: u64::MAX,
            ..RigState::default()
        });
        roundtrip(ImpedanceCommand {
            gamma: [1.5, -2.25],
            iterations: 9,
            ..ImpedanceCommand::default()
        });
        let mut t = LoopTiming::default();
        t.compute_us_log2[23] = 5;
        t.lateness_us_log2[0] = 3;
        roundtrip(t);
        roundtrip(SensorSample {
            encoder_count: -5,
            ..SensorSample::default()
        });
        roundtrip(MotorStatus::default());
        roundtrip(MotorCommandRequest::default());
        roundtrip(ServiceStatus::default());
        roundtrip(StepRequest::default());
        roundtrip(StepDone {
            service: 4,
            ..StepDone::default()
        });
        roundtrip(SafetyState {
            latched: true,
            cause_code: 7,
            node_fault_bits: 0x08,
            latch_count: 3,
            host_heartbeats_sent: u64::MAX,
            ..SafetyState::default()
        });
    }

    #[test]
    fn field_names_are_unique_per_type() {
        for schema in [
            RigState::schema(),
            SensorSample::schema(),
            MotorStatus::schema(),
            LoopTiming::schema(),
            ImpedanceCommand::schema(),
            SafetyState::schema(),
        ] {
            let mut names: Vec<_> = schema.iter().map(|(n, _)| *n).collect();
            let n = names.len();
            names.sort_unstable();
            names.dedup();
            assert_eq!(names.len(), n);
        }
    }
}
