//! Loading, presets and validation errors of the rig's configuration.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::{BusSection, ConfigError, RigConfig, presets};
use std::io::Write;

#[test]
fn every_shipped_preset_loads_and_validates() {
    for name in presets::names() {
        let cfg = RigConfig::preset(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(cfg.rig.name, name, "preset {name} names itself");
        // Round trip through TOML gives the same configuration.
        let text = cfg.to_toml_string().unwrap();
        let back = RigConfig::from_toml_str(&text, "roundtrip").unwrap();
        assert_eq!(back, cfg, "{name} survives a TOML round trip");
    }
}

#[test]
fn presets_carry_the_seed_tables() {
    let a = RigConfig::preset("seed-ch2-assistive").unwrap();
    let s = RigConfig::preset("seed-ch2-active-safety").unwrap();
    // Table 2.1: shared values.
    for c in [&a, &s] {
        assert_eq!(c.mechanics.torque_sensor_stiffness_nm_per_rad, 1000.0);
        assert_eq!(c.mechanics.wheel_inertia_kg_m2, 1e-2);
        assert_eq!(c.mechanics.column_inertia_kg_m2, 1e-2);
        assert_eq!(c.mechanics.motor_inertia_kg_m2, 1e-3);
        assert_eq!(c.driver.arm_inertia_kg_m2, 1e-3);
        assert_eq!(c.mechanics.belt_ratio, 1.0);
        assert_eq!(c.automation.alpha_stiffness_per_s, -1.0);
        assert_eq!(c.nmpc.horizon_steps, 10);
        assert_eq!(c.nmpc.sample_time_s, 1e-2);
        assert_eq!(c.nmpc.max_iterations, 12);
        assert_eq!(c.nmpc.kkt_tolerance, 5e-2);
    }
    // Table 2.1: mode-dependent values.
    assert_eq!(a.automation.beta_stiffness, 0.1);
    assert_eq!(s.automation.beta_stiffness, 1.0);
    assert_eq!(
        (
            a.driver.mean_damping_nms_per_rad,
            a.driver.mean_stiffness_nm_per_rad
        ),
        (0.5, 1.0)
    );
    assert_eq!(
        (
            s.driver.mean_damping_nms_per_rad,
            s.driver.mean_stiffness_nm_per_rad
        ),
        (0.1, 0.1)
    );
    // Table 4.1.
    let h = RigConfig::preset("seed-ch4-assistive").unwrap();
    let l = RigConfig::preset("seed-ch4-active-safety").unwrap();
    assert_eq!(h.driver.mean_stiffness_nm_per_rad, 3.0);
    assert_eq!(l.driver.mean_stiffness_nm_per_rad, 0.5);
    assert_eq!(l.driver.mean_damping_nms_per_rad, 0.2);
    assert_eq!(h.nmpc.sample_time_s, 0.002);
    assert_eq!(h.nmpc.control_horizon_steps, 2);
    assert_eq!(h.vehicle.speed_m_per_s, 20.0);
    assert_eq!(h.vehicle.mass_kg, 1385.0);
    // Table 3.1: the real rig's belt and bus.
    let hw = RigConfig::preset("rig-hardware").unwrap();
    assert_eq!(hw.mechanics.belt_ratio, 4.8);
    assert_eq!(
        hw.bus,
        BusSection::Socketcan {
            interface: "can0".into()
        }
    );
    // §3.2.3's five grip levels.
    assert_eq!(a.grip.levels.len(), 5);
    assert_eq!(a.grip.levels[4].damping_nms_per_rad, 1.0);
}

#[test]
fn out_of_range_value_names_file_key_value_and_range() {
    let text =
        "preset = \"seed-ch2-assistive\"\n[mechanics]\ntorque_sensor_stiffness_nm_per_rad = -5.0\n";
    let err = RigConfig::from_toml_str(text, "my-rig.toml").unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, ConfigError::Invalid { .. }), "{msg}");
    assert!(msg.contains("my-rig.toml"), "{msg}");
    assert!(
        msg.contains("mechanics.torque_sensor_stiffness_nm_per_rad"),
        "{msg}"
    );
    assert!(msg.contains("-5"), "{msg}");
    assert!(msg.contains("in [1, 100000] (Table 2.1"), "{msg}");
    assert_eq!(err.issues().len(), 1);
}

#[test]
fn every_invalid_value_is_reported_not_only_the_first() {
    let text = "preset = \"seed-ch2-assistive\"\n[motor]\nresistance_ohm = 0.0\n[automation]\nalpha_damping_per_s = 1.0\n[rig]\ndomain = \"Has Spaces\"\n";
    let err = RigConfig::from_toml_str(text, "x.toml").unwrap_err();
    let keys: Vec<_> = err.issues().iter().map(|i| i.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "rig.domain",
            "motor.resistance_ohm",
            "automation.alpha_damping_per_s"
        ]
    );
}

#[test]
fn mistyped_value_names_file_and_key() {
    let text = "preset = \"seed-ch2-assistive\"\n[mechanics]\nbelt_ratio = \"four\"\n";
    let msg = RigConfig::from_toml_str(text, "typo.toml")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("typo.toml"), "{msg}");
    assert!(msg.contains("belt_ratio"), "{msg}");
}

#[test]
fn unknown_key_is_rejected_with_its_name() {
    let text = "preset = \"seed-ch2-assistive\"\n[mechanics]\nbelt_ration = 2.0\n";
    let msg = RigConfig::from_toml_str(text, "typo.toml")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("belt_ration"), "{msg}");
}

#[test]
fn unknown_preset_lists_the_known_ones() {
    let msg = RigConfig::from_toml_str("preset = \"nope\"", "p.toml")
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("\"nope\"") && msg.contains("seed-ch2-assistive"),
        "{msg}"
    );
}

#[test]
fn missing_section_without_preset_is_an_error_naming_it() {
    let msg = RigConfig::from_toml_str("[rig]\nname = \"x\"\ndomain = \"x\"\n", "bare.toml")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("bare.toml") && msg.contains("bus"), "{msg}");
}

#[test]
fn switching_the_bus_backend_does_not_inherit_the_other_backends_keys() {
    let text = "preset = \"seed-ch2-assistive\"\n[bus]\nbackend = \"socketcand\"\nhost = \"127.0.0.1\"\nport = 29536\nbus = \"can0\"\n";
    let cfg = RigConfig::from_toml_str(text, "remote.toml").unwrap();
    assert!(matches!(
        cfg.bus,
        BusSection::Socketcand { port: 29536, .. }
    ));
}

#[test]
fn load_reads_a_file_and_names_it_in_errors() {
    let dir = std::env::temp_dir().join(format!("rig-config-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("rig.toml");
    let mut f = std::fs::File::create(&path).unwrap();
    writeln!(
        f,
        "preset = \"rig-hardware\"\n[nodes]\nmotor_watchdog_cycles = 0"
    )
    .unwrap();
    drop(f);
    let msg = RigConfig::load(&path).unwrap_err().to_string();
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    assert!(msg.contains("nodes.motor_watchdog_cycles = 0"), "{msg}");
    let missing = RigConfig::load(&dir.join("absent.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        missing.contains("absent.toml") && missing.contains("cannot read"),
        "{missing}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn grip_levels_must_ascend_and_end_at_one() {
    let text = "preset = \"seed-ch2-assistive\"\n[grip]\ncalibration_min_n = 5.0\ncalibration_max_n = 60.0\nlevels = [ { name = \"a\", upper = 0.5, damping_nms_per_rad = 0.1, stiffness_nm_per_rad = 0.1 }, { name = \"b\", upper = 0.4, damping_nms_per_rad = 0.1, stiffness_nm_per_rad = 0.1 } ]\n";
    let err = RigConfig::from_toml_str(text, "g.toml").unwrap_err();
    let keys: Vec<_> = err.issues().iter().map(|i| i.key.as_str()).collect();
    assert!(keys.contains(&"grip.levels[1].upper"), "{keys:?}");
    assert!(keys.contains(&"grip.levels"), "{keys:?}");
}

proptest::proptest! {
    /// The loader never panics, whatever text it is given.
    #[test]
    fn loader_never_panics_on_arbitrary_text(s in "\\PC{0,200}") {
        let _ = RigConfig::from_toml_str(&s, "fuzz.toml");
    }

    /// Any non-finite or negative stiffness is rejected, never accepted.
    #[test]
    fn negative_stiffness_always_rejected(k in -1e6f64..0.0) {
        let text = format!("preset = \"seed-ch2-assistive\"\n[driver]\nmean_stiffness_nm_per_rad = {k:?}\n");
        let err = RigConfig::from_toml_str(&text, "p.toml").unwrap_err();
        proptest::prop_assert_eq!(err.issues().len(), 1);
    }
}

#[test]
#[ignore = "prints sample error messages: cargo test -p rig-config -- --ignored --nocapture"]
fn show_error_messages() {
    for text in [
        "preset = \"seed-ch2-assistive\"\n[mechanics]\nbelt_ratio = \"four\"\n",
        "preset = \"seed-ch2-assistive\"\n[mechanics]\nbelt_ration = 2.0\n",
        "preset = \"seed-ch2-assistive\"\n[motor]\nresistance_ohm = 0.0\n",
    ] {
        println!(
            "{}\n",
            RigConfig::from_toml_str(text, "example.toml").unwrap_err()
        );
    }
}

#[test]
fn the_topic_deadline_must_lie_between_the_modulator_period_and_the_hang_bound() {
    let with = |extra: &str| {
        RigConfig::from_toml_str(
            &format!("preset = \"seed-ch2-assistive\"\n{extra}"),
            "deadline.toml",
        )
    };
    // Not below the hang bound: a silent topic is a fault before its service is hung.
    let err = with("[host.supervisor]\ntopic_deadline_s = 2.0\n").unwrap_err();
    let msg = err.to_string();
    assert_eq!(err.issues().len(), 1, "{msg}");
    assert_eq!(
        err.issues()[0].key,
        "host.supervisor.topic_deadline_s",
        "{msg}"
    );
    assert!(msg.contains("heartbeat_silent_after_s = 2"), "{msg}");
    // Not above two modulator periods: its topic is published once a period.
    let err =
        with("[host.supervisor]\ntopic_deadline_s = 0.1\n[host.modulator]\nperiod_s = 0.05\n")
            .unwrap_err();
    let msg = err.to_string();
    assert_eq!(err.issues().len(), 1, "{msg}");
    assert_eq!(
        err.issues()[0].key,
        "host.supervisor.topic_deadline_s",
        "{msg}"
    );
    assert!(msg.contains("host.modulator.period_s"), "{msg}");
    // In between: accepted.
    let cfg = with("[host.supervisor]\ntopic_deadline_s = 0.1\n").unwrap();
    assert_eq!(cfg.host.supervisor.topic_deadline_s, 0.1);
}

#[test]
fn safety_thresholds_no_run_could_cross_are_refused_naming_the_bound() {
    let text = "preset = \"seed-ch2-assistive\"\n[host.safety]\nsensor_torque_limit_nm = 500.0\ncurrent_limit_a = 100.0\ne2e_max_errors_per_window = 1000000\n";
    let err = RigConfig::from_toml_str(text, "blind.toml").unwrap_err();
    let msg = err.to_string();
    let keys: Vec<_> = err.issues().iter().map(|i| i.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "host.safety.sensor_torque_limit_nm",
            "host.safety.current_limit_a",
            "host.safety.e2e_max_errors_per_window"
        ],
        "{msg}"
    );
    assert!(msg.contains("sensors.torque_range_nm = 50"), "{msg}");
    assert!(msg.contains("motor.current_limit_a = 100"), "{msg}");
    assert!(msg.contains("100 frames"), "{msg}");
    // Just below each bound: accepted.
    let ok = "preset = \"seed-ch2-assistive\"\n[host.safety]\nsensor_torque_limit_nm = 49.9\ncurrent_limit_a = 99.9\ne2e_max_errors_per_window = 99\n";
    RigConfig::from_toml_str(ok, "ok.toml").unwrap();
}

#[test]
fn a_command_current_limit_at_or_above_the_safety_limit_is_refused() {
    // The law's saturated current must stay below the over-current fault's threshold.
    for (cmd, safety) in [("90.0", "90.0"), ("95.0", "90.0"), ("13.0", "12.0")] {
        let text = format!(
            "preset = \"seed-ch2-assistive\"\n[host.plant]\ncommand_current_limit_a = {cmd}\n[host.safety]\ncurrent_limit_a = {safety}\n"
        );
        let err = RigConfig::from_toml_str(&text, "sat.toml").unwrap_err();
        let msg = err.to_string();
        let keys: Vec<_> = err.issues().iter().map(|i| i.key.as_str()).collect();
        assert!(keys.contains(&"host.safety.current_limit_a"), "{msg}");
        assert!(msg.contains("host.plant.command_current_limit_a"), "{msg}");
    }
    // The highest impedance must not be saturated inside the working range either: a limit
    // whose torque is below K_max·0.5 + B_max·1 = 3.5 N·m (n k_I = 0.04 N·m/A) is refused.
    let text = "preset = \"seed-ch2-assistive\"\n[host.plant]\ncommand_current_limit_a = 80.0\n";
    let err = RigConfig::from_toml_str(text, "low.toml").unwrap_err();
    let keys: Vec<_> = err.issues().iter().map(|i| i.key.as_str()).collect();
    assert_eq!(keys, ["automation.max_stiffness_nm_per_rad"], "{err}");
    // Below the safety limit and above the working range's need: accepted.
    let ok = "preset = \"seed-ch2-assistive\"\n[host.plant]\ncommand_current_limit_a = 89.0\n";
    RigConfig::from_toml_str(ok, "ok.toml").unwrap();
}

#[test]
fn the_adaptive_scheme_needs_one_set_of_weights_per_grip_level() {
    let c = RigConfig::preset("seed-ch2-assistive").unwrap();
    assert_eq!(c.nmpc.schemes.adaptive.levels.len(), c.grip.levels.len());
    // Four sets for five grip levels.
    let text = "preset = \"seed-ch2-assistive\"\n[nmpc.schemes.adaptive]\ntransition_time_constant_s = 0.2\nlevels = [\n{ track_driver = 0.01, track_automation = 0.99, differential_torque = 0.1 },\n{ track_driver = 0.25, track_automation = 0.75, differential_torque = 0.1 },\n{ track_driver = 0.5, track_automation = 0.5, differential_torque = 0.1 },\n{ track_driver = 0.99, track_automation = 0.01, differential_torque = 0.1 },\n]\n";
    let e = RigConfig::from_toml_str(text, "a.toml").unwrap_err();
    assert!(
        e.issues()
            .iter()
            .any(|i| i.key == "nmpc.schemes.adaptive.levels"
                && i.allowed.contains("grip.levels has 5")),
        "{e}"
    );
    // A transition faster than a millisecond is a step.
    let text = "preset = \"seed-ch2-assistive\"\n[nmpc.schemes.adaptive]\ntransition_time_constant_s = 0.0\n";
    let e = RigConfig::from_toml_str(text, "b.toml").unwrap_err();
    assert!(
        e.issues()
            .iter()
            .any(|i| i.key == "nmpc.schemes.adaptive.transition_time_constant_s"),
        "{e}"
    );
}

#[test]
fn a_plant_period_other_than_the_nodes_fast_cycle_is_refused_naming_both() {
    // Either side changed alone: the lock-step step and the plant's loop would disagree.
    for (text, value) in [
        ("[host.plant]\nperiod_s = 0.002\n", "0.002"),
        ("[nodes]\nfast_cycle_s = 0.0005\n", "0.001"),
    ] {
        let text = format!("preset = \"seed-ch2-assistive\"\n{text}");
        let err = RigConfig::from_toml_str(&text, "tie.toml").unwrap_err();
        let keys: Vec<_> = err.issues().iter().map(|i| i.key.clone()).collect();
        assert_eq!(keys, ["host.plant.period_s"], "{err}");
        let msg = err.to_string();
        assert!(
            msg.contains(value) && msg.contains("nodes.fast_cycle_s"),
            "{msg}"
        );
    }
    // Both changed together (a 2 kHz rig): accepted.
    let both = "preset = \"seed-ch2-assistive\"\n[host.plant]\nperiod_s = 0.0005\n[nodes]\nfast_cycle_s = 0.0005\n";
    RigConfig::from_toml_str(both, "fast.toml").unwrap();
}

#[test]
fn presets_carry_chapter_3s_course_pursuit_and_protocol() {
    for name in presets::names() {
        let c = RigConfig::preset(name).unwrap();
        // §3.2.2 and §3.2.4.
        assert_eq!(c.course.length_m, 850.0);
        assert_eq!((c.course.left_turns, c.course.right_turns), (5, 5));
        assert_eq!(c.course.road_width_m, 8.0);
        assert_eq!(c.course.shoulder_width_m, 6.0);
        assert_eq!(c.course.obstacle_count, 10);
        assert_eq!(c.course.obstacle_diameter_m, 2.0);
        assert_eq!(
            (
                c.course.obstacle_spacing_min_m,
                c.course.obstacle_spacing_max_m
            ),
            (40.0, 50.0)
        );
        assert_eq!(c.course.visibility_m, 40.0);
        // Table 3.2: 8 cells, 10 obstacles, the automation left at 5.
        assert_eq!(c.protocol.cells.len(), 8);
        assert_eq!(c.protocol.total(), 10);
        let left = c
            .protocol
            .cells
            .iter()
            .filter(|k| k.automation_side() == rig_config::Side::Left)
            .map(|k| k.count)
            .sum::<u64>();
        assert_eq!(left, 5, "{name}");
    }
}

#[test]
fn world_rules_between_keys_name_the_key_and_why() {
    for (text, key, why) in [
        (
            "[pursuit]\navoid_offset_m = 2.0\n",
            "pursuit.avoid_offset_m",
            "course.obstacle_diameter_m",
        ),
        (
            "[pursuit]\navoid_start_before_m = 30.0\n",
            "pursuit.avoid_start_before_m",
            "course.obstacle_spacing_min_m",
        ),
        // The arc's own shape, the rules rig-world's path builder applies (one definition,
        // rig_config::ArcShape): more than a semicircle, not clear over the footprint's
        // length, shorter than the footprint passing the obstacle.
        (
            "[pursuit]\navoid_start_before_m = 4.0\navoid_end_after_m = 4.0\navoid_offset_m = 4.5\n",
            "pursuit.avoid_offset_m",
            "semicircle",
        ),
        (
            "[pursuit]\navoid_start_before_m = 4.0\navoid_end_after_m = 4.0\navoid_offset_m = 2.6\n",
            "pursuit.avoid_offset_m",
            "while the footprint passes it",
        ),
        (
            "[pursuit]\navoid_start_before_m = 3.2\navoid_end_after_m = 3.2\n",
            "pursuit.avoid_start_before_m",
            "span the footprint",
        ),
        (
            "[course]\nend_free_m = 10.0\n",
            "pursuit.avoid_end_after_m",
            "course.end_free_m = 10",
        ),
        (
            "[course]\nturn_radius_min_m = 9.0\n",
            "course.turn_radius_min_m",
            "half-width",
        ),
        (
            "[course]\nobstacle_spacing_min_m = 55.0\n",
            "course.obstacle_spacing_min_m",
            "obstacle_spacing_max_m",
        ),
        (
            "[course]\nlength_m = 500.0\n",
            "course.length_m",
            "obstacles",
        ),
    ] {
        let full = format!("preset = \"seed-ch2-assistive\"\n{text}");
        let e = RigConfig::from_toml_str(&full, "w.toml").unwrap_err();
        assert!(
            e.issues()
                .iter()
                .any(|i| i.key == key && i.allowed.contains(why)),
            "{text}: no issue on {key} saying {why:?}: {e}"
        );
    }
}
