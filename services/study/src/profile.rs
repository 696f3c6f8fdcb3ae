//! Obstacle-frame profiles (the data of seed Fig. 3.5 and 3.9): a run's track resampled at
//! fixed offsets from each obstacle's centre station, so that the passes of many obstacles
//! can be laid over one another (docs/study.md, "profiles.csv").
//!
//! The offsets are k · `metrics.profile_step_m` for the integers k with
//! −`window_before_m` ≤ k · step ≤ `window_after_m`; at each, the lateral offset, τ_T and the
//! measured grip force are interpolated linearly in station between the two samples whose
//! stations bracket it (the 1 kHz samples are 1.3 cm apart at 13 m/s). The obstacles are
//! those [`obstacle_metrics`](crate::obstacle_metrics) measures: every obstacle whose window
//! the track reaches to its end. An offset no pair of samples brackets (a track that starts
//! inside the first window) is left out.
//!
//! Pure and deterministic: the same track gives the same bits.

use crate::{MetricsError, TrackSample, checked_last_station};
use rig_config::{GripRequest, RigConfig, Side};
use rig_world::{Course, RunPlan};

/// The window and step of the profiles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileWindow {
    /// `metrics.window_before_m`.
    pub before_m: f64,
    /// `metrics.window_after_m`.
    pub after_m: f64,
    /// `metrics.profile_step_m`.
    pub step_m: f64,
}

impl ProfileWindow {
    /// From a configuration's `[metrics]`.
    pub fn from_config(cfg: &RigConfig) -> Self {
        Self {
            before_m: cfg.metrics.window_before_m,
            after_m: cfg.metrics.window_after_m,
            step_m: cfg.metrics.profile_step_m,
        }
    }

    /// The offsets from the obstacle's centre, m, in increasing order (module docs). Empty
    /// for a step that is not positive and finite.
    pub fn offsets(&self) -> Vec<f64> {
        if !(self.step_m.is_finite() && self.step_m > 0.0) {
            return Vec::new();
        }
        // A small tolerance: a window that is a whole number of steps keeps its ends.
        let first = (-self.before_m / self.step_m - 1e-9).ceil() as i64;
        let last = (self.after_m / self.step_m + 1e-9).floor() as i64;
        (first..=last).map(|k| k as f64 * self.step_m).collect()
    }
}

/// One resampled point of a profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfilePoint {
    /// Station minus the obstacle's centre station, m.
    pub offset_m: f64,
    /// Lateral offset from the centreline, m, left positive.
    pub lateral_m: f64,
    /// τ_T, N·m.
    pub differential_torque_nm: f64,
    /// The measured grip force, N.
    pub grip_force_n: f64,
}

/// The profile of one obstacle, with what the run plan asked there.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleProfile {
    /// The obstacle's index along the road.
    pub index: u32,
    /// Its centre's station, m.
    pub station_m: f64,
    /// Same intent (the driver's and the automation's sides agree).
    pub cooperative: bool,
    /// The grip asked of the driver.
    pub grip: GripRequest,
    /// The side the participant was asked to pass on (the figures mirror the lateral offset
    /// and τ_T so that it is positive).
    pub human_side: Side,
    /// The points, in increasing offset.
    pub points: Vec<ProfilePoint>,
}

/// The track resampled at `centre_m + offset` for each of `offsets` (increasing), linearly
/// in station between the bracketing samples; offsets no pair of consecutive samples
/// brackets are left out. The track is taken in its order: on a track whose station goes
/// back and forth, the first bracket at or after the previous offset's is used.
pub fn resample(track: &[TrackSample], centre_m: f64, offsets: &[f64]) -> Vec<ProfilePoint> {
    let mut out = Vec::with_capacity(offsets.len());
    let mut i = 0usize;
    for &offset_m in offsets {
        let s = centre_m + offset_m;
        let start = i;
        let found = loop {
            let (Some(a), Some(b)) = (track.get(i), track.get(i + 1)) else {
                break None;
            };
            if a.station_m <= s && s <= b.station_m {
                break Some((a, b));
            }
            i += 1;
        };
        let Some((a, b)) = found else {
            // Not bracketed from here on: the next offset searches from the same place.
            i = start;
            continue;
        };
        let span = b.station_m - a.station_m;
        let u = if span > 0.0 {
            (s - a.station_m) / span
        } else {
            0.0
        };
        let lerp = |x: f64, y: f64| x + (y - x) * u;
        out.push(ProfilePoint {
            offset_m,
            lateral_m: lerp(a.lateral_m, b.lateral_m),
            differential_torque_nm: lerp(a.differential_torque_nm, b.differential_torque_nm),
            grip_force_n: lerp(a.grip_force_n, b.grip_force_n),
        });
    }
    out
}

/// The profile of every obstacle the track reaches past its window's end (module docs), in
/// the course's order.
pub fn obstacle_profiles(
    course: &Course,
    plan: &RunPlan,
    window: &ProfileWindow,
    track: &[TrackSample],
) -> Result<Vec<ObstacleProfile>, MetricsError> {
    let last_station = checked_last_station(course, plan, track)?;
    let offsets = window.offsets();
    let mut out = Vec::new();
    for (o, p) in course.obstacles().iter().zip(&plan.obstacles) {
        if last_station < o.station_m + window.after_m {
            continue;
        }
        // The samples from just before the window on: the search starts near it.
        let from = track
            .iter()
            .position(|s| s.station_m >= o.station_m - window.before_m)
            .map_or(0, |k| k.saturating_sub(1));
        out.push(ObstacleProfile {
            index: p.index,
            station_m: o.station_m,
            cooperative: p.cooperative,
            grip: p.grip,
            human_side: p.human_side,
            points: resample(&track[from..], o.station_m, &offsets),
        });
    }
    Ok(out)
}

/// The header of [`profile_csv_rows`]' rows.
pub const PROFILE_CSV_HEADER: &str = "run,participant,scheme,obstacle,cooperative,grip,human_side,offset_m,lateral_m,differential_torque_nm,grip_force_n";

/// The CSV rows of one obstacle's profile, each ending in a newline (floats in shortest
/// round-trip form).
pub fn profile_csv_rows(run: &str, participant: &str, scheme: &str, p: &ObstacleProfile) -> String {
    let grip = match p.grip {
        GripRequest::High => "high",
        GripRequest::Low => "low",
    };
    let side = match p.human_side {
        Side::Left => "left",
        Side::Right => "right",
    };
    let mut s = String::new();
    for q in &p.points {
        s.push_str(&format!(
            "{run},{participant},{scheme},{},{},{grip},{side},{},{},{},{}\n",
            p.index,
            u8::from(p.cooperative),
            q.offset_m,
            q.lateral_m,
            q.differential_torque_nm,
            q.grip_force_n
        ));
    }
    s
}
