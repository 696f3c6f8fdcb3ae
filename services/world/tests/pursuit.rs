//! The automation's higher level: pure pursuit keeps the kinematic vehicle on the
//! centreline at 13 m/s, its arcs clear every obstacle by the footprint's half-width plus the
//! margin in closed loop, and θ_A follows the plant's conventions.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::cfg;
use rig_config::Side;
use rig_world::{
    Course, CourseSpec, KinematicBicycle, Obstacle, PathError, Pose, PurePursuit, ReferencePath,
    RunPlan, Segment, SimOptions, Trace, simulate,
};
use std::f64::consts::PI;

/// The law's and the vehicle's step in these runs.
const DT_S: f64 = 0.01;
/// Lane keeping: the largest lateral deviation of the centre of gravity allowed (issue #15).
const LANE_TOLERANCE_M: f64 = 0.2;

fn run(path: &ReferencePath) -> Trace {
    let c = cfg();
    let pursuit = PurePursuit::from_config(&c.pursuit, &c.vehicle).unwrap();
    simulate(
        path,
        &pursuit,
        &c.vehicle,
        &c.pursuit,
        SimOptions {
            dt_s: DT_S,
            max_time_s: 2.0 * path.course().length_m() / c.vehicle.speed_m_per_s,
        },
    )
    .unwrap()
}

#[test]
fn pure_pursuit_keeps_the_lane_within_0_2_m_on_the_turns_at_13_m_per_s() {
    let c = cfg();
    assert_eq!(c.vehicle.speed_m_per_s, 13.0);
    let mut worst: f64 = 0.0;
    let mut on_turns = 0usize;
    for seed in 0..60 {
        let course = Course::generate(&c.course, seed).unwrap();
        let trace = run(&ReferencePath::centreline(&course));
        let last = trace.samples.last().unwrap();
        assert!(
            last.station_m >= course.length_m(),
            "seed {seed}: the run reaches the end"
        );
        for s in &trace.samples {
            let turning = course.curvature_at(s.station_m) != 0.0;
            on_turns += usize::from(turning);
            assert!(
                s.lateral_m.abs() <= LANE_TOLERANCE_M,
                "seed {seed}: {:.3} m off the centreline at station {:.1} (turn: {turning})",
                s.lateral_m,
                s.station_m
            );
            worst = worst.max(s.lateral_m.abs());
        }
    }
    assert!(on_turns > 10_000, "the runs spent time on the turns");
    eprintln!("largest lane-keeping deviation over 60 courses: {worst:.4} m");
}

#[test]
fn every_arc_clears_its_obstacle_by_half_width_plus_margin_in_closed_loop() {
    let c = cfg();
    let need_gap = c.pursuit.clearance_margin_m;
    let need_pass = c.pursuit.required_clearance_m(c.course.obstacle_diameter_m);
    let mut least_gap = f64::INFINITY;
    for seed in 0..60 {
        let course = Course::generate(&c.course, seed).unwrap();
        let plan = RunPlan::new(&course, &c.protocol, seed).unwrap();
        let sides = plan.automation_sides();
        let path = ReferencePath::around_obstacles(&course, &sides, &c.pursuit).unwrap();
        let trace = run(&path);
        for (i, gap) in trace.obstacle_gaps_m.iter().enumerate() {
            // Footprint edge to obstacle edge ≥ margin, i.e. the vehicle's centre passes the
            // obstacle's centre at ≥ radius + half-width + margin.
            assert!(
                *gap >= need_gap,
                "seed {seed}, obstacle {i}: the footprint came {gap:.3} m from the obstacle (needs {need_gap} m)"
            );
            least_gap = least_gap.min(*gap);
            assert!(
                trace.obstacle_passes_m[i] >= need_pass,
                "seed {seed}, obstacle {i}: passed at {:.3} m",
                trace.obstacle_passes_m[i]
            );
        }
        // On the chosen side: the lateral offset at the obstacle has the side's sign.
        for (o, side) in course.obstacles().iter().zip(&sides) {
            let at = trace
                .samples
                .iter()
                .min_by(|a, b| {
                    (a.station_m - o.station_m)
                        .abs()
                        .total_cmp(&(b.station_m - o.station_m).abs())
                })
                .unwrap();
            assert_eq!(
                at.lateral_m.signum(),
                side.sign(),
                "seed {seed}: side at {}",
                o.station_m
            );
        }
    }
    eprintln!("smallest footprint-to-obstacle gap over 60 runs: {least_gap:.3} m");
}

fn straight_course(len: f64, obstacles: Vec<Obstacle>) -> Course {
    Course::new(CourseSpec {
        seed: 0,
        road_width_m: 8.0,
        shoulder_width_m: 6.0,
        obstacle_diameter_m: 2.0,
        obstacle_height_m: 0.5,
        visibility_m: 40.0,
        self_clearance_m: 5.0,
        segments: vec![Segment::straight(len)],
        obstacles,
    })
    .unwrap()
}

#[test]
fn theta_a_is_the_steering_ratio_times_a_left_positive_road_wheel_angle() {
    let c = cfg();
    let pursuit = PurePursuit::from_config(&c.pursuit, &c.vehicle).unwrap();
    let course = straight_course(100.0, vec![]);
    let path = ReferencePath::centreline(&course);
    // 1 m to the right of the centreline, heading along it: steer left (δ > 0).
    let rear = Pose {
        x: 10.0,
        y: -1.0,
        heading: 0.0,
    };
    let s = pursuit.steer(&path, rear, 10.0, 10.0);
    assert!(s.road_wheel_angle_rad > 0.0, "{s:?}");
    assert_eq!(
        s.column_angle_rad,
        c.vehicle.steering_ratio * s.road_wheel_angle_rad
    );
    assert!(((s.goal - rear.position()).norm() - c.pursuit.look_ahead_m).abs() < 1e-9);
    // The closed form: α = asin(1/L_d), κ = 2 sin α / L_d, δ = atan(κ L).
    let ld = c.pursuit.look_ahead_m;
    let l = c.vehicle.cg_to_front_axle_m + c.vehicle.cg_to_rear_axle_m;
    let alpha = (1.0 / ld).asin();
    let want = (2.0 * alpha.sin() / ld * l).atan();
    assert!((s.road_wheel_angle_rad - want).abs() < 1e-9);
    // 1 m to the left: the mirror image.
    let m = pursuit.steer(
        &path,
        Pose {
            x: 10.0,
            y: 1.0,
            heading: 0.0,
        },
        10.0,
        10.0,
    );
    assert!((m.road_wheel_angle_rad + s.road_wheel_angle_rad).abs() < 1e-12);
}

#[test]
fn on_a_long_left_turn_theta_a_settles_at_the_ratio_times_atan_of_wheelbase_over_radius() {
    let c = cfg();
    let r = 60.0;
    let course = Course::new(CourseSpec {
        segments: vec![
            Segment::straight(30.0),
            Segment::turn(r, PI, true),
            Segment::straight(30.0),
        ],
        ..straight_course(10.0, vec![]).spec().clone()
    })
    .unwrap();
    let trace = run(&ReferencePath::centreline(&course));
    let mid = 30.0 + r * PI / 2.0;
    let at = trace
        .samples
        .iter()
        .min_by(|a, b| {
            (a.station_m - mid)
                .abs()
                .total_cmp(&(b.station_m - mid).abs())
        })
        .unwrap();
    let l = c.vehicle.cg_to_front_axle_m + c.vehicle.cg_to_rear_axle_m;
    let want = c.vehicle.steering_ratio * (l / r).atan();
    assert!(at.column_angle_rad > 0.0, "a left turn is a positive θ_A");
    assert!(
        (at.column_angle_rad - want).abs() < 0.01 * want,
        "θ_A {} vs r_sw·atan(L/R) {want}",
        at.column_angle_rad
    );
}

#[test]
fn the_kinematic_bicycle_drives_a_circle_of_radius_wheelbase_over_tan_delta() {
    let v = cfg().vehicle;
    let mut car = KinematicBicycle::from_config(&v, Pose::default()).unwrap();
    let l = v.cg_to_front_axle_m + v.cg_to_rear_axle_m;
    let delta: f64 = 0.05;
    let radius = l / delta.tan(); // of the rear axle
    let centre = car.rear_axle().position() + car.rear_axle().left() * radius;
    for _ in 0..2000 {
        car.step(0.01, delta);
        let d = (car.rear_axle().position() - centre).norm();
        assert!((d - radius).abs() < 1e-6, "{d} vs {radius}");
    }
}

#[test]
fn an_arc_that_cannot_clear_its_obstacle_is_refused() {
    let c = cfg();
    let course = straight_course(200.0, vec![Obstacle { station_m: 100.0 }]);
    let mut p = c.pursuit.clone();
    p.avoid_offset_m = 2.0; // below 1 + 1.08 + 0.5
    let e = ReferencePath::around_obstacles(&course, &[Side::Left], &p).unwrap_err();
    assert!(
        matches!(
            e,
            PathError::Config {
                key: "avoid_offset_m",
                ..
            }
        ),
        "{e}"
    );
    // More than a semicircle (c² > ab): the arc would not rejoin the centreline.
    let mut p = c.pursuit.clone();
    (
        p.avoid_start_before_m,
        p.avoid_end_after_m,
        p.avoid_offset_m,
    ) = (4.0, 4.0, 4.5);
    let e = ReferencePath::around_obstacles(&course, &[Side::Left], &p).unwrap_err();
    assert!(e.to_string().contains("semicircle"), "{e}");
    // Clear at the obstacle but not over the footprint's length (±3.285 m).
    let mut p = c.pursuit.clone();
    (
        p.avoid_start_before_m,
        p.avoid_end_after_m,
        p.avoid_offset_m,
    ) = (4.0, 4.0, 2.6);
    let e = ReferencePath::around_obstacles(&course, &[Side::Left], &p).unwrap_err();
    assert!(
        e.to_string().contains("while the footprint passes it"),
        "{e}"
    );
    // An arc shorter than the footprint passing the obstacle.
    let mut p = c.pursuit.clone();
    (p.avoid_start_before_m, p.avoid_end_after_m) = (3.2, 3.2);
    let e = ReferencePath::around_obstacles(&course, &[Side::Left], &p).unwrap_err();
    assert!(
        matches!(
            e,
            PathError::Config {
                key: "avoid_start_before_m",
                ..
            }
        ),
        "{e}"
    );
    let e = ReferencePath::around_obstacles(&course, &[], &c.pursuit).unwrap_err();
    assert!(
        matches!(
            e,
            PathError::SideCount {
                given: 0,
                obstacles: 1
            }
        ),
        "{e}"
    );
    let mut p = c.pursuit.clone();
    p.avoid_offset_m = 9.5; // + 1.08 beyond the 10 m band
    p.avoid_start_before_m = 20.0;
    p.avoid_end_after_m = 20.0;
    let e = ReferencePath::around_obstacles(&course, &[Side::Right], &p).unwrap_err();
    assert!(e.to_string().contains("band"), "{e}");
    let near_start = straight_course(200.0, vec![Obstacle { station_m: 10.0 }]);
    let e = ReferencePath::around_obstacles(&near_start, &[Side::Right], &c.pursuit).unwrap_err();
    assert!(matches!(e, PathError::OffCourse { .. }), "{e}");
}

#[test]
fn the_arc_is_the_circle_through_its_ends_and_the_offset_point() {
    let c = cfg();
    let course = straight_course(200.0, vec![Obstacle { station_m: 100.0 }]);
    let path = ReferencePath::around_obstacles(&course, &[Side::Right], &c.pursuit).unwrap();
    let (a, b, off) = (
        c.pursuit.avoid_start_before_m,
        c.pursuit.avoid_end_after_m,
        c.pursuit.avoid_offset_m,
    );
    assert_eq!(path.offset_at(100.0 - a - 1e-9), 0.0);
    assert!(path.offset_at(100.0 - a).abs() < 1e-9);
    assert!(path.offset_at(100.0 + b).abs() < 1e-9);
    assert!(
        (path.offset_at(100.0) + off).abs() < 1e-9,
        "right: negative"
    );
    // Concave towards the obstacle: the offset's magnitude is concave in s.
    let m = |s: f64| -path.offset_at(s);
    for k in 1..39 {
        let s = 100.0 - a + k as f64;
        assert!(m(s) >= 0.5 * (m(s - 1.0) + m(s + 1.0)) - 1e-12);
    }
}
