//! The recorded messages, field by field: every contract message as a flat list of named,
//! typed fields ([`Fields`]), so a recording is self-describing (its header lists every
//! stream's fields and kinds), exports need no Rust types, and a divergence names its field.
//! The lists are the contract's (`rig_contract::fields`, one `fields!` after each message
//! struct); this module re-exports them.
//!
//! Floats are carried as their IEEE-754 bits: a value read back is bit-identical to the one
//! recorded (NaN payloads and signed zeros included).

pub use rig_contract::fields::{FieldValue, Fields, Kind, Value};

#[cfg(test)]
mod tests {
    use super::*;
    use rig_contract::{
        ImpedanceCommand, LoopTiming, MotorCommandRequest, MotorStatus, RigState, SafetyState,
        SensorSample, ServiceStatus, StepDone, StepRequest,
    };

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

    struct RoundTrip(usize);
    impl rig_contract::StreamVisitor for RoundTrip {
        fn visit<T: rig_contract::Recorded>(&mut self) {
            roundtrip(T::default());
            self.0 += 1;
        }
    }

    #[test]
    fn every_recorded_message_round_trips_and_its_field_names_are_unique() {
        let mut v = RoundTrip(0);
        rig_contract::for_each_stream(&mut v);
        assert_eq!(v.0, crate::StreamId::ALL.len());
        for id in crate::StreamId::ALL {
            let mut names: Vec<_> = id.schema().iter().map(|(n, _)| *n).collect();
            let n = names.len();
            names.sort_unstable();
            names.dedup();
            assert_eq!(names.len(), n, "{}", id.type_name());
        }
    }
}
