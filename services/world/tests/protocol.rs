//! The protocol of seed Table 3.2 per run, for many seeds: the table's eight cells, 4 same
//! and 6 reverse intents, 5 high and 5 low grips, and the automation left at 5 and right
//! at 5 obstacles.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::cfg;
use rig_config::{GripRequest, RigConfig, Side};
use rig_world::{Course, PlanError, RunPlan};
use std::collections::BTreeSet;

/// Table 3.2 as written in the seed: (same intent, grip, driver's side, count).
const TABLE_3_2: [(bool, GripRequest, Side, usize); 8] = [
    (true, GripRequest::High, Side::Right, 1),
    (true, GripRequest::High, Side::Left, 1),
    (true, GripRequest::Low, Side::Right, 1),
    (true, GripRequest::Low, Side::Left, 1),
    (false, GripRequest::High, Side::Right, 1),
    (false, GripRequest::High, Side::Left, 2),
    (false, GripRequest::Low, Side::Right, 2),
    (false, GripRequest::Low, Side::Left, 1),
];

#[test]
fn every_run_has_table_3_2s_counts_and_the_automation_goes_left_five_times() {
    let c = cfg();
    let course = Course::generate(&c.course, 4).unwrap();
    let mut orders = BTreeSet::new();
    for run_seed in 0..500u64 {
        let plan = RunPlan::new(&course, &c.protocol, run_seed).unwrap();
        let o = &plan.obstacles;
        assert_eq!(o.len(), 10);
        for (coop, grip, side, n) in TABLE_3_2 {
            let found = o
                .iter()
                .filter(|p| p.cooperative == coop && p.grip == grip && p.human_side == side)
                .count();
            assert_eq!(found, n, "run {run_seed}: cell {coop}/{grip:?}/{side:?}");
        }
        let count =
            |f: &dyn Fn(&rig_world::PlannedObstacle) -> bool| o.iter().filter(|p| f(p)).count();
        assert_eq!(count(&|p| p.cooperative), 4, "run {run_seed}: same intents");
        assert_eq!(
            count(&|p| !p.cooperative),
            6,
            "run {run_seed}: reverse intents"
        );
        assert_eq!(count(&|p| p.grip == GripRequest::High), 5);
        assert_eq!(count(&|p| p.grip == GripRequest::Low), 5);
        assert_eq!(
            count(&|p| p.automation_side == Side::Left),
            5,
            "run {run_seed}: automation left"
        );
        assert_eq!(count(&|p| p.automation_side == Side::Right), 5);
        assert_eq!(count(&|p| p.human_side == Side::Left), 5);
        for (i, p) in o.iter().enumerate() {
            assert_eq!(p.index as usize, i);
            assert_eq!(p.station_m.get(), course.obstacles()[i].station_m);
            assert_eq!(p.cooperative, p.automation_side == p.human_side);
        }
        plan.check_against(&course, &c.protocol).unwrap();
        orders.insert(format!("{o:?}"));
    }
    assert!(
        orders.len() > 400,
        "the order is randomised per run: {} distinct of 500",
        orders.len()
    );
}

#[test]
fn the_same_run_seed_gives_the_same_plan() {
    let c = cfg();
    let course = Course::generate(&c.course, 9).unwrap();
    assert_eq!(
        RunPlan::new(&course, &c.protocol, 3).unwrap(),
        RunPlan::new(&course, &c.protocol, 3).unwrap()
    );
    assert_ne!(
        RunPlan::new(&course, &c.protocol, 3).unwrap(),
        RunPlan::new(&course, &c.protocol, 4).unwrap()
    );
}

#[test]
fn a_plan_for_another_course_or_protocol_is_refused() {
    let c = cfg();
    let course = Course::generate(&c.course, 1).unwrap();
    let other = Course::generate(&c.course, 2).unwrap();
    let plan = RunPlan::new(&course, &c.protocol, 1).unwrap();
    assert!(matches!(
        plan.check_against(&other, &c.protocol),
        Err(PlanError::OtherCourse { plan: 1, course: 2 })
    ));
    let mut moved = plan.clone();
    moved.obstacles[3].station_m =
        rig_world::F64Bits::new(moved.obstacles[3].station_m.get() + 0.5);
    assert!(matches!(
        moved.check_against(&course, &c.protocol),
        Err(PlanError::Station { index: 3, .. })
    ));
    let mut p = c.protocol.clone();
    p.cells[5].count = 1;
    p.cells[4].count = 2;
    assert!(matches!(
        plan.check_against(&course, &p),
        Err(PlanError::Counts { .. })
    ));
    p.cells[4].count = 1;
    assert!(matches!(
        RunPlan::new(&course, &p, 1),
        Err(PlanError::CountMismatch {
            entries: 9,
            obstacles: 10
        })
    ));
}

#[test]
fn a_protocol_that_does_not_match_the_obstacles_is_refused_at_load_naming_the_key() {
    let text = "preset = \"seed-ch2-assistive\"\n[protocol]\ncells = [ { cooperative = true, grip = \"high\", human_side = \"right\", count = 9 } ]\n";
    let e = RigConfig::from_toml_str(text, "p.toml").unwrap_err();
    assert!(e.issues().iter().any(|i| i.key == "protocol.cells"), "{e}");
    let twice = "preset = \"seed-ch2-assistive\"\n[protocol]\ncells = [ { cooperative = true, grip = \"high\", human_side = \"right\", count = 5 }, { cooperative = true, grip = \"high\", human_side = \"right\", count = 5 } ]\n";
    let e = RigConfig::from_toml_str(twice, "p.toml").unwrap_err();
    assert!(
        e.issues().iter().any(|i| i.key == "protocol.cells[1]"),
        "{e}"
    );
}
