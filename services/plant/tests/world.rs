//! The chapter-3 world phase (`rig_plant::StudyWorld`, issue #15 item 2): the vehicle on the
//! course driven by θ_S, the automation's pursuit θ_A and the estimate θ̂_H on the driver's
//! instructed path, the next obstacle and what the plan asks there.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::{RigConfig, Side};
use rig_plant::{StudyWorld, WorldSample};
use rig_world::{Course, RunPlan};

#[global_allocator]
static GLOBAL: rig_testkit::alloc::Counting = rig_testkit::alloc::Counting;

fn cfg() -> RigConfig {
    RigConfig::preset("seed-ch2-assistive").unwrap()
}

fn world(c: &RigConfig, course_seed: u64, run_seed: u64) -> StudyWorld {
    let course = Course::generate(&c.course, course_seed).unwrap();
    let plan = RunPlan::new(&course, &c.protocol, run_seed).unwrap();
    StudyWorld::new(c, course, plan).unwrap()
}

/// Drives to the end with θ_S = `pick(sample)` of the previous cycle (an ideal wheel that
/// follows that angle), at the 1 kHz loop's period; returns every sample.
fn drive(w: &mut StudyWorld, dt: f64, pick: fn(&WorldSample) -> f64) -> Vec<WorldSample> {
    let mut out = Vec::new();
    let mut s = *w.last();
    for _ in 0..200_000 {
        s = w.step(dt, pick(&s));
        out.push(s);
        if s.finished {
            break;
        }
    }
    out
}

/// Per obstacle: the centre of gravity's lateral offset where it passes the obstacle (the
/// sample whose centre of gravity, l_r ahead of the rear axle's station, is nearest to it).
fn passes(w: &StudyWorld, run: &[WorldSample], lr: f64) -> Vec<f64> {
    w.course()
        .obstacles()
        .iter()
        .map(|o| {
            run.iter()
                .min_by(|a, b| {
                    let da = (a.station_m + lr - o.station_m).abs();
                    let db = (b.station_m + lr - o.station_m).abs();
                    da.total_cmp(&db)
                })
                .unwrap()
                .lateral_m
        })
        .collect()
}

fn side_sign(s: Side) -> f64 {
    match s {
        Side::Left => 1.0,
        Side::Right => -1.0,
    }
}

#[test]
fn the_automation_alone_passes_every_obstacle_on_its_side_and_reaches_the_end() {
    let c = cfg();
    let half = 0.5 * c.pursuit.footprint_width_m;
    let r = c.course.obstacle_diameter_m / 2.0;
    for seed in [1, 11, 42] {
        let mut w = world(&c, seed, seed + 100);
        let run = drive(&mut w, c.host.plant.period_s, |s| s.theta_a_rad);
        assert!(run.last().unwrap().finished, "seed {seed}: did not finish");
        // Stations never go backwards; the obstacles come in order.
        for p in run.windows(2) {
            assert!(p[1].station_m >= p[0].station_m - 1e-9, "seed {seed}");
        }
        let mut seen = Vec::new();
        for s in &run {
            if let Some(n) = s.next_obstacle {
                if seen.last() != Some(&n.index) {
                    seen.push(n.index);
                }
                assert_eq!(
                    n.visible,
                    n.distance_m <= c.course.visibility_m,
                    "seed {seed}: {n:?}"
                );
            }
        }
        assert_eq!(seen, (0..10).collect::<Vec<u32>>(), "seed {seed}");
        let plan = w.plan().clone();
        for (i, lat) in passes(&w, &run, c.vehicle.cg_to_rear_axle_m)
            .into_iter()
            .enumerate()
        {
            let want = side_sign(plan.obstacles[i].automation_side);
            assert!(
                lat * want >= r + half,
                "seed {seed} obstacle {i}: lateral {lat} on the wrong side or too close"
            );
        }
    }
}

#[test]
fn theta_h_estimate_is_the_pursuit_on_the_drivers_instructed_path() {
    let c = cfg();
    let half = 0.5 * c.pursuit.footprint_width_m;
    let r = c.course.obstacle_diameter_m / 2.0;
    let mut w = world(&c, 5, 9);
    let run = drive(&mut w, c.host.plant.period_s, |s| s.theta_h_estimate_rad);
    assert!(run.last().unwrap().finished);
    let plan = w.plan().clone();
    let mut reverse = 0;
    for (i, lat) in passes(&w, &run, c.vehicle.cg_to_rear_axle_m)
        .into_iter()
        .enumerate()
    {
        let p = &plan.obstacles[i];
        assert!(
            lat * side_sign(p.human_side) >= r + half,
            "obstacle {i}: {lat}"
        );
        reverse += usize::from(!p.cooperative);
        // Where the intents differ, θ_A and θ̂_H steer to opposite sides of the obstacle.
    }
    assert_eq!(reverse, 6, "Table 3.2: six reverse-intent obstacles");
    let opposite = run
        .iter()
        .filter(|s| {
            s.next_obstacle
                .is_some_and(|n| !n.cooperative && n.visible && n.distance_m < 15.0)
        })
        .filter(|s| s.theta_a_rad * s.theta_h_estimate_rad < 0.0)
        .count();
    assert!(opposite > 100, "{opposite} cycles with opposite intents");
}

#[test]
fn same_inputs_give_the_same_bits_and_a_cycle_does_not_allocate() {
    let c = cfg();
    let mut a = world(&c, 3, 4);
    let mut b = world(&c, 3, 4);
    let ra = drive(&mut a, 1e-3, |s| s.theta_a_rad);
    let rb = drive(&mut b, 1e-3, |s| s.theta_a_rad);
    assert_eq!(ra.len(), rb.len());
    for (x, y) in ra.iter().zip(&rb) {
        assert_eq!(x.pose.x.to_bits(), y.pose.x.to_bits());
        assert_eq!(x.pose.y.to_bits(), y.pose.y.to_bits());
        assert_eq!(x.theta_a_rad.to_bits(), y.theta_a_rad.to_bits());
    }
    let mut w = world(&c, 3, 4);
    let mut theta = 0.0;
    let before = rig_testkit::alloc::allocations();
    for _ in 0..5000 {
        theta = w.step(1e-3, theta).theta_a_rad;
    }
    assert_eq!(rig_testkit::alloc::allocations() - before, 0);
}

#[test]
fn a_plan_for_another_course_and_bad_inputs_are_handled() {
    let c = cfg();
    let course = Course::generate(&c.course, 1).unwrap();
    let other = Course::generate(&c.course, 2).unwrap();
    let plan = RunPlan::new(&other, &c.protocol, 1).unwrap();
    let e = StudyWorld::new(&c, course, plan).unwrap_err();
    assert!(e.to_string().contains("seed"), "{e}");
    // A non-finite θ_S steers straight ahead; a bad dt leaves the vehicle in place.
    let mut w = world(&c, 1, 1);
    let s0 = *w.last();
    let s = w.step(f64::NAN, 0.1);
    assert_eq!(s.pose, s0.pose);
    let s = w.step(1e-3, f64::NAN);
    assert!(s.pose.x > s0.pose.x && s.pose.heading == s0.pose.heading);
}
