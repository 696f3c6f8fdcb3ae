//! Convention maps (seed Fig. 4.4): V_coop and V_comp of a closed-loop encounter over a grid
//! of (w_HR, w_AR) ∈ [0, 1]², with w_HL = 1 − w_HR, w_AL = 1 − w_AR and w_θ from
//! `[conventions]`, for each lower-level mode. Every grid point is an independent encounter;
//! they run on `threads` worker threads that take points from a shared counter, and the
//! result is in grid order whatever the thread count (each point is deterministic).

use crate::agent::Weights;
use crate::classify::Interaction;
use crate::encounter::Encounter;
use crate::nash::NashError;
use rig_config::{InteractionMode, RigConfig};
use std::io::Write;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// What to map.
#[derive(Debug, Clone, PartialEq)]
pub struct MapRequest {
    /// The modes (Fig. 4.4's columns).
    pub modes: Vec<InteractionMode>,
    /// Grid points per axis (≥ 2): w = i/(points − 1).
    pub points: usize,
    /// Worker threads (≥ 1).
    pub threads: usize,
}

/// One grid point's encounter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapPoint {
    /// The mode.
    pub mode: InteractionMode,
    /// w_HR.
    pub human_right: f64,
    /// w_AR.
    pub automation_right: f64,
    /// V_coop: mean J_coop over the encounter.
    pub cooperative: f64,
    /// V_comp: mean J_comp.
    pub competitive: f64,
    /// §4.3.1's behaviour of the weights.
    pub interaction: Interaction,
    /// Whether the vehicle hit the obstacle.
    pub hit: bool,
    /// y_V at the obstacle (m).
    pub lateral_at_obstacle_m: f64,
    /// max |τ_T| (N·m).
    pub peak_sensor_torque_nm: f64,
    /// RMS τ_T (N·m).
    pub rms_sensor_torque_nm: f64,
    /// Most Nash rounds in one step.
    pub max_nash_iterations: u32,
    /// Steps whose Nash iteration did not converge.
    pub unconverged_steps: usize,
    /// Largest Nash residual.
    pub max_residual: f64,
}

/// The grid's weights: `i/(points − 1)`, i = 0 … points − 1.
pub fn grid(points: usize) -> Vec<f64> {
    let n = points.max(2);
    (0..n).map(|i| i as f64 / (n - 1) as f64).collect()
}

/// One encounter of the map.
pub fn map_point(
    cfg: &RigConfig,
    mode: InteractionMode,
    human_right: f64,
    automation_right: f64,
) -> Result<MapPoint, NashError> {
    let effort = cfg.conventions.effort_weight_per_rad2;
    let e = Encounter::new(
        cfg,
        mode,
        Weights::from_right(human_right, effort),
        Weights::from_right(automation_right, effort),
    )?;
    let interaction = e.classification();
    let o = e.run()?;
    Ok(MapPoint {
        mode,
        human_right,
        automation_right,
        cooperative: o.mean_cooperative,
        competitive: o.mean_competitive,
        interaction,
        hit: o.hit,
        lateral_at_obstacle_m: o.lateral_at_obstacle_m,
        peak_sensor_torque_nm: o.peak_sensor_torque_nm,
        rms_sensor_torque_nm: o.rms_sensor_torque_nm,
        max_nash_iterations: o.max_nash_iterations,
        unconverged_steps: o.unconverged_steps,
        max_residual: o.max_residual,
    })
}

/// The whole map, mode by mode, w_HR-major; `progress(done, total)` after every point.
pub fn convention_map(
    cfg: &RigConfig,
    req: &MapRequest,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<MapPoint>, NashError> {
    let g = grid(req.points);
    let jobs: Vec<(InteractionMode, f64, f64)> = req
        .modes
        .iter()
        .flat_map(|&m| {
            g.iter()
                .flat_map(move |&h| grid(req.points).into_iter().map(move |a| (m, h, a)))
        })
        .collect();
    let total = jobs.len();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<MapPoint, NashError>>>> = Mutex::new(vec![None; total]);
    std::thread::scope(|s| {
        for _ in 0..req.threads.max(1).min(total.max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(m, h, a)) = jobs.get(i) else { break };
                    let r = map_point(cfg, m, h, a);
                    let failed = r.is_err();
                    if let Ok(mut v) = results.lock() {
                        v[i] = Some(r);
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                    if failed {
                        // Stop handing out work; the error is reported below.
                        next.store(total, Ordering::Relaxed);
                    }
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_default();
    let mut out = Vec::with_capacity(total);
    for r in results.into_iter().flatten() {
        out.push(r?);
    }
    Ok(out)
}

/// The CSV header of [`write_csv`].
pub const CSV_HEADER: &str = "mode,w_hr,w_ar,v_coop,v_comp,interaction,hit,lateral_at_obstacle_m,peak_tau_t_nm,rms_tau_t_nm,max_nash_iterations,unconverged_steps,max_residual";

/// Writes the points as CSV (one row each, [`CSV_HEADER`] first).
pub fn write_csv(points: &[MapPoint], mut w: impl Write) -> std::io::Result<()> {
    writeln!(w, "{CSV_HEADER}")?;
    for p in points {
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            p.mode.name(),
            p.human_right,
            p.automation_right,
            p.cooperative,
            p.competitive,
            p.interaction.name(),
            p.hit,
            p.lateral_at_obstacle_m,
            p.peak_sensor_torque_nm,
            p.rms_sensor_torque_nm,
            p.max_nash_iterations,
            p.unconverged_steps,
            p.max_residual
        )?;
    }
    Ok(())
}
