//! Decoders never panic and say what is wrong.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use embedded_can::{ExtendedId, Id, StandardId};
use proptest::prelude::*;
use rig_protocol::e2e::{self, AliveCounter};
use rig_protocol::spec::{self, ids};
use rig_protocol::{
    DecodeError, EStop, GripForce, Heartbeat, MESSAGES, MotorCommand, MotorMode, MotorState,
    SteeringState, decode_any,
};

fn sid(id: u16) -> StandardId {
    StandardId::new(id).unwrap()
}

/// Sets counter nibble to `counter` and a valid CRC, so the value checks are reached.
fn protected(id: u16, mut data: Vec<u8>, counter: u8) -> Vec<u8> {
    if data.len() >= 2 {
        data[1] = (data[1] & 0xF0) | (counter % 15);
        data[0] = e2e::e2e_crc(id, &data);
    }
    data
}

#[test]
fn errors_name_the_message_and_the_problem() {
    let ok = MotorCommand {
        mode: MotorMode::Duty,
        duty: 0.5,
    }
    .encode(AliveCounter::ZERO);
    let id = sid(ids::MOTOR_COMMAND);
    assert_eq!(
        MotorCommand::decode(id, &ok.payload()[..3]),
        Err(DecodeError::WrongDlc {
            message: "MotorCommand",
            expected: 4,
            found: 3
        })
    );
    assert_eq!(
        MotorCommand::decode(sid(0x183), ok.payload()),
        Err(DecodeError::WrongId {
            message: "MotorCommand",
            id: 0x183,
            extended: false
        })
    );
    let ext: Id = ExtendedId::new(0x202).unwrap().into();
    assert!(matches!(
        decode_any(ext, ok.payload()),
        Err(DecodeError::UnknownId {
            id: 0x202,
            extended: true
        })
    ));
    assert_eq!(
        decode_any(sid(0x7FF), &[]),
        Err(DecodeError::UnknownId {
            id: 0x7FF,
            extended: false
        })
    );
    let mut bad = ok.data;
    bad[2] ^= 1;
    assert!(matches!(
        MotorCommand::decode(id, &bad[..4]),
        Err(DecodeError::Crc {
            message: "MotorCommand",
            ..
        })
    ));

    // Reserved mode 7.
    let d = protected(ids::MOTOR_COMMAND, vec![0, 0x70, 0, 0], 0);
    let e = MotorCommand::decode(id, &d).unwrap_err();
    assert_eq!(
        e,
        DecodeError::ReservedValue {
            message: "MotorCommand",
            signal: "Mode",
            raw: 7
        }
    );
    assert_eq!(e.to_string(), "MotorCommand.Mode: reserved value 7");
    // Duty raw 10001 (> 1.0).
    let d = protected(ids::MOTOR_COMMAND, vec![0, 0x10, 0x11, 0x27], 0);
    assert_eq!(
        MotorCommand::decode(id, &d).unwrap_err(),
        DecodeError::OutOfRange {
            message: "MotorCommand",
            signal: "Duty",
            raw: 10_001,
            min: -10_000,
            max: 10_000
        }
    );
    // Torque raw -32768.
    let d = protected(ids::STEERING_STATE, vec![0, 0, 0, 0, 0, 0, 0x00, 0x80], 0);
    let e = SteeringState::decode(sid(ids::STEERING_STATE), &d).unwrap_err();
    assert_eq!(
        e.to_string(),
        "SteeringState.Torque: raw value -32768 outside -32767..=32767"
    );
    // Reserved e-stop reason, reserved NMT state.
    let d = protected(ids::ESTOP_GRIP, vec![0, 0, 200, 0], 0);
    assert!(matches!(
        EStop::decode(sid(ids::ESTOP_GRIP), &d),
        Err(DecodeError::ReservedValue {
            message: "EStop_Grip",
            signal: "Reason",
            raw: 200
        })
    ));
    assert!(matches!(
        Heartbeat::decode(sid(ids::HEARTBEAT_MOTOR), &[3, 0, 0, 0, 0, 0, 0]),
        Err(DecodeError::ReservedValue {
            message: "Heartbeat_Motor",
            signal: "State",
            raw: 3
        })
    ));
    assert!(matches!(
        Heartbeat::decode(sid(0x705), &[5; 7]),
        Err(DecodeError::WrongId { .. })
    ));
    assert!(matches!(
        EStop::decode(sid(0x000), &[0; 4]),
        Err(DecodeError::WrongId { .. })
    ));
    assert!(
        spec::is_estop_id(1)
            && spec::is_estop_id(4)
            && !spec::is_estop_id(0)
            && !spec::is_estop_id(5)
    );
}

#[test]
fn raw_frame_converts_to_embedded_can_frames() {
    #[derive(Debug)]
    struct F(Id, Vec<u8>);
    impl embedded_can::Frame for F {
        fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
            (data.len() <= 8).then(|| F(id.into(), data.to_vec()))
        }
        fn new_remote(_: impl Into<Id>, _: usize) -> Option<Self> {
            None
        }
        fn is_extended(&self) -> bool {
            matches!(self.0, Id::Extended(_))
        }
        fn is_remote_frame(&self) -> bool {
            false
        }
        fn id(&self) -> Id {
            self.0
        }
        fn dlc(&self) -> usize {
            self.1.len()
        }
        fn data(&self) -> &[u8] {
            &self.1
        }
    }
    let raw = GripForce {
        raw_count: 5,
        force_n: 1.5,
        ..Default::default()
    }
    .encode(AliveCounter::MAX);
    let f: F = raw.to_frame().unwrap();
    assert_eq!(f.1.len(), 8);
    assert_eq!(rig_protocol::RawFrame::from_frame(&f), Some(raw));
    let ext = F(ExtendedId::new(1).unwrap().into(), vec![]);
    assert_eq!(rig_protocol::RawFrame::from_frame(&ext), None);
}

fn decode_each(id: Id, data: &[u8]) {
    let _ = decode_any(id, data);
    let _ = EStop::decode(id, data);
    let _ = MotorCommand::decode(id, data);
    let _ = MotorState::decode(id, data);
    let _ = SteeringState::decode(id, data);
    let _ = GripForce::decode(id, data);
    let _ = Heartbeat::decode(id, data);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2048))]

    #[test]
    fn prop_decoders_never_panic_on_arbitrary_frames(
        id in 0u16..0x800, ext in any::<u32>(), data in prop::collection::vec(any::<u8>(), 0..=16)
    ) {
        decode_each(sid(id).into(), &data);
        decode_each(ExtendedId::new(ext & 0x1FFF_FFFF).unwrap().into(), &data);
    }

    /// Random bytes with a valid CRC on every known id: decoding either fails with a value
    /// error or succeeds, and then re-encoding gives back the same bytes (except the e-stop's
    /// reserved nibble).
    #[test]
    fn prop_valid_crc_random_payloads(index in 0usize..12, bytes in prop::collection::vec(any::<u8>(), 8), c in 0u8..15) {
        let spec = &MESSAGES[index];
        let mut data = bytes[..usize::from(spec.dlc)].to_vec();
        if spec.e2e {
            data = protected(spec.id, data, c);
        }
        match decode_any(sid(spec.id), &data) {
            Ok((msg, counter)) => {
                let again = msg.encode(counter.unwrap_or_default());
                let mut want = data.clone();
                if spec.id <= ids::ESTOP_GRIP {
                    want[1] &= 0x0F;
                    want[0] = e2e::e2e_crc(spec.id, &want);
                }
                prop_assert_eq!(again.payload(), &want[..]);
            }
            Err(e) => prop_assert!(
                matches!(e, DecodeError::OutOfRange { .. } | DecodeError::ReservedValue { .. }),
                "{}", e
            ),
        }
    }
}
