#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The 1 kHz loop's receive-side validation of [`MotorStatus`] on arbitrary bit patterns
//! (issue 3's fuzzing, as a property test: cargo-fuzz needs nightly; SensorSample and
//! ImpedanceCommand validation: `rig-contract --test validate_prop`, and the whole loop on
//! wild inputs: `--test proptest`). Built field by field (`bool`s as `bool`s). Property: no
//! panic; rejected (counted) exactly when a value is non-finite or the mode unknown; the
//! loop's next request is valid. Rerun with
//! `PROPTEST_CASES=N cargo test -p rig-plant --test receive_prop`.

mod common;

use proptest::prelude::*;
use rig_contract::{MotorStatus, Stamp, StreamCounters};
use rig_plant::PlantLoop;

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        2 => any::<u64>().prop_map(f64::from_bits),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(-1e300),
        6 => -50.0..50.0f64,
    ]
}

fn motor_status() -> impl Strategy<Value = MotorStatus> {
    (
        (any::<u64>(), any_f64(), any_f64(), any_f64(), any_f64()),
        (any::<u8>(), 0u8..8, any::<[bool; 3]>(), any::<[u8; 3]>()),
        (any::<[u64; 6]>(), any::<u64>()),
    )
        .prop_map(|(a, b, c)| MotorStatus {
            stamp: Stamp::default(),
            motor_rx_ns: a.0,
            applied_duty: a.1,
            current_a: a.2,
            bus_voltage_v: a.3,
            commanded_duty: a.4,
            node_fault_bits: b.0,
            node_mode: b.1,
            request_stale: b.2[0],
            motor_state_stale: b.2[1],
            limited: b.2[2],
            reserved: b.3,
            motor_state: StreamCounters {
                ok: c.0[0],
                lost: c.0[1],
                repeated: c.0[2],
                corrupt: c.0[3],
                wrong_sequence: c.0[4],
                undecodable: c.0[5],
            },
            commands_sent: c.1,
        })
}

/// Cases per property: `PROPTEST_CASES` if set, else the default given.
fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(2048)))]

    #[test]
    fn motor_status_validation_rejects_exactly_the_non_finite_or_unknown(m in motor_status()) {
        let mut lp = PlantLoop::new(&common::cfg()).unwrap();
        let t = 1_000_000_000;
        lp.on_sensor_sample(&common::sample(0, t, 0.1, 0.5, 10.0), t).unwrap();
        let mut m = m;
        m.stamp = Stamp { seq: 0, t_ns: t };
        lp.on_motor_status(&m, t);
        let bad = ![m.applied_duty, m.current_a, m.bus_voltage_v, m.commanded_duty]
            .iter()
            .all(|v| v.is_finite())
            || m.node_mode > 3;
        prop_assert_eq!(lp.rejected().motor_statuses, u64::from(bad));
        let out = lp.step(t);
        prop_assert!(out.request.validate().is_ok(), "{:?}", out.request);
    }
}
