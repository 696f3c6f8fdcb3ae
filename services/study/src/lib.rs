//! The chapter-3 study's analysis (seed §3.2.5, Fig. 3.4; docs/study.md).
//!
//! [`obstacle_metrics`] turns a run's track (one [`TrackSample`] per recorded cycle: the
//! vehicle's pose, its course position and the differential torque τ_T) into the five
//! metrics of each obstacle, from the samples whose station lies in the window
//! `[station − metrics.window_before_m, station + metrics.window_after_m]`:
//!
//! * **hit**: the vehicle's footprint (`pursuit.footprint_length_m` × `footprint_width_m`,
//!   centred on the middle of the wheelbase) comes within the obstacle's radius of its
//!   centre at some sample of the window;
//! * **A and B**: the first and the last sample of the manoeuvre around the obstacle: the
//!   contiguous run of samples with |lateral offset| ≥ `metrics.departure_m` that contains
//!   the passage (the sample nearest the obstacle's station), or, when the vehicle passes the
//!   obstacle nearer the centreline than that, the last such run that began before the
//!   passage (Fig. 3.4a: where the path crosses the expanded boundary; "the vehicle starts
//!   maneuvering one meter away from the road's centerline"). Runs of a neighbouring
//!   obstacle's manoeuvre inside the window are not this obstacle's;
//! * **RMS lateral deviation**: the root mean square of the lateral offsets from A to B
//!   (both included), for avoided obstacles only (§3.3.1);
//! * **safe approach distance**: the obstacle's station minus A's, minus
//!   `metrics.safe_approach_margin_m` (15 m): negative when the manoeuvre began late;
//! * **peak excursion**: the largest |lateral offset| in the window (Fig. 3.4b);
//! * **peak differential torque**: the largest |τ_T| in the window.
//!
//! Without a crossing (the vehicle never left the centreline by `departure_m`) A, B, the RMS
//! and the approach distance are `None`. A window the track does not reach (a run cut short)
//! gives no metrics for that obstacle ([`MetricsError::NotReached`] is not an error of the
//! whole run: the obstacle is reported as not reached).
//!
//! [`profile`] resamples the track at fixed offsets from each obstacle (Fig. 3.5, 3.9).
//!
//! Pure and deterministic: the same track gives the same bits.

pub mod analysis;
pub mod profile;
pub mod stats;

pub use profile::{
    ObstacleProfile, PROFILE_CSV_HEADER, ProfilePoint, ProfileWindow, obstacle_profiles,
    profile_csv_rows,
};

use rig_config::{GripRequest, MetricsSection, RigConfig, Side};
use rig_world::{Course, Pose, Rect, RunPlan, Vec2};

/// One recorded cycle of a run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackSample {
    /// Time of the cycle, s.
    pub t_s: f64,
    /// The vehicle's centre of gravity and heading (course frame).
    pub pose: Pose,
    /// The rear axle's centreline station, m (the course position the world publishes).
    pub station_m: f64,
    /// The centre of gravity's lateral offset from the centreline, m, left positive.
    pub lateral_m: f64,
    /// τ_T, the differential (torque-sensor) torque, N·m.
    pub differential_torque_nm: f64,
    /// The measured grip force, N (the sensor sample the cycle's rig state used).
    pub grip_force_n: f64,
}

/// The five metrics of one obstacle (seed §3.2.5), with what the run plan asked there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleMetrics {
    /// The obstacle's index along the road.
    pub index: u32,
    /// Its centre's station, m.
    pub station_m: f64,
    /// What the plan asked of the driver, and the automation's side.
    pub human_side: Side,
    /// The automation's side.
    pub automation_side: Side,
    /// The grip asked of the driver.
    pub grip: GripRequest,
    /// Same intent (the two sides agree).
    pub cooperative: bool,
    /// The samples in the window.
    pub samples: usize,
    /// The footprint touched the obstacle.
    pub hit: bool,
    /// The smallest distance from the obstacle's centre to the footprint, m (below the
    /// radius: a hit).
    pub min_clearance_m: f64,
    /// Station of point A (first |lateral| ≥ departure), m.
    pub a_station_m: Option<f64>,
    /// Station of point B (last |lateral| ≥ departure), m.
    pub b_station_m: Option<f64>,
    /// RMS lateral deviation from A to B, m (avoided obstacles with a crossing only).
    pub rms_lateral_m: Option<f64>,
    /// The obstacle's station minus A's, m.
    pub approach_m: Option<f64>,
    /// `approach_m − metrics.safe_approach_margin_m`, m.
    pub safe_approach_m: Option<f64>,
    /// The largest |lateral offset| in the window, m.
    pub peak_excursion_m: f64,
    /// The lateral offset of the peak, m.
    pub peak_lateral_m: f64,
    /// The lateral offset at the passage (the sample nearest the obstacle's station; its
    /// sign is the side the vehicle passed on), m.
    pub passing_lateral_m: f64,
    /// The largest |τ_T| in the window, N·m.
    pub peak_differential_torque_nm: f64,
}

impl ObstacleMetrics {
    /// The side the vehicle passed on (the sign of the lateral offset at the passage).
    pub fn passed_side(&self) -> Side {
        if self.passing_lateral_m >= 0.0 {
            Side::Left
        } else {
            Side::Right
        }
    }
}

/// Why metrics cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// The plan does not fit the course.
    #[error("the run plan has {plan} obstacles, the course {course}")]
    Plan {
        /// Obstacles of the plan.
        plan: usize,
        /// Obstacles of the course.
        course: usize,
    },
    /// A sample is not finite (a damaged track).
    #[error("track sample {index} has a non-finite {field}")]
    NotFinite {
        /// Its index.
        index: usize,
        /// The field.
        field: &'static str,
    },
}

/// The geometry the metrics need from the configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricsGeometry {
    /// `[metrics]`.
    pub window_before_m: f64,
    /// `[metrics]`.
    pub window_after_m: f64,
    /// `[metrics]`.
    pub departure_m: f64,
    /// `[metrics]`.
    pub safe_approach_margin_m: f64,
    /// `pursuit.footprint_length_m`.
    pub footprint_length_m: f64,
    /// `pursuit.footprint_width_m`.
    pub footprint_width_m: f64,
    /// From the centre of gravity forward to the footprint's centre (half the difference
    /// of `vehicle.cg_to_front_axle_m` and `cg_to_rear_axle_m`), m.
    pub footprint_offset_m: f64,
}

impl MetricsGeometry {
    /// From a configuration.
    pub fn from_config(cfg: &RigConfig) -> Self {
        let m: &MetricsSection = &cfg.metrics;
        Self {
            window_before_m: m.window_before_m,
            window_after_m: m.window_after_m,
            departure_m: m.departure_m,
            safe_approach_margin_m: m.safe_approach_margin_m,
            footprint_length_m: cfg.pursuit.footprint_length_m,
            footprint_width_m: cfg.pursuit.footprint_width_m,
            footprint_offset_m: 0.5
                * (cfg.vehicle.cg_to_front_axle_m - cfg.vehicle.cg_to_rear_axle_m),
        }
    }

    fn footprint(&self, pose: Pose) -> Rect {
        let c = pose.position() + pose.forward() * self.footprint_offset_m;
        Rect {
            pose: Pose {
                x: c.x,
                y: c.y,
                heading: pose.heading,
            },
            length_m: self.footprint_length_m,
            width_m: self.footprint_width_m,
        }
    }
}

/// Checks that `plan` is `course`'s and `track` is finite; the track's last station.
pub(crate) fn checked_last_station(
    course: &Course,
    plan: &RunPlan,
    track: &[TrackSample],
) -> Result<f64, MetricsError> {
    if plan.obstacles.len() != course.obstacles().len() {
        return Err(MetricsError::Plan {
            plan: plan.obstacles.len(),
            course: course.obstacles().len(),
        });
    }
    check(track)?;
    Ok(track.iter().map(|s| s.station_m).fold(f64::MIN, f64::max))
}

fn check(track: &[TrackSample]) -> Result<(), MetricsError> {
    for (index, s) in track.iter().enumerate() {
        for (field, v) in [
            ("t_s", s.t_s),
            ("pose.x", s.pose.x),
            ("pose.y", s.pose.y),
            ("pose.heading", s.pose.heading),
            ("station_m", s.station_m),
            ("lateral_m", s.lateral_m),
            ("differential_torque_nm", s.differential_torque_nm),
            ("grip_force_n", s.grip_force_n),
        ] {
            if !v.is_finite() {
                return Err(MetricsError::NotFinite { index, field });
            }
        }
    }
    Ok(())
}

/// The metrics of every obstacle the track reaches past its window's end (module docs), in
/// the course's order. Obstacles whose window the track does not cover to its end are left
/// out (a run cut short).
pub fn obstacle_metrics(
    course: &Course,
    plan: &RunPlan,
    geometry: &MetricsGeometry,
    track: &[TrackSample],
) -> Result<Vec<ObstacleMetrics>, MetricsError> {
    let last_station = checked_last_station(course, plan, track)?;
    let radius = course.obstacle_radius_m();
    let mut out = Vec::with_capacity(plan.obstacles.len());
    for (o, p) in course.obstacles().iter().zip(&plan.obstacles) {
        let lo = o.station_m - geometry.window_before_m;
        let hi = o.station_m + geometry.window_after_m;
        if last_station < hi {
            continue;
        }
        let centre: Vec2 = course.point_at(o.station_m);
        let window: Vec<&TrackSample> = track
            .iter()
            .filter(|s| s.station_m >= lo && s.station_m <= hi)
            .collect();
        let mut min_clearance = f64::INFINITY;
        let (mut peak, mut peak_lat, mut peak_tau) = (0.0f64, 0.0f64, 0.0f64);
        for s in &window {
            min_clearance = min_clearance.min(geometry.footprint(s.pose).distance_to(centre));
            if s.lateral_m.abs() > peak {
                peak = s.lateral_m.abs();
                peak_lat = s.lateral_m;
            }
            peak_tau = peak_tau.max(s.differential_torque_nm.abs());
        }
        let hit = min_clearance < radius;
        let passage = window
            .iter()
            .enumerate()
            .min_by(|(_, x), (_, y)| {
                (x.station_m - o.station_m)
                    .abs()
                    .total_cmp(&(y.station_m - o.station_m).abs())
            })
            .map(|(i, _)| i);
        let passing_lateral = passage.map_or(0.0, |i| window[i].lateral_m);
        let (rms, a_station, b_station) =
            match passage.and_then(|p| manoeuvre(&window, p, geometry.departure_m)) {
                Some((a, b)) => {
                    let seg = &window[a..=b];
                    let ms = seg.iter().map(|s| s.lateral_m * s.lateral_m).sum::<f64>()
                        / seg.len() as f64;
                    (
                        (!hit).then_some(ms.sqrt()),
                        Some(window[a].station_m),
                        Some(window[b].station_m),
                    )
                }
                _ => (None, None, None),
            };
        let approach = a_station.map(|s| o.station_m - s);
        out.push(ObstacleMetrics {
            index: p.index,
            station_m: o.station_m,
            human_side: p.human_side,
            automation_side: p.automation_side,
            grip: p.grip,
            cooperative: p.cooperative,
            samples: window.len(),
            hit,
            min_clearance_m: min_clearance,
            a_station_m: a_station,
            b_station_m: b_station,
            rms_lateral_m: rms,
            approach_m: approach,
            safe_approach_m: approach.map(|d| d - geometry.safe_approach_margin_m),
            peak_excursion_m: peak,
            peak_lateral_m: peak_lat,
            passing_lateral_m: passing_lateral,
            peak_differential_torque_nm: peak_tau,
        });
    }
    Ok(out)
}

/// The manoeuvre around the passage `p` (module docs): the index range of the run of
/// samples with |lateral| ≥ `departure` that contains `p`, else of the last one that began
/// before `p`.
fn manoeuvre(window: &[&TrackSample], p: usize, departure: f64) -> Option<(usize, usize)> {
    let out = |i: usize| window[i].lateral_m.abs() >= departure;
    let run_end = |start: usize| {
        let mut e = start;
        while e + 1 < window.len() && out(e + 1) {
            e += 1;
        }
        e
    };
    if out(p) {
        let mut a = p;
        while a > 0 && out(a - 1) {
            a -= 1;
        }
        return Some((a, run_end(p)));
    }
    // The last run ending before the passage.
    let end = (0..p).rev().find(|&i| out(i))?;
    let mut a = end;
    while a > 0 && out(a - 1) {
        a -= 1;
    }
    Some((a, end))
}

/// The CSV header of [`csv_row`].
pub const CSV_HEADER: &str = "run,participant,scheme,obstacle,station_m,cooperative,grip,human_side,automation_side,hit,min_clearance_m,a_station_m,b_station_m,rms_lateral_m,approach_m,safe_approach_m,peak_excursion_m,passed_side,peak_differential_torque_nm";

fn side(s: Side) -> &'static str {
    match s {
        Side::Left => "left",
        Side::Right => "right",
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(String::new, |x| x.to_string())
}

/// One CSV row: the run's name, the participant, the scheme, then the metrics (empty cells
/// for `None`; floats in shortest round-trip form).
pub fn csv_row(run: &str, participant: &str, scheme: &str, m: &ObstacleMetrics) -> String {
    format!(
        "{run},{participant},{scheme},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        m.index,
        m.station_m,
        u8::from(m.cooperative),
        match m.grip {
            GripRequest::High => "high",
            GripRequest::Low => "low",
        },
        side(m.human_side),
        side(m.automation_side),
        u8::from(m.hit),
        m.min_clearance_m,
        opt(m.a_station_m),
        opt(m.b_station_m),
        opt(m.rms_lateral_m),
        opt(m.approach_m),
        opt(m.safe_approach_m),
        m.peak_excursion_m,
        side(m.passed_side()),
        m.peak_differential_torque_nm,
    )
}
