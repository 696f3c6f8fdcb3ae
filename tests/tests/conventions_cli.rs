//! `rig conventions` (issue #17 item 4) from the command line: `map` writes map.csv with one
//! row per grid point and mode and a PNG heat map, with a progress line; `encounters` writes
//! Fig. 4.5-4.7's CSV and PNGs and says which encounter hit; bad options and configuration
//! keys are refused naming them, before anything runs.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{fresh_dir, rig_ok, rig_refused};

fn is_png(path: &std::path::Path) -> bool {
    std::fs::read(path)
        .map(|b| b.starts_with(b"\x89PNG\r\n\x1a\n") && b.len() > 1000)
        .unwrap_or(false)
}

#[test]
fn map_writes_the_grid_and_its_heat_map() {
    let dir = fresh_dir("conv-map", "a");
    let out = dir.join("m");
    let text = rig_ok(&[
        "conventions",
        "map",
        "--points",
        "2",
        "--modes",
        "neutral,active-safety",
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(text.contains("8/8 encounters"), "{text}");
    let csv = std::fs::read_to_string(out.join("map.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 9, "{csv}");
    assert!(rows[0].starts_with("mode,w_hr,w_ar,v_coop,v_comp,interaction,hit"));
    assert!(rows[1].starts_with("neutral,0,0,"), "{}", rows[1]);
    // Neutral, reverse intent: the commands cancel, the car hits; agreement clears.
    let hit = |r: &str| r.split(',').nth(6).unwrap() == "true";
    let neutral_conflict = rows.iter().find(|r| r.starts_with("neutral,1,0,")).unwrap();
    let neutral_agree = rows.iter().find(|r| r.starts_with("neutral,1,1,")).unwrap();
    assert!(hit(neutral_conflict) && !hit(neutral_agree), "{csv}");
    assert!(
        neutral_conflict.contains(",uncooperative,"),
        "{neutral_conflict}"
    );
    assert!(is_png(&out.join("fig4-4-map.png")));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn encounters_write_the_figures_of_4_5_to_4_7() {
    let dir = fresh_dir("conv-enc", "a");
    let out = dir.join("e");
    let text = rig_ok(&["conventions", "encounters", "--out", out.to_str().unwrap()]);
    assert!(text.contains("neutral w_HR = 1 w_AR = 0: HIT"), "{text}");
    assert!(
        text.contains("assistive w_HR = 1 w_AR = 0: clear"),
        "{text}"
    );
    assert!(
        text.contains("active-safety w_HR = 1 w_AR = 0: clear"),
        "{text}"
    );
    for f in [
        "fig4-5-neutral.png",
        "fig4-6-assistive.png",
        "fig4-7-active-safety.png",
    ] {
        assert!(is_png(&out.join(f)), "{f}");
    }
    let csv = std::fs::read_to_string(out.join("encounters.csv")).unwrap();
    assert!(csv.starts_with("mode,w_hr,w_ar,t_s,station_m,lateral_m"));
    // 9 encounters, each every step of its run.
    assert!(csv.lines().count() > 9 * 1000, "{}", csv.lines().count());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn encounters_take_any_weights_and_modes() {
    let dir = fresh_dir("conv-enc", "b");
    let out = dir.join("e");
    let text = rig_ok(&[
        "conventions",
        "encounters",
        "--modes",
        "neutral",
        "--human-right",
        "0.2",
        "--automation-right",
        "0.2,0.8",
        "--out",
        out.to_str().unwrap(),
    ]);
    // Fig. 4.9's pair before adaptation hits; agreeing on the driver's weights clears.
    assert!(
        text.contains("neutral w_HR = 0.2 w_AR = 0.8: HIT"),
        "{text}"
    );
    assert!(
        text.contains("neutral w_HR = 0.2 w_AR = 0.2: clear"),
        "{text}"
    );
    assert!(is_png(&out.join("fig4-5-neutral.png")));
    assert!(!out.join("fig4-6-assistive.png").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_options_and_keys_are_refused_naming_them() {
    let dir = fresh_dir("conv-bad", "a");
    let out = dir.join("x");
    let o = out.to_str().unwrap();
    let e = rig_refused(&["conventions", "map", "--modes", "fast", "--out", o]);
    assert!(e.contains("--modes fast") && e.contains("neutral"), "{e}");
    let e = rig_refused(&["conventions", "map", "--points", "1", "--out", o]);
    assert!(e.contains("--points 1"), "{e}");
    let e = rig_refused(&["conventions", "map", "--jobs", "0", "--out", o]);
    assert!(e.contains("--jobs 0"), "{e}");
    let e = rig_refused(&[
        "conventions",
        "encounters",
        "--human-right",
        "1.5",
        "--out",
        o,
    ]);
    assert!(e.contains("--human-right 1.5"), "{e}");
    let e = rig_refused(&[
        "conventions",
        "encounters",
        "--automation-right",
        "0.2,-1",
        "--out",
        o,
    ]);
    assert!(e.contains("--automation-right -1"), "{e}");
    let e = rig_refused(&[
        "conventions",
        "encounters",
        "--set",
        "conventions.control_horizon_steps=7",
        "--out",
        o,
    ]);
    assert!(e.contains("conventions.control_horizon_steps"), "{e}");
    let e = rig_refused(&[
        "conventions",
        "map",
        "--set",
        "conventions.path_offset_m=1.0",
        "--out",
        o,
    ]);
    assert!(e.contains("conventions.path_offset_m"), "{e}");
    let cfg = dir.join("bad.toml");
    std::fs::write(
        &cfg,
        "preset = \"seed-ch4-assistive\"\n[conventions]\nsample_time_s = -1\n",
    )
    .unwrap();
    let e = rig_refused(&[
        "conventions",
        "map",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        o,
    ]);
    assert!(e.contains("conventions.sample_time_s"), "{e}");
    assert!(!out.exists(), "nothing is written for a refused run");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn train_writes_a_policy_that_adapt_runs_against_the_held_weights() {
    let dir = fresh_dir("conv-train", "a");
    let pol = dir.join("p");
    let small = [
        "--set",
        "conventions.adaptation.ddpg.hidden_units=8",
        "--set",
        "conventions.adaptation.ddpg.replay_start_size=4",
        "--set",
        "conventions.adaptation.ddpg.minibatch_size=4",
        "--set",
        "conventions.adaptation.ddpg.steps_per_action=1000",
    ];
    let mut args = vec![
        "conventions",
        "train",
        "--episodes",
        "2",
        "--seed",
        "3",
        "--out",
    ];
    args.push(pol.to_str().unwrap());
    args.extend(small);
    let text = rig_ok(&args);
    assert!(text.contains("2 episodes (6 actions"), "{text}");
    for f in [
        "policy.safetensors",
        "policy.toml",
        "config.toml",
        "training.csv",
    ] {
        assert!(pol.join(f).exists(), "{f}");
    }
    let curve = std::fs::read_to_string(pol.join("training.csv")).unwrap();
    assert_eq!(curve.lines().count(), 3, "{curve}");
    let out = dir.join("a");
    let mut args = vec!["conventions", "adapt", "--policy"];
    let p = pol.join("policy.safetensors");
    args.push(p.to_str().unwrap());
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(small);
    let text = rig_ok(&args);
    // Fig. 4.9's pair with the weights held: reverse intents at equal impedance hit.
    assert!(text.contains("held: HIT"), "{text}");
    assert!(text.contains("adapted: "), "{text}");
    assert!(is_png(&out.join("fig4-9-adaptation.png")));
    let csv = std::fs::read_to_string(out.join("adapt.csv")).unwrap();
    assert!(
        csv.lines().any(|l| l.starts_with("held,"))
            && csv.lines().any(|l| l.starts_with("adapted,"))
    );

    // A policy of other dimensions, a missing one, a bad weight: refused, naming them.
    let bad = dir.join("bad.safetensors");
    std::fs::write(&bad, b"not a policy").unwrap();
    let e = rig_refused(&[
        "conventions",
        "adapt",
        "--policy",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("bad"), "{e}");
    let e = rig_refused(&[
        "conventions",
        "adapt",
        "--policy",
        p.to_str().unwrap(),
        "--human-right",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("--human-right 2"), "{e}");
    let e = rig_refused(&[
        "conventions",
        "train",
        "--episodes",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("--episodes 0"), "{e}");
    let e = rig_refused(&[
        "conventions",
        "train",
        "--parallel",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("--parallel 0"), "{e}");

    // Two encounters at once: the same policy twice (one result per seed and K), every
    // episode once in the curve.
    let par = |tag: &str| {
        let d = dir.join(tag);
        let mut args = vec![
            "conventions",
            "train",
            "--episodes",
            "3",
            "--seed",
            "3",
            "--parallel",
            "2",
            "--out",
        ];
        args.push(d.to_str().unwrap());
        args.extend(small);
        rig_ok(&args);
        let curve = std::fs::read_to_string(d.join("training.csv")).unwrap();
        let mut episodes: Vec<&str> = curve
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap())
            .collect();
        episodes.sort_unstable();
        assert_eq!(episodes, ["0", "1", "2"], "{curve}");
        std::fs::read(d.join("policy.safetensors")).unwrap()
    };
    assert_eq!(
        par("k2a"),
        par("k2b"),
        "parallel training is not deterministic"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
