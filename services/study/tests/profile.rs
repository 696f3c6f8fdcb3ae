//! Obstacle-frame profiles on hand-built tracks with known answers: a track whose lateral
//! offset, τ_T and grip force are linear in station resamples exactly (linear interpolation
//! is exact on a line) at the offsets k · step of the window, for every obstacle the track
//! passes; a track cut short gives the profiles of the obstacles it passed; a track starting
//! inside a window leaves out the offsets before its first sample; a NaN grip force is
//! refused naming the sample.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::RigConfig;
use rig_study::{
    MetricsError, PROFILE_CSV_HEADER, ProfileWindow, TrackSample, obstacle_profiles,
    profile::resample, profile_csv_rows,
};
use rig_world::{Course, Pose, RunPlan};

fn setup() -> (RigConfig, Course, RunPlan) {
    let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
    let course = Course::generate(&cfg.course, 1).unwrap();
    let plan = RunPlan::new(&course, &cfg.protocol, 1).unwrap();
    (cfg, course, plan)
}

/// Samples every 1.3 cm from `from_m` to `to_m`: lateral 0.01 s, τ_T 2 − 0.001 s, grip
/// 10 + 0.05 s (s the station).
fn line_track(from_m: f64, to_m: f64) -> Vec<TrackSample> {
    let ds = 0.013;
    let n = ((to_m - from_m) / ds) as usize;
    (0..=n)
        .map(|k| {
            let s = from_m + k as f64 * ds;
            TrackSample {
                t_s: k as f64 * 1e-3,
                pose: Pose {
                    x: s,
                    y: 0.0,
                    heading: 0.0,
                },
                station_m: s,
                lateral_m: 0.01 * s,
                differential_torque_nm: 2.0 - 0.001 * s,
                grip_force_n: 10.0 + 0.05 * s,
            }
        })
        .collect()
}

#[test]
fn the_offsets_are_whole_steps_across_the_window() {
    let w = ProfileWindow {
        before_m: 25.0,
        after_m: 25.0,
        step_m: 0.5,
    };
    let o = w.offsets();
    assert_eq!(o.len(), 101);
    assert_eq!((o[0], o[50], o[100]), (-25.0, 0.0, 25.0));
    let w = ProfileWindow {
        before_m: 1.0,
        after_m: 0.7,
        step_m: 0.3,
    };
    let o = w.offsets();
    assert_eq!(o.len(), 6, "{o:?}");
    assert!((o[0] + 0.9).abs() < 1e-12 && (o[5] - 0.6).abs() < 1e-12);
    assert!(ProfileWindow { step_m: 0.0, ..w }.offsets().is_empty());
}

#[test]
fn a_linear_track_resamples_exactly_at_every_obstacle() {
    let (cfg, course, plan) = setup();
    let w = ProfileWindow::from_config(&cfg);
    assert_eq!(w.step_m, 0.5, "the shipped step");
    let t = line_track(0.0, course.length_m());
    let p = obstacle_profiles(&course, &plan, &w, &t).unwrap();
    assert_eq!(p.len(), course.obstacles().len());
    for (q, (o, planned)) in p.iter().zip(course.obstacles().iter().zip(&plan.obstacles)) {
        assert_eq!(q.index, planned.index);
        assert_eq!(q.station_m, o.station_m);
        assert_eq!((q.cooperative, q.grip), (planned.cooperative, planned.grip));
        assert_eq!(q.points.len(), 101, "obstacle {}", q.index);
        for (k, pt) in q.points.iter().enumerate() {
            let off = -25.0 + 0.5 * k as f64;
            assert_eq!(pt.offset_m, off);
            let s = o.station_m + off;
            assert!((pt.lateral_m - 0.01 * s).abs() < 1e-9, "{pt:?} at {s}");
            assert!((pt.differential_torque_nm - (2.0 - 0.001 * s)).abs() < 1e-9);
            assert!((pt.grip_force_n - (10.0 + 0.05 * s)).abs() < 1e-9);
        }
    }
    // The CSV: one row per point, the plan's cells.
    let rows = profile_csv_rows("r0000-x-assistive-0", "x", "assistive", &p[0]);
    assert_eq!(rows.lines().count(), 101);
    let first: Vec<&str> = rows.lines().next().unwrap().split(',').collect();
    assert_eq!(first.len(), PROFILE_CSV_HEADER.split(',').count());
    assert_eq!(first[7], "-25");
    // The plan's side of the participant, which the figures mirror by.
    let side = match plan.obstacles[0].human_side {
        rig_config::Side::Left => "left",
        rig_config::Side::Right => "right",
    };
    assert_eq!(
        (first[5], first[6]),
        (grip_name(plan.obstacles[0].grip), side)
    );
}

fn grip_name(g: rig_config::GripRequest) -> &'static str {
    match g {
        rig_config::GripRequest::High => "high",
        rig_config::GripRequest::Low => "low",
    }
}

#[test]
fn a_cut_track_profiles_the_obstacles_it_passed() {
    let (cfg, course, plan) = setup();
    let w = ProfileWindow::from_config(&cfg);
    let third = course.obstacles()[2].station_m;
    let t = line_track(0.0, third + 26.0);
    let p = obstacle_profiles(&course, &plan, &w, &t).unwrap();
    assert_eq!(p.len(), 3);
}

#[test]
fn offsets_before_the_first_sample_are_left_out() {
    // Centre at 10 m, samples from 0 m: the offsets −25 .. −10.5 are not bracketed.
    let t = line_track(0.0, 40.0);
    let w = ProfileWindow {
        before_m: 25.0,
        after_m: 25.0,
        step_m: 0.5,
    };
    let p = resample(&t, 10.0, &w.offsets());
    assert_eq!(p.first().map(|q| q.offset_m), Some(-10.0));
    // To 30 m after the centre (40 m): −10 .. 25 all bracketed.
    assert_eq!(p.len(), 71);
    // Two samples, the midpoint.
    let two = [t[0], t[1]];
    let m = resample(&two, 0.0065, &[0.0]);
    assert_eq!(m.len(), 1);
    assert!((m[0].grip_force_n - (10.0 + 0.05 * 0.0065)).abs() < 1e-12);
}

#[test]
fn a_non_finite_grip_force_is_refused() {
    let (cfg, course, plan) = setup();
    let mut t = line_track(0.0, 100.0);
    t[4].grip_force_n = f64::NAN;
    let e = obstacle_profiles(&course, &plan, &ProfileWindow::from_config(&cfg), &t).unwrap_err();
    assert_eq!(
        e,
        MetricsError::NotFinite {
            index: 4,
            field: "grip_force_n"
        }
    );
}
