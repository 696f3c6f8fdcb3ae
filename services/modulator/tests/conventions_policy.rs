//! The chapter-4 policy in the modulator's step function (docs/conventions.md §11):
//! selected by configuration, its commands (code, scheme, weights, the mode's Z_A, θ_A and
//! its rate), and its fallback on a measurement it cannot use (θ_A held, the fallback
//! impedance, said in the command), on the shipped scenario and on a non-default mode.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::{InteractionMode, RigConfig, Scenario};
use rig_contract::{FallbackCode, PolicyCode, RigState, SchemeCode};
use rig_modulator::Modulator;

const MS: u64 = 1_000_000;

fn scenario(name: &str) -> (Scenario, RigConfig) {
    let s = Scenario::shipped(name).unwrap();
    let c = s.rig_config(name).unwrap();
    (s, c)
}

/// A rig state at `t_ns`, the vehicle `station` m down the road, the wheel pushed left by τ_T.
fn state(t_ns: u64, station: f64, tau: f64) -> RigState {
    let mut s = RigState::default();
    s.stamp.t_ns = t_ns;
    s.sensor_torque_nm = tau;
    s.vehicle_distance_m = station;
    s.driver_damping_nms_per_rad = 0.5;
    s.driver_stiffness_nm_per_rad = 3.0;
    s
}

fn run(c: &RigConfig, s: &Scenario) {
    let mut m = Modulator::for_scenario(c, s).unwrap();
    m.set_start_ns(0);
    let ratio = c.conventions.impedance_ratio(c.conventions.online.mode);
    let z = [
        ratio * c.conventions.driver_damping_nms_per_rad,
        ratio * c.conventions.driver_stiffness_nm_per_rad,
    ];
    let mut last = None;
    // 1.2 s at 2 ms on a constant leftward push near the obstacle (the paths diverge).
    for k in 0..600u64 {
        let t = k * 2 * MS;
        m.on_rig_state(&state(t, 60.0 + 0.04 * k as f64, 1.0), t);
        let cmd = m.step(t).unwrap();
        cmd.validate().unwrap();
        assert_eq!(cmd.policy, PolicyCode::Conventions as u8);
        assert_eq!(cmd.scheme, SchemeCode::Conventions as u8);
        assert_eq!(cmd.fallback, FallbackCode::None as u8, "at {k}");
        assert_eq!([cmd.damping_nms_per_rad, cmd.stiffness_nm_per_rad], z);
        assert!((cmd.weights[0] + cmd.weights[1] - 1.0).abs() < 1e-12);
        assert!(cmd.kkt_norm >= 0.0 && cmd.kkt_norm < 1.0);
        if let Some((a, r)) = last {
            // θ_A integrates the previous command's rate over T_s.
            let want: f64 = a + r * 0.002;
            assert!(
                (cmd.intent_rad - want).abs() < 1e-12,
                "θ_A {} vs {want}",
                cmd.intent_rad
            );
        }
        last = Some((cmd.intent_rad, cmd.intent_rate_rad_per_s));
    }
    let (held, _) = last.unwrap();
    assert!(held.abs() > 1e-3, "θ_A never moved");
    // A measurement it cannot use (the vehicle's state non-finite): the fallback impedance,
    // θ_A held where it was with rate 0, and the reason in the command.
    let t = 600 * 2 * MS;
    let mut bad = state(t, 84.0, 1.0);
    bad.vehicle_lateral_position_m = f64::NAN;
    m.on_rig_state(&bad, t);
    let cmd = m.step(t).unwrap();
    cmd.validate().unwrap();
    assert_eq!(cmd.fallback, FallbackCode::InvalidInput as u8);
    assert_eq!(
        [cmd.damping_nms_per_rad, cmd.stiffness_nm_per_rad],
        [
            c.host.plant.fallback_damping_nms_per_rad,
            c.host.plant.fallback_stiffness_nm_per_rad
        ]
    );
    assert_eq!(cmd.intent_rate_rad_per_s, 0.0);
    let (a, r) = last.unwrap();
    assert!(
        (cmd.intent_rad - (a + r * 0.002)).abs() < 1e-12,
        "θ_A held where the move ended"
    );
    // And back on a good state.
    let t = 601 * 2 * MS;
    m.on_rig_state(&state(t, 84.04, 1.0), t);
    let good = m.step(t).unwrap();
    assert_eq!(good.fallback, FallbackCode::None as u8);
    // No rig state for longer than host.modulator.rig_state_stale_after_s: the modulator's
    // fallback, θ_A held where the last move ended, rate 0.
    let stale_ns = (c.host.modulator.rig_state_stale_after_s * 1e9) as u64;
    let t = t + stale_ns + 2 * MS;
    let stale = m.step(t).unwrap();
    assert_eq!(stale.fallback, FallbackCode::StaleInput as u8);
    assert_eq!(stale.intent_rate_rad_per_s, 0.0);
    let want = good.intent_rad + good.intent_rate_rad_per_s * 0.002;
    assert!(
        (stale.intent_rad - want).abs() < 1e-12,
        "θ_A {} vs {want}",
        stale.intent_rad
    );
}

#[test]
fn the_shipped_scenarios_policy_publishes_the_games_intent_and_the_modes_impedance() {
    let (s, c) = scenario("conventions-held");
    run(&c, &s);
}

#[test]
fn a_non_default_mode_and_weights_run_the_same_way() {
    let (s, mut c) = scenario("conventions-held");
    c.conventions.online.mode = InteractionMode::Assistive;
    c.conventions.online.driver_right_weight = 0.7;
    c.conventions.online.automation_right_weight = 0.1;
    c.check("test").unwrap();
    run(&c, &s);
}
