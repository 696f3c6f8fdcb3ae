//! E2E: CRC, alive counter, receiver verdicts.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{crc8_ref, e2e_crc_ref};
use proptest::prelude::*;
use rig_protocol::e2e::{self, AliveCounter, Checker, CounterGen, Verdict};
use rig_protocol::spec::{E2E_DATA_IDS, ids};
use rig_protocol::{
    GripForce, MESSAGES, Message, MotorCommand, MotorMode, MotorState, RawFrame, SteeringState,
};

fn cmd(counter: AliveCounter) -> RawFrame {
    MotorCommand {
        mode: MotorMode::Duty,
        duty: 0.1,
    }
    .encode(counter)
}

fn c(v: u8) -> AliveCounter {
    AliveCounter::new(v).unwrap()
}

#[test]
fn crc8_j1850_check_value_and_reference() {
    assert_eq!(e2e::crc8_j1850(b"123456789"), 0x4B);
    assert_eq!(crc8_ref(b"123456789"), 0x4B);
    assert_eq!(e2e::crc8_j1850(&[]), 0x00);
    let data = [0x00, 0x05, 0x10, 0x27, 0x00, 0xFF, 0xAA, 0x55];
    for id in [0x001, 0x182, 0x202, 0x7FF] {
        assert_eq!(e2e::e2e_crc(id, &data), e2e_crc_ref(id, &data));
    }
}

#[test]
fn counter_generator_wraps_at_15() {
    let mut g = CounterGen::new();
    let seq: Vec<u8> = (0..32).map(|_| g.tick().value()).collect();
    let expected: Vec<u8> = (0..32).map(|i| (i % 15) as u8).collect();
    assert_eq!(seq, expected);
    assert_eq!(AliveCounter::new(15), None);
    assert_eq!(AliveCounter::MAX.succ(), AliveCounter::ZERO);
    assert_eq!(c(0).delta_from(c(14)), 1);
    assert_eq!(c(3).delta_from(c(3)), 0);
}

#[test]
fn ok_sequence_with_wrap() {
    let mut g = CounterGen::new();
    let mut rx = Checker::new(ids::MOTOR_COMMAND, 3);
    assert_eq!(rx.check(cmd(g.tick()).payload()), Verdict::Initial);
    for _ in 0..40 {
        assert_eq!(rx.check(cmd(g.tick()).payload()), Verdict::Ok);
    }
    let n = rx.counts();
    assert_eq!((n.initial, n.ok, n.rejected(), n.total()), (1, 40, 0, 41));
}

#[test]
fn lost_repeated_wrong_sequence_and_resync() {
    let mut rx = Checker::new(ids::MOTOR_COMMAND, 3);
    assert_eq!(rx.check(cmd(c(13)).payload()), Verdict::Initial);
    assert_eq!(rx.check(cmd(c(14)).payload()), Verdict::Ok);
    assert_eq!(
        rx.check(cmd(c(1)).payload()),
        Verdict::OkLost(1),
        "14 -> 1 across the wrap: 0 lost"
    );
    assert_eq!(rx.check(cmd(c(1)).payload()), Verdict::Repeated);
    assert_eq!(rx.check(cmd(c(4)).payload()), Verdict::OkLost(2));
    assert_eq!(
        rx.check(cmd(c(8)).payload()),
        Verdict::WrongSequence,
        "delta 4 > max 3"
    );
    assert_eq!(
        rx.check(cmd(c(9)).payload()),
        Verdict::Ok,
        "resynchronised on the bad frame"
    );
    assert_eq!(
        rx.check(cmd(c(8)).payload()),
        Verdict::WrongSequence,
        "going back = delta 14"
    );
    let n = *rx.counts();
    assert_eq!(
        (
            n.initial,
            n.ok,
            n.ok_lost,
            n.frames_lost,
            n.repeated,
            n.wrong_sequence
        ),
        (1, 2, 2, 3, 1, 2)
    );
    rx.reset();
    assert_eq!(
        rx.check(cmd(c(2)).payload()),
        Verdict::Initial,
        "after the caller's timeout"
    );
    assert!(Verdict::OkLost(2).is_usable() && !Verdict::Repeated.is_usable());
}

#[test]
fn counter_15_is_a_wrong_sequence_and_not_decodable() {
    let mut f = cmd(c(0));
    f.data[1] |= 0x0F;
    f.data[0] = e2e::e2e_crc(ids::MOTOR_COMMAND, f.payload());
    let mut rx = Checker::new(ids::MOTOR_COMMAND, 3);
    assert_eq!(rx.check(f.payload()), Verdict::WrongSequence);
    assert_eq!(rx.last_counter(), None);
    assert!(MotorCommand::decode(f.id, f.payload()).is_err());
}

#[test]
fn wrong_id_is_detected() {
    let s = SteeringState {
        encoder_count: 42,
        torque_nm: 1.0,
        ..Default::default()
    }
    .encode(c(0));
    let mut rx = Checker::new(ids::MOTOR_STATE, 3);
    assert_eq!(
        rx.check(s.payload()),
        Verdict::WrongId {
            data_id: ids::STEERING_STATE
        }
    );
    assert_eq!(rx.counts().wrong_id, 1);
    // The codec refuses it too, naming the message.
    let err = MotorState::decode(
        embedded_can::StandardId::new(ids::MOTOR_STATE).unwrap(),
        s.payload(),
    )
    .unwrap_err();
    assert!(err.to_string().starts_with("MotorState: E2E CRC"), "{err}");
    // A checker with no other ids to compare against calls it a CRC error.
    let mut rx = Checker::with_other_ids(ids::MOTOR_STATE, 3, &[]);
    assert_eq!(rx.check(s.payload()), Verdict::CrcError);
}

#[test]
fn every_single_bit_flip_is_detected() {
    let frames: Vec<RawFrame> = [
        Message::from(MotorCommand {
            mode: MotorMode::Duty,
            duty: -0.5,
        }),
        MotorState {
            applied_duty: 0.2,
            current_a: 3.0,
            bus_voltage_v: 24.0,
            ..Default::default()
        }
        .into(),
        SteeringState {
            encoder_count: -1000,
            torque_nm: 2.5,
            ..Default::default()
        }
        .into(),
        GripForce {
            raw_count: 100_000,
            force_n: 10.0,
            ..Default::default()
        }
        .into(),
        rig_protocol::EStop {
            source: rig_protocol::Node::Host,
            reason: rig_protocol::EStopReason::OperatorButton,
            detail: 0,
        }
        .into(),
    ]
    .iter()
    .flat_map(|m| (0..15).map(move |k| m.encode(c(k))))
    .collect();
    let (mut crc_errors, mut wrong_ids) = (0, 0);
    for f in &frames {
        let dlc = usize::from(f.dlc);
        for bit in 0..dlc * 8 {
            let mut d = f.data;
            d[bit / 8] ^= 1 << (bit % 8);
            let mut rx = Checker::new(f.raw_id(), 14);
            match rx.check(&d[..dlc]) {
                Verdict::CrcError => crc_errors += 1,
                Verdict::WrongId { .. } => wrong_ids += 1,
                v => panic!("{:#x} bit {bit} flipped: {v:?}", f.raw_id()),
            }
            assert!(rig_protocol::decode_any(f.id, &d[..dlc]).is_err());
        }
    }
    // CRC-8 detects every single-bit error; all must be CRC errors unless the flip happens
    // to equal another data id's CRC.
    assert!(crc_errors > 0);
    println!("single-bit flips: {crc_errors} CRC errors, {wrong_ids} classified as wrong id");
}

#[test]
fn every_double_bit_flip_is_detected() {
    // CRC-8 0x1D has Hamming distance 4 up to 119 data bits, more than any rig frame.
    let f = SteeringState {
        encoder_count: 77,
        torque_nm: -3.0,
        ..Default::default()
    }
    .encode(c(5));
    for i in 0..64 {
        for j in (i + 1)..64 {
            let mut d = f.data;
            d[i / 8] ^= 1 << (i % 8);
            d[j / 8] ^= 1 << (j % 8);
            assert!(!e2e::crc_ok(ids::STEERING_STATE, &d), "bits {i},{j}");
        }
    }
}

#[test]
fn max_delta_is_clamped() {
    assert_eq!(Checker::new(1, 0).max_delta(), 1);
    assert_eq!(Checker::new(1, 200).max_delta(), 14);
    assert_eq!(
        E2E_DATA_IDS.len(),
        MESSAGES.iter().filter(|m| m.e2e).count()
    );
}

#[test]
fn short_payloads_are_crc_errors() {
    let mut rx = Checker::new(ids::MOTOR_COMMAND, 3);
    assert_eq!(rx.check(&[]), Verdict::CrcError);
    assert_eq!(rx.check(&[0x12]), Verdict::CrcError);
}

proptest! {
    #[test]
    fn prop_verdict_follows_counter_delta(start in 0u8..15, steps in prop::collection::vec(0u8..15, 1..64), max in 1u8..15) {
        let mut rx = Checker::new(ids::MOTOR_COMMAND, max);
        let mut cur = c(start);
        prop_assert_eq!(rx.check(cmd(cur).payload()), Verdict::Initial);
        for step in steps {
            let next = AliveCounter::wrapping(cur.value() + step);
            let v = rx.check(cmd(next).payload());
            let expected = match step {
                0 => Verdict::Repeated,
                1 => Verdict::Ok,
                d if d <= max => Verdict::OkLost(d - 1),
                _ => Verdict::WrongSequence,
            };
            prop_assert_eq!(v, expected);
            cur = next;
        }
    }

    #[test]
    fn prop_checker_never_panics(data in prop::collection::vec(any::<u8>(), 0..=8), id in 0u16..0x800) {
        let mut rx = Checker::new(id, 5);
        let v = rx.check(&data);
        prop_assert_eq!(rx.counts().total(), 1);
        if v.is_usable() {
            prop_assert!(e2e::crc_ok(id, &data));
        }
    }
}
