//! The obstacle scenario of seed Fig. 4.2: a straight road, one obstacle on the centreline,
//! and the two ways around it, r_R (right, negative lateral offset) and r_L (left), each the
//! concave arc of chapter 3's reference path (rig-world's [`AvoidArc`], docs/world.md §2).
//! The vehicle drives at constant speed v_x, so the station is `s(t) = v_x t` and the paths
//! are functions of time.

use rig_config::{ConventionsSection, Side};
use rig_world::path::AvoidArc;

/// The scenario of one encounter.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    right: AvoidArc,
    left: AvoidArc,
    speed_m_per_s: f64,
    obstacle_station_m: f64,
    clearance_m: f64,
    end_station_m: f64,
}

impl Scenario {
    /// From `[conventions]` (validated) and the vehicle's speed v_x.
    pub fn new(cfg: &ConventionsSection, speed_m_per_s: f64) -> Self {
        let arc = |side| {
            AvoidArc::new(
                0,
                cfg.obstacle_station_m,
                side,
                cfg.path_before_m,
                cfg.path_after_m,
                cfg.path_offset_m,
            )
        };
        Self {
            right: arc(Side::Right),
            left: arc(Side::Left),
            speed_m_per_s,
            obstacle_station_m: cfg.obstacle_station_m,
            clearance_m: cfg.clearance_m(),
            end_station_m: cfg.obstacle_station_m + cfg.run_after_obstacle_m,
        }
    }

    /// Station at time `t` (s).
    #[inline]
    pub fn station_m(&self, t: f64) -> f64 {
        self.speed_m_per_s * t
    }

    /// `[r_R(t), r_L(t)]`.
    #[inline]
    pub fn references(&self, t: f64) -> [f64; 2] {
        let s = self.station_m(t);
        [self.right.offset_at(s), self.left.offset_at(s)]
    }

    /// Station of the obstacle.
    pub fn obstacle_station_m(&self) -> f64 {
        self.obstacle_station_m
    }

    /// Closest lateral distance to the obstacle's centre that is not a hit.
    pub fn clearance_m(&self) -> f64 {
        self.clearance_m
    }

    /// Duration of a run from station 0 to the end station.
    pub fn duration_s(&self) -> f64 {
        self.end_station_m / self.speed_m_per_s
    }
}
