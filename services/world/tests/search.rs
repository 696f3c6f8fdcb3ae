//! The pursuit's goal search and the path's cached lookups give the bits of the plain ones:
//! the cached point equals `point_at` at stations across the whole course (on and off the
//! arcs, straights and turns, beyond both ends), and `goal_station` equals the search as
//! first written (a full bracket walk, 48 halvings, `hypot >= L_d`) from rear axles on and
//! off the path; a course cut to its first obstacles is the course of the cut spec.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::cfg;
use rig_config::Side;
use rig_world::path::PathCursor;
use rig_world::rng::SplitMix64;
use rig_world::{Course, PurePursuit, ReferencePath, Vec2};

/// The course of seed 1 with an arc around every obstacle, alternating sides.
fn path() -> ReferencePath {
    let c = cfg();
    let course = Course::generate(&c.course, 1).unwrap();
    let sides: Vec<Side> = (0..course.obstacles().len())
        .map(|i| if i % 2 == 0 { Side::Left } else { Side::Right })
        .collect();
    ReferencePath::around_obstacles(&course, &sides, &c.pursuit).unwrap()
}

/// `goal_station` as first written.
fn goal_station_plain(ld: f64, path: &ReferencePath, rear: Vec2, from_m: f64) -> f64 {
    let dist = |s: f64| (path.point_at(s) - rear).norm();
    if dist(from_m) >= ld {
        return from_m;
    }
    let step = ld / 8.0;
    let (mut lo, mut hi) = (from_m, from_m);
    for _ in 0..4096 {
        hi += step;
        if dist(hi) >= ld {
            break;
        }
        lo = hi;
    }
    for _ in 0..48 {
        let mid = 0.5 * (lo + hi);
        if dist(mid) >= ld {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

#[test]
fn the_cached_point_is_the_point_bit_for_bit() {
    let path = path();
    let len = path.course().length_m();
    let mut rng = SplitMix64::new(7);
    // Sweeps in both directions (the cursor moving forward and back) and random jumps.
    let mut cursor = PathCursor::default();
    let mut stations: Vec<f64> = (0..=20_000)
        .map(|i| -20.0 + (len + 40.0) * f64::from(i) / 20_000.0)
        .collect();
    stations.extend(stations.clone().iter().rev());
    stations.extend((0..20_000).map(|_| -10.0 + (len + 20.0) * rng.next_f64()));
    stations.extend([0.0, -0.0, len, f64::NAN, f64::INFINITY, f64::NEG_INFINITY]);
    for &(s0, _) in path.course().segment_starts() {
        stations.extend([s0, s0.next_up(), s0.next_down()]);
    }
    for a in path.arcs() {
        for s in [a.start_m, a.end_m] {
            stations.extend([s, s.next_up(), s.next_down()]);
        }
    }
    for s in stations {
        let a = path.point_at(s);
        let b = path.point_at_cached(s, &mut cursor);
        assert_eq!(
            (a.x.to_bits(), a.y.to_bits()),
            (b.x.to_bits(), b.y.to_bits()),
            "station {s}: {a:?} != {b:?}"
        );
    }
}

#[test]
fn the_goal_search_is_the_plain_search_bit_for_bit() {
    let c = cfg();
    let path = path();
    let len = path.course().length_m();
    let mut rng = SplitMix64::new(11);
    for look_ahead in [c.pursuit.look_ahead_m, 3.7, 9.25] {
        let mut p = c.pursuit.clone();
        p.look_ahead_m = look_ahead;
        let pursuit = PurePursuit::from_config(&p, &c.vehicle).unwrap();
        for i in 0..20_000 {
            // Stations across the course and past its ends, rear axles near the path and up
            // to 8 m off it.
            let s = -5.0 + (len + 10.0) * rng.next_f64();
            let off = if i % 4 == 0 { 8.0 } else { 1.0 };
            let base = path.point_at(s);
            let rear = Vec2::new(
                base.x + off * (2.0 * rng.next_f64() - 1.0),
                base.y + off * (2.0 * rng.next_f64() - 1.0),
            );
            let from = s + 0.5 * (2.0 * rng.next_f64() - 1.0);
            let want = goal_station_plain(look_ahead, &path, rear, from);
            let got = pursuit.goal_station(&path, rear, from);
            assert_eq!(
                want.to_bits(),
                got.to_bits(),
                "look-ahead {look_ahead}, rear {rear:?}, from {from}: {want} != {got}"
            );
        }
    }
}

#[test]
fn a_course_with_its_first_obstacles_is_the_course_of_the_truncated_spec() {
    let course = Course::generate(&cfg().course, 1).unwrap();
    for k in 0..=course.obstacles().len() + 1 {
        let mut spec = course.spec().clone();
        spec.obstacles.truncate(k);
        assert_eq!(
            course.with_first_obstacles(k),
            Course::new(spec).unwrap(),
            "k = {k}"
        );
    }
}
