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

use crate::course::Course;
use crate::geometry::Vec2;
use rig_config::{PursuitSection, Side};

/// One arc around one obstacle.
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
    /// u_c of the module docs.
    centre_u: f64,
    /// k.
    k: f64,
    /// ρ².
    rho2: f64,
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
        let (a, b, c) = (before, after, offset);
        let k = (c * c - a * b) / (2.0 * c);
        let half = 0.5 * (a + b);
        Self {
            obstacle,
            obstacle_m,
            side,
            start_m: obstacle_m - a,
            end_m: obstacle_m + b,
            centre_u: 0.5 * (b - a),
            k,
            rho2: half * half + k * k,
        }
    }

    /// |d(s)|: the arc's unsigned offset at station `s` (0 outside it).
    pub fn magnitude_at(&self, s: f64) -> f64 {
        if !(self.start_m..=self.end_m).contains(&s) {
            return 0.0;
        }
        let u = s - self.obstacle_m - self.centre_u;
        (self.k + (self.rho2 - u * u).max(0.0).sqrt()).max(0.0)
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
    /// The arc does not clear its obstacle by the footprint's half-width plus the margin.
    #[error(
        "the arc around obstacle {obstacle} passes {offset_m:.3} m from its centre at the footprint's ends, less than the {required_m:.3} m it needs (obstacle radius + footprint_width_m / 2 + clearance_margin_m)"
    )]
    Clearance {
        obstacle: usize,
        offset_m: f64,
        required_m: f64,
    },
    /// The arc leaves the road and shoulder band.
    #[error(
        "the arc around obstacle {obstacle} puts the footprint's edge {edge_m:.3} m from the centreline, beyond the band's {band_m:.3} m"
    )]
    OffBand {
        obstacle: usize,
        edge_m: f64,
        band_m: f64,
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

/// The centreline with an arc around each obstacle (or none: the lane-keeping path).
#[derive(Debug, Clone, PartialEq)]
pub struct ReferencePath {
    course: Course,
    arcs: Vec<AvoidArc>,
}

impl ReferencePath {
    /// The centreline itself (lane keeping, no obstacles avoided).
    pub fn centreline(course: &Course) -> Self {
        Self {
            course: course.clone(),
            arcs: Vec::new(),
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
        let r = course.obstacle_radius_m();
        let reach = r + 0.5 * cfg.footprint_length_m;
        if reach >= cfg.avoid_start_before_m.min(cfg.avoid_end_after_m) {
            return Err(PathError::Config {
                key: "avoid_start_before_m",
                value: rig_config::fmt_num(cfg.avoid_start_before_m),
                allowed: format!(
                    "with avoid_end_after_m above the obstacle's radius + footprint_length_m / 2 = {} m (the arc must span the footprint passing the obstacle)",
                    rig_config::fmt_num(reach)
                ),
            });
        }
        let required = cfg.required_clearance_m(course.spec().obstacle_diameter_m);
        let band = course.band_half_width_m();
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
            let least = arc
                .magnitude_at(o.station_m - reach)
                .min(arc.magnitude_at(o.station_m + reach))
                .min(arc.magnitude_at(o.station_m));
            if least.is_nan() || least < required {
                return Err(PathError::Clearance {
                    obstacle: i,
                    offset_m: least,
                    required_m: required,
                });
            }
            let most = arc.k + arc.rho2.sqrt(); // the circle's top, at u = u_c within [−a, b]
            let edge = most + 0.5 * cfg.footprint_width_m;
            if edge > band {
                return Err(PathError::OffBand {
                    obstacle: i,
                    edge_m: edge,
                    band_m: band,
                });
            }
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
            arcs,
        })
    }

    /// The course the path runs on.
    pub fn course(&self) -> &Course {
        &self.course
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
