//! The NMPC policy in the modulator's step function: selection by configuration, health in
//! every command, and the fallbacks (non-finite input, divergence, stale input).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::host::ModulatorPolicy;
use rig_config::{RigConfig, Scenario, SharingScheme};
use rig_contract::{FallbackCode, ImpedanceCommand, PolicyCode, RigState};
use rig_modulator::nmpc::NmpcPolicy;
use rig_modulator::{Modulator, ModulatorError, Policy};

const MS: u64 = 1_000_000;

fn scenario(name: &str) -> (Scenario, RigConfig) {
    let s = Scenario::shipped(name).unwrap();
    let mut c = s.rig_config(name).unwrap();
    c.host.modulator.policy = ModulatorPolicy::Nmpc;
    (s, c)
}

/// A rig state of a wheel at `theta` with the driver's impedance estimate `z_h`.
fn state(t_ns: u64, theta: f64, z_h: [f64; 2]) -> RigState {
    let mut s = RigState::default();
    s.stamp.t_ns = t_ns;
    s.column_angle_rad = theta;
    s.driver_damping_nms_per_rad = z_h[0];
    s.driver_stiffness_nm_per_rad = z_h[1];
    s
}

fn finite(c: &ImpedanceCommand) -> bool {
    [
        c.damping_nms_per_rad,
        c.stiffness_nm_per_rad,
        c.gamma[0],
        c.gamma[1],
        c.kkt_norm,
        c.intent_rad,
    ]
    .iter()
    .all(|v| v.is_finite())
}

/// Runs the modulator for `n` periods of 10 ms, feeding a fresh state each time.
fn run(m: &mut Modulator, n: u64, theta: impl Fn(u64) -> f64) -> Vec<ImpedanceCommand> {
    (0..n)
        .filter_map(|k| {
            let t = k * 10 * MS;
            m.on_rig_state(&state(t, theta(k), [0.5, 1.0]), t);
            m.step(t)
        })
        .collect()
}

#[test]
fn the_policy_is_selected_by_the_configuration() {
    let s = Scenario::shipped("uncooperative-assistive").unwrap();
    let fixed = s.rig_config("x").unwrap();
    assert_eq!(fixed.host.modulator.policy, ModulatorPolicy::Fixed);
    let mut m = Modulator::for_scenario(&fixed, &s).unwrap();
    assert_eq!(m.step(0).unwrap().policy, PolicyCode::Fixed as u8);

    // A scenario selects the NMPC through its [config] overrides.
    let text = include_str!("../../../rig-config/scenarios/uncooperative-assistive.toml").replacen(
        "[driver]",
        "[config]\nhost.modulator.policy = \"nmpc\"\n\n[driver]",
        1,
    );
    let s = Scenario::from_toml_str(&text, "test").unwrap();
    let c = s.rig_config("test").unwrap();
    assert_eq!(c.host.modulator.policy, ModulatorPolicy::Nmpc);
    let mut m = Modulator::for_scenario(&c, &s).unwrap();
    let out = run(&mut m, 5, |_| 0.0);
    assert_eq!(out.len(), 5);
    assert!(out.iter().all(|c| c.policy == PolicyCode::Nmpc as u8));

    // The PC variant publishes its own code.
    let mut pc = c.clone();
    pc.nmpc.variant = rig_config::NmpcVariant::Pc;
    let mut m = Modulator::for_scenario(&pc, &s).unwrap();
    assert_eq!(run(&mut m, 1, |_| 0.0)[0].policy, PolicyCode::NmpcPc as u8);

    // Modulator::new cannot build the NMPC (it has no scenario), and says so.
    let e = Modulator::new(&c, s.automation.intent.clone()).unwrap_err();
    assert!(matches!(
        e,
        ModulatorError::PolicyUnavailable(ModulatorPolicy::Nmpc)
    ));
}

#[test]
fn a_period_other_than_the_prediction_step_is_rejected_naming_both_keys() {
    let (s, mut c) = scenario("uncooperative-assistive");
    c.host.modulator.period_s = 0.005;
    let e = Modulator::for_scenario(&c, &s).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("host.modulator.period_s") && msg.contains("nmpc.sample_time_s"),
        "{msg}"
    );
}

#[test]
fn every_command_carries_the_solvers_health() {
    let (s, c) = scenario("uncooperative-assistive");
    let mut m = Modulator::for_scenario(&c, &s).unwrap();
    let out = run(&mut m, 50, |_| 0.0);
    for cmd in &out {
        cmd.validate().unwrap();
        assert_eq!(cmd.fallback, FallbackCode::None as u8);
        assert!(cmd.kkt_norm >= 0.0 && cmd.kkt_norm < c.nmpc.divergence_kkt_norm);
        // 0 when GMRES's start already meets its tolerance (the intents at rest).
        assert!(u64::from(cmd.iterations) <= c.nmpc.max_iterations);
        assert!(cmd.solve_ns > 0, "solve time measured");
    }
    assert!(
        out.iter().any(|c| c.iterations >= 1),
        "GMRES never iterated"
    );
    // With the intents at rest the assistive NMPC lets Z_A decay from Z̄_H (Eq. 2.3b's α).
    let last = out.last().unwrap();
    assert!(last.damping_nms_per_rad < 0.5 && last.stiffness_nm_per_rad < 1.0);
    assert!(last.damping_nms_per_rad > 0.0 && last.stiffness_nm_per_rad > 0.0);
    // Off: the command stream is reproducible bit for bit.
    let mut a = Modulator::for_scenario(&c, &s).unwrap();
    let mut b = Modulator::for_scenario(&c, &s).unwrap();
    a.set_measure_solve_time(false);
    b.set_measure_solve_time(false);
    assert_eq!(
        run(&mut a, 20, |k| 0.01 * k as f64),
        run(&mut b, 20, |k| 0.01 * k as f64)
    );
}

#[test]
fn a_non_finite_measurement_falls_back_flagged_with_finite_outputs() {
    let (s, c) = scenario("uncooperative-assistive");
    let mut p = NmpcPolicy::new(&c, &s).unwrap();
    let ok = p.update(0.0, 0.01, &state(0, 0.0, [0.5, 1.0]), 0.0);
    assert_eq!(ok.fallback, None);
    let mut bad = state(10 * MS, f64::NAN, [0.5, 1.0]);
    bad.sensor_torque_nm = f64::NAN;
    let o = p.update(0.01, 0.01, &bad, 0.0);
    assert_eq!(o.fallback, Some(FallbackCode::InvalidInput));
    // Z_A moves from where it was towards the configured fallback, with its time constant.
    let share = 1.0 - (-c.nmpc.sample_time_s / c.nmpc.fallback_time_constant_s).exp();
    let from = [ok.damping_nms_per_rad, ok.stiffness_nm_per_rad];
    let to = [
        c.nmpc.fallback_damping_nms_per_rad,
        c.nmpc.fallback_stiffness_nm_per_rad,
    ];
    for (i, got) in [o.damping_nms_per_rad, o.stiffness_nm_per_rad]
        .into_iter()
        .enumerate()
    {
        let want = from[i] + (to[i] - from[i]) * share;
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    }
    assert!(o.gamma.iter().chain([&o.kkt_norm]).all(|v| v.is_finite()));
    // It recovers on the next good measurement.
    let again = p.update(0.02, 0.01, &state(20 * MS, 0.0, [0.5, 1.0]), 0.0);
    assert_eq!(again.fallback, None);
    assert!(p.last_output().unwrap().status.kkt_norm < c.nmpc.divergence_kkt_norm);

    // Through the modulator, a NaN rig state never reaches the policy: it is rejected and
    // counted, and with no fresh state left the command is the stale-input fallback.
    let mut m = Modulator::for_scenario(&c, &s).unwrap();
    m.on_rig_state(&state(0, 0.0, [0.5, 1.0]), 0);
    assert_eq!(m.step(0).unwrap().fallback, FallbackCode::None as u8);
    m.on_rig_state(&bad, 10 * MS);
    assert_eq!(m.rejected(), 1);
    let cmd = m.step(20 * MS).unwrap();
    assert_eq!(cmd.fallback, FallbackCode::StaleInput as u8);
    assert!(finite(&cmd));
    cmd.validate().unwrap();
}

#[test]
fn divergence_falls_back_to_the_configured_impedance_flagged() {
    let (s, mut c) = scenario("uncooperative-assistive");
    // Injected divergence: no ‖F‖ the solver reaches counts as converged.
    c.nmpc.divergence_kkt_norm = 1e-12;
    let mut m = Modulator::for_scenario(&c, &s).unwrap();
    let out = run(&mut m, 10, |k| 0.1 * k as f64);
    assert_eq!(out.len(), 10);
    for cmd in &out {
        let why = FallbackCode::from_code(cmd.fallback).unwrap();
        assert!(
            matches!(why, FallbackCode::Diverged | FallbackCode::InitFailed),
            "{why:?}"
        );
        assert!(finite(cmd));
        cmd.validate().unwrap();
        assert_eq!(cmd.damping_nms_per_rad, c.nmpc.fallback_damping_nms_per_rad);
        assert_eq!(
            cmd.stiffness_nm_per_rad,
            c.nmpc.fallback_stiffness_nm_per_rad
        );
    }

    // A diverging update after a healthy start: the measurement jumps by 50 rad.
    let (s, c) = scenario("uncooperative-assistive");
    let mut p = NmpcPolicy::new(&c, &s).unwrap();
    assert_eq!(
        p.update(0.0, 0.01, &state(0, 0.0, [0.5, 1.0]), 0.0)
            .fallback,
        None
    );
    let mut c2 = c.clone();
    c2.nmpc.divergence_kkt_norm = 1e-6;
    let mut q = NmpcPolicy::new(&c2, &s).unwrap();
    let first = q.update(0.0, 0.01, &state(0, 0.0, [0.5, 1.0]), 0.0);
    let jump = q.update(0.01, 0.01, &state(10 * MS, 50.0, [0.5, 1.0]), 0.0);
    for o in [first, jump] {
        assert!(o.damping_nms_per_rad.is_finite() && o.stiffness_nm_per_rad.is_finite());
        assert!(o.damping_nms_per_rad >= 0.0 && o.stiffness_nm_per_rad >= 0.0);
    }
    assert!(
        jump.fallback.is_some(),
        "‖F‖ after a 50 rad jump exceeds 1e-6"
    );
}

#[test]
fn stale_input_gives_the_hosts_fallback_flagged() {
    let (s, c) = scenario("uncooperative-assistive");
    let mut m = Modulator::for_scenario(&c, &s).unwrap();
    // No rig state at all.
    let cmd = m.step(0).unwrap();
    assert_eq!(cmd.fallback, FallbackCode::StaleInput as u8);
    assert_eq!(cmd.policy, PolicyCode::Nmpc as u8);
    assert_eq!(
        cmd.damping_nms_per_rad,
        c.host.plant.fallback_damping_nms_per_rad
    );
    assert_eq!(
        cmd.stiffness_nm_per_rad,
        c.host.plant.fallback_stiffness_nm_per_rad
    );
    // A state older than rig_state_stale_after_s.
    m.on_rig_state(&state(5 * MS, 0.0, [0.5, 1.0]), 5 * MS);
    assert_eq!(m.step(10 * MS).unwrap().fallback, FallbackCode::None as u8);
    let late = 10 * MS + (c.host.modulator.rig_state_stale_after_s * 1e9) as u64 + 5 * MS;
    let cmd = m.step(late + 10 * MS).unwrap();
    assert_eq!(cmd.fallback, FallbackCode::StaleInput as u8);
    assert!(finite(&cmd));
}

#[test]
fn the_scheme_schedule_sets_the_weights_in_force() {
    let (s, c) = scenario("four-modes");
    let p = NmpcPolicy::new(&c, &s).unwrap();
    let at = |t| p.scheme_at(t);
    assert_eq!(at(0.0), SharingScheme::ActiveSafety);
    assert_eq!(at(20.0), SharingScheme::Assistive);
    assert_eq!(at(31.0), SharingScheme::ActiveSafety);
    assert_eq!(at(59.0), SharingScheme::Assistive);
    // Without a schedule, nmpc.scheme.
    let (mut s, c) = scenario("uncooperative-active-safety");
    s.automation.schemes.clear();
    let p = NmpcPolicy::new(&c, &s).unwrap();
    assert_eq!(p.scheme_at(3.0), c.nmpc.scheme);
}

/// The adaptive scheme (seed §3.2.4.3): the weights in force follow the plant's grip level
/// to that level's `[nmpc.schemes.adaptive]` weights, first order with
/// `transition_time_constant_s` (no step, no restart), and the NMPC stays healthy through
/// every change; on the shipped weights and on a non-default 3-level grip map.
#[test]
fn the_adaptive_scheme_follows_the_grip_level_smoothly() {
    for narrowed in [false, true] {
        let (mut s, mut c) = scenario("uncooperative-assistive");
        s.automation.schemes.clear();
        c.nmpc.scheme = SharingScheme::Adaptive;
        if narrowed {
            // Three grip levels, three sets of weights, a faster transition.
            c.grip.levels.truncate(3);
            if let Some(last) = c.grip.levels.last_mut() {
                last.upper = 1.0;
            }
            c.nmpc.schemes.adaptive.levels.truncate(3);
            c.nmpc.schemes.adaptive.transition_time_constant_s = 0.05;
        }
        c.check("adaptive").unwrap();
        let levels = c.nmpc.schemes.adaptive.levels.clone();
        let tau = c.nmpc.schemes.adaptive.transition_time_constant_s;
        let mut p = NmpcPolicy::new(&c, &s).unwrap();
        let ts = c.nmpc.sample_time_s;
        let top = (levels.len() - 1) as u8;
        // 1 s at the lowest grip, 2 s at the highest, 2 s at the lowest again.
        let level_at = |k: u64| if (100..300).contains(&k) { top } else { 0 };
        let mut prev = None::<[f64; 3]>;
        for k in 0..500u64 {
            let t = k as f64 * ts;
            let mut st = state(k * 10 * MS, 0.05 * (t * 2.0).sin(), [0.5, 0.06]);
            st.grip_level = level_at(k);
            let out = p.update(t, ts, &st, 0.0);
            assert!(out.fallback.is_none(), "k {k}: fallback {:?}", out.fallback);
            assert!(out.kkt_norm.is_finite());
            let w = p.weights_in_force();
            let g = &levels[usize::from(level_at(k))];
            let target = [g.track_driver, g.track_automation, g.differential_torque];
            if let Some(q) = prev {
                for j in 0..3 {
                    // Each update moves by the first-order share of the remaining gap.
                    let expect = q[j] + (target[j] - q[j]) * (1.0 - (-ts / tau).exp());
                    assert!(
                        (w[j] - expect).abs() < 1e-12,
                        "k {k} w{j}: {} vs {expect}",
                        w[j]
                    );
                    // No step: at most the share of the largest gap between two levels.
                    assert!((w[j] - q[j]).abs() <= 1.0 - (-ts / tau).exp() + 1e-12);
                }
            }
            // Settled after 5 τ of a level.
            let since = match k {
                0..100 => k,
                100..300 => k - 100,
                _ => k - 300,
            };
            if since as f64 * ts > 5.0 * tau + ts {
                for j in 0..3 {
                    assert!(
                        (w[j] - target[j]).abs() < 0.01,
                        "k {k} w{j}: {} vs {}",
                        w[j],
                        target[j]
                    );
                }
            }
            prev = Some(w);
        }
        // A loose grip leaves the automation's intent the heavier weight, a firm one the
        // driver's (seed: "when a human's grip force is high, ... it yields control").
        assert!(levels[0].track_automation > levels[0].track_driver);
        if !narrowed {
            let high = &levels[usize::from(top)];
            assert!(high.track_driver > high.track_automation);
        }
    }
}

/// A scheme switch (`nmpc.schemes.switch_time_constant_s`): with 0 the weights step and the
/// solver re-initialises (seed Fig. 2.9); above 0 they move first order to the new scheme's
/// with no step and no restart, and the NMPC stays healthy; on the four-modes schedule
/// (switches at 15, 30, 45 s) and two time constants.
#[test]
fn a_scheme_switch_steps_at_zero_and_is_smooth_with_a_time_constant() {
    for tau in [0.0, 0.2, 0.05] {
        let (s, mut c) = scenario("four-modes");
        c.nmpc.schemes.switch_time_constant_s = tau;
        c.check("switch").unwrap();
        let ts = c.nmpc.sample_time_s;
        let mut p = NmpcPolicy::new(&c, &s).unwrap();
        let share = 1.0 - (-ts / tau).exp();
        let mut prev = None::<[f64; 3]>;
        let mut restarts_at = Vec::new();
        for k in 0..3500u64 {
            let t = k as f64 * ts;
            let before = p.counters().restarts;
            let st = state(k * 10 * MS, 0.05 * (t * 2.0).sin(), [0.5, 1.0]);
            let out = p.update(t, ts, &st, 0.0);
            assert!(out.fallback.is_none(), "τ {tau}, k {k}: {:?}", out.fallback);
            if p.counters().restarts > before {
                restarts_at.push(k);
            }
            let w = p.weights_in_force();
            let g = c.nmpc.schemes.weights(p.scheme_at(t));
            let target = [g.track_driver, g.track_automation, g.differential_torque];
            if let Some(q) = prev {
                for j in 0..3 {
                    if tau == 0.0 {
                        assert_eq!(w[j], target[j], "τ 0, k {k}: the scheme's weights");
                    } else {
                        let expect = q[j] + (target[j] - q[j]) * share;
                        assert!((w[j] - expect).abs() < 1e-12, "τ {tau}, k {k} w{j}");
                        assert!((w[j] - q[j]).abs() <= share + 1e-12, "a step");
                    }
                }
            }
            prev = Some(w);
        }
        if tau == 0.0 {
            // The schedule's switches at 15 and 30 s (the first scheme is no switch).
            assert_eq!(restarts_at, vec![1500, 3000], "restarts at the switches");
        } else {
            assert!(restarts_at.is_empty(), "τ {tau}: restarts {restarts_at:?}");
        }
    }
}
