//! The course generator meets every geometric rule of seed §3.2.2 and `[course]`, for many
//! seeds; the course's geometry (arc length, projection, visibility) is exact.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{cfg, fnv1a};
use rig_world::{
    Course, CourseError, CourseSpec, GenerateError, Obstacle, Segment, Vec2, is_visible,
};
use std::f64::consts::PI;

/// Seeds the rule test covers.
const SEEDS: u64 = 300;
/// The generated length is the configured one within this (floating-point sums).
const LENGTH_TOLERANCE_M: f64 = 1e-9;

#[test]
fn generated_courses_meet_every_rule_for_300_seeds() {
    let c = cfg().course;
    for seed in 0..SEEDS {
        let course = Course::generate(&c, seed).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let why = |what: &str| format!("seed {seed}: {what}");
        // 850 m.
        let sum: f64 = course.segments().iter().map(|s| s.length_m).sum();
        assert!(
            (course.length_m() - 850.0).abs() <= LENGTH_TOLERANCE_M,
            "{}",
            why("length")
        );
        assert!(
            (sum - 850.0).abs() <= LENGTH_TOLERANCE_M,
            "{}",
            why("sum of segments")
        );
        // Exactly 5 left and 5 right turns, radii and angles in their ranges, straights
        // between them at least straight_min_m.
        assert_eq!(course.turn_counts(), (5, 5), "{}", why("turns"));
        let mut last_was_turn = true;
        for (i, s) in course.segments().iter().enumerate() {
            if s.is_turn() {
                let r = 1.0 / s.curvature_per_m.abs();
                let a = s.length_m * s.curvature_per_m.abs();
                assert!(
                    (c.turn_radius_min_m..=c.turn_radius_max_m).contains(&r),
                    "{}",
                    why("radius")
                );
                assert!(
                    a >= c.turn_angle_min_rad * (1.0 - 1e-12)
                        && a <= c.turn_angle_max_rad * (1.0 + 1e-12),
                    "{}",
                    why("turn angle")
                );
                assert!(
                    !last_was_turn || i == 0,
                    "{}",
                    why("a straight between two turns")
                );
                last_was_turn = true;
            } else {
                assert!(
                    s.length_m >= c.straight_min_m - 1e-9,
                    "{}",
                    why("straight length")
                );
                last_was_turn = false;
            }
        }
        // 10 obstacles on the centreline, 40-50 m apart, within the free zones.
        let obs = course.obstacles();
        assert_eq!(obs.len(), 10, "{}", why("obstacle count"));
        assert!(
            obs[0].station_m >= c.start_free_m,
            "{}",
            why("start-free zone")
        );
        assert!(
            obs[0].station_m
                <= c.start_free_m + c.obstacle_spacing_max_m - c.obstacle_spacing_min_m,
            "{}",
            why("first obstacle's latest station")
        );
        assert!(
            obs[9].station_m + c.end_free_m <= 850.0,
            "{}",
            why("end-free zone")
        );
        for w in obs.windows(2) {
            let gap = w[1].station_m - w[0].station_m;
            assert!(
                (40.0..=50.0).contains(&gap),
                "{}: gap {gap}",
                why("spacing")
            );
        }
        for o in obs {
            let p = course.point_at(o.station_m);
            let pr = course.project(p);
            assert!(
                pr.lateral_m.abs() < 1e-9,
                "{}",
                why("obstacle on the centreline")
            );
            assert!(
                (pr.station_m - o.station_m).abs() < 1e-6,
                "{}",
                why("obstacle's station")
            );
        }
        assert_no_self_intersection(&course, c.self_clearance_m, seed);
    }
}

/// An independent check of the band rule: every point on the band's edges, pushed out by
/// half the self-clearance, projects back onto its own station at its own offset. If two
/// parts of the band came closer than the clearance, such a point would be nearer to the
/// other part of the centreline and project there.
fn assert_no_self_intersection(course: &Course, clearance: f64, seed: u64) {
    let lat = course.band_half_width_m() + 0.5 * clearance;
    let mut s = 0.0;
    while s <= course.length_m() {
        for side in [-1.0, 1.0] {
            let p = course.offset_point(s, side * lat);
            let pr = course.project(p);
            assert!(
                (pr.station_m - s).abs() < 1e-6 && (pr.lateral_m - side * lat).abs() < 1e-6,
                "seed {seed}: the band's edge at station {s} (offset {}) projects to station {} at {}: the band overlaps itself",
                side * lat,
                pr.station_m,
                pr.lateral_m
            );
        }
        s += 1.0;
    }
}

#[test]
fn the_same_seed_gives_the_same_course_bit_for_bit() {
    let c = cfg().course;
    for seed in [0, 1, 7, 42, u64::MAX] {
        let a = Course::generate(&c, seed).unwrap();
        let b = Course::generate(&c, seed).unwrap();
        assert_eq!(a, b);
        let bits = |c: &Course| -> Vec<u64> {
            c.segments()
                .iter()
                .flat_map(|s| [s.length_m.to_bits(), s.curvature_per_m.to_bits()])
                .chain(c.obstacles().iter().map(|o| o.station_m.to_bits()))
                .collect()
        };
        assert_eq!(bits(&a), bits(&b));
    }
    let a = Course::generate(&c, 1).unwrap();
    let b = Course::generate(&c, 2).unwrap();
    assert_ne!(
        a.segments(),
        b.segments(),
        "different seeds, different courses"
    );
}

/// The course of seed 1 is pinned: its file's text (every f64 in shortest round-trip
/// form). The generator uses only integer arithmetic and IEEE + − × ÷ for the course's
/// numbers, so this holds on every machine; a change of the generator's rules or of the
/// order of its draws shows here (and must be a new course, on purpose).
#[test]
fn the_course_of_seed_1_is_pinned() {
    let course = Course::generate(&cfg().course, 1).unwrap();
    let text = course.to_toml_string().unwrap();
    let h = fnv1a(text.as_bytes());
    assert_eq!(
        h, PIN_SEED_1,
        "course of seed 1 changed: fnv1a {h:#018x}\n{text}"
    );
}

const PIN_SEED_1: u64 = 0x6978_a6da_703e_7369;

#[test]
fn arc_length_is_exact_along_turns() {
    // One left quarter turn of radius 50 after 10 m of straight.
    let spec = spec(vec![
        Segment::straight(10.0),
        Segment::turn(50.0, PI / 2.0, true),
        Segment::straight(10.0),
    ]);
    let c = Course::new(spec).unwrap();
    let end_turn = 10.0 + 50.0 * PI / 2.0;
    let p = c.pose_at(end_turn);
    assert!(
        (p.x - 60.0).abs() < 1e-9 && (p.y - 50.0).abs() < 1e-9,
        "{p:?}"
    );
    assert!((p.heading - PI / 2.0).abs() < 1e-12);
    let mid = c.pose_at(10.0 + 50.0 * PI / 4.0);
    let r = (mid.position() - Vec2::new(10.0, 50.0)).norm();
    assert!((r - 50.0).abs() < 1e-9, "on the circle: {r}");
    assert_eq!(c.curvature_at(20.0), 1.0 / 50.0);
    assert_eq!(c.curvature_at(5.0), 0.0);
    // The end continues straight.
    let beyond = c.pose_at(c.length_m() + 5.0);
    assert!((beyond.x - 60.0).abs() < 1e-9 && (beyond.y - 65.0).abs() < 1e-9);
}

#[test]
fn projection_recovers_station_and_signed_offset_everywhere_on_the_band() {
    let c = cfg().course;
    for seed in 0..20 {
        let course = Course::generate(&c, seed).unwrap();
        let band = course.band_half_width_m();
        let mut rng = rig_world::rng::SplitMix64::new(seed);
        for _ in 0..500 {
            let s = rng.uniform(0.0, course.length_m());
            let d = rng.uniform(-band, band);
            let p = course.offset_point(s, d);
            let pr = course.project(p);
            assert!(
                (pr.station_m - s).abs() < 1e-6,
                "seed {seed}: station {s} -> {}",
                pr.station_m
            );
            assert!(
                (pr.lateral_m - d).abs() < 1e-6,
                "seed {seed}: offset {d} -> {}",
                pr.lateral_m
            );
            let near = course.project_near(p, s + 3.0, 10.0);
            assert!((near.station_m - s).abs() < 1e-6);
        }
    }
}

#[test]
fn a_tracker_with_a_hint_does_not_jump_to_another_part_of_the_course() {
    // A hairpin: two straights 30 m apart. A point far off the first straight, close to the
    // second, projects onto the second globally but stays on the first with a hint there.
    let spec = CourseSpec {
        shoulder_width_m: 0.0,
        road_width_m: 8.0,
        self_clearance_m: 1.0,
        ..spec(vec![
            Segment::straight(100.0),
            Segment::turn(15.0, PI, true),
            Segment::straight(100.0),
        ])
    };
    let c = Course::new(spec).unwrap();
    let p = Vec2::new(50.0, 25.0);
    let global = c.project(p);
    assert!(global.station_m > 100.0 + 15.0 * PI, "{global:?}");
    let tracked = c.project_near(p, 50.0, 10.0);
    assert!((tracked.station_m - 50.0).abs() < 1e-9, "{tracked:?}");
    assert!((tracked.lateral_m - 25.0).abs() < 1e-9);
}

#[test]
fn the_visibility_rule_opens_an_obstacle_at_40_m() {
    let course = Course::generate(&cfg().course, 3).unwrap();
    for (i, o) in course.obstacles().iter().enumerate() {
        let s = o.station_m;
        assert!(!is_visible(s, s - 40.0 - 1e-6, 40.0));
        assert!(is_visible(s, s - 40.0, 40.0));
        assert!(is_visible(s, s - 1.0, 40.0));
        assert!(
            course
                .visible_obstacles(s - 40.0 - 1e-6)
                .all(|(j, _)| j < i)
        );
        assert!(course.visible_obstacles(s - 40.0).any(|(j, _)| j == i));
        assert_eq!(course.next_obstacle(s - 0.5).map(|(j, _)| j), Some(i));
    }
    // 40 m at 13 m/s: three seconds of warning (§3.2.4).
    assert!((40.0 / cfg().vehicle.speed_m_per_s - 3.08).abs() < 0.01);
}

fn spec(segments: Vec<Segment>) -> CourseSpec {
    CourseSpec {
        seed: 0,
        road_width_m: 8.0,
        shoulder_width_m: 6.0,
        obstacle_diameter_m: 2.0,
        obstacle_height_m: 0.5,
        visibility_m: 40.0,
        self_clearance_m: 5.0,
        segments,
        obstacles: vec![Obstacle { station_m: 5.0 }],
    }
}

#[test]
fn a_self_intersecting_road_is_refused() {
    // Four left quarter turns of radius 15 with 20 m straights: a closed square loop whose
    // end runs over its start.
    let mut segs = Vec::new();
    for _ in 0..4 {
        segs.push(Segment::straight(20.0));
        segs.push(Segment::turn(15.0, PI / 2.0, true));
    }
    segs.push(Segment::straight(30.0));
    let e = Course::new(spec(segs)).unwrap_err();
    assert!(matches!(e, CourseError::SelfIntersection { .. }), "{e}");
    // A hairpin whose two legs' shoulders come within 5 m is refused, a wider one is not.
    let hairpin = |r: f64| {
        spec(vec![
            Segment::straight(50.0),
            Segment::turn(r, PI, false),
            Segment::straight(50.0),
        ])
    };
    assert!(matches!(
        Course::new(hairpin(12.0)),
        Err(CourseError::SelfIntersection { .. })
    ));
    let wide = Course::new(hairpin(13.0));
    assert!(wide.is_ok(), "{wide:?}");
}

#[test]
fn a_turn_tighter_than_the_band_names_its_field() {
    let e = Course::new(spec(vec![
        Segment::straight(10.0),
        Segment::turn(9.0, 1.0, true),
    ]))
    .unwrap_err();
    assert_eq!(e.field(), Some("segments[1].curvature_per_m"), "{e}");
}

#[test]
fn an_impossible_course_section_is_a_clear_error_not_a_panic() {
    let mut c = cfg().course;
    // Shoulders that must stay 1 km apart: no wiggly 850 m course can.
    c.self_clearance_m = 1000.0;
    c.max_attempts = 5;
    match Course::generate(&c, 1) {
        Err(GenerateError::Exhausted {
            attempts: 5, last, ..
        }) => {
            assert!(last.contains("overlaps itself"), "{last}")
        }
        other => panic!("{other:?}"),
    }
    let mut c = cfg().course;
    c.turn_radius_min_m = 5.0; // below the band's half-width
    let e = Course::generate(&c, 1).unwrap_err();
    assert!(e.to_string().contains("course.turn_radius_min_m"), "{e}");
}
