//! The course (seed §3.2.2, Fig. 3.3): a centreline of straights and constant-curvature
//! turns with exact arc-length parametrisation, the road and shoulder band around it, and
//! the obstacles on it.
//!
//! Coordinates: x, y in metres in the course's plane, heading ψ counterclockwise from +x;
//! the course starts at the origin heading along +x. A lateral offset is positive to the
//! **left** of the centreline's heading, as the plant's vehicle model counts y and ψ
//! (services/plant/src/vehicle.rs): a positive road-wheel angle turns left.

use crate::geometry::{Pose, Vec2};
use crate::rng::SplitMix64;
use rig_config::CourseSection;
use std::f64::consts::PI;

/// Sampling step of the self-intersection check. The continuous distance between two parts
/// of the centreline is at least the sampled one minus one step, so the check adds one step
/// to the distance it requires.
pub const CHECK_STEP_M: f64 = 0.5;

/// One piece of the centreline: a straight (`curvature_per_m` = 0) or a constant-curvature
/// arc (positive: a left turn, negative: a right turn).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Arc length of the piece.
    pub length_m: f64,
    /// Signed curvature 1/R (0 for a straight).
    pub curvature_per_m: f64,
}

impl Segment {
    /// A straight of `length_m`.
    pub fn straight(length_m: f64) -> Self {
        Self {
            length_m,
            curvature_per_m: 0.0,
        }
    }

    /// A turn of `radius_m` through `angle_rad` to the left (`left`) or right.
    pub fn turn(radius_m: f64, angle_rad: f64, left: bool) -> Self {
        let k = 1.0 / radius_m;
        Self {
            length_m: radius_m * angle_rad,
            curvature_per_m: if left { k } else { -k },
        }
    }

    /// `true` for an arc.
    pub fn is_turn(&self) -> bool {
        self.curvature_per_m != 0.0
    }

    /// The pose after `t` metres along the piece from `start` (exact: the chord formula
    /// 2/κ · sin(κt/2) along the mean heading, a straight line for κ = 0).
    pub fn advance(&self, start: Pose, t: f64) -> Pose {
        let k = self.curvature_per_m;
        if k == 0.0 {
            return Pose {
                x: start.x + t * start.heading.cos(),
                y: start.y + t * start.heading.sin(),
                heading: start.heading,
            };
        }
        let half = 0.5 * k * t;
        let chord = 2.0 * (half).sin() / k;
        let mean = start.heading + half;
        Pose {
            x: start.x + chord * mean.cos(),
            y: start.y + chord * mean.sin(),
            heading: start.heading + k * t,
        }
    }
}

/// Most segments a course may have (a file's bound on the geometry checks' work).
pub const MAX_SEGMENTS: usize = 1000;
/// Most obstacles a course may have.
pub const MAX_OBSTACLES: usize = 1000;

/// A cylindrical obstacle standing on the centreline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Station (arc length along the centreline) of its centre.
    pub station_m: f64,
}

/// The closest point of the centreline to a world point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Station of the closest point.
    pub station_m: f64,
    /// Signed lateral offset of the point from the centreline (left positive).
    pub lateral_m: f64,
    /// Distance from the point to the closest point (|lateral| unless the closest point is
    /// an end of the search range).
    pub distance_m: f64,
}

/// What a course is made of; [`Course::new`] checks it and adds the derived geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct CourseSpec {
    /// The seed it was generated from (kept with the course, 0 for a hand-made one).
    pub seed: u64,
    /// Width of the road (centred).
    pub road_width_m: f64,
    /// Width of each shoulder.
    pub shoulder_width_m: f64,
    /// Diameter of the obstacles.
    pub obstacle_diameter_m: f64,
    /// Height of the obstacles (drawn only).
    pub obstacle_height_m: f64,
    /// Obstacles become visible from this far before them (along the road).
    pub visibility_m: f64,
    /// Smallest gap between the shoulders of two distinct parts of the course.
    pub self_clearance_m: f64,
    /// The centreline, from the start.
    pub segments: Vec<Segment>,
    /// The obstacles, ascending in station.
    pub obstacles: Vec<Obstacle>,
}

/// Why a course description is not a course. `field` names the offending entry as the
/// course file spells it (`segments[3].curvature_per_m`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CourseError {
    /// A value out of its range.
    #[error("{field} = {value}: {allowed}")]
    Invalid {
        field: String,
        value: String,
        allowed: String,
    },
    /// Two distinct parts of the road and shoulder band come closer than allowed.
    #[error(
        "the road and shoulder band overlaps itself: stations {station_a_m:.1} m and {station_b_m:.1} m are {distance_m:.2} m apart, less than the {required_m:.2} m the band's width and self_clearance_m need"
    )]
    SelfIntersection {
        station_a_m: f64,
        station_b_m: f64,
        distance_m: f64,
        required_m: f64,
    },
}

impl CourseError {
    fn invalid(field: impl Into<String>, value: f64, allowed: impl Into<String>) -> Self {
        CourseError::Invalid {
            field: field.into(),
            value: rig_config::fmt_num(value),
            allowed: allowed.into(),
        }
    }

    /// The field this error names, if any.
    pub fn field(&self) -> Option<&str> {
        match self {
            CourseError::Invalid { field, .. } => Some(field),
            CourseError::SelfIntersection { .. } => Some("segments"),
        }
    }
}

/// Why no course could be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GenerateError {
    /// The `[course]` section cannot give a course (a key out of its range).
    #[error("[course] cannot generate a course: {0}")]
    Config(String),
    /// Every candidate broke a rule.
    #[error(
        "no course for seed {seed} within course.max_attempts = {attempts} candidates; the last one was refused because {last}"
    )]
    Exhausted {
        seed: u64,
        attempts: u64,
        last: String,
    },
}

/// A checked course with its derived geometry (the start pose and station of every
/// segment).
#[derive(Debug, Clone, PartialEq)]
pub struct Course {
    spec: CourseSpec,
    starts: Vec<(f64, Pose)>,
    /// `starts[i].1.forward()`: the unit vector of each segment's start heading (a straight
    /// segment's heading throughout), computed once for [`Course::offset_point_cached`].
    start_forward: Vec<Vec2>,
    length_m: f64,
    min_radius_m: f64,
}

/// The segment of the last station looked up through it (see
/// [`Course::offset_point_cached`]): segment `index` holds the stations in `[lo, hi)`.
/// A miss (the initial state) looks the segment up as [`Course::pose_at`] does.
#[derive(Debug, Clone, Copy)]
pub struct SegmentCursor {
    index: usize,
    lo: f64,
    hi: f64,
}

impl Default for SegmentCursor {
    fn default() -> Self {
        // An empty interval: the first lookup misses.
        Self {
            index: 0,
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }
}

impl Course {
    /// Checks `spec` (every length finite and > 0, every radius above the band's
    /// half-width, obstacles ascending on the course, the band free of self-intersection)
    /// and builds the geometry.
    pub fn new(spec: CourseSpec) -> Result<Self, CourseError> {
        let positive = |field: &str, v: f64, hi: f64| -> Result<(), CourseError> {
            if v.is_finite() && v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(CourseError::invalid(
                    field,
                    v,
                    format!("finite, > 0 and at most {}", rig_config::fmt_num(hi)),
                ))
            }
        };
        positive("road_width_m", spec.road_width_m, 1000.0)?;
        if !(spec.shoulder_width_m.is_finite()
            && spec.shoulder_width_m >= 0.0
            && spec.shoulder_width_m <= 1000.0)
        {
            return Err(CourseError::invalid(
                "shoulder_width_m",
                spec.shoulder_width_m,
                "finite, ≥ 0 and at most 1000",
            ));
        }
        positive("obstacle_diameter_m", spec.obstacle_diameter_m, 100.0)?;
        positive("obstacle_height_m", spec.obstacle_height_m, 100.0)?;
        positive("visibility_m", spec.visibility_m, 10_000.0)?;
        if !(spec.self_clearance_m.is_finite()
            && spec.self_clearance_m >= 0.0
            && spec.self_clearance_m <= 1000.0)
        {
            return Err(CourseError::invalid(
                "self_clearance_m",
                spec.self_clearance_m,
                "finite, ≥ 0 and at most 1000",
            ));
        }
        if spec.segments.is_empty() {
            return Err(CourseError::invalid(
                "segments",
                0.0,
                "at least one segment",
            ));
        }
        // The checks below compare samples pairwise: bound the work a file can ask for.
        if spec.segments.len() > MAX_SEGMENTS {
            return Err(CourseError::invalid(
                "segments",
                spec.segments.len() as f64,
                format!("at most {MAX_SEGMENTS} segments"),
            ));
        }
        if spec.obstacles.len() > MAX_OBSTACLES {
            return Err(CourseError::invalid(
                "obstacles",
                spec.obstacles.len() as f64,
                format!("at most {MAX_OBSTACLES} obstacles"),
            ));
        }
        let half = 0.5 * spec.road_width_m + spec.shoulder_width_m;
        let mut starts = Vec::with_capacity(spec.segments.len());
        let mut pose = Pose::default();
        let mut s = 0.0;
        let mut min_radius = f64::INFINITY;
        for (i, seg) in spec.segments.iter().enumerate() {
            positive(
                &format!("segments[{i}].length_m"),
                seg.length_m,
                rig_config::COURSE_MAX_M,
            )?;
            let k = seg.curvature_per_m;
            if !(k.is_finite() && k.abs() < 1.0 / half) {
                return Err(CourseError::invalid(
                    format!("segments[{i}].curvature_per_m"),
                    k,
                    format!(
                        "finite with |curvature| below 1 / (road_width_m / 2 + shoulder_width_m) = {} /m (a tighter turn folds its inner shoulder)",
                        rig_config::fmt_num(1.0 / half)
                    ),
                ));
            }
            if k != 0.0 {
                if seg.length_m * k.abs() > PI * (1.0 + 1e-12) {
                    return Err(CourseError::invalid(
                        format!("segments[{i}].length_m"),
                        seg.length_m,
                        format!(
                            "a turn of at most π rad: length_m · |curvature_per_m| ≤ π, here length ≤ {} m",
                            rig_config::fmt_num(PI / k.abs())
                        ),
                    ));
                }
                min_radius = min_radius.min(1.0 / k.abs());
            }
            starts.push((s, pose));
            pose = seg.advance(pose, seg.length_m);
            s += seg.length_m;
        }
        if s > rig_config::COURSE_MAX_M {
            return Err(CourseError::invalid(
                "segments",
                s,
                format!(
                    "a total length of at most {} m",
                    rig_config::fmt_num(rig_config::COURSE_MAX_M)
                ),
            ));
        }
        let mut prev = f64::NEG_INFINITY;
        for (i, o) in spec.obstacles.iter().enumerate() {
            let v = o.station_m;
            if !(v.is_finite() && (0.0..=s).contains(&v)) {
                return Err(CourseError::invalid(
                    format!("obstacles[{i}].station_m"),
                    v,
                    format!("on the course, in [0, {}]", rig_config::fmt_num(s)),
                ));
            }
            if v <= prev {
                return Err(CourseError::invalid(
                    format!("obstacles[{i}].station_m"),
                    v,
                    format!(
                        "above the previous obstacle's {} (ascending)",
                        rig_config::fmt_num(prev)
                    ),
                ));
            }
            prev = v;
        }
        let start_forward = starts.iter().map(|(_, p)| p.forward()).collect();
        let course = Course {
            spec,
            starts,
            start_forward,
            length_m: s,
            min_radius_m: min_radius,
        };
        course.check_self_intersection()?;
        Ok(course)
    }

    /// Generates the course of `seed` under the rules of `cfg` (see docs/world.md, "The
    /// generator"): candidates are drawn from one SplitMix64 stream until one meets every
    /// rule, at most `cfg.max_attempts` of them.
    pub fn generate(cfg: &CourseSection, seed: u64) -> Result<Self, GenerateError> {
        let mut c = rig_config::Checker::new();
        rig_config::Validate::validate(cfg, &mut c);
        if let Some(i) = c.issues().first() {
            return Err(GenerateError::Config(format!("course.{i}")));
        }
        let mut rng = SplitMix64::new(seed);
        let mut last = String::from("no candidate was drawn");
        for _ in 0..cfg.max_attempts {
            match candidate(cfg, seed, &mut rng) {
                Ok(course) => return Ok(course),
                Err(why) => last = why,
            }
        }
        Err(GenerateError::Exhausted {
            seed,
            attempts: cfg.max_attempts,
            last,
        })
    }

    /// The course with only its first `k` obstacles (all of them if it has fewer): what
    /// [`Course::new`] gives for the spec with the obstacles truncated to `k`, without
    /// checking again what the truncation cannot change (the geometry, the band, the
    /// remaining obstacles' order).
    pub fn with_first_obstacles(&self, k: usize) -> Course {
        let mut c = self.clone();
        c.spec.obstacles.truncate(k);
        c
    }

    /// What the course is made of.
    pub fn spec(&self) -> &CourseSpec {
        &self.spec
    }

    /// The seed the course was generated from.
    pub fn seed(&self) -> u64 {
        self.spec.seed
    }

    /// The centreline's pieces.
    pub fn segments(&self) -> &[Segment] {
        &self.spec.segments
    }

    /// The obstacles, ascending in station.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.spec.obstacles
    }

    /// Total length of the centreline.
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// Half-width of the road and shoulder band.
    pub fn band_half_width_m(&self) -> f64 {
        0.5 * self.spec.road_width_m + self.spec.shoulder_width_m
    }

    /// Half-width of the road.
    pub fn road_half_width_m(&self) -> f64 {
        0.5 * self.spec.road_width_m
    }

    /// Radius of the obstacles.
    pub fn obstacle_radius_m(&self) -> f64 {
        0.5 * self.spec.obstacle_diameter_m
    }

    /// Smallest turn radius (infinite without turns).
    pub fn min_radius_m(&self) -> f64 {
        self.min_radius_m
    }

    /// Number of left and right turns (arcs of positive and negative curvature).
    pub fn turn_counts(&self) -> (usize, usize) {
        let left = self
            .segments()
            .iter()
            .filter(|s| s.curvature_per_m > 0.0)
            .count();
        let right = self
            .segments()
            .iter()
            .filter(|s| s.curvature_per_m < 0.0)
            .count();
        (left, right)
    }

    /// Start station and pose of each segment.
    pub fn segment_starts(&self) -> &[(f64, Pose)] {
        &self.starts
    }

    fn segment_at(&self, s: f64) -> usize {
        let i = self.starts.partition_point(|(s0, _)| *s0 <= s);
        i.saturating_sub(1).min(self.starts.len().saturating_sub(1))
    }

    /// The centreline's pose at station `s`. Beyond its ends the centreline continues
    /// straight along the end's heading (what the pursuit's look-ahead sees there).
    pub fn pose_at(&self, s: f64) -> Pose {
        if s <= 0.0 {
            return Segment::straight(0.0).advance(Pose::default(), s);
        }
        if s >= self.length_m {
            let end = self.end_pose();
            return Segment::straight(0.0).advance(end, s - self.length_m);
        }
        let i = self.segment_at(s);
        let (s0, p0) = self.starts[i];
        self.spec.segments[i].advance(p0, s - s0)
    }

    /// The pose at the end of the course.
    pub fn end_pose(&self) -> Pose {
        match (self.starts.last(), self.spec.segments.last()) {
            (Some((_, p)), Some(seg)) => seg.advance(*p, seg.length_m),
            _ => Pose::default(),
        }
    }

    /// The centreline's position at station `s`.
    pub fn point_at(&self, s: f64) -> Vec2 {
        self.pose_at(s).position()
    }

    /// The centreline's signed curvature at station `s` (0 beyond the ends).
    pub fn curvature_at(&self, s: f64) -> f64 {
        if !(0.0..self.length_m).contains(&s) {
            return 0.0;
        }
        self.spec.segments[self.segment_at(s)].curvature_per_m
    }

    /// The point `lateral_m` to the left of the centreline at station `s`.
    pub fn offset_point(&self, s: f64, lateral_m: f64) -> Vec2 {
        let p = self.pose_at(s);
        p.position() + p.left() * lateral_m
    }

    /// [`Course::offset_point`], bit for bit, for many stations close together (a search
    /// along the road): the segment is looked up through `cursor` (the last lookup's
    /// segment when `s` is still on it), a straight segment's heading vector is the one
    /// computed with the course, and on a turn the left vector is not formed for a zero
    /// offset (it would add ±0 to non-zero coordinates).
    pub fn offset_point_cached(&self, s: f64, lateral_m: f64, cursor: &mut SegmentCursor) -> Vec2 {
        // Stations outside the course (or NaN): the plain path.
        if !(s > 0.0 && s < self.length_m) {
            return self.offset_point(s, lateral_m);
        }
        let i = if cursor.lo <= s && s < cursor.hi {
            cursor.index
        } else {
            // starts ascends (every length > 0), so `segment_at(s)` is the segment whose
            // [start, next start) holds s.
            let i = self.segment_at(s);
            *cursor = SegmentCursor {
                index: i,
                lo: self.starts[i].0,
                hi: self.starts.get(i + 1).map_or(f64::INFINITY, |n| n.0),
            };
            i
        };
        let (s0, p0) = self.starts[i];
        let seg = &self.spec.segments[i];
        let t = s - s0;
        if seg.curvature_per_m == 0.0 {
            // Segment::advance on a straight, and the left vector of its (unchanged) heading.
            let f = self.start_forward[i];
            let p = Vec2::new(p0.x + t * f.x, p0.y + t * f.y);
            return p + Vec2::new(-f.y, f.x) * lateral_m;
        }
        let p = seg.advance(p0, t);
        if lateral_m == 0.0 && p.x != 0.0 && p.y != 0.0 && p.heading.is_finite() {
            // x + (±0) = x for x ≠ 0: the sum below, without its sine and cosine.
            return p.position();
        }
        p.position() + p.left() * lateral_m
    }

    /// Projects `p` onto the whole centreline, stations 0 to the length: the closest point
    /// over every segment (exact for lines and arcs). Inside the road and shoulder band the
    /// closest point is unique, because the band does not overlap itself (checked at
    /// construction), so this never jumps between distant parts of the course for a point
    /// on the band.
    pub fn project(&self, p: Vec2) -> Projection {
        self.project_range(p, 0.0, self.length_m)
    }

    /// Projects `p` onto the stretch of the centreline within `window_m` of `hint_m`: what a
    /// tracker uses with its last station as the hint, so that it cannot jump to another
    /// part of the course even far off the road. The window may reach beyond the course's
    /// ends, onto its straight continuations (stations below 0 or above the length).
    pub fn project_near(&self, p: Vec2, hint_m: f64, window_m: f64) -> Projection {
        let w = window_m.abs();
        self.project_range(p, hint_m - w, hint_m + w)
    }

    /// [`Course::pose_at`] and its pose's forward vector (a straight segment's computed
    /// with the course).
    fn pose_and_forward_at(&self, s: f64) -> (Pose, Vec2) {
        if s > 0.0 && s < self.length_m {
            let i = self.segment_at(s);
            let seg = &self.spec.segments[i];
            if seg.curvature_per_m == 0.0 {
                let (s0, p0) = self.starts[i];
                let f = self.start_forward[i];
                let t = s - s0;
                // Segment::advance on a straight.
                let pose = Pose {
                    x: p0.x + t * f.x,
                    y: p0.y + t * f.y,
                    heading: p0.heading,
                };
                return (pose, f);
            }
        }
        let pose = self.pose_at(s);
        (pose, pose.forward())
    }

    fn project_range(&self, p: Vec2, lo: f64, hi: f64) -> Projection {
        let mut best: Option<Projection> = None;
        let mut consider = |s: f64| {
            let (pose, f) = self.pose_and_forward_at(s);
            let d = p - pose.position();
            // pose.left() = (−f.y, f.x).
            let cand = Projection {
                station_m: s,
                lateral_m: Vec2::new(-f.y, f.x).dot(d),
                distance_m: d.norm(),
            };
            if best.is_none_or(|b| cand.distance_m < b.distance_m) {
                best = Some(cand);
            }
        };
        // The straight continuation before the start.
        if lo < 0.0 {
            let t = p.x.min(0.0).clamp(lo, 0.0);
            consider(t);
        }
        for (i, seg) in self.spec.segments.iter().enumerate() {
            let (s0, p0) = self.starts[i];
            let (a, b) = (s0.max(lo), (s0 + seg.length_m).min(hi));
            if a > b {
                continue;
            }
            let t = closest_on_segment(seg, p0, self.start_forward[i], p) + s0;
            consider(t.clamp(a, b));
        }
        if hi > self.length_m {
            let end = self.end_pose();
            let along = end.forward().dot(p - end.position());
            consider((self.length_m + along.max(0.0)).clamp(lo.max(self.length_m), hi));
        }
        best.unwrap_or(Projection {
            station_m: lo.max(0.0).min(self.length_m),
            lateral_m: 0.0,
            distance_m: f64::INFINITY,
        })
    }

    /// The obstacles visible from station `s`: an obstacle is perceptible once the vehicle
    /// is within `visibility_m` before it along the road (§3.2.4), and it stays so
    /// (behind the vehicle it is out of view anyway).
    pub fn visible_obstacles(&self, s: f64) -> impl Iterator<Item = (usize, &Obstacle)> {
        let vis = self.spec.visibility_m;
        self.spec
            .obstacles
            .iter()
            .enumerate()
            .filter(move |(_, o)| is_visible(o.station_m, s, vis))
    }

    /// The first obstacle whose centre is at or ahead of station `s`.
    pub fn next_obstacle(&self, s: f64) -> Option<(usize, &Obstacle)> {
        self.spec
            .obstacles
            .iter()
            .enumerate()
            .find(|(_, o)| o.station_m >= s)
    }

    /// The centreline sampled every [`CHECK_STEP_M`] (and at the end): station, point.
    pub fn samples(&self, step_m: f64) -> Vec<(f64, Vec2)> {
        let step = if step_m.is_finite() && step_m > 0.0 {
            step_m
        } else {
            CHECK_STEP_M
        };
        let n = (self.length_m / step).ceil() as usize;
        let mut out = Vec::with_capacity(n + 1);
        for i in 0..n {
            let s = i as f64 * step;
            out.push((s, self.point_at(s)));
        }
        out.push((self.length_m, self.point_at(self.length_m)));
        out
    }

    /// The band rule: any two centreline points at least π·R_min apart along the road
    /// (R_min the smallest turn radius) are at least 2·(road/2 + shoulder) +
    /// self_clearance_m (+ one sampling step) apart in the plane. Every pair of points at
    /// which the band could touch itself (a double normal of the centreline) turns through
    /// at least π between them, so lies at least π·R_min apart along it; pairs closer along
    /// the road cannot overlap because every radius exceeds the band's half-width.
    fn check_self_intersection(&self) -> Result<(), CourseError> {
        if !self.min_radius_m.is_finite() {
            return Ok(()); // a straight line never meets itself
        }
        let required = 2.0 * self.band_half_width_m() + self.spec.self_clearance_m + CHECK_STEP_M;
        let apart = PI * self.min_radius_m;
        let pts = self.samples(CHECK_STEP_M);
        let r2 = required * required;
        for (i, (sa, pa)) in pts.iter().enumerate() {
            for (sb, pb) in pts[i + 1..].iter() {
                if sb - sa < apart {
                    continue;
                }
                let d = *pb - *pa;
                let d2 = d.dot(d);
                if d2 < r2 {
                    return Err(CourseError::SelfIntersection {
                        station_a_m: *sa,
                        station_b_m: *sb,
                        distance_m: d2.sqrt(),
                        required_m: required,
                    });
                }
            }
        }
        Ok(())
    }
}

/// The visibility rule (§3.2.4): an obstacle at `obstacle_m` is perceptible from station
/// `vehicle_m` once `obstacle_m − vehicle_m ≤ visibility_m`.
pub fn is_visible(obstacle_m: f64, vehicle_m: f64, visibility_m: f64) -> bool {
    obstacle_m - vehicle_m <= visibility_m
}

/// Arc length along `seg` (starting at `p0`) of the point closest to `p`, unclamped for a
/// straight, clamped to the arc for a turn (a turn spans at most π).
/// `forward` is `p0.forward()` (computed with the course).
fn closest_on_segment(seg: &Segment, p0: Pose, forward: Vec2, p: Vec2) -> f64 {
    let k = seg.curvature_per_m;
    if k == 0.0 {
        return forward.dot(p - p0.position()).clamp(0.0, seg.length_m);
    }
    // Centre of the turn: 1/κ to the left of the start (p0.left() = (−f.y, f.x)).
    let centre = p0.position() + Vec2::new(-forward.y, forward.x) * (1.0 / k);
    let v = p - centre;
    if v.norm() == 0.0 {
        return 0.0;
    }
    // On the arc, p(t) − centre = −left(ψ(t))/κ, so the heading whose radius points at p is
    // ψ* with (−sin ψ*, cos ψ*) = −sign(κ) v/|v|.
    let sg = k.signum();
    let target = (sg * v.x).atan2(-sg * v.y);
    let mid_heading = p0.heading + 0.5 * k * seg.length_m;
    let dpsi = wrap_angle(target - mid_heading);
    (0.5 * seg.length_m + dpsi / k).clamp(0.0, seg.length_m)
}

/// `a` wrapped into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * PI;
    let mut x = a % two_pi;
    if x > PI {
        x -= two_pi;
    } else if x <= -PI {
        x += two_pi;
    }
    x
}

/// One candidate course from the stream, or why it was refused. The order of the draws is
/// part of the course's definition (docs/world.md): the turn directions (a Fisher-Yates
/// shuffle of the lefts then the rights), then per turn its radius and its angle, then one
/// share per straight, then the obstacles' intervals.
fn candidate(cfg: &CourseSection, seed: u64, rng: &mut SplitMix64) -> Result<Course, String> {
    let n_left = cfg.left_turns as usize;
    let n_turns = n_left + cfg.right_turns as usize;
    let mut dirs: Vec<bool> = (0..n_turns).map(|i| i < n_left).collect();
    rng.shuffle(&mut dirs);
    let turns: Vec<Segment> = dirs
        .iter()
        .map(|&left| {
            let r = rng.uniform(cfg.turn_radius_min_m, cfg.turn_radius_max_m);
            let a = rng.uniform(cfg.turn_angle_min_rad, cfg.turn_angle_max_rad);
            Segment::turn(r, a, left)
        })
        .collect();
    let shares: Vec<f64> = (0..=n_turns).map(|_| rng.next_f64()).collect();
    let mut gaps = Vec::with_capacity(cfg.obstacle_count as usize);
    gaps.push(rng.uniform(0.0, cfg.obstacle_spacing_max_m - cfg.obstacle_spacing_min_m));
    for _ in 1..cfg.obstacle_count {
        gaps.push(rng.uniform(cfg.obstacle_spacing_min_m, cfg.obstacle_spacing_max_m));
    }
    let turning: f64 = turns.iter().map(|t| t.length_m).sum();
    let free = cfg.length_m - turning - (n_turns as f64 + 1.0) * cfg.straight_min_m;
    if free < 0.0 {
        return Err(format!(
            "its turns take {turning:.1} m, leaving less than straight_min_m for each straight"
        ));
    }
    let total_share: f64 = shares.iter().sum();
    let mut segments = Vec::with_capacity(2 * n_turns + 1);
    let mut used = 0.0;
    for (i, share) in shares.iter().enumerate() {
        let frac = if total_share > 0.0 {
            share / total_share
        } else {
            1.0 / shares.len() as f64
        };
        let mut len = cfg.straight_min_m + free * frac;
        if i == n_turns {
            // The last straight takes what is left, so the total is the length.
            len = cfg.length_m - used;
        }
        if len > 0.0 {
            segments.push(Segment::straight(len));
            used += len;
        }
        if let Some(t) = turns.get(i) {
            segments.push(*t);
            used += t.length_m;
        }
    }
    let mut obstacles = Vec::with_capacity(gaps.len());
    let mut s = cfg.start_free_m;
    for g in gaps {
        s += g;
        obstacles.push(Obstacle { station_m: s });
    }
    if s + cfg.end_free_m > cfg.length_m {
        return Err(format!(
            "its last obstacle at {s:.1} m leaves less than end_free_m"
        ));
    }
    Course::new(CourseSpec {
        seed,
        road_width_m: cfg.road_width_m,
        shoulder_width_m: cfg.shoulder_width_m,
        obstacle_diameter_m: cfg.obstacle_diameter_m,
        obstacle_height_m: cfg.obstacle_height_m,
        visibility_m: cfg.visibility_m,
        self_clearance_m: cfg.self_clearance_m,
        segments,
        obstacles,
    })
    .map_err(|e| e.to_string())
}
