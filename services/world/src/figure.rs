//! The course figure of seed Fig. 3.3 with a run plan: the automation's reference path
//! (dotted black), the driver's instructed path (dotted blue) and the kinematic vehicle's
//! closed-loop trajectory when the automation drives alone (green). Shared by `rig course
//! draw` and the `draw_course` example.

use rig_config::RigConfig;

use crate::{
    Course, DrawOptions, Overlay, PathError, PurePursuit, PursuitError, ReferencePath, RunPlan,
    SimOptions, Trace, simulate,
};

/// Why the figure's paths could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// A reference path (an arc that does not fit).
    #[error("reference path: {0}")]
    Path(#[from] PathError),
    /// The pursuit's or the vehicle's parameters.
    #[error("pursuit: {0}")]
    Pursuit(#[from] PursuitError),
}

/// What [`study_overlays`] drew, for a caption.
#[derive(Debug, Clone)]
pub struct FigureSummary {
    /// The automation driving alone on its reference path.
    pub trace: Trace,
    /// The smallest footprint-to-obstacle gap of that run (m).
    pub smallest_gap_m: f64,
}

/// The overlays of a course figure for `plan`: the driver's instructed path, the
/// automation's reference path and its closed-loop trajectory (in that drawing order).
pub fn study_overlays(
    course: &Course,
    plan: &RunPlan,
    cfg: &RigConfig,
) -> Result<(Vec<Overlay>, FigureSummary), FigureError> {
    let automation =
        ReferencePath::around_obstacles(course, &plan.automation_sides(), &cfg.pursuit)?;
    let human = ReferencePath::around_obstacles(course, &plan.human_sides(), &cfg.pursuit)?;
    let pursuit = PurePursuit::from_config(&cfg.pursuit, &cfg.vehicle)?;
    let trace = simulate(
        &automation,
        &pursuit,
        &cfg.vehicle,
        &cfg.pursuit,
        SimOptions {
            dt_s: 0.01,
            max_time_s: 2.0 * course.length_m() / cfg.vehicle.speed_m_per_s,
        },
    )?;
    let smallest_gap_m = trace
        .obstacle_gaps_m
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let overlays = vec![
        Overlay {
            points: human.polyline(0.5),
            colour: [40, 90, 220],
            dashed: true,
            width_px: 1,
        },
        Overlay {
            points: trace.samples.iter().map(|s| s.pose.position()).collect(),
            colour: [40, 200, 60],
            dashed: false,
            width_px: 2,
        },
        Overlay {
            points: automation.polyline(0.5),
            colour: [0, 0, 0],
            dashed: true,
            width_px: 1,
        },
    ];
    Ok((
        overlays,
        FigureSummary {
            trace,
            smallest_gap_m,
        },
    ))
}

/// Drawing options at `px_per_m` with the figure's overlays (none without a plan).
pub fn figure_options(
    course: &Course,
    plan: Option<&RunPlan>,
    cfg: &RigConfig,
    px_per_m: f64,
) -> Result<(DrawOptions, Option<FigureSummary>), FigureError> {
    let mut opts = DrawOptions {
        px_per_m,
        ..DrawOptions::default()
    };
    let summary = match plan {
        Some(p) => {
            let (overlays, s) = study_overlays(course, p, cfg)?;
            opts.overlays = overlays;
            Some(s)
        }
        None => None,
    };
    Ok((opts, summary))
}
