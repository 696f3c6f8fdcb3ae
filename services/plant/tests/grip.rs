//! Grip normalisation (seed Eq. 3.3) and the five levels of §3.2.3.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

mod common;

use common::{MS, cfg, sample};
use rig_plant::{GripMap, PlantLoop};

fn map_0_10() -> GripMap {
    let mut g = cfg().grip;
    g.calibration_min_n = 0.0;
    g.calibration_max_n = 10.0;
    GripMap::from_config(&g).unwrap()
}

#[test]
fn normalisation_follows_eq_3_3_and_clamps_out_of_calibration_values() {
    let g = cfg().grip; // min 5 N, max 60 N
    let m = GripMap::from_config(&g).unwrap();
    assert_eq!(m.normalise(5.0), 0.0);
    assert_eq!(m.normalise(60.0), 1.0);
    assert!((m.normalise(32.5) - 0.5).abs() < 1e-15);
    assert!((m.normalise(16.0) - 0.2).abs() < 1e-15);
    // Below G_f,min and above G_f,max: clamped.
    assert_eq!(m.normalise(0.0), 0.0);
    assert_eq!(m.normalise(-50.0), 0.0);
    assert_eq!(m.normalise(100.0), 1.0);
    assert_eq!(m.normalise(f64::INFINITY), 1.0);
    assert_eq!(m.normalise(f64::NEG_INFINITY), 0.0);
    assert_eq!(m.normalise(f64::NAN), 0.0);
}

#[test]
fn levels_map_to_the_seeds_impedance_pairs() {
    let m = map_0_10();
    // (force, level, B̂_H, K̂_H) at the centre of each range, §3.2.3.
    for (f, level, b, k) in [
        (1.0, 0, 0.1, 0.02),
        (3.0, 1, 0.25, 0.04),
        (5.0, 2, 0.5, 0.06),
        (7.0, 3, 0.75, 0.08),
        (9.0, 4, 1.0, 0.1),
    ] {
        let e = m.estimate(f);
        assert_eq!(e.level, level, "force {f}");
        assert_eq!(e.damping_nms_per_rad, b);
        assert_eq!(e.stiffness_nm_per_rad, k);
    }
}

#[test]
fn an_exact_boundary_belongs_to_the_lower_level() {
    let m = map_0_10();
    // 2/10 == 0.2 exactly in f64 (correctly rounded), and so on.
    for (f, level) in [(0.0, 0), (2.0, 0), (4.0, 1), (6.0, 2), (8.0, 3), (10.0, 4)] {
        assert_eq!(
            m.estimate(f).level,
            level,
            "force {f} (G = {})",
            m.normalise(f)
        );
    }
    // Just above a boundary: the upper level.
    for (g, level) in [(0.2, 1), (0.4, 2), (0.6, 3), (0.8, 4)] {
        assert_eq!(m.level_of(f64::from_bits(f64::to_bits(g) + 1)), level);
    }
    // Out of calibration: the end levels.
    assert_eq!(m.estimate(-3.0).level, 0);
    assert_eq!(m.estimate(1e3).level, 4);
    assert_eq!(m.level_of(1.5), 4);
    assert_eq!(m.level_of(-0.5), 0);
}

#[test]
fn the_loop_reports_grip_level_and_z_hat_h_and_holds_it_while_grip_is_stale() {
    let mut lp = PlantLoop::new(&cfg()).unwrap();
    // Before any reading: the lowest level.
    let o = lp.step(0);
    assert_eq!(o.state.grip_level, 0);
    assert_eq!(o.state.grip_normalised, 0.0);
    assert_eq!(o.state.driver_damping_nms_per_rad, 0.1);
    // 60 N is the calibration maximum: high.
    lp.on_sensor_sample(&sample(0, MS, 0.0, 0.0, 60.0), MS)
        .unwrap();
    let o = lp.step(MS);
    assert_eq!(o.state.grip_level, 4);
    assert_eq!(o.state.grip_normalised, 1.0);
    assert_eq!(o.state.driver_damping_nms_per_rad, 1.0);
    assert_eq!(o.state.driver_stiffness_nm_per_rad, 0.1);
    // A stale grip channel: the estimate is held, even though the force reads 0.
    let mut s = sample(1, 2 * MS, 0.0, 0.0, 0.0);
    s.grip_stale = true;
    lp.on_sensor_sample(&s, 2 * MS).unwrap();
    assert_eq!(lp.step(2 * MS).state.grip_level, 4);
    // Fresh again at 18.75 N → G = 0.25: medium-low.
    lp.on_sensor_sample(&sample(2, 3 * MS, 0.0, 0.0, 18.75), 3 * MS)
        .unwrap();
    let o = lp.step(3 * MS);
    assert_eq!(o.state.grip_level, 1);
    assert!((o.state.grip_normalised - 0.25).abs() < 1e-12);
}
