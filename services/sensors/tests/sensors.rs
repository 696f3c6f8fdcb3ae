//! The sensors step functions, frame by frame: decoding, staleness, the per-stream counters,
//! what is ignored, and robustness against arbitrary frames.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] fns

use embedded_can::Frame as _;
use proptest::prelude::*;
use rig_can::{CanFrame, FrameKind};
use rig_config::RigConfig;
use rig_protocol::{
    AliveCounter, GripForce, GripStatus, Heartbeat, MotorState, NmtState, Node, RawFrame,
    SteeringState, SteeringStatus, e2e,
};
use rig_sensors::{
    Sensors, grip_status_bits, grip_status_from_bits, steering_status_bits,
    steering_status_from_bits,
};
use std::f64::consts::TAU;

const MS: u64 = 1_000_000;

fn cfg() -> RigConfig {
    RigConfig::preset("seed-ch2-assistive").unwrap()
}

fn can(raw: RawFrame, t_ns: u64) -> CanFrame {
    CanFrame::standard(raw.raw_id(), raw.payload())
        .unwrap()
        .with_timestamp(t_ns)
}

fn counter(v: u8) -> AliveCounter {
    AliveCounter::wrapping(v)
}

fn steering(count: i32, torque_nm: f64, c: u8, t_ns: u64) -> CanFrame {
    let s = SteeringState {
        encoder_count: count,
        torque_nm,
        status: SteeringStatus::default(),
    };
    can(s.encode(counter(c)), t_ns)
}

fn grip(force_n: f64, c: u8, t_ns: u64) -> CanFrame {
    let g = GripForce {
        raw_count: (force_n * 1000.0) as i32,
        force_n,
        status: GripStatus::default(),
    };
    can(g.encode(counter(c)), t_ns)
}

/// A frame with the given id and payload, E2E-protected with `c` (whatever the payload).
fn protected(id: u16, mut payload: Vec<u8>, c: u8, t_ns: u64) -> CanFrame {
    e2e::protect(id, &mut payload, counter(c));
    CanFrame::standard(id, &payload)
        .unwrap()
        .with_timestamp(t_ns)
}

#[test]
fn decoded_values_equal_what_was_encoded() {
    let c = cfg();
    let mut s = Sensors::new(&c);
    let cpr = (c.sensors.encoder_pulses_per_rev * c.sensors.encoder_edges_per_pulse) as f64;
    assert_eq!(s.counts_per_rev(), 16384);
    let st = SteeringState {
        encoder_count: -12_345,
        torque_nm: -3.456, // on the 0.002 N·m grid
        status: SteeringStatus {
            encoder_fault: true,
            torque_fault: false,
            torque_overrange: true,
            not_homed: true,
        },
    };
    let gf = GripForce {
        raw_count: -1_234_567,
        force_n: 42.4242,
        status: GripStatus {
            sample_stale: false,
            adc_saturated: true,
            not_tared: true,
            sensor_fault: false,
        },
    };
    s.on_frame(&can(st.encode(counter(3)), 5 * MS));
    s.on_frame(&can(gf.encode(counter(9)), 6 * MS));
    let out = s.sample(7 * MS);
    assert_eq!(out.stamp.t_ns, 7 * MS);
    assert_eq!(out.stamp.seq, 0, "the IPC writer numbers the messages");
    assert_eq!(out.encoder_count, -12_345);
    assert!((out.column_angle_rad - (-12_345.0 * TAU / cpr)).abs() < 1e-12);
    assert!((out.sensor_torque_nm - -3.456).abs() < 1e-9);
    assert_eq!(out.steering_status_bits, 0b1101);
    assert_eq!(
        steering_status_from_bits(out.steering_status_bits),
        st.status
    );
    assert_eq!(out.steering_rx_ns, 5 * MS);
    assert_eq!(out.grip_raw_count, -1_234_567);
    assert!((out.grip_force_n - 42.4242).abs() < 1e-9);
    assert_eq!(out.grip_status_bits, 0b0110);
    assert_eq!(grip_status_from_bits(out.grip_status_bits), gf.status);
    assert_eq!(out.grip_rx_ns, 6 * MS);
    assert!(!out.steering_stale && !out.grip_stale);
    assert_eq!(
        s.latest_steering().map(|(v, _)| v.encoder_count),
        Some(-12_345)
    );
    assert_eq!(
        s.latest_grip().map(|(v, t)| (v.raw_count, t)),
        Some((-1_234_567, 6 * MS))
    );
    assert_eq!(out.steering.ok, 1);
    assert_eq!(out.grip.ok, 1);
    assert_eq!(s.counts().steering, out.steering);
    assert_eq!(s.counts().grip, out.grip);
    out.validate().unwrap();
}

#[test]
fn angle_follows_the_count_with_sign() {
    let mut s = Sensors::new(&cfg());
    for (k, (count, angle)) in [
        (16_384, TAU),
        (-4_096, -TAU / 4.0),
        (0, 0.0),
        (1, TAU / 16_384.0),
    ]
    .into_iter()
    .enumerate()
    {
        s.on_frame(&steering(count, 0.0, k as u8, k as u64 * MS));
        let out = s.sample(k as u64 * MS);
        assert!(
            (out.column_angle_rad - angle).abs() < 1e-12,
            "{count}: {}",
            out.column_angle_rad
        );
    }
}

#[test]
fn status_bit_helpers_round_trip_in_struct_order() {
    for bits in 0u8..16 {
        assert_eq!(steering_status_bits(&steering_status_from_bits(bits)), bits);
        assert_eq!(grip_status_bits(&grip_status_from_bits(bits)), bits);
    }
    let only_last = SteeringStatus {
        not_homed: true,
        ..Default::default()
    };
    assert_eq!(steering_status_bits(&only_last), 0b1000);
    let only_first = GripStatus {
        sample_stale: true,
        ..Default::default()
    };
    assert_eq!(grip_status_bits(&only_first), 0b0001);
}

#[test]
fn before_any_frame_everything_is_stale_and_zero() {
    let s = Sensors::new(&cfg());
    let out = s.sample(123);
    assert!(out.steering_stale && out.grip_stale);
    assert_eq!(out.steering_rx_ns, 0);
    assert_eq!(out.grip_rx_ns, 0);
    assert_eq!(out.column_angle_rad, 0.0);
    assert_eq!(out.grip_force_n, 0.0);
    assert_eq!(out.steering, Default::default());
    assert_eq!(out.reserved, [0; 4]);
}

#[test]
fn staleness_flips_after_the_bound_and_back() {
    let c = cfg();
    let steer_bound = (c.host.sensors.steering_stale_after_s * 1e9).round() as u64;
    let grip_bound = (c.host.sensors.grip_stale_after_s * 1e9).round() as u64;
    let mut s = Sensors::new(&c);
    let t0 = 10 * MS;
    s.on_frame(&steering(100, 0.5, 0, t0));
    s.on_frame(&grip(10.0, 0, t0));
    assert!(!s.sample(t0).steering_stale);
    assert!(
        !s.sample(t0 + steer_bound).steering_stale,
        "at the bound: still fresh"
    );
    let late = s.sample(t0 + steer_bound + 1);
    assert!(late.steering_stale, "just past the bound");
    assert!(!late.grip_stale, "grip has its own, longer bound");
    assert_eq!(late.encoder_count, 100, "a stale value is still reported");
    assert!(!s.sample(t0 + grip_bound).grip_stale);
    assert!(s.sample(t0 + grip_bound + 1).grip_stale);
    // A frame stamped after `now` counts as fresh.
    assert!(!s.sample(t0 - MS).steering_stale);

    // Fresh frames bring the streams back.
    let t1 = t0 + grip_bound + 2;
    s.on_frame(&steering(200, 0.5, 1, t1));
    s.on_frame(&grip(11.0, 1, t1));
    let back = s.sample(t1 + 1);
    assert!(!back.steering_stale && !back.grip_stale);
    assert_eq!(back.encoder_count, 200);
    assert_eq!(back.steering_rx_ns, t1);
}

#[test]
fn lost_frames_are_counted_and_the_data_used() {
    let mut s = Sensors::new(&cfg());
    s.on_frame(&steering(1, 0.0, 0, 0));
    s.on_frame(&steering(2, 0.0, 1, MS));
    // Counters 2 and 3 lost.
    s.on_frame(&steering(5, 0.0, 4, 2 * MS));
    let c = s.counts().steering;
    assert_eq!((c.ok, c.lost), (3, 2));
    assert_eq!(s.sample(2 * MS).encoder_count, 5);
    // Across the wrap 14 -> 0: 13, then 1 (14 and 0 lost).
    s.on_frame(&steering(6, 0.0, 13, 3 * MS)); // delta 9 > 5: wrong sequence, resync
    s.on_frame(&steering(7, 0.0, 1, 4 * MS));
    let c = s.counts().steering;
    assert_eq!((c.ok, c.lost, c.wrong_sequence), (4, 4, 1));
    assert_eq!(s.sample(4 * MS).encoder_count, 7);
}

#[test]
fn repeated_frames_are_counted_and_not_used() {
    let mut s = Sensors::new(&cfg());
    s.on_frame(&steering(1, 0.0, 7, 0));
    s.on_frame(&steering(999, 0.0, 7, MS)); // same counter, other content
    s.on_frame(&grip(5.0, 2, 0));
    s.on_frame(&grip(6.0, 2, MS));
    let out = s.sample(MS);
    assert_eq!(out.steering.repeated, 1);
    assert_eq!(out.steering.ok, 1);
    assert_eq!(out.encoder_count, 1);
    assert_eq!(
        out.steering_rx_ns, 0,
        "the repeat did not refresh the stream"
    );
    assert_eq!(out.grip.repeated, 1);
    assert!((out.grip_force_n - 5.0).abs() < 1e-9);
}

#[test]
fn a_sender_stuck_on_one_frame_goes_stale_and_stays_repeated() {
    let c = cfg();
    let mut s = Sensors::new(&c);
    for k in 0..20 {
        s.on_frame(&steering(42, 0.0, 3, k * MS));
    }
    let out = s.sample(19 * MS);
    assert_eq!((out.steering.ok, out.steering.repeated), (1, 19));
    assert!(out.steering_stale);
}

#[test]
fn corrupt_and_misrouted_frames_are_counted_and_not_used() {
    let mut s = Sensors::new(&cfg());
    s.on_frame(&steering(1, 0.0, 0, 0));
    // One bit flipped in the encoder count.
    let mut bad = steering(2, 0.0, 1, MS);
    bad.data_mut()[3] ^= 0x10;
    s.on_frame(&bad);
    // A GripForce payload delivered with the SteeringState id: CRC good under 0x184.
    let g = GripForce {
        raw_count: 1,
        force_n: 1.0,
        status: GripStatus::default(),
    }
    .encode(counter(1));
    s.on_frame(
        &CanFrame::standard(0x183, g.payload())
            .unwrap()
            .with_timestamp(MS),
    );
    // A GripForce frame with a bad CRC byte.
    let mut badg = grip(3.0, 0, MS);
    badg.data_mut()[0] ^= 0xFF;
    s.on_frame(&badg);
    let out = s.sample(MS);
    assert_eq!(out.steering.corrupt, 2);
    assert_eq!(out.steering.ok, 1);
    assert_eq!(out.encoder_count, 1);
    assert_eq!(out.grip.corrupt, 1);
    assert!(out.grip_stale, "no usable grip frame");
    // The stream continues in sequence after the corrupt frames.
    s.on_frame(&steering(3, 0.0, 1, 2 * MS));
    assert_eq!(s.counts().steering.ok, 2);
    assert_eq!(s.counts().steering.lost, 0);
}

#[test]
fn wrong_sequence_is_counted_not_used_and_the_stream_resynchronises() {
    let mut s = Sensors::new(&cfg());
    s.on_frame(&steering(1, 0.0, 0, 0));
    s.on_frame(&steering(2, 0.0, 8, MS)); // delta 8 > max_counter_delta 5
    assert_eq!(s.sample(MS).encoder_count, 1);
    s.on_frame(&steering(3, 0.0, 9, 2 * MS)); // in sequence with the rejected frame
    let out = s.sample(2 * MS);
    assert_eq!(out.steering.wrong_sequence, 1);
    assert_eq!(out.steering.ok, 2);
    assert_eq!(out.encoder_count, 3);
    // Counter 15 (never sent) is a wrong sequence too.
    let mut f = steering(4, 0.0, 10, 3 * MS);
    let mut payload = f.data().to_vec();
    payload[1] |= 0x0F;
    payload[0] = e2e::e2e_crc(0x183, &payload);
    f = CanFrame::standard(0x183, &payload).unwrap();
    s.on_frame(&f);
    assert_eq!(s.counts().steering.wrong_sequence, 2);
    assert_eq!(s.sample(3 * MS).encoder_count, 3);
}

#[test]
fn after_a_silence_longer_than_the_bound_the_stream_restarts_cleanly() {
    let mut s = Sensors::new(&cfg());
    s.on_frame(&steering(1, 0.0, 0, 0));
    // 20 ms of silence: the counter (mod 15) says nothing about how many were lost.
    s.on_frame(&steering(2, 0.0, 9, 20 * MS));
    let c = s.counts().steering;
    assert_eq!((c.ok, c.wrong_sequence, c.lost), (2, 0, 0));
    assert_eq!(s.sample(20 * MS).encoder_count, 2);
    assert!(!s.sample(20 * MS).steering_stale);
}

#[test]
fn frames_that_pass_e2e_but_do_not_decode_are_undecodable() {
    let mut s = Sensors::new(&cfg());
    s.on_frame(&steering(1, 0.0, 0, 0));
    // Torque raw -32768 is outside the signal's range (±32767).
    let mut p = vec![0u8; 8];
    p[6..8].copy_from_slice(&(-32768i16).to_le_bytes());
    s.on_frame(&protected(0x183, p, 1, MS));
    // DLC 6 instead of 8, CRC right for its 6 bytes.
    s.on_frame(&protected(0x183, vec![0u8; 6], 2, 2 * MS));
    // GripForce force raw -8388608 is out of range.
    let mut g = vec![0u8; 8];
    g[5..8].copy_from_slice(&[0x00, 0x00, 0x80]);
    s.on_frame(&protected(0x184, g, 0, MS));
    let out = s.sample(2 * MS);
    assert_eq!(out.steering.undecodable, 2);
    assert_eq!(out.steering.ok, 1);
    assert_eq!(out.encoder_count, 1);
    assert_eq!(out.steering_rx_ns, 0);
    assert_eq!(out.grip.undecodable, 1);
    assert!(out.grip_stale);
}

#[test]
fn every_other_frame_is_ignored() {
    let mut s = Sensors::new(&cfg());
    let before = s.counts();
    let ms = MotorState::default().encode(counter(0));
    s.on_frame(&can(ms, 0));
    let hb = Heartbeat {
        node: Node::Steering,
        state: NmtState::Operational,
        uptime_ms: 1,
        error_count: 0,
    }
    .encode();
    s.on_frame(&can(hb, 0));
    // A valid SteeringState payload under an extended id with the same number.
    let st = SteeringState::default().encode(counter(0));
    let ext = embedded_can::ExtendedId::new(0x183).unwrap();
    s.on_frame(&CanFrame::data_frame(ext, st.payload()).unwrap());
    // Remote and error frames.
    s.on_frame(&CanFrame::new_remote(embedded_can::StandardId::new(0x183).unwrap(), 8).unwrap());
    s.on_frame(&CanFrame::error_frame(0x4, [0; 8]));
    let raw = st.data;
    s.on_frame(&CanFrame::from_raw_parts(0x183, false, FrameKind::Error(1), 8, raw, 0).unwrap());
    assert_eq!(s.counts(), before);
    assert!(s.latest_steering().is_none() && s.latest_grip().is_none());
    assert!(s.sample(0).steering_stale);
}

fn arb_frame() -> impl Strategy<Value = CanFrame> {
    (
        prop_oneof![
            Just(0x183u32),
            Just(0x184),
            Just(0x182),
            0u32..0x800,
            0u32..0x2000_0000
        ],
        any::<bool>(),
        prop_oneof![
            Just(FrameKind::Data),
            Just(FrameKind::Remote),
            any::<u32>().prop_map(FrameKind::Error)
        ],
        0u8..=8,
        any::<[u8; 8]>(),
        any::<u64>(),
        any::<bool>(),
    )
        .prop_map(|(id, ext, kind, dlc, mut data, t, protect)| {
            let ext = ext || id >= 0x800;
            if protect && !ext && id < 0x800 {
                // Often give it a good CRC so the decoder's paths are exercised too.
                let c = counter(data[1]);
                e2e::protect(id as u16, &mut data[..usize::from(dlc)], c);
            }
            for b in data.iter_mut().skip(usize::from(dlc)) {
                *b = 0;
            }
            CanFrame::from_raw_parts(id, ext, kind, dlc, data, t).unwrap()
        })
}

proptest! {
    #[test]
    fn never_panics_and_counts_every_protected_frame_once(
        frames in proptest::collection::vec(arb_frame(), 0..200),
        now in any::<u64>(),
    ) {
        let mut s = Sensors::new(&cfg());
        let (mut n_steer, mut n_grip) = (0u64, 0u64);
        for f in &frames {
            s.on_frame(f);
            if !f.is_extended() && f.kind() == FrameKind::Data {
                match f.raw_id() {
                    0x183 => n_steer += 1,
                    0x184 => n_grip += 1,
                    _ => {}
                }
            }
            let out = s.sample(now);
            prop_assert!(out.column_angle_rad.is_finite());
            prop_assert!(out.sensor_torque_nm.is_finite());
            prop_assert!(out.grip_force_n.is_finite());
        }
        let c = s.counts();
        let total = |c: rig_contract::StreamCounters| c.ok + c.repeated + c.corrupt + c.wrong_sequence + c.undecodable;
        prop_assert_eq!(total(c.steering), n_steer);
        prop_assert_eq!(total(c.grip), n_grip);
    }

    #[test]
    fn any_encoded_steering_state_reads_back(
        count in any::<i32>(),
        raw_torque in -32_767i32..=32_767,
        bits in 0u8..16,
        c in 0u8..15,
    ) {
        let mut s = Sensors::new(&cfg());
        let st = SteeringState {
            encoder_count: count,
            torque_nm: f64::from(raw_torque) * 0.002,
            status: steering_status_from_bits(bits),
        };
        s.on_frame(&can(st.encode(counter(c)), 1));
        let out = s.sample(1);
        prop_assert_eq!(out.encoder_count, i64::from(count));
        prop_assert!((out.sensor_torque_nm - st.torque_nm).abs() < 1e-9);
        prop_assert_eq!(out.steering_status_bits, bits);
        prop_assert!((out.column_angle_rad - f64::from(count) * TAU / 16_384.0).abs() < 1e-9);
    }
}
