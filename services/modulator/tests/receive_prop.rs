#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The modulator's receive side on arbitrary rig states (issue 3's fuzzing, as a property
//! test: cargo-fuzz needs nightly). Every `f64` of [`RigState`] from any bit pattern or the
//! values that break arithmetic; `bool`s as `bool`s. Properties: no panic; a state is
//! rejected (counted) exactly when a field the policy reads is non-finite; every command
//! the modulator publishes passes the plant's `ImpedanceCommand::validate`. Rerun with
//! `PROPTEST_CASES=N cargo test -p rig-modulator --test receive_prop`.

use proptest::prelude::*;
use rig_config::Scenario;
use rig_config::host::ModulatorPolicy;
use rig_contract::{RigState, Stamp};
use rig_modulator::Modulator;

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        2 => any::<u64>().prop_map(f64::from_bits),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(-1e300),
        6 => -2.0..2.0f64,
    ]
}

fn rig_state() -> impl Strategy<Value = RigState> {
    (
        proptest::collection::vec(any_f64(), 19),
        any::<u8>(),
        any::<[bool; 3]>(),
        any::<(u64, u64)>(),
    )
        .prop_map(|(v, grip_level, b, seqs)| RigState {
            stamp: Stamp::default(),
            column_angle_rad: v[0],
            column_rate_rad_per_s: v[1],
            column_accel_rad_per_s2: v[2],
            sensor_torque_nm: v[3],
            grip_normalised: v[4],
            driver_damping_nms_per_rad: v[5],
            driver_stiffness_nm_per_rad: v[6],
            automation_damping_nms_per_rad: v[7],
            automation_stiffness_nm_per_rad: v[8],
            automation_intent_rad: v[9],
            automation_intent_rate_rad_per_s: v[10],
            automation_torque_nm: v[11],
            duty: v[12],
            vehicle_lateral_velocity_m_per_s: v[13],
            vehicle_yaw_rate_rad_per_s: v[14],
            vehicle_lateral_position_m: v[15],
            vehicle_yaw_rad: v[16],
            vehicle_distance_m: v[17],
            grip_level,
            sensors_stale: b[0],
            impedance_stale: b[1],
            motor_stale: b[2],
            reserved: [0; 4],
            sensor_seq: seqs.0,
            impedance_seq: seqs.1,
        })
}

fn read_fields_finite(s: &RigState) -> bool {
    [
        s.column_angle_rad,
        s.column_rate_rad_per_s,
        s.sensor_torque_nm,
        s.driver_damping_nms_per_rad,
        s.driver_stiffness_nm_per_rad,
    ]
    .iter()
    .all(|v| v.is_finite())
}

/// Cases per property: `PROPTEST_CASES` if set, else the default given.
fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(64)))]

    #[test]
    fn arbitrary_rig_states_are_rejected_or_give_valid_commands(
        nmpc in any::<bool>(),
        states in proptest::collection::vec(rig_state(), 1..30),
    ) {
        let s = Scenario::shipped("uncooperative-assistive").unwrap();
        let mut cfg = s.rig_config(&s.name).unwrap();
        if nmpc {
            cfg.host.modulator.policy = ModulatorPolicy::Nmpc;
        }
        let mut m = Modulator::for_scenario(&cfg, &s).unwrap();
        m.set_start_ns(0);
        let mut rejected = 0;
        for (k, mut st) in states.into_iter().enumerate() {
            let t = k as u64 * 10_000_000;
            st.stamp = Stamp { seq: k as u64, t_ns: t };
            rejected += u64::from(!read_fields_finite(&st));
            m.on_rig_state(&st, t);
            prop_assert_eq!(m.rejected(), rejected);
            if let Some(c) = m.step(t) {
                prop_assert!(c.validate().is_ok(), "{:?} from {:?}", c.validate(), st);
            }
        }
    }
}
