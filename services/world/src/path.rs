//! The automation's reference path (seed §3.2.3): the centreline, modified by a concave arc
//! around each obstacle on the side the automation chose.
//!
//! The path is a lateral offset d(s) from the centreline as a function of the centreline's
//! station s; the point of the path at s is c(s) + d(s)·n(s) (n: the centreline's left
//! normal). Around an obstacle at station s_o, with a = `avoid_start_before_m`, b =
//! `avoid_end_after_m`, c = `avoid_offset_m` and σ = +1 (left) or −1 (right):
//!
//! ```text
//! d(s) = σ · ( k + sqrt(ρ² − (u − u_c)²) ),   u = s − s_o ∈ [−a, b], 0 elsewhere
//! u_c = (b − a)/2,  k = (c² − a·b)/(2c),  ρ² = ((a + b)/2)² + k²
//! ```
//!
//! the circle through (−a, 0), (b, 0) and (0, c) in the (s, d) plane: it leaves and rejoins
//! the centreline at the arc's ends and passes the obstacle at offset c. Seen from the
//! obstacle the arc is concave (it bends around it). With a = b it is symmetric and its
//! apex is at the obstacle.

use crate::course::{Course, SegmentCursor};
use crate::geometry::Vec2;
use rig_config::{ArcShape, PursuitSection, Side};

/// One arc around one obstacle: [`ArcShape`] (rig-config, the one definition the
/// configuration's checks use too) placed at the obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AvoidArc {
    /// Index of the obstacle in the course.
    pub obstacle: usize,
    /// Station of the obstacle.
    pub obstacle_m: f64,
    /// Side on which the path passes the obstacle.
    pub side: Side,
    /// Station where the arc leaves the centreline.
    pub start_m: f64,
    /// Station where it rejoins the centreline.
    pub end_m: f64,
    /// The arc's shape.
    pub shape: ArcShape,
}

impl AvoidArc {
    /// The arc for an obstacle at `obstacle_m`: leaves `before` m ahead of it, rejoins
    /// `after` m past it, passes it at `offset` m on `side`.
    pub fn new(
        obstacle: usize,
        obstacle_m: f64,
        side: Side,
        before: f64,
        after: f64,
        offset: f64,
    ) -> Self {
        Self {
            obstacle,
            obstacle_m,
            side,
            start_m: obstacle_m - before,
            end_m: obstacle_m + after,
            shape: ArcShape::new(before, after, offset),
        }
    }

    /// |d(s)|: the arc's unsigned offset at station `s` (0 outside it).
    pub fn magnitude_at(&self, s: f64) -> f64 {
        if !(self.start_m..=self.end_m).contains(&s) {
            return 0.0;
        }
        self.shape.magnitude(s - self.obstacle_m)
    }

    /// d(s), signed (left positive).
    pub fn offset_at(&self, s: f64) -> f64 {
        self.side.sign() * self.magnitude_at(s)
    }
}

/// Why a reference path cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathError {
    /// One side per obstacle is needed.
    #[error("{given} sides for {obstacles} obstacles: one side per obstacle")]
    SideCount { given: usize, obstacles: usize },
    /// A `[pursuit]` value cannot make an arc.
    #[error("pursuit.{key} = {value}: {allowed}")]
    Config {
        key: &'static str,
        value: String,
        allowed: String,
    },
    /// The arc starts before the course's start or ends after its end.
    #[error(
        "the arc around obstacle {obstacle} spans stations {start_m:.1}..{end_m:.1} m, not within the course's 0..{length_m:.1} m"
    )]
    OffCourse {
        obstacle: usize,
        start_m: f64,
        end_m: f64,
        length_m: f64,
    },
    /// Two arcs overlap.
    #[error(
        "the arcs around obstacles {first} and {second} overlap: the first ends at {end_m:.1} m, the second starts at {start_m:.1} m"
    )]
    Overlap {
        first: usize,
        second: usize,
        end_m: f64,
        start_m: f64,
    },
}

/// The arc of the last station looked up through it: arc `index` (or none, past the
/// last) is the first ending at or after every station in `(lo, hi]`.
#[derive(Debug, Clone, Copy)]
struct ArcCursor {
    index: usize,
    lo: f64,
    hi: f64,
}

/// Lookups of [`ReferencePath::point_at_cached`] kept between calls on one path (start each
/// search with `PathCursor::default()`).
#[derive(Debug, Clone, Copy)]
pub struct PathCursor {
    arc: ArcCursor,
    segment: SegmentCursor,
}

impl Default for PathCursor {
    fn default() -> Self {
        Self {
            // An empty interval: the first lookup misses.
            arc: ArcCursor {
                index: 0,
                lo: f64::INFINITY,
                hi: f64::NEG_INFINITY,
            },
            segment: SegmentCursor::default(),
        }
    }
}

/// The centreline with an arc around each obstacle (or none: the lane-keeping path).
#[derive(Debug, Clone, PartialEq)]
pub struct ReferencePath {
    course: Course,
    arcs: Vec<AvoidArc>,
    /// [`ReferencePath::slope_bound`].
    slope_bound: f64,
}

/// A bound on |dP/ds| of the path P(s) = c(s) + d(s)·n(s): |dP/ds| = |(1 − κd)·t + d'·n|
/// ≤ √((1 + κ_max·d_max)² + d'_max²), with |d'| largest at an arc's ends (|u − u_c| =
/// (a+b)/2, where √(ρ² − (a+b)²/4) = |k|), 1 % added for the rounding of the arcs'
/// parameters; infinite when an arc meets the centreline (nearly) square. Beyond the course's
/// ends the path is the centreline's straight continuation (|dP/ds| = 1).
fn slope_bound(course: &Course, arcs: &[AvoidArc]) -> f64 {
    let kappa = course
        .segments()
        .iter()
        .fold(0.0_f64, |m, s| m.max(s.curvature_per_m.abs()));
    let (mut d_max, mut slope_max) = (0.0_f64, 0.0_f64);
    for a in arcs {
        let sh = &a.shape;
        let half = 0.5 * (sh.before_m + sh.after_m);
        let rest = sh.rho2 - half * half;
        if !rest.is_finite() || rest <= 1e-6 * sh.rho2 {
            return f64::INFINITY;
        }
        d_max = d_max.max(sh.top().abs());
        slope_max = slope_max.max(half / rest.sqrt());
    }
    let b = ((1.0 + kappa * d_max).powi(2) + slope_max * slope_max).sqrt() * 1.01;
    if b.is_finite() { b } else { f64::INFINITY }
}

impl ReferencePath {
    /// The centreline itself (lane keeping, no obstacles avoided).
    pub fn centreline(course: &Course) -> Self {
        Self {
            course: course.clone(),
            arcs: Vec::new(),
            slope_bound: slope_bound(course, &[]),
        }
    }

    /// The centreline with an arc around obstacle i on `sides[i]`, shaped by `cfg`. Checks
    /// that each arc clears its obstacle by `cfg.required_clearance_m` over the whole
    /// footprint's length (the footprint centred on the path point, from r +
    /// footprint_length_m/2 before to as far after the obstacle), keeps the footprint on
    /// the road and shoulder band, lies on the course and does not overlap the next arc.
    pub fn around_obstacles(
        course: &Course,
        sides: &[Side],
        cfg: &PursuitSection,
    ) -> Result<Self, PathError> {
        let obstacles = course.obstacles();
        if sides.len() != obstacles.len() {
            return Err(PathError::SideCount {
                given: sides.len(),
                obstacles: obstacles.len(),
            });
        }
        let positive = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(PathError::Config {
                    key,
                    value: rig_config::fmt_num(v),
                    allowed: "finite and > 0".into(),
                })
            }
        };
        positive("avoid_start_before_m", cfg.avoid_start_before_m)?;
        positive("avoid_end_after_m", cfg.avoid_end_after_m)?;
        positive("avoid_offset_m", cfg.avoid_offset_m)?;
        positive("footprint_width_m", cfg.footprint_width_m)?;
        positive("footprint_length_m", cfg.footprint_length_m)?;
        let band = course.band_half_width_m();
        if let Some((key, value, allowed)) = cfg.arc_issue(course.spec().obstacle_diameter_m, band)
        {
            return Err(PathError::Config {
                key,
                value: rig_config::fmt_num(value),
                allowed,
            });
        }
        let mut arcs: Vec<AvoidArc> = Vec::with_capacity(obstacles.len());
        for (i, (o, side)) in obstacles.iter().zip(sides).enumerate() {
            let arc = AvoidArc::new(
                i,
                o.station_m,
                *side,
                cfg.avoid_start_before_m,
                cfg.avoid_end_after_m,
                cfg.avoid_offset_m,
            );
            if arc.start_m < 0.0 || arc.end_m > course.length_m() {
                return Err(PathError::OffCourse {
                    obstacle: i,
                    start_m: arc.start_m,
                    end_m: arc.end_m,
                    length_m: course.length_m(),
                });
            }
            if let Some(prev) = arcs.last().copied()
                && arc.start_m < prev.end_m
            {
                return Err(PathError::Overlap {
                    first: prev.obstacle,
                    second: i,
                    end_m: prev.end_m,
                    start_m: arc.start_m,
                });
            }
            arcs.push(arc);
        }
        Ok(Self {
            course: course.clone(),
            slope_bound: slope_bound(course, &arcs),
            arcs,
        })
    }

    /// The course the path runs on.
    pub fn course(&self) -> &Course {
        &self.course
    }

    /// A bound on how fast the path's point moves with the centreline's station, |dP/ds|
    /// (m/m; about 1 on the centreline, infinite when no bound is known).
    pub fn slope_bound(&self) -> f64 {
        self.slope_bound
    }

    /// The arcs, in station order.
    pub fn arcs(&self) -> &[AvoidArc] {
        &self.arcs
    }

    /// d(s): the path's signed lateral offset from the centreline at station `s`.
    pub fn offset_at(&self, s: f64) -> f64 {
        let i = self.arcs.partition_point(|a| a.end_m < s);
        match self.arcs.get(i) {
            Some(a) if a.start_m <= s => a.offset_at(s),
            _ => 0.0,
        }
    }

    /// The path's point at centreline station `s` (beyond the course's ends, on its
    /// straight continuation).
    pub fn point_at(&self, s: f64) -> Vec2 {
        self.course.offset_point(s, self.offset_at(s))
    }

    /// [`Self::point_at`], bit for bit, for many stations close together (a search along
    /// the path): the arc and the course's segment are looked up through `cursor`.
    pub fn point_at_cached(&self, s: f64, cursor: &mut PathCursor) -> Vec2 {
        let c = &mut cursor.arc;
        // The arc lookup of `offset_at`: the first arc ending at or after s. The arcs
        // ascend (they do not overlap, each ends after it starts), so that is arc i exactly
        // when s lies in (end of arc i−1, end of arc i].
        let i = if c.lo < s && s <= c.hi {
            c.index
        } else {
            let i = self.arcs.partition_point(|a| a.end_m < s);
            *c = ArcCursor {
                index: i,
                lo: i
                    .checked_sub(1)
                    .and_then(|j| self.arcs.get(j))
                    .map_or(f64::NEG_INFINITY, |a| a.end_m),
                hi: self.arcs.get(i).map_or(f64::INFINITY, |a| a.end_m),
            };
            i
        };
        let d = match self.arcs.get(i) {
            Some(a) if a.start_m <= s => a.offset_at(s),
            _ => 0.0,
        };
        self.course.offset_point_cached(s, d, &mut cursor.segment)
    }

    /// The path sampled every `step_m` from the start to the end of the course.
    pub fn polyline(&self, step_m: f64) -> Vec<Vec2> {
        let step = if step_m.is_finite() && step_m > 0.0 {
            step_m
        } else {
            1.0
        };
        let n = (self.course.length_m() / step).ceil() as usize;
        (0..=n)
            .map(|i| self.point_at((i as f64 * step).min(self.course.length_m())))
            .collect()
    }
}
