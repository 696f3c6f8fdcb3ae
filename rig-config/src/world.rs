//! The chapter-3 driving simulator's world: the course (seed §3.2.2, Fig. 3.3), the
//! automation's higher level (pure pursuit with concave arcs around the obstacles, §3.2.3)
//! and the protocol of Table 3.2 (§3.2.4). The library that uses them is `rig-world`
//! (`services/world`, docs/world.md).
//!
//! What the seed gives is marked with its section; the rest (turn radii and angles, straight
//! lengths, the obstacle-free zones, the arc's geometry, the look-ahead, the footprint) is not
//! in the seed and is this project's choice, documented in docs/world.md.

use crate::validate::fmt_num;
use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// Longest course any key accepts (10 km).
pub const COURSE_MAX_M: f64 = 10_000.0;
const COURSE_SOURCE: &str =
    "§3.2.2: 850 m; at most 10 km (a study run of ~90 s at 13 m/s is 1.2 km)";
const COUNT_SOURCE: &str = "§3.2.2: 5 left and 5 right turns, 10 obstacles; at most 100 each";

/// The course (seed §3.2.2, Fig. 3.3): a road of straights and constant-curvature turns,
/// generated from a seed by `rig-world`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CourseSection {
    /// Total length of the centreline (§3.2.2: 850 m).
    pub length_m: f64,
    /// Number of left turns (§3.2.2: 5).
    pub left_turns: u64,
    /// Number of right turns (§3.2.2: 5).
    pub right_turns: u64,
    /// Width of the paved road, centred on the centreline (§3.2.2: 8 m).
    pub road_width_m: f64,
    /// Width of each shoulder, beyond the road's edges (§3.2.2: 6 m).
    pub shoulder_width_m: f64,
    /// Smallest radius of a turn's centreline (not in seed).
    pub turn_radius_min_m: f64,
    /// Largest radius of a turn's centreline (not in seed).
    pub turn_radius_max_m: f64,
    /// Smallest heading change of one turn (not in seed).
    pub turn_angle_min_rad: f64,
    /// Largest heading change of one turn (not in seed).
    pub turn_angle_max_rad: f64,
    /// Shortest straight before, between and after the turns (not in seed).
    pub straight_min_m: f64,
    /// Smallest gap between the outer edges (shoulders) of two distinct parts of the course
    /// (not in seed): the road and shoulder band never overlaps itself, with this margin.
    pub self_clearance_m: f64,
    /// Candidate courses the generator draws before it gives up (each candidate that breaks
    /// a rule is redrawn from the same random stream).
    pub max_attempts: u64,
    /// Number of obstacles (§3.2.2: 10).
    pub obstacle_count: u64,
    /// Diameter of the cylindrical obstacles (§3.2.2: 2 m).
    pub obstacle_diameter_m: f64,
    /// Height of the obstacles (§3.2.2: 0.5 m; drawn only).
    pub obstacle_height_m: f64,
    /// Smallest arc-length interval between consecutive obstacles (§3.2.2: 40 m).
    pub obstacle_spacing_min_m: f64,
    /// Largest arc-length interval between consecutive obstacles (§3.2.2: 50 m).
    pub obstacle_spacing_max_m: f64,
    /// An obstacle becomes visible when the vehicle is this far before it, along the road
    /// (§3.2.4: 40 m, three seconds at 13 m/s).
    pub visibility_m: f64,
    /// Smallest station of the first obstacle: the obstacle-free zone after the start (not
    /// in seed). The first obstacle lies in [start_free_m, start_free_m + spacing_max −
    /// spacing_min].
    pub start_free_m: f64,
    /// Smallest distance from the last obstacle to the end of the course (not in seed).
    pub end_free_m: f64,
}

impl CourseSection {
    /// Half-width of the road and shoulder band (road_width/2 + shoulder_width).
    pub fn band_half_width_m(&self) -> f64 {
        0.5 * self.road_width_m + self.shoulder_width_m
    }

    /// The longest stretch the obstacles can take: the first one's latest station plus the
    /// largest intervals plus the end zone.
    pub fn obstacle_span_max_m(&self) -> f64 {
        let gaps = self.obstacle_count.saturating_sub(1) as f64;
        self.start_free_m
            + (self.obstacle_spacing_max_m - self.obstacle_spacing_min_m)
            + gaps * self.obstacle_spacing_max_m
            + self.end_free_m
    }
}

impl Validate for CourseSection {
    fn validate(&self, c: &mut Checker) {
        c.range("length_m", self.length_m, 10.0, COURSE_MAX_M, COURSE_SOURCE);
        c.int_range("left_turns", self.left_turns, 0, 100, COUNT_SOURCE);
        c.int_range("right_turns", self.right_turns, 0, 100, COUNT_SOURCE);
        c.range(
            "road_width_m",
            self.road_width_m,
            2.0,
            50.0,
            "§3.2.2: 8 m; a single lane is 3 m, a motorway 30 m",
        );
        c.range(
            "shoulder_width_m",
            self.shoulder_width_m,
            0.0,
            50.0,
            "§3.2.2: 6 m",
        );
        c.range(
            "turn_radius_min_m",
            self.turn_radius_min_m,
            1.0,
            COURSE_MAX_M,
            "not in seed: 40 m (4.2 m/s² at 13 m/s); above the band's half-width",
        );
        c.range(
            "turn_radius_max_m",
            self.turn_radius_max_m,
            1.0,
            COURSE_MAX_M,
            "not in seed: 80 m",
        );
        c.range(
            "turn_angle_min_rad",
            self.turn_angle_min_rad,
            1e-3,
            std::f64::consts::PI,
            "not in seed: 0.35 rad (20°); at most a U-turn",
        );
        c.range(
            "turn_angle_max_rad",
            self.turn_angle_max_rad,
            1e-3,
            std::f64::consts::PI,
            "not in seed: 1.22 rad (70°); at most a U-turn",
        );
        c.range(
            "straight_min_m",
            self.straight_min_m,
            0.0,
            COURSE_MAX_M,
            "not in seed: 10 m",
        );
        c.range(
            "self_clearance_m",
            self.self_clearance_m,
            0.0,
            1000.0,
            "not in seed: 5 m between the shoulders of two parts of the course",
        );
        c.int_range(
            "max_attempts",
            self.max_attempts,
            1,
            1_000_000,
            "not in seed: 10 000 candidates",
        );
        c.int_range("obstacle_count", self.obstacle_count, 1, 100, COUNT_SOURCE);
        c.range(
            "obstacle_diameter_m",
            self.obstacle_diameter_m,
            0.1,
            10.0,
            "§3.2.2: 2 m",
        );
        c.range(
            "obstacle_height_m",
            self.obstacle_height_m,
            0.01,
            10.0,
            "§3.2.2: 0.5 m",
        );
        c.range(
            "obstacle_spacing_min_m",
            self.obstacle_spacing_min_m,
            1.0,
            COURSE_MAX_M,
            "§3.2.2: 40 m",
        );
        c.range(
            "obstacle_spacing_max_m",
            self.obstacle_spacing_max_m,
            1.0,
            COURSE_MAX_M,
            "§3.2.2: 50 m",
        );
        c.range(
            "visibility_m",
            self.visibility_m,
            1.0,
            1000.0,
            "§3.2.4: 40 m (3 s at 13 m/s)",
        );
        c.range(
            "start_free_m",
            self.start_free_m,
            0.0,
            COURSE_MAX_M,
            "not in seed: 60 m (4.6 s at 13 m/s to settle)",
        );
        c.range(
            "end_free_m",
            self.end_free_m,
            0.0,
            COURSE_MAX_M,
            "not in seed: 30 m",
        );
        // Rules between the keys of the section.
        let half = self.band_half_width_m();
        c.require(
            self.turn_radius_min_m > half,
            "turn_radius_min_m",
            fmt_num(self.turn_radius_min_m),
            &format!(
                "above the band's half-width road_width_m/2 + shoulder_width_m = {} (the inner shoulder of a tighter turn folds over itself)",
                fmt_num(half)
            ),
        );
        c.require(
            self.turn_radius_min_m <= self.turn_radius_max_m,
            "turn_radius_min_m",
            fmt_num(self.turn_radius_min_m),
            &format!(
                "at most turn_radius_max_m = {}",
                fmt_num(self.turn_radius_max_m)
            ),
        );
        c.require(
            self.turn_angle_min_rad <= self.turn_angle_max_rad,
            "turn_angle_min_rad",
            fmt_num(self.turn_angle_min_rad),
            &format!(
                "at most turn_angle_max_rad = {}",
                fmt_num(self.turn_angle_max_rad)
            ),
        );
        c.require(
            self.obstacle_spacing_min_m <= self.obstacle_spacing_max_m,
            "obstacle_spacing_min_m",
            fmt_num(self.obstacle_spacing_min_m),
            &format!(
                "at most obstacle_spacing_max_m = {}",
                fmt_num(self.obstacle_spacing_max_m)
            ),
        );
        let turns = (self.left_turns + self.right_turns) as f64;
        let least = turns * self.turn_radius_min_m * self.turn_angle_min_rad
            + (turns + 1.0) * self.straight_min_m;
        c.require(
            least <= self.length_m,
            "length_m",
            fmt_num(self.length_m),
            &format!(
                "at least the shortest course the turn and straight keys allow, (left_turns + right_turns) · turn_radius_min_m · turn_angle_min_rad + (turns + 1) · straight_min_m = {} m",
                fmt_num(least)
            ),
        );
        let span = self.obstacle_span_max_m();
        c.require(
            span <= self.length_m,
            "length_m",
            fmt_num(self.length_m),
            &format!(
                "at least the obstacles' longest stretch, start_free_m + (spacing_max − spacing_min) + (obstacle_count − 1) · obstacle_spacing_max_m + end_free_m = {} m",
                fmt_num(span)
            ),
        );
    }
}

/// The automation's higher level (seed §3.2.3): pure pursuit on a reference path that is the
/// centreline with a concave arc around each obstacle on the side the automation chose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PursuitSection {
    /// Look-ahead distance L_d: the goal point lies on the reference path this far (straight
    /// line) from the rear axle (not in seed).
    pub look_ahead_m: f64,
    /// The arc around an obstacle leaves the centreline this far (arc length) before the
    /// obstacle's station (not in seed).
    pub avoid_start_before_m: f64,
    /// The arc joins the centreline again this far after the obstacle's station (not in
    /// seed).
    pub avoid_end_after_m: f64,
    /// Lateral offset of the arc from the centreline at the obstacle's station (not in seed).
    pub avoid_offset_m: f64,
    /// Margin beyond the vehicle's half-width by which the vehicle must clear an obstacle
    /// (not in seed).
    pub clearance_margin_m: f64,
    /// Width of the vehicle's footprint, for the clearance (seed §3.2.2's HMMWV: 2.16 m).
    pub footprint_width_m: f64,
    /// Length of the vehicle's footprint, centred on the middle of the wheelbase (seed
    /// §3.2.2's HMMWV: 4.57 m).
    pub footprint_length_m: f64,
}

impl PursuitSection {
    /// The smallest distance between the vehicle's footprint and an obstacle's centre:
    /// the obstacle's radius + the footprint's half-width + the margin.
    pub fn required_clearance_m(&self, obstacle_diameter_m: f64) -> f64 {
        0.5 * obstacle_diameter_m + 0.5 * self.footprint_width_m + self.clearance_margin_m
    }
}

/// The concave arc around an obstacle (docs/world.md §2): the circle through (−a, 0), (b, 0)
/// and (0, c) in the (station from the obstacle, lateral offset) plane, with a =
/// `avoid_start_before_m`, b = `avoid_end_after_m`, c = `avoid_offset_m`:
/// `d(u) = k + √(ρ² − (u − u_c)²)` for u ∈ [−a, b], `u_c = (b − a)/2`, `k = (c² − ab)/(2c)`,
/// `ρ² = ((a + b)/2)² + k²`. It leaves and rejoins the centreline only when `c² ≤ ab` (k ≤ 0:
/// at most a semicircle); [`PursuitSection::arc_issue`] checks that and the rest. One
/// definition for the configuration's checks and rig-world's path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcShape {
    /// a.
    pub before_m: f64,
    /// b.
    pub after_m: f64,
    /// u_c.
    pub centre_u: f64,
    /// k.
    pub k: f64,
    /// ρ².
    pub rho2: f64,
}

impl ArcShape {
    /// The arc of `before`, `after` and `offset` (see the type's docs).
    pub fn new(before: f64, after: f64, offset: f64) -> Self {
        let (a, b, c) = (before, after, offset);
        let k = (c * c - a * b) / (2.0 * c);
        let half = 0.5 * (a + b);
        Self {
            before_m: a,
            after_m: b,
            centre_u: 0.5 * (b - a),
            k,
            rho2: half * half + k * k,
        }
    }

    /// |d(u)| at `u` m from the obstacle (0 outside [−a, b]).
    pub fn magnitude(&self, u: f64) -> f64 {
        if !(-self.before_m..=self.after_m).contains(&u) {
            return 0.0;
        }
        let v = u - self.centre_u;
        (self.k + (self.rho2 - v * v).max(0.0).sqrt()).max(0.0)
    }

    /// The largest |d|, at u = u_c.
    pub fn top(&self) -> f64 {
        self.k + self.rho2.sqrt()
    }
}

impl PursuitSection {
    /// The arc of this section.
    pub fn arc(&self) -> ArcShape {
        ArcShape::new(
            self.avoid_start_before_m,
            self.avoid_end_after_m,
            self.avoid_offset_m,
        )
    }

    /// What is wrong with this section's arc around an obstacle of `obstacle_diameter_m`
    /// on a band of half-width `band_half_width_m`, as (key, value, why), or `None`: it must
    /// meet the centreline at both ends (`avoid_offset_m² ≤ avoid_start_before_m ·
    /// avoid_end_after_m`), span the footprint passing the obstacle (the obstacle's radius +
    /// `footprint_length_m / 2` below both a and b), clear the obstacle by
    /// [`Self::required_clearance_m`] over that whole stretch, and keep the footprint on the
    /// band.
    pub fn arc_issue(
        &self,
        obstacle_diameter_m: f64,
        band_half_width_m: f64,
    ) -> Option<(&'static str, f64, String)> {
        let (a, b, c) = (
            self.avoid_start_before_m,
            self.avoid_end_after_m,
            self.avoid_offset_m,
        );
        if c * c > a * b {
            return Some((
                "avoid_offset_m",
                c,
                format!(
                    "at most √(avoid_start_before_m · avoid_end_after_m) = {} m (beyond it the arc is more than a semicircle and does not rejoin the centreline)",
                    crate::fmt_num((a * b).sqrt())
                ),
            ));
        }
        let reach = 0.5 * obstacle_diameter_m + 0.5 * self.footprint_length_m;
        if reach >= a.min(b) {
            return Some((
                "avoid_start_before_m",
                a,
                format!(
                    "with avoid_end_after_m above the obstacle's radius + footprint_length_m / 2 = {} m (the arc must span the footprint passing the obstacle)",
                    crate::fmt_num(reach)
                ),
            ));
        }
        let arc = self.arc();
        let required = self.required_clearance_m(obstacle_diameter_m);
        let least = arc
            .magnitude(-reach)
            .min(arc.magnitude(reach))
            .min(arc.magnitude(0.0));
        if least.is_nan() || least < required {
            return Some((
                "avoid_offset_m",
                c,
                format!(
                    "such that the arc stays {} m (obstacle radius + footprint_width_m / 2 + clearance_margin_m) from the obstacle's centre while the footprint passes it (±{} m); it is {} m there",
                    crate::fmt_num(required),
                    crate::fmt_num(reach),
                    crate::fmt_num(least)
                ),
            ));
        }
        let edge = arc.top() + 0.5 * self.footprint_width_m;
        if edge > band_half_width_m {
            return Some((
                "avoid_offset_m",
                c,
                format!(
                    "such that the arc's top + footprint_width_m / 2 = {} m stays within the road and shoulder band's {} m",
                    crate::fmt_num(edge),
                    crate::fmt_num(band_half_width_m)
                ),
            ));
        }
        None
    }
}

impl Validate for PursuitSection {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "look_ahead_m",
            self.look_ahead_m,
            0.5,
            100.0,
            "not in seed: 6 m (0.46 s at 13 m/s); pure pursuit needs L_d > 0",
        );
        c.range(
            "avoid_start_before_m",
            self.avoid_start_before_m,
            1.0,
            1000.0,
            "not in seed: 20 m, within the 40 m visibility of §3.2.4",
        );
        c.range(
            "avoid_end_after_m",
            self.avoid_end_after_m,
            1.0,
            1000.0,
            "not in seed: 20 m",
        );
        c.range(
            "avoid_offset_m",
            self.avoid_offset_m,
            0.1,
            50.0,
            "not in seed: 3 m, the road's 8 m leave 4 m on each side of the centreline",
        );
        c.range(
            "clearance_margin_m",
            self.clearance_margin_m,
            0.0,
            10.0,
            "not in seed: 0.5 m",
        );
        c.range(
            "footprint_width_m",
            self.footprint_width_m,
            0.5,
            5.0,
            "§3.2.2: an HMMWV, 2.16 m wide",
        );
        c.range(
            "footprint_length_m",
            self.footprint_length_m,
            1.0,
            20.0,
            "§3.2.2: an HMMWV, 4.57 m long",
        );
    }
}

/// A side of an obstacle (as the driver sees it, looking along the road).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Side {
    /// Pass the obstacle on its left (positive lateral offset).
    Left,
    /// Pass the obstacle on its right (negative lateral offset).
    Right,
}

impl Side {
    /// The other side.
    pub fn opposite(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }

    /// +1 for left, −1 for right: the sign of the lateral offset (left of the heading is
    /// positive, as the plant's vehicle model counts y and ψ).
    pub fn sign(self) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }
}

/// The grip (impedance) level asked of the driver at an obstacle (§3.2.4: high or low).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GripRequest {
    /// Hold the wheel tightly.
    High,
    /// Hold the wheel loosely.
    Low,
}

/// One cell of Table 3.2: `count` obstacles per run where the driver is asked to pass on
/// `human_side` with `grip`; `cooperative` (same intent) means the automation goes the same
/// way, otherwise the opposite way.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolCell {
    /// Same intent (cooperative) or reverse intent (uncooperative).
    pub cooperative: bool,
    /// The grip level asked of the driver.
    pub grip: GripRequest,
    /// Table 3.2's "Direction": the side asked of the driver.
    pub human_side: Side,
    /// Table 3.2's "Sub-repetition": obstacles of this kind per run.
    pub count: u64,
}

impl ProtocolCell {
    /// The automation's side: the driver's when cooperative, the other one otherwise.
    pub fn automation_side(&self) -> Side {
        if self.cooperative {
            self.human_side
        } else {
            self.human_side.opposite()
        }
    }
}

/// The protocol of seed Table 3.2 (§3.2.4): which obstacles of a run ask what of the
/// driver. The cells' counts add up to `course.obstacle_count`; their order is shuffled per
/// run from the run's seed (`rig-world`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolSection {
    /// The cells of Table 3.2.
    pub cells: Vec<ProtocolCell>,
}

impl ProtocolSection {
    /// Obstacles per run over all cells.
    pub fn total(&self) -> u64 {
        self.cells
            .iter()
            .fold(0u64, |acc, c| acc.saturating_add(c.count))
    }
}

impl Validate for ProtocolSection {
    fn validate(&self, c: &mut Checker) {
        c.rule(
            !self.cells.is_empty(),
            "cells",
            self.cells.len(),
            "at least one cell",
            "Table 3.2 has eight",
        );
        for (i, cell) in self.cells.iter().enumerate() {
            c.section(&format!("cells[{i}]"), |c| {
                c.int_range(
                    "count",
                    cell.count,
                    1,
                    100,
                    "Table 3.2's sub-repetitions: 1 or 2; at most the 100 obstacles a course may have",
                );
            });
            for (j, other) in self.cells.iter().enumerate().take(i) {
                c.require(
                    !(other.cooperative == cell.cooperative
                        && other.grip == cell.grip
                        && other.human_side == cell.human_side),
                    &format!("cells[{i}]"),
                    format!(
                        "{:?}/{:?}/{:?}",
                        cell.cooperative, cell.grip, cell.human_side
                    ),
                    &format!("a kind not already listed (cells[{j}] has it: merge their counts)"),
                );
            }
        }
    }
}

/// The per-obstacle performance metrics of seed §3.2.5 (Fig. 3.4): the window around each
/// obstacle and the thresholds that define its points A and B.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricsSection {
    /// The window starts this far before the obstacle's centre, along the road (m).
    pub window_before_m: f64,
    /// ... and ends this far after it (m).
    pub window_after_m: f64,
    /// |lateral offset| from the centreline at which the vehicle counts as manoeuvring:
    /// the first crossing in the window is point A, the last point B (m).
    pub departure_m: f64,
    /// Subtracted from the raw approach distance (obstacle centre − A) to give the safe
    /// approach distance (m).
    pub safe_approach_margin_m: f64,
    /// The step of the obstacle-frame profiles `rig study` writes (`runs/<run>.profile.csv`,
    /// Fig. 3.5 and 3.9's analogues): the track resampled every this many metres of station
    /// from `window_before_m` before the obstacle's centre to `window_after_m` after it (m).
    pub profile_step_m: f64,
}

const METRICS_SOURCE: &str = "§3.2.5 (line 1014-1019)";

impl Validate for MetricsSection {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "window_before_m",
            self.window_before_m,
            1.0,
            200.0,
            "§3.2.5: 25 m before the obstacle",
        );
        c.range(
            "window_after_m",
            self.window_after_m,
            1.0,
            200.0,
            "§3.2.5: 25 m after the obstacle",
        );
        c.range(
            "departure_m",
            self.departure_m,
            0.01,
            10.0,
            "§3.2.5: one meter away from the road's centerline",
        );
        c.range(
            "safe_approach_margin_m",
            self.safe_approach_margin_m,
            0.0,
            200.0,
            METRICS_SOURCE,
        );
        c.range(
            "profile_step_m",
            self.profile_step_m,
            0.01,
            10.0,
            "not in seed: the resampling step of the obstacle-frame profiles (Fig. 3.5, 3.9)",
        );
    }
}
