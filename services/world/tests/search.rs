//! The pursuit's goal search and the path's cached lookups give the bits of the plain ones:
//! the cached point equals `point_at` at stations across the whole course (on and off the
//! arcs, straights and turns, beyond both ends), and `goal_station` equals the search as
//! first written (a full bracket walk, 48 halvings, `hypot >= L_d`) from rear axles on and
//! off the path (also where a bound on the path's slope settles a decision without the
//! point); the projection equals the one first written; a course cut to its first obstacles
//! is the course of the cut spec; the slope bound bounds the path's slope.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::cfg;
use rig_config::Side;
use rig_world::course::wrap_angle;
use rig_world::path::PathCursor;
use rig_world::rng::SplitMix64;
use rig_world::{Course, Pose, Projection, PurePursuit, ReferencePath, Segment, Vec2};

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

/// The closest station on one segment, as first written.
fn closest_on_segment_plain(seg: &Segment, p0: Pose, p: Vec2) -> f64 {
    let k = seg.curvature_per_m;
    if k == 0.0 {
        return p0.forward().dot(p - p0.position()).clamp(0.0, seg.length_m);
    }
    let centre = p0.position() + p0.left() * (1.0 / k);
    let v = p - centre;
    if v.norm() == 0.0 {
        return 0.0;
    }
    let sg = k.signum();
    let target = (sg * v.x).atan2(-sg * v.y);
    let mid_heading = p0.heading + 0.5 * k * seg.length_m;
    let dpsi = wrap_angle(target - mid_heading);
    (0.5 * seg.length_m + dpsi / k).clamp(0.0, seg.length_m)
}

/// `project_near` as first written.
fn project_near_plain(c: &Course, p: Vec2, hint_m: f64, window_m: f64) -> Projection {
    let w = window_m.abs();
    let (lo, hi) = (hint_m - w, hint_m + w);
    let mut best: Option<Projection> = None;
    let mut consider = |s: f64| {
        let pose = c.pose_at(s);
        let d = p - pose.position();
        let cand = Projection {
            station_m: s,
            lateral_m: pose.left().dot(d),
            distance_m: d.norm(),
        };
        if best.is_none_or(|b| cand.distance_m < b.distance_m) {
            best = Some(cand);
        }
    };
    if lo < 0.0 {
        consider(p.x.min(0.0).clamp(lo, 0.0));
    }
    for (seg, &(s0, p0)) in c.segments().iter().zip(c.segment_starts()) {
        let (a, b) = (s0.max(lo), (s0 + seg.length_m).min(hi));
        if a > b {
            continue;
        }
        consider((closest_on_segment_plain(seg, p0, p) + s0).clamp(a, b));
    }
    if hi > c.length_m() {
        let end = c.end_pose();
        let along = end.forward().dot(p - end.position());
        consider((c.length_m() + along.max(0.0)).clamp(lo.max(c.length_m()), hi));
    }
    best.unwrap_or(Projection {
        station_m: lo.max(0.0).min(c.length_m()),
        lateral_m: 0.0,
        distance_m: f64::INFINITY,
    })
}

#[test]
fn the_projection_is_the_plain_projection_bit_for_bit() {
    let path = path();
    let course = path.course();
    let len = course.length_m();
    let mut rng = SplitMix64::new(13);
    for i in 0..50_000 {
        let s = -15.0 + (len + 30.0) * rng.next_f64();
        let off = if i % 5 == 0 { 12.0 } else { 2.0 };
        let base = path.point_at(s);
        let p = Vec2::new(
            base.x + off * (2.0 * rng.next_f64() - 1.0),
            base.y + off * (2.0 * rng.next_f64() - 1.0),
        );
        let hint = s + 3.0 * (2.0 * rng.next_f64() - 1.0);
        let window = [5.0, 10.0, 0.5][i % 3];
        let want = project_near_plain(course, p, hint, window);
        let got = course.project_near(p, hint, window);
        assert_eq!(
            [want.station_m, want.lateral_m, want.distance_m].map(f64::to_bits),
            [got.station_m, got.lateral_m, got.distance_m].map(f64::to_bits),
            "{p:?} near {hint} ± {window}: {want:?} != {got:?}"
        );
    }
}

#[test]
fn the_slope_bound_bounds_how_fast_the_path_point_moves() {
    let path = path();
    let bound = path.slope_bound();
    assert!(bound.is_finite() && bound >= 1.0, "{bound}");
    let len = path.course().length_m();
    let h = 1e-3;
    let mut steepest = 0.0_f64;
    let mut s = -10.0;
    while s < len + 10.0 {
        let v = (path.point_at(s + h) - path.point_at(s)).norm() / h;
        steepest = steepest.max(v);
        s += 0.01;
    }
    assert!(steepest <= bound, "{steepest} > {bound}");
    // Not loose by much: the arcs' ends move the point at about 1.05 m/m.
    assert!(
        steepest > 1.0 && bound < 1.2 * steepest,
        "{steepest} vs {bound}"
    );
    let centreline = ReferencePath::centreline(path.course());
    assert!((1.0..1.02).contains(&centreline.slope_bound()));
}
