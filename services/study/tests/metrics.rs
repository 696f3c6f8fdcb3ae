//! The five metrics of seed §3.2.5 on hand-built tracks with known answers: a straight pass
//! along the centreline through an obstacle is a hit without a crossing; a trapezoidal
//! swerve of known shape gives its A, B, RMS, approach distance and peak; a swerve that
//! grazes the obstacle is a hit; a track cut short gives no metrics for the obstacles it
//! did not pass; a damaged track is refused naming the sample and the field.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::RigConfig;
use rig_study::{MetricsError, MetricsGeometry, TrackSample, obstacle_metrics};
use rig_world::{Course, Pose, RunPlan};

fn setup() -> (RigConfig, Course, RunPlan) {
    let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
    let course = Course::generate(&cfg.course, 1).unwrap();
    let plan = RunPlan::new(&course, &cfg.protocol, 1).unwrap();
    (cfg, course, plan)
}

/// A track at 13 m/s sampled at 1 kHz (1.3 cm), lateral offset `lat(s)` from the centreline.
fn track(course: &Course, to_m: f64, lat: impl Fn(f64) -> f64) -> Vec<TrackSample> {
    let ds = 0.013;
    let n = (to_m / ds) as usize;
    (0..=n)
        .map(|k| {
            let s = k as f64 * ds;
            let d = lat(s);
            let p = course.offset_point(s, d);
            TrackSample {
                t_s: k as f64 * 1e-3,
                pose: Pose {
                    x: p.x,
                    y: p.y,
                    heading: course.pose_at(s).heading,
                },
                station_m: s,
                lateral_m: d,
                differential_torque_nm: 0.1 * d,
                grip_force_n: 5.0,
            }
        })
        .collect()
}

/// A trapezoid of height `h` centred on `o`: 0 until o−20, up to h at o−10, held to o+10,
/// down to 0 at o+20.
fn trapezoid(o: f64, h: f64) -> impl Fn(f64) -> f64 {
    move |s| {
        let u = (s - o).abs();
        if u >= 20.0 {
            0.0
        } else if u <= 10.0 {
            h
        } else {
            h * (20.0 - u) / 10.0
        }
    }
}

#[test]
fn a_straight_pass_through_an_obstacle_is_a_hit_without_a_crossing() {
    let (cfg, course, plan) = setup();
    let g = MetricsGeometry::from_config(&cfg);
    let t = track(&course, course.length_m(), |_| 0.0);
    let m = obstacle_metrics(&course, &plan, &g, &t).unwrap();
    assert_eq!(m.len(), course.obstacles().len());
    for o in &m {
        assert!(o.hit, "obstacle {}: not a hit", o.index);
        assert!(o.min_clearance_m < 1e-9);
        assert_eq!(o.a_station_m, None);
        assert_eq!(o.rms_lateral_m, None);
        assert_eq!(o.safe_approach_m, None);
        assert_eq!(o.peak_excursion_m, 0.0);
        assert!(
            o.samples > 3000,
            "the ±25 m window at 1.3 cm: {}",
            o.samples
        );
    }
}

#[test]
fn a_known_swerve_gives_its_a_b_rms_approach_and_peak() {
    let (cfg, course, plan) = setup();
    let g = MetricsGeometry::from_config(&cfg);
    for (h, side) in [(3.0, 1.0), (3.5, -1.0)] {
        let stations: Vec<f64> = course.obstacles().iter().map(|o| o.station_m).collect();
        let t = track(&course, course.length_m(), |s| {
            stations
                .iter()
                .map(|o| side * trapezoid(*o, h)(s))
                .sum::<f64>()
        });
        let m = obstacle_metrics(&course, &plan, &g, &t).unwrap();
        assert_eq!(m.len(), stations.len());
        // A and B where |lateral| = 1 m on the ramps: 20 − 10/h from the centre.
        let reach = 20.0 - 10.0 / h;
        // Mean square from A to B: two ramps from 1 to h of length L, the top of 20 m.
        let l = 10.0 * (h - 1.0) / h;
        let ramp = l * (h * h * h - 1.0) / (3.0 * (h - 1.0));
        let rms = ((2.0 * ramp + 20.0 * h * h) / (2.0 * l + 20.0)).sqrt();
        for (o, s) in m.iter().zip(&stations) {
            assert!(!o.hit, "obstacle {}: a {h} m swerve hit", o.index);
            let a = o.a_station_m.unwrap();
            let b = o.b_station_m.unwrap();
            assert!((a - (s - reach)).abs() < 0.02, "A {a} vs {}", s - reach);
            assert!((b - (s + reach)).abs() < 0.02, "B {b} vs {}", s + reach);
            assert!((o.approach_m.unwrap() - reach).abs() < 0.02);
            let safe = o.safe_approach_m.unwrap();
            assert!((safe - (reach - 15.0)).abs() < 0.02, "safe {safe}");
            let got = o.rms_lateral_m.unwrap();
            assert!((got - rms).abs() < 2e-3, "RMS {got} vs {rms}");
            assert!((o.peak_excursion_m - h).abs() < 1e-12);
            assert_eq!(o.peak_lateral_m.signum(), side);
            assert!((o.peak_differential_torque_nm - 0.1 * h).abs() < 1e-12);
            // The footprint's nearest edge: h − width/2 from the centre, less on a turn,
            // where the straight footprint's ends (half its length plus its offset from the
            // centre of gravity) reach towards the inside by up to reach² / (2 (R_min − h)).
            let edge = h - 0.5 * cfg.pursuit.footprint_width_m;
            let ends = 0.5 * cfg.pursuit.footprint_length_m + g.footprint_offset_m.abs();
            let bend = ends * ends / (2.0 * (cfg.course.turn_radius_min_m - h));
            assert!(
                o.min_clearance_m <= edge + 1e-6 && o.min_clearance_m >= edge - bend - 1e-3,
                "clearance {} vs {edge} − [0, {bend}]",
                o.min_clearance_m
            );
        }
    }
}

#[test]
fn a_swerve_that_grazes_the_obstacle_is_a_hit_with_no_rms() {
    let (cfg, course, plan) = setup();
    let g = MetricsGeometry::from_config(&cfg);
    // 1.5 m: the footprint's edge (1.08 m half-width) 0.42 m from the centre, inside the
    // 1 m radius.
    let stations: Vec<f64> = course.obstacles().iter().map(|o| o.station_m).collect();
    let t = track(&course, course.length_m(), |s| {
        stations.iter().map(|o| trapezoid(*o, 1.5)(s)).sum::<f64>()
    });
    for o in obstacle_metrics(&course, &plan, &g, &t).unwrap() {
        assert!(o.hit);
        assert!(o.a_station_m.is_some(), "it crossed 1 m");
        assert_eq!(o.rms_lateral_m, None, "RMS of avoided obstacles only");
    }
}

#[test]
fn a_track_cut_short_reports_only_the_obstacles_it_passed() {
    let (cfg, course, plan) = setup();
    let g = MetricsGeometry::from_config(&cfg);
    let third = course.obstacles()[2].station_m;
    let t = track(&course, third + 10.0, |_| 0.0);
    let m = obstacle_metrics(&course, &plan, &g, &t).unwrap();
    assert_eq!(m.len(), 2, "the third's window ends 25 m after it");
    assert!(
        obstacle_metrics(&course, &plan, &g, &[])
            .unwrap()
            .is_empty()
    );
}

#[test]
fn a_damaged_track_is_refused_naming_the_sample_and_the_field() {
    let (cfg, course, plan) = setup();
    let g = MetricsGeometry::from_config(&cfg);
    let mut t = track(&course, 100.0, |_| 0.0);
    t[7].lateral_m = f64::NAN;
    let e = obstacle_metrics(&course, &plan, &g, &t).unwrap_err();
    assert_eq!(
        e,
        MetricsError::NotFinite {
            index: 7,
            field: "lateral_m"
        }
    );
    assert!(e.to_string().contains("sample 7") && e.to_string().contains("lateral_m"));
    let other = RunPlan::new(&Course::generate(&cfg.course, 2).unwrap(), &cfg.protocol, 1).unwrap();
    let mut short = other.clone();
    short.obstacles.truncate(3);
    let e = obstacle_metrics(&course, &short, &g, &t).unwrap_err();
    assert!(matches!(e, MetricsError::Plan { plan: 3, .. }), "{e}");
}
