//! Chapter 4's higher level inside the rig's processes (docs/conventions.md §11): the
//! modulator's `conventions` policy (the automation's half of the Nash game at 500 Hz on the
//! rig's measurement, the adaptation policy re-weighting w_A) against the emulator's Nash
//! driver, in multi-process lock-step (`rig up`) and in one process (`rig sim`).
//! Timeouts bound a hang only; nothing asserts how fast anything ran.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{TestDomain, bin_path, fresh_dir, output_text, rig_refused, shm_files};
use std::path::Path;
use std::process::Command;

/// Column `name` of a CSV file as f64.
fn column(path: &Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let i = header
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("no column {name} in {}", path.display()));
    lines
        .map(|l| l.split(',').nth(i).unwrap().parse::<f64>().unwrap())
        .collect()
}

fn sim(scenario: &str, seconds: &str, out: &Path) {
    let o = Command::new(bin_path("rig"))
        .args(["sim", "--scenario", scenario, "--duration", seconds])
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "rig sim: {}", output_text(&o));
}

fn mean_abs(v: &[f64]) -> f64 {
    v.iter().map(|x| x.abs()).sum::<f64>() / v.len().max(1) as f64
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

#[test]
fn adapting_the_automations_weights_lowers_the_conflict_torque_in_the_rig() {
    let (held, adapted) = (
        fresh_dir("rig-conv", "held"),
        fresh_dir("rig-conv", "adapt"),
    );
    sim("conventions-held", "6", &held);
    sim("conventions-adapted", "6", &adapted);
    let tau_held = column(&held.join("rig_state.csv"), "sensor_torque_nm");
    let tau_adapted = column(&adapted.join("rig_state.csv"), "sensor_torque_nm");
    let ask_held = column(&held.join("rig_state.csv"), "automation_torque_nm");
    let ask_adapted = column(&adapted.join("rig_state.csv"), "automation_torque_nm");
    let (th, ta) = (mean_abs(&tau_held), mean_abs(&tau_adapted));
    let (ah, aa) = (mean_abs(&ask_held), mean_abs(&ask_adapted));
    println!(
        "mean |τ_T|: held {th:.3}, adapted {ta:.3} N·m; mean |τ_A asked|: held {ah:.3}, adapted {aa:.3} N·m"
    );
    // Held: the reverse-intent conflict escalates (the automation asks for many times what
    // its actuator gives); adapted: it yields and the conflict torque drops.
    assert!(
        ah > 5.0 * aa,
        "the adapted automation still fights: {ah} vs {aa}"
    );
    assert!(ta < 0.8 * th, "τ_T did not drop: held {th}, adapted {ta}");
    // Held w_AR stays 0.8 throughout.
    let w = column(&held.join("impedance.csv"), "weights[0]");
    assert!(w.iter().all(|v| (*v - 0.8).abs() < 1e-12));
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
    // The Nash game at another period than the modulator's.
    let f = dir.join("period.toml");
    std::fs::write(
        &f,
        base.replace(
            "[config]\n",
            "[config]\nhost.modulator.period_s = 0.01\nhost.modulator.rig_state_stale_after_s = 0.02\nhost.plant.impedance_stale_after_s = 0.05\n",
        ),
    )
    .unwrap();
    let out = rig_refused(&["config", "check", f.to_str().unwrap()]);
    assert!(
        out.contains("period_s") && out.contains("conventions.sample_time_s"),
        "{out}"
    );
    // A mode whose Z_A lies outside the automation's bounds.
    let f = dir.join("mode.toml");
    std::fs::write(
        &f,
        base.replace(
            "conventions.online.mode = \"neutral\"",
            "conventions.online.mode = \"active-safety\"\nautomation.max_stiffness_nm_per_rad = 20.0",
        ),
    )
    .unwrap();
    let out = rig_refused(&["config", "check", f.to_str().unwrap()]);
    assert!(
        out.contains("conventions.online.mode = active-safety"),
        "{out}"
    );
    // A Nash driver in a study run.
    let study = include_str!("../../rig-config/scenarios/study-run.toml");
    let f = dir.join("study.toml");
    std::fs::write(&f, format!("{study}\n[driver]\nhigher_level = \"nash\"\n")).unwrap();
    let out = rig_refused(&["config", "check", f.to_str().unwrap()]);
    assert!(out.contains("driver.higher_level"), "{out}");
    let _ = std::fs::remove_dir_all(dir);
}
