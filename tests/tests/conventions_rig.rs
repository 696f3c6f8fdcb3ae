//! Chapter 4's higher level inside the rig's processes (docs/conventions.md §11): the
//! modulator's `conventions` policy (the automation's half of the Nash game at 500 Hz on the
//! rig's measurement, the adaptation policy re-weighting w_A) against the emulator's Nash
//! driver, in multi-process lock-step (`rig up`) and in one process (`rig sim`).
//! Timeouts bound a hang only; nothing asserts how fast anything ran.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{TestDomain, bin_path, fresh_dir, output_text, rig_refused, shm_files};
use std::path::Path;
use std::process::Command;

fn column(path: &Path, name: &str) -> Vec<f64> {
    rig_tests::csv_column(path, name)
}

fn sim(scenario: &str, seconds: &str, out: &Path) {
    let o = Command::new(bin_path("rig"))
        .args(["sim", "--scenario", scenario, "--duration", seconds])
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "rig sim: {}", output_text(&o));
}

#[test]
fn the_nash_automation_and_driver_run_in_rig_up_at_500_hz_and_equal_the_in_process_run() {
    let domain = TestDomain::new("conv-up");
    let rec = fresh_dir("rig-conv", "rec");
    let simd = fresh_dir("rig-conv", "sim");
    let o = Command::new(bin_path("rig"))
        .args(["up", "--domain", domain.name(), "--no-socketcand"])
        .args(["--scenario", "conventions-adapted", "--clock", "lock-step"])
        .args(["--duration", "3", "--record", rec.to_str().unwrap()])
        .output()
        .unwrap();
    let text = output_text(&o);
    assert!(o.status.success(), "rig up: {text}");
    assert!(
        text.contains("Nash driver saw") && text.contains(", 0 failed"),
        "the emulator's Nash driver did not play (or failed): {text}"
    );
    sim("conventions-adapted", "3", &simd);
    // The recording replays bit for bit (the Nash driver and the policy included).
    let o = Command::new(bin_path("rig"))
        .args(["replay", rec.to_str().unwrap(), "--verify"])
        .output()
        .unwrap();
    let text = output_text(&o);
    assert!(
        o.status.success() && text.contains("bit-identical"),
        "rig replay: {text}"
    );
    assert_eq!(
        std::fs::read(rec.join("rig_state.csv")).unwrap(),
        std::fs::read(simd.join("rig_state.csv")).unwrap(),
        "multi-process and in-process chapter-4 runs differ"
    );

    // One command per T_s = 2 ms, each the conventions policy's, none a fallback, every
    // Nash solve converged to a small residual (‖F‖ carries it), solve time measured.
    let imp = rec.join("impedance.csv");
    let policy = column(&imp, "policy");
    assert_eq!(policy.len(), 1500, "3 s at 2 ms");
    assert!(policy.iter().all(|p| *p == 3.0), "policy code conventions");
    assert!(column(&imp, "scheme").iter().all(|s| *s == 4.0));
    assert!(column(&imp, "fallback").iter().all(|f| *f == 0.0));
    let residual = column(&imp, "kkt_norm");
    assert!(
        residual
            .iter()
            .all(|r| r.is_finite() && *r >= 0.0 && *r < 1.0),
        "Nash residual out of range: max {:?}",
        residual.iter().cloned().fold(0.0, f64::max)
    );
    let rounds = column(&imp, "iterations");
    assert!(rounds.iter().all(|r| *r >= 1.0 && *r <= 50.0));
    assert!(column(&imp, "solve_ns").iter().all(|s| *s > 0.0));
    // Z_A is the neutral mode's: z_H = [0.5, 3].
    assert!(
        column(&imp, "damping_nms_per_rad")
            .iter()
            .all(|b| *b == 0.5)
    );
    assert!(
        column(&imp, "stiffness_nm_per_rad")
            .iter()
            .all(|k| *k == 3.0)
    );

    // The adaptation acts once per M_sub = 200 updates: w_AR changes only at those
    // updates, and it moves towards the driver's side (w_HR = 0.2) from 0.8.
    let w = column(&imp, "weights[0]");
    for (k, pair) in w.windows(2).enumerate() {
        if (k + 1) % 200 != 0 {
            assert_eq!(
                pair[0],
                pair[1],
                "w_AR changed between actions at update {}",
                k + 1
            );
        }
    }
    let late_min = w[600..].iter().cloned().fold(1.0, f64::min);
    assert!(
        late_min < 0.5,
        "w_AR stayed on the automation's side: {late_min}"
    );
    let wl = column(&imp, "weights[1]");
    assert!(w.iter().zip(&wl).all(|(r, l)| (r + l - 1.0).abs() < 1e-12));

    // θ_A in the rig state is the command's intent, extrapolated by its rate.
    let theta_a = column(&rec.join("rig_state.csv"), "automation_intent_rad");
    assert!(theta_a.iter().all(|v| v.is_finite()));
    assert!(theta_a.iter().any(|v| v.abs() > 0.1), "θ_A never moved");

    let left = shm_files(domain.name());
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    for d in [rec, simd] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// y_V where the distance travelled passes `station_m` (linear interpolation).
fn lateral_at(dir: &Path, station_m: f64) -> f64 {
    let s = column(&dir.join("rig_state.csv"), "vehicle_distance_m");
    let y = column(&dir.join("rig_state.csv"), "vehicle_lateral_position_m");
    let k = s
        .windows(2)
        .position(|w| w[0] <= station_m && w[1] >= station_m)
        .unwrap();
    let f = (station_m - s[k]) / (s[k + 1] - s[k]);
    y[k] + f * (y[k + 1] - y[k])
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

#[test]
fn the_rig_reproduces_the_models_fig_4_9_held_and_adapted() {
    use rig_conventions::adapt::{ACTION_DIM, OBSERVATION_DIM, adapted_encounter};
    let (held, adapted) = (
        fresh_dir("rig-conv", "held"),
        fresh_dir("rig-conv", "adapt"),
    );
    sim("conventions-held", "6", &held);
    sim("conventions-adapted", "6", &adapted);
    // The same case in the model alone (rig-conventions' encounter: both agents with the
    // exact state, the exact zero-order hold, no rig).
    let scenario = rig_config::Scenario::shipped("conventions-adapted").unwrap();
    let cfg = scenario.rig_config("conventions-adapted").unwrap();
    let o = &cfg.conventions.online;
    let (hr, ar) = (o.driver_right_weight, o.automation_right_weight);
    let policy = rig_ddpg::Policy::load_for(
        &rig_conventions::online::shipped_policy_path(),
        OBSERVATION_DIM,
        ACTION_DIM,
    )
    .unwrap();
    let m_sub = policy.meta().config.steps_per_action;
    let held_model = adapted_encounter::<rig_ddpg::PolicyError>(&cfg, m_sub, hr, ar, None).unwrap();
    let mut act = |o: &[f32]| policy.act(o);
    let adapted_model = adapted_encounter(&cfg, m_sub, hr, ar, Some(&mut act)).unwrap();

    let c = &cfg.conventions;
    let clearance = c.clearance_m();
    let (y_held, y_adapted) = (
        lateral_at(&held, c.obstacle_station_m),
        lateral_at(&adapted, c.obstacle_station_m),
    );
    let tau_held = rms(&column(&held.join("rig_state.csv"), "sensor_torque_nm"));
    let tau_adapted = rms(&column(&adapted.join("rig_state.csv"), "sensor_torque_nm"));
    println!(
        "held: y at the obstacle rig {y_held:+.3} / model {:+.3} m, RMS τ_T rig {tau_held:.2} / model {:.2} N·m",
        held_model.lateral_at_obstacle_m, held_model.rms_sensor_torque_nm
    );
    println!(
        "adapted: y rig {y_adapted:+.3} / model {:+.3} m, RMS τ_T rig {tau_adapted:.2} / model {:.2} N·m",
        adapted_model.lateral_at_obstacle_m, adapted_model.rms_sensor_torque_nm
    );
    // Held: the reverse-intent conflict hits the obstacle, as in the model.
    assert!(y_held.abs() < clearance, "held cleared: {y_held}");
    assert!(held_model.hit);
    // Adapted: clears on the driver's side (left, y > 0), as in the model.
    assert!(y_adapted > clearance, "adapted: {y_adapted}");
    // The rig is not the model (a 1 kHz plant on quantised, filtered sensors, the motor's
    // electrics, θ_H observed instead of known, θ_A extrapolated between commands), and the
    // policy turns small differences of its observation into different actions. The
    // tolerances: y_V within 0.25 m; RMS τ_T within 5 % held (the conflict's torque is the
    // mechanics') and 25 % adapted; every action's w_AR within ε_coop / 2 of the model's, and
    // the last within ε_coop of the driver's w_HR in both (§4.3.1's cooperative automation).
    assert!(
        (y_adapted - adapted_model.lateral_at_obstacle_m).abs() < 0.25,
        "adapted y: rig {y_adapted}, model {}",
        adapted_model.lateral_at_obstacle_m
    );
    for (rig, model, tol) in [
        (tau_held, held_model.rms_sensor_torque_nm, 0.05),
        (tau_adapted, adapted_model.rms_sensor_torque_nm, 0.25),
    ] {
        assert!(
            (rig - model).abs() < tol * model,
            "RMS τ_T rig {rig}, model {model}"
        );
    }
    // The policy's actions: the rig's w_AR per action against the model's.
    let w_rig = column(&adapted.join("impedance.csv"), "weights[0]");
    let w_model: Vec<f64> = adapted_model
        .samples
        .iter()
        .map(|s| s.automation_right_weight)
        .collect();
    let worst = w_rig
        .iter()
        .zip(&w_model)
        .step_by(m_sub)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let round = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .step_by(m_sub)
            .map(|w| (w * 1000.0).round() / 1000.0)
            .collect()
    };
    println!("w_AR per action: rig {:?}", round(&w_rig));
    println!("w_AR per action: model {:?}", round(&w_model));
    let eps = c.epsilon_cooperative;
    assert!(
        worst < eps / 2.0,
        "w_AR per action differs by up to {worst}"
    );
    for w in [w_rig[w_rig.len() - 1], w_model[w_model.len() - 1]] {
        assert!((w - hr).abs() < eps, "final w_AR {w}, the driver's {hr}");
    }
    // Held w_AR stays 0.8 throughout.
    let w = column(&held.join("impedance.csv"), "weights[0]");
    assert!(w.iter().all(|v| (*v - ar).abs() < 1e-12));
    for d in [held, adapted] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn bad_chapter_4_inputs_are_refused_before_anything_runs() {
    let dir = fresh_dir("rig-conv", "bad");
    let base = include_str!("../../rig-config/scenarios/conventions-held.toml");
    // A policy file that does not exist: named with the key.
    let missing = dir.join("missing.safetensors");
    let f = dir.join("missing-policy.toml");
    std::fs::write(
        &f,
        base.replace(
            "conventions.online.policy = \"\"",
            &format!(
                "conventions.online.policy = {:?}",
                missing.to_str().unwrap()
            ),
        ),
    )
    .unwrap();
    let out = rig_refused(&[
        "sim",
        "--scenario",
        f.to_str().unwrap(),
        "--duration",
        "0.01",
    ]);
    assert!(
        out.contains("conventions.online.policy") && out.contains("missing.safetensors"),
        "{out}"
    );
    // `rig config check` of the shipped scenario with `from` replaced by `to`: refused,
    // naming `named`.
    let check_refused = |name: &str, from: &str, to: &str, named: &[&str]| {
        assert!(base.contains(from), "{from}");
        let f = dir.join(name);
        std::fs::write(&f, base.replace(from, to)).unwrap();
        let out = rig_refused(&["config", "check", f.to_str().unwrap()]);
        assert!(named.iter().all(|n| out.contains(n)), "{name}: {out}");
    };
    // The Nash game at another period than the modulator's.
    check_refused(
        "period.toml",
        "[config]\n",
        "[config]\nhost.modulator.period_s = 0.01\nhost.modulator.rig_state_stale_after_s = 0.02\nhost.plant.impedance_stale_after_s = 0.05\n",
        &["period_s", "conventions.sample_time_s"],
    );
    // A mode whose Z_A lies outside the automation's bounds.
    check_refused(
        "mode.toml",
        "conventions.online.mode = \"neutral\"",
        "conventions.online.mode = \"active-safety\"\nautomation.max_stiffness_nm_per_rad = 20.0",
        &["conventions.online.mode = active-safety"],
    );
    // A Nash driver in a study run.
    let study = include_str!("../../rig-config/scenarios/study-run.toml");
    let f = dir.join("study.toml");
    std::fs::write(&f, format!("{study}\n[driver]\nhigher_level = \"nash\"\n")).unwrap();
    let out = rig_refused(&["config", "check", f.to_str().unwrap()]);
    assert!(out.contains("driver.higher_level"), "{out}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_conventions_policy_runs_in_real_time_beside_a_cpu_hog() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let domain = TestDomain::new("conv-rt");
    let rec = fresh_dir("rig-conv", "rt");
    let stop = Arc::new(AtomicBool::new(false));
    let hog = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut x = 0u64;
            while !stop.load(Ordering::Relaxed) {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            }
        })
    };
    let o = Command::new(bin_path("rig"))
        .args(["up", "--domain", domain.name(), "--no-socketcand"])
        .args(["--scenario", "conventions-adapted", "--clock", "real-time"])
        .args(["--duration", "3", "--record", rec.to_str().unwrap()])
        .output()
        .unwrap();
    stop.store(true, Ordering::Relaxed);
    hog.join().unwrap();
    let text = output_text(&o);
    assert!(o.status.success(), "rig up: {text}");
    let imp = rec.join("impedance.csv");
    let policy = column(&imp, "policy");
    assert!(!policy.is_empty(), "no impedance command in 3 s");
    assert!(policy.iter().all(|p| *p == 3.0), "policy code conventions");
    // The only fallback a loaded host may cause is a stale rig state (3); the Nash solve
    // itself never fails, gives a non-finite value or an out-of-bounds Z_A.
    let fallback = column(&imp, "fallback");
    assert!(
        fallback.iter().all(|f| *f == 0.0 || *f == 3.0),
        "{fallback:?}"
    );
    let solve = column(&imp, "solve_ns");
    let mut solved: Vec<f64> = solve
        .iter()
        .zip(&fallback)
        .filter(|(_, f)| **f == 0.0)
        .map(|(s, _)| *s)
        .collect();
    assert!(!solved.is_empty() && solved.iter().all(|s| *s > 0.0));
    solved.sort_by(f64::total_cmp);
    println!(
        "{} commands in 3 s beside a CPU hog; solve median {:.0} µs, p99 {:.0} µs (debug build)",
        policy.len(),
        solved[solved.len() / 2] * 1e-3,
        solved[(solved.len() - 1) * 99 / 100] * 1e-3
    );
    // The adaptation acted (its first action is at the first update).
    assert!(column(&imp, "weights[0]").iter().any(|w| *w != 0.8));
    let left = shm_files(domain.name());
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    let _ = std::fs::remove_dir_all(rec);
}
