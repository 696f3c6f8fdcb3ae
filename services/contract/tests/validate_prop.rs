#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Receive-side validation of every contract message on arbitrary bit patterns (the
//! fuzzing of issue 3; cargo-fuzz needs a nightly toolchain, this workspace builds on
//! stable). The messages are `#[repr(C)]` and `Copy`; they are built field by field from
//! strategies (every `f64` from any bit pattern, NaN, ±∞, ±f64::MAX, 1e300, subnormals, and
//! plausible values; every integer and code from its whole range; `bool`s as `bool`s, since
//! any other byte would be undefined behaviour), so no `unsafe` is needed. Properties:
//! `validate` never panics, and it accepts exactly the messages whose checked fields are
//! finite, in range and whose codes are known — in particular it rejects every non-finite
//! checked value. Rerun with more cases:
//! `PROPTEST_CASES=100000 cargo test -p rig-contract --test validate_prop`.

use proptest::prelude::*;
use rig_contract::{
    Fault, FaultCode, ImpedanceCommand, MotorCommandRequest, SafetyCommand, SafetyCommandCode,
    SensorSample, ServiceId, Stamp, StreamCounters,
};

/// Any f64, weighted towards the values that break arithmetic.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => any::<u64>().prop_map(f64::from_bits),
        1 => Just(f64::NAN),
        1 => Just(-f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(-f64::MAX),
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(f64::MIN_POSITIVE / 2.0),
        1 => Just(-0.0),
        4 => -2e5..2e5f64,
        4 => -1.5..1.5f64,
    ]
}

fn stamp() -> impl Strategy<Value = Stamp> {
    (any::<u64>(), any::<u64>()).prop_map(|(seq, t_ns)| Stamp { seq, t_ns })
}

fn counters() -> impl Strategy<Value = StreamCounters> {
    any::<[u64; 6]>().prop_map(|c| StreamCounters {
        ok: c[0],
        lost: c[1],
        repeated: c[2],
        corrupt: c[3],
        wrong_sequence: c[4],
        undecodable: c[5],
    })
}

fn sensor_sample() -> impl Strategy<Value = SensorSample> {
    (
        (stamp(), any::<u64>(), any_f64(), any::<i64>(), any_f64()),
        (
            any::<u8>(),
            any::<bool>(),
            any::<u8>(),
            any::<bool>(),
            any::<[u8; 4]>(),
        ),
        (
            any::<u64>(),
            any_f64(),
            any::<i64>(),
            counters(),
            counters(),
        ),
    )
        .prop_map(|(a, b, c)| SensorSample {
            stamp: a.0,
            steering_rx_ns: a.1,
            column_angle_rad: a.2,
            encoder_count: a.3,
            sensor_torque_nm: a.4,
            steering_status_bits: b.0,
            steering_stale: b.1,
            grip_status_bits: b.2,
            grip_stale: b.3,
            reserved: b.4,
            grip_rx_ns: c.0,
            grip_force_n: c.1,
            grip_raw_count: c.2,
            steering: c.3,
            grip: c.4,
        })
}

fn request() -> impl Strategy<Value = MotorCommandRequest> {
    (stamp(), any_f64(), any_f64(), any::<u8>(), any::<[u8; 7]>()).prop_map(
        |(stamp, duty, column_torque_nm, mode, reserved)| MotorCommandRequest {
            stamp,
            duty,
            column_torque_nm,
            mode,
            reserved,
        },
    )
}

fn impedance() -> impl Strategy<Value = ImpedanceCommand> {
    (
        (
            stamp(),
            any_f64(),
            any_f64(),
            any_f64(),
            any_f64(),
            any_f64(),
        ),
        (
            any_f64(),
            any_f64(),
            any_f64(),
            any::<u64>(),
            any::<u32>(),
            0u8..8,
            0u8..8,
            0u8..6,
            any::<[u8; 1]>(),
        ),
        (any_f64(), any_f64(), any_f64()),
    )
        .prop_map(|(a, b, w)| ImpedanceCommand {
            stamp: a.0,
            damping_nms_per_rad: a.1,
            stiffness_nm_per_rad: a.2,
            intent_rad: a.3,
            intent_rate_rad_per_s: a.4,
            intent_accel_rad_per_s2: a.5,
            gamma: [b.0, b.1],
            kkt_norm: b.2,
            solve_ns: b.3,
            iterations: b.4,
            policy: b.5,
            fallback: b.6,
            scheme: b.7,
            reserved: b.8,
            weights: [w.0, w.1, w.2],
        })
}

fn fault() -> impl Strategy<Value = Fault> {
    (
        stamp(),
        any::<u8>(),
        any::<u8>(),
        any::<u8>(),
        any::<bool>(),
        any::<[u8; 4]>(),
        any::<u64>(),
        any_f64(),
        any_f64(),
    )
        .prop_map(
            |(stamp, source, code, severity, active, reserved, detail, value, limit)| Fault {
                stamp,
                source,
                code,
                severity,
                active,
                reserved,
                detail,
                value,
                limit,
            },
        )
}

fn within(v: f64, lo: f64, hi: f64) -> bool {
    v.is_finite() && v >= lo && v <= hi
}

/// Cases per property: `PROPTEST_CASES` if set, else the default given.
fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(4096)))]

    #[test]
    fn sensor_sample_validation_accepts_exactly_the_finite_in_range_samples(s in sensor_sample()) {
        let ok = within(s.column_angle_rad, -100.0, 100.0)
            && within(s.sensor_torque_nm, -100.0, 100.0)
            && within(s.grip_force_n, -1000.0, 1000.0);
        prop_assert_eq!(s.validate().is_ok(), ok, "{:?}", s);
        if !s.column_angle_rad.is_finite() || !s.sensor_torque_nm.is_finite() || !s.grip_force_n.is_finite() {
            prop_assert!(s.validate().is_err());
        }
        if let Err(e) = s.validate() {
            prop_assert!(!e.to_string().is_empty());
        }
    }

    #[test]
    fn motor_request_validation_accepts_exactly_the_finite_in_range_requests(r in request()) {
        let ok = within(r.duty, -1.0, 1.0)
            && r.column_torque_nm.is_finite()
            && r.mode <= 3;
        prop_assert_eq!(r.validate().is_ok(), ok, "{:?}", r);
        if !r.duty.is_finite() || !r.column_torque_nm.is_finite() {
            prop_assert!(r.validate().is_err());
        }
    }

    #[test]
    fn impedance_validation_accepts_exactly_the_finite_in_range_commands(c in impedance()) {
        // gamma, kkt_norm, solve_ns, iterations, weights are diagnostics: the plant never
        // uses them.
        let ok = within(c.damping_nms_per_rad, 0.0, 1e4)
            && within(c.stiffness_nm_per_rad, 0.0, 1e5)
            && within(c.intent_rad, -100.0, 100.0)
            && c.intent_rate_rad_per_s.is_finite()
            && c.intent_accel_rad_per_s2.is_finite()
            && c.policy <= 3
            && c.fallback <= 7
            && c.scheme <= 4;
        prop_assert_eq!(c.validate().is_ok(), ok, "{:?}", c);
    }

    /// The motor driver and the supervisor read faults by their codes; unknown codes,
    /// severities and non-finite values must not panic their accessors.
    #[test]
    fn a_fault_with_any_fields_is_described_without_panic(f in fault()) {
        let _ = f.source_service();
        prop_assert_eq!(f.fault_code().is_some(), FaultCode::from_code(f.code).is_some());
        prop_assert_eq!(f.is_safety_onset(), f.active && f.severity >= 2);
        let d = f.describe();
        prop_assert!(!d.is_empty());
        let _ = ServiceId::from_code(f.source);
    }

    #[test]
    fn a_safety_command_with_any_code_is_known_or_none(command in any::<u8>(), pid in any::<u64>()) {
        let c = SafetyCommand { stamp: Stamp::default(), command, reserved: [0; 7], requester_pid: pid };
        prop_assert_eq!(SafetyCommandCode::from_code(c.command).is_some(), (1..=2).contains(&command));
    }
}
