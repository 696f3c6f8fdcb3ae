//! Scenario files: the shipped §2.4 cases load, resolve their config, and mean what they say.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::{ClockMode, IntentProfile, Scenario, Scheme};

#[test]
fn every_shipped_scenario_loads_with_its_config() {
    for name in Scenario::shipped_names() {
        let s = Scenario::shipped(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.name, name);
        assert_eq!(
            s.clock,
            ClockMode::LockStep,
            "shipped scenarios are lock-step simulations of the seed's cases"
        );
        let cfg = s.rig_config(name).unwrap();
        assert_eq!(cfg.rig.name, s.preset, "{name} starts from its preset");
    }
}

#[test]
fn uncooperative_cases_oppose_the_drivers_intent_and_cooperative_ones_follow_it() {
    for (name, sign) in [
        ("uncooperative-assistive", -0.9),
        ("uncooperative-active-safety", -0.9),
        ("cooperative-assistive", 0.9),
        ("cooperative-active-safety", 0.9),
    ] {
        let s = Scenario::shipped(name).unwrap();
        for t in [0.5, 2.0, 4.0, 7.0, 9.5, 12.0] {
            let h = s.driver.intent.at(t).angle_rad;
            let a = s.automation.intent.at(t).angle_rad;
            assert!(
                (a - sign * h).abs() < 1e-12,
                "{name} at {t}: θ_A = {a}, θ_H = {h}"
            );
        }
    }
    let s = Scenario::shipped("uncooperative-active-safety").unwrap();
    assert_eq!(s.scheme_at(3.0), Scheme::ActiveSafety);
    let cfg = s.rig_config("x").unwrap();
    assert_eq!(cfg.driver.mean_stiffness_nm_per_rad, 0.1);
}

#[test]
fn four_modes_runs_the_four_interaction_modes_in_the_seeds_order() {
    let s = Scenario::shipped("four-modes").unwrap();
    // (segment start, scheme, Z̄_H stiffness, θ_A / θ_H)
    let expect = [
        (0.0, Scheme::ActiveSafety, 0.1, 0.9),
        (15.0, Scheme::Assistive, 1.0, -0.9),
        (30.0, Scheme::ActiveSafety, 0.1, -0.9),
        (45.0, Scheme::Assistive, 1.0, 0.9),
    ];
    for (t0, scheme, k, ratio) in expect {
        let t = t0 + 7.0; // the hold phase of Eq. 2.24 inside the segment
        assert_eq!(s.scheme_at(t), scheme, "scheme at {t}");
        let z = s
            .driver
            .impedance
            .iter()
            .rev()
            .find(|z| z.at_s <= t)
            .unwrap();
        assert_eq!(z.stiffness_nm_per_rad, k, "Z̄_H at {t}");
        let h = s.driver.intent.at(t).angle_rad;
        assert!((h - 1.0).abs() < 1e-12, "θ_H holds W = 1 at {t}: {h}");
        assert!((s.automation.intent.at(t).angle_rad - ratio * h).abs() < 1e-12);
    }
    let cfg = s.rig_config("four-modes").unwrap();
    assert_eq!(
        cfg.driver.stiffness_sigma_nm_per_rad, 0.0,
        "no uncertainty in Fig. 2.9"
    );
}

#[test]
fn a_bad_scenario_names_the_file_and_the_key() {
    let text = r#"
name = "bad"
description = "x"
preset = "seed-ch2-assistive"
duration_s = -1.0
seed = 1
clock = "lock-step"
[driver]
intent = { kind = "constant", angle_rad = 0.1 }
impedance = [ { at_s = 2.0, damping_nms_per_rad = 0.1, stiffness_nm_per_rad = 0.1 }, { at_s = 1.0, damping_nms_per_rad = 0.1, stiffness_nm_per_rad = -0.1 } ]
[automation]
intent = { kind = "constant", angle_rad = 0.1 }
"#;
    let err = Scenario::from_toml_str(text, "bad.toml").unwrap_err();
    let keys: Vec<_> = err.issues().iter().map(|i| i.key.clone()).collect();
    assert!(err.to_string().contains("bad.toml"));
    assert_eq!(
        keys,
        [
            "duration_s",
            "driver.impedance[1].at_s",
            "driver.impedance[1].stiffness_nm_per_rad"
        ]
    );
    let bad_override = text
        .replace("duration_s = -1.0", "duration_s = 1.0")
        .replace("{ at_s = 2.0", "{ at_s = 0.5")
        .replace("stiffness_nm_per_rad = -0.1", "stiffness_nm_per_rad = 0.1")
        .replace(
            "clock = \"lock-step\"",
            "clock = \"lock-step\"\n[config]\nmechanics.belt_ratio = 0.0",
        );
    let msg = Scenario::from_toml_str(&bad_override, "o.toml")
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("o.toml") && msg.contains("mechanics.belt_ratio"),
        "{msg}"
    );
}

#[test]
fn sequence_profiles_evaluate_each_segment_on_its_own_clock() {
    let p: IntentProfile = toml::from_str::<toml::Table>(
        "p = { kind = \"sequence\", segments = [ { start_s = 1.0, profile = { kind = \"step\", at_s = 1.0, before_rad = 0.0, after_rad = 2.0 } } ] }",
    )
    .unwrap()["p"]
        .clone()
        .try_into()
        .unwrap();
    assert_eq!(p.at(0.5).angle_rad, 0.0, "before the first segment");
    assert_eq!(p.at(1.5).angle_rad, 0.0, "segment clock 0.5 < step at 1.0");
    assert_eq!(p.at(2.5).angle_rad, 2.0);
    assert_eq!(p.scaled(-1.0).at(2.5).angle_rad, -2.0);
}
