//! `rig conventions`: seed chapter 4 offline (docs/conventions.md).
//!
//! * `rig conventions map --out DIR` computes the convention map (Fig. 4.4): V_coop and
//!   V_comp of a closed-loop encounter at every (w_HR, w_AR) of a grid, for the three
//!   lower-level modes, on every core, with a progress bar; writes `DIR/map.csv` and
//!   `DIR/fig4-4-map.png` (heat maps, 2 rows × 3 modes).
//! * `rig conventions encounters --out DIR` runs Fig. 4.5-4.7's encounters (the driver
//!   right, w_HR = 1; the automation left, undecided, right: w_AR = 0, ½, 1; other weights
//!   with `--human-right W --automation-right W,...`, other modes with `--modes`) in each mode and
//!   writes `DIR/encounters.csv` (every step) and `DIR/fig4-5-neutral.png`,
//!   `fig4-6-assistive.png`, `fig4-7-active-safety.png` (lateral position with r_R, r_L;
//!   τ_T; per row one automation).
//!
//! * `rig conventions train --out DIR` trains the DDPG intent adaptation of §4.3.3 on
//!   encounters (progress bar, seed), writes the policy (safetensors + TOML sidecar with the
//!   hyperparameters, seed and training curve), the configuration and the curve as CSV.
//! * `rig conventions adapt --policy FILE --out DIR` runs Fig. 4.9's case with the policy
//!   adapting w_A and with w_A held, and draws `fig4-9-adaptation.png`.
//!
//! All take `--config FILE` (a rig configuration; default the `seed-ch4-assistive`
//! preset, Table 4.1's vehicle at 20 m/s) and `--set KEY=VALUE` overrides, validated before
//! anything runs.

use super::study::apply_set;
use super::study_plot::{
    BLACK_RGB, FONT_PX, PALETTE, PlotError, TITLE_PX, Texts, draw_err, draw_texts, font_or_warn,
    panel, range_of, save,
};
use super::study_plot::{Band, ProfileFigure};
use crate::SupervisorError;
use ab_glyph::FontVec;
use plotters::prelude::*;
use rig_config::{InteractionMode, RigConfig};
use rig_conventions::adapt::{ACTION_DIM, IntentEnv, OBSERVATION_DIM, adapted_encounter};
use rig_conventions::map::{MapRequest, convention_map, write_csv};
use rig_conventions::{Encounter, MapPoint, Outcome, Weights};
use rig_ddpg::{Policy, TrainOptions};
use rig_repro::plot::{Anchor, fmt_tick};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// The preset the commands start from.
pub const DEFAULT_PRESET: &str = "seed-ch4-assistive";

/// `rig conventions`.
#[derive(Debug, clap::Args)]
pub struct ConventionsArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: ConventionsCommand,
}

/// `rig conventions`' subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum ConventionsCommand {
    /// The convention map (Fig. 4.4): map.csv and fig4-4-map.png.
    Map(MapArgs),
    /// Fig. 4.5-4.7's encounters: encounters.csv and fig4-5/6/7 PNGs.
    Encounters(EncountersArgs),
    /// Train the DDPG intent adaptation (§4.3.3): DIR/policy.safetensors (+ .toml sidecar
    /// with the hyperparameters, seed and training curve), DIR/config.toml, DIR/training.csv.
    Train(TrainArgs),
    /// Fig. 4.9: the encounter with a trained policy adapting w_A, beside the same encounter
    /// with w_A held: adapt.csv and fig4-9-adaptation.png.
    Adapt(AdaptArgs),
}

/// `rig conventions train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Episodes [default: conventions.adaptation.training_episodes].
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Seed [default: conventions.adaptation.training_seed].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Encounters stepped at once, one thread each [default:
    /// conventions.adaptation.parallel_episodes = 2, the shipped policy's; 1 is Algorithm 3
    /// exactly]; the result depends on K and the seed, not on the machine's cores.
    #[arg(long)]
    pub parallel: Option<u32>,
    /// The configuration.
    #[command(flatten)]
    pub config: ConfigOptions,
}

/// `rig conventions adapt`.
#[derive(Debug, clap::Args)]
pub struct AdaptArgs {
    /// A policy's weights file (`rig conventions train`'s DIR/policy.safetensors).
    #[arg(long)]
    pub policy: PathBuf,
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    /// The driver's w_HR [default: conventions.adaptation.figure_driver_right, 0.2].
    #[arg(long)]
    pub human_right: Option<f64>,
    /// The automation's first w_AR [default: conventions.adaptation.figure_automation_right,
    /// 0.8].
    #[arg(long)]
    pub automation_right: Option<f64>,
    /// The configuration.
    #[command(flatten)]
    pub config: ConfigOptions,
}

/// The configuration options both subcommands share.
#[derive(Debug, clap::Args)]
pub struct ConfigOptions {
    /// A rig configuration (TOML; may start from a preset) [default: the seed-ch4-assistive
    /// preset].
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Overrides, `KEY=VALUE` with a TOML value: `--set conventions.effort_weight_per_rad2=2`.
    /// Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// `rig conventions map`.
#[derive(Debug, clap::Args)]
pub struct MapArgs {
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Grid points per axis [default: conventions.map_points].
    #[arg(long)]
    pub points: Option<usize>,
    /// Modes, comma-separated [default: assistive,neutral,active-safety].
    #[arg(long, value_delimiter = ',')]
    pub modes: Vec<String>,
    /// Worker threads [default: the cores available].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// The configuration.
    #[command(flatten)]
    pub config: ConfigOptions,
}

/// `rig conventions encounters`.
#[derive(Debug, clap::Args)]
pub struct EncountersArgs {
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    /// The driver's w_HR.
    #[arg(long, default_value_t = 1.0)]
    pub human_right: f64,
    /// The automations' w_AR, comma-separated: one row of each figure per value.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.5, 1.0])]
    pub automation_right: Vec<f64>,
    /// Modes, comma-separated [default: neutral,assistive,active-safety].
    #[arg(long, value_delimiter = ',')]
    pub modes: Vec<String>,
    /// The configuration.
    #[command(flatten)]
    pub config: ConfigOptions,
}

fn setup(what: impl Into<String>, reason: impl std::fmt::Display) -> SupervisorError {
    SupervisorError::Setup {
        what: what.into(),
        reason: reason.to_string(),
    }
}

/// The configuration `opts` name, validated.
pub fn load_config(opts: &ConfigOptions) -> Result<RigConfig, SupervisorError> {
    let (mut table, origin) = match &opts.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| setup(format!("--config {}", path.display()), e))?;
            let t: toml::Table = text
                .parse()
                .map_err(|e| setup(format!("--config {}", path.display()), e))?;
            (t, path.display().to_string())
        }
        None => {
            let mut t = toml::Table::new();
            t.insert("preset".into(), toml::Value::String(DEFAULT_PRESET.into()));
            (t, format!("preset:{DEFAULT_PRESET}"))
        }
    };
    for kv in &opts.set {
        apply_set(&mut table, kv)?;
    }
    let text = toml::to_string(&table).map_err(|e| setup("the configuration", e))?;
    RigConfig::from_toml_str(&text, &origin).map_err(|e| setup("rig conventions", e))
}

fn modes(names: &[String]) -> Result<Vec<InteractionMode>, SupervisorError> {
    if names.is_empty() {
        return Ok(InteractionMode::ALL.to_vec());
    }
    names
        .iter()
        .map(|n| {
            InteractionMode::from_name(n.trim()).ok_or_else(|| {
                setup(
                    format!("--modes {n}"),
                    "expected assistive, neutral or active-safety",
                )
            })
        })
        .collect()
}

fn create_dir(out: &Path) -> Result<(), SupervisorError> {
    std::fs::create_dir_all(out).map_err(|e| setup(format!("--out {}", out.display()), e))
}

/// `rig conventions ...`.
pub fn conventions(args: &ConventionsArgs) -> Result<std::process::ExitCode, SupervisorError> {
    match &args.command {
        ConventionsCommand::Map(a) => map(a).map(|_| std::process::ExitCode::SUCCESS),
        ConventionsCommand::Encounters(a) => encounters(a).map(|_| std::process::ExitCode::SUCCESS),
        ConventionsCommand::Train(a) => train(a).map(|_| std::process::ExitCode::SUCCESS),
        ConventionsCommand::Adapt(a) => adapt(a).map(|_| std::process::ExitCode::SUCCESS),
    }
}

/// `rig conventions map`: returns the files written.
pub fn map(args: &MapArgs) -> Result<Vec<PathBuf>, SupervisorError> {
    let cfg = load_config(&args.config)?;
    let points = args.points.unwrap_or(cfg.conventions.map_points as usize);
    if !(2..=201).contains(&points) {
        return Err(setup(
            format!("--points {points}"),
            "expected 2 to 201 grid points per axis",
        ));
    }
    let threads = match args.jobs {
        Some(0) => return Err(setup("--jobs 0", "expected at least 1 thread")),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let req = MapRequest {
        modes: modes(&args.modes)?,
        points,
        threads,
    };
    create_dir(&args.out)?;
    let start = Instant::now();
    let tty = std::io::stderr().is_terminal();
    let last = Mutex::new(0usize);
    let progress = |done: usize, total: usize| {
        let line = progress_line(done, total, start.elapsed().as_secs_f64());
        if tty {
            eprint!("\r{line}\x1b[K");
            if done == total {
                eprintln!();
            }
        } else if let Ok(mut l) = last.lock() {
            // One line per tenth in a log.
            if done * 10 / total.max(1) > *l || done == total {
                *l = done * 10 / total.max(1);
                eprintln!("{line}");
            }
        }
    };
    let pts = convention_map(&cfg, &req, &progress).map_err(|e| setup("rig conventions map", e))?;
    let csv = args.out.join("map.csv");
    let file = std::fs::File::create(&csv).map_err(|e| setup(csv.display().to_string(), e))?;
    write_csv(&pts, std::io::BufWriter::new(file))
        .map_err(|e| setup(csv.display().to_string(), e))?;
    let png = args.out.join("fig4-4-map.png");
    let font = font_or_warn();
    map_figure(&png, &pts, &req.modes, font.as_ref())
        .map_err(|e| setup("rig conventions map", e))?;
    eprintln!(
        "rig conventions map: {} encounters in {:.1} s on {threads} threads; wrote {} and {}",
        pts.len(),
        start.elapsed().as_secs_f64(),
        csv.display(),
        png.display()
    );
    Ok(vec![csv, png])
}

/// `rig conventions: [#####-----] n/N encounters, 12 s, ETA 30 s`.
fn progress_line(done: usize, total: usize, elapsed_s: f64) -> String {
    const WIDTH: usize = 30;
    let filled = (done * WIDTH / total.max(1)).min(WIDTH);
    let bar = "#".repeat(filled) + &"-".repeat(WIDTH - filled);
    let eta = elapsed_s / done.max(1) as f64 * total.saturating_sub(done) as f64;
    format!(
        "rig conventions: [{bar}] {done}/{total} encounters, {elapsed_s:.0} s elapsed, ETA {eta:.0} s"
    )
}

/// A colour for `v` in `[lo, hi]`: a sequential scale (dark blue → yellow).
fn colour(v: f64, lo: f64, hi: f64) -> RGBColor {
    let f = if hi > lo {
        ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    // viridis-like anchors
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [68.0, 1.0, 84.0]),
        (0.25, [59.0, 82.0, 139.0]),
        (0.5, [33.0, 145.0, 140.0]),
        (0.75, [94.0, 201.0, 98.0]),
        (1.0, [253.0, 231.0, 37.0]),
    ];
    let mut c = STOPS[4].1;
    for w in STOPS.windows(2) {
        let ((a, ca), (b, cb)) = (w[0], w[1]);
        if f <= b {
            let t = (f - a) / (b - a);
            c = [0, 1, 2].map(|i| ca[i] + t * (cb[i] - ca[i]));
            break;
        }
    }
    RGBColor(c[0] as u8, c[1] as u8, c[2] as u8)
}

/// Pixel size of the map figure.
pub const MAP_SIZE: (u32, u32) = (1200, 820);

/// Fig. 4.4's analogue: per mode a column, V_coop above, V_comp below; x = w_AR, y = w_HR;
/// each panel its own colour range (as the seed's), given under it.
pub fn map_figure(
    path: &Path,
    points: &[MapPoint],
    modes: &[InteractionMode],
    font: Option<&FontVec>,
) -> Result<(), PlotError> {
    if points
        .iter()
        .any(|p| !(p.cooperative.is_finite() && p.competitive.is_finite()))
    {
        return Err(PlotError::Data {
            path: path.to_path_buf(),
            reason: "a grid point has a non-finite value".into(),
        });
    }
    let (w, h) = MAP_SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let mut texts: Texts = Vec::new();
    let err = draw_err(path);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let body = root.margin(60, 40, 40, 20);
        let cols = modes.len().max(1);
        let areas = body.split_evenly((2, cols));
        for (j, mode) in modes.iter().enumerate() {
            let mine: Vec<&MapPoint> = points.iter().filter(|p| p.mode == *mode).collect();
            let mut grid: Vec<f64> = mine.iter().map(|p| p.automation_right).collect();
            grid.sort_by(f64::total_cmp);
            grid.dedup();
            let step = if grid.len() > 1 {
                grid[1] - grid[0]
            } else {
                1.0
            };
            for (i, (name, value)) in [
                (
                    "V_coop",
                    (|p: &MapPoint| p.cooperative) as fn(&MapPoint) -> f64,
                ),
                ("V_comp", |p: &MapPoint| p.competitive),
            ]
            .into_iter()
            .enumerate()
            {
                let area = &areas[i * cols + j];
                let lo = mine.iter().map(|p| value(p)).fold(f64::INFINITY, f64::min);
                let hi = mine
                    .iter()
                    .map(|p| value(p))
                    .fold(f64::NEG_INFINITY, f64::max);
                let half = 0.5 * step;
                let mut chart = ChartBuilder::on(area)
                    .margin_top(26)
                    .margin_bottom(46)
                    .margin_left(48)
                    .margin_right(16)
                    .build_cartesian_2d(-half..1.0 + half, -half..1.0 + half)
                    .map_err(|e| err(e.to_string()))?;
                chart
                    .draw_series(mine.iter().map(|p| {
                        let (x, y) = (p.automation_right, p.human_right);
                        Rectangle::new(
                            [(x - half, y - half), (x + half, y + half)],
                            colour(value(p), lo, hi).filled(),
                        )
                    }))
                    .map_err(|e| err(e.to_string()))?;
                // The obstacle hits: a small red dot.
                chart
                    .draw_series(
                        mine.iter().filter(|p| p.hit).map(|p| {
                            Circle::new((p.automation_right, p.human_right), 2, RED.filled())
                        }),
                    )
                    .map_err(|e| err(e.to_string()))?;
                chart
                    .plotting_area()
                    .draw(&Rectangle::new(
                        [(-half, -half), (1.0 + half, 1.0 + half)],
                        BLACK,
                    ))
                    .map_err(|e| err(e.to_string()))?;
                let at = |x: f64, y: f64| {
                    let (px, py) = chart.backend_coord(&(x, y));
                    (px as f32, py as f32)
                };
                for t in [0.0, 0.5, 1.0] {
                    let (px, py) = at(t, -half);
                    texts.push((
                        fmt_tick(t),
                        px,
                        py + 11.0,
                        FONT_PX,
                        Anchor::Center,
                        BLACK_RGB,
                    ));
                    let (px, py) = at(-half, t);
                    texts.push((fmt_tick(t), px - 5.0, py, FONT_PX, Anchor::Right, BLACK_RGB));
                }
                let (px, py) = at(-half, 1.0 + half);
                texts.push((
                    format!("{}: {name}", mode.name()),
                    px,
                    py - 12.0,
                    FONT_PX,
                    Anchor::Left,
                    BLACK_RGB,
                ));
                let (px, py) = at(0.5, -half);
                texts.push((
                    format!(
                        "w_AR   (colour {} … {}, red dot: hit)",
                        fmt_tick(lo),
                        fmt_tick(hi)
                    ),
                    px,
                    py + 30.0,
                    FONT_PX,
                    Anchor::Center,
                    BLACK_RGB,
                ));
            }
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let wf = w as f32;
    texts.push((
        "Convention map (seed Fig. 4.4): mean J_coop and J_comp of each encounter's Nash solutions"
            .into(),
        wf / 2.0,
        20.0,
        TITLE_PX,
        Anchor::Center,
        BLACK_RGB,
    ));
    texts.push((
        "y: w_HR (driver's weight on the right path); x: w_AR (automation's); dark = low, yellow = high".into(),
        wf / 2.0,
        42.0,
        FONT_PX,
        Anchor::Center,
        BLACK_RGB,
    ));
    draw_texts(&mut buf, (w, h), font, &texts);
    save(path, &buf, (w, h))
}

/// The figures' file names, mode by mode.
pub fn encounter_file(mode: InteractionMode) -> &'static str {
    match mode {
        InteractionMode::Neutral => "fig4-5-neutral.png",
        InteractionMode::Assistive => "fig4-6-assistive.png",
        InteractionMode::ActiveSafety => "fig4-7-active-safety.png",
    }
}

/// The CSV header of encounters.csv.
pub const ENCOUNTER_CSV_HEADER: &str = "mode,w_hr,w_ar,t_s,station_m,lateral_m,right_path_m,left_path_m,tau_t_nm,theta_h_rad,theta_a_rad,theta_s_rad,j_h,j_a,j_coop,j_comp,nash_iterations,nash_residual";

/// `rig conventions encounters`: returns the files written.
pub fn encounters(args: &EncountersArgs) -> Result<Vec<PathBuf>, SupervisorError> {
    let cfg = load_config(&args.config)?;
    let weight_ok = |w: f64| w.is_finite() && (0.0..=1.0).contains(&w);
    if !weight_ok(args.human_right) {
        return Err(setup(
            format!("--human-right {}", args.human_right),
            "expected a weight in [0, 1]",
        ));
    }
    if args.automation_right.is_empty() || args.automation_right.len() > 10 {
        return Err(setup("--automation-right", "expected 1 to 10 weights"));
    }
    if let Some(w) = args.automation_right.iter().find(|w| !weight_ok(**w)) {
        return Err(setup(
            format!("--automation-right {w}"),
            "expected weights in [0, 1]",
        ));
    }
    let modes = if args.modes.is_empty() {
        vec![
            InteractionMode::Neutral,
            InteractionMode::Assistive,
            InteractionMode::ActiveSafety,
        ]
    } else {
        modes(&args.modes)?
    };
    create_dir(&args.out)?;
    let effort = cfg.conventions.effort_weight_per_rad2;
    let hr = args.human_right;
    let jobs: Vec<(InteractionMode, f64)> = modes
        .iter()
        .flat_map(|&m| args.automation_right.iter().map(move |&ar| (m, ar)))
        .collect();
    let start = Instant::now();
    let results: Vec<Result<Outcome, SupervisorError>> = std::thread::scope(|s| {
        let handles: Vec<_> = jobs
            .iter()
            .map(|&(mode, ar)| {
                let cfg = &cfg;
                s.spawn(move || {
                    Encounter::new(
                        cfg,
                        mode,
                        Weights::from_right(hr, effort),
                        Weights::from_right(ar, effort),
                    )
                    .and_then(|e| e.run())
                    .map_err(|e| setup(format!("encounter {} w_AR = {ar}", mode.name()), e))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(setup("rig conventions encounters", "a worker panicked"))
                })
            })
            .collect()
    });
    let mut outcomes = Vec::with_capacity(jobs.len());
    for r in results {
        outcomes.push(r?);
    }
    let csv = args.out.join("encounters.csv");
    let mut text = String::from(ENCOUNTER_CSV_HEADER);
    text.push('\n');
    for ((mode, ar), o) in jobs.iter().zip(&outcomes) {
        for s in &o.samples {
            text.push_str(&format!(
                "{},{hr},{ar},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                mode.name(),
                s.t_s,
                s.station_m,
                s.lateral_m,
                s.right_path_m,
                s.left_path_m,
                s.sensor_torque_nm,
                s.human_intent_rad,
                s.automation_intent_rad,
                s.column_rad,
                s.nash.j_human,
                s.nash.j_automation,
                s.nash.cooperative(),
                s.nash.competitive(),
                s.nash.iterations,
                s.nash.residual
            ));
        }
    }
    std::fs::write(&csv, text).map_err(|e| setup(csv.display().to_string(), e))?;
    let font = font_or_warn();
    let mut written = vec![csv];
    let obstacle = cfg.conventions.obstacle_station_m;
    for &mode in &modes {
        let rows: Vec<(f64, &Outcome)> = jobs
            .iter()
            .zip(&outcomes)
            .filter(|((m, _), _)| *m == mode)
            .map(|((_, ar), o)| (*ar, o))
            .collect();
        let path = args.out.join(encounter_file(mode));
        encounter_figure(&path, mode, hr, &rows, obstacle, font.as_ref())
            .map_err(|e| setup("rig conventions encounters", e))?;
        written.push(path);
    }
    for ((mode, ar), o) in jobs.iter().zip(&outcomes) {
        eprintln!(
            "rig conventions encounters: {} w_HR = {hr} w_AR = {ar}: {}, y at the obstacle {:+.2} m, peak |τ_T| {:.2} N·m, V_coop {:.1}, V_comp {:.1}",
            mode.name(),
            if o.hit { "HIT" } else { "clear" },
            o.lateral_at_obstacle_m,
            o.peak_sensor_torque_nm,
            o.mean_cooperative,
            o.mean_competitive
        );
    }
    eprintln!(
        "rig conventions encounters: {} encounters in {:.1} s; wrote {}",
        outcomes.len(),
        start.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(written)
}

/// Pixel size of an encounter figure.
pub const ENCOUNTER_SIZE: (u32, u32) = (1100, 900);

fn line(points: impl Iterator<Item = (f64, f64)>) -> Band {
    Band {
        points: points.map(|(x, y)| (x, y, y, y, 1)).collect(),
        passes: 1,
    }
}

/// Fig. 4.5-4.7's analogue for one mode: per row one automation ([`ENCOUNTER_ROWS`]), left
/// the lateral position (black) with r_R (blue) and r_L (green), right τ_T; x is the
/// station relative to the obstacle.
pub fn encounter_figure(
    path: &Path,
    mode: InteractionMode,
    human_right: f64,
    rows: &[(f64, &Outcome)],
    obstacle_station_m: f64,
    font: Option<&FontVec>,
) -> Result<(), PlotError> {
    let (w, h) = ENCOUNTER_SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let mut texts: Texts = Vec::new();
    let rel = |s: f64| s - obstacle_station_m;
    let lat: Vec<[Band; 3]> = rows
        .iter()
        .map(|(_, o)| {
            [
                line(o.samples.iter().map(|s| (rel(s.station_m), s.lateral_m))),
                line(o.samples.iter().map(|s| (rel(s.station_m), s.right_path_m))),
                line(o.samples.iter().map(|s| (rel(s.station_m), s.left_path_m))),
            ]
        })
        .collect();
    let tau: Vec<Band> = rows
        .iter()
        .map(|(_, o)| {
            line(
                o.samples
                    .iter()
                    .map(|s| (rel(s.station_m), s.sensor_torque_nm)),
            )
        })
        .collect();
    if lat.iter().flatten().chain(&tau).any(|b| {
        b.points
            .iter()
            .any(|p| !(p.0.is_finite() && p.1.is_finite()))
    }) {
        return Err(PlotError::Data {
            path: path.to_path_buf(),
            reason: "an encounter has a non-finite sample".into(),
        });
    }
    let x = lat
        .iter()
        .flatten()
        .flat_map(|b| b.points.iter().map(|p| p.0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, v| {
            (a.0.min(v), a.1.max(v))
        });
    let x = if x.1 > x.0 { x } else { (-1.0, 1.0) };
    let yl = range_of(&lat.iter().flatten().collect::<Vec<_>>());
    let yt = range_of(&tau.iter().collect::<Vec<_>>());
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let body = root.margin(60, 30, 170, 10);
        let areas = body.split_evenly((rows.len().max(1), 2));
        for (i, (_, o)) in rows.iter().enumerate() {
            let l = &lat[i];
            panel(
                &areas[i * 2],
                path,
                &[
                    (&l[1], PALETTE[0]),
                    (&l[2], PALETTE[1]),
                    (&l[0], RGBColor(20, 20, 20)),
                ],
                x,
                yl,
                Some(ProfileFigure::Lateral),
                format!(
                    "y_V [m]: {}",
                    if o.hit {
                        "hits the obstacle"
                    } else {
                        "clears it"
                    }
                ),
                &mut texts,
            )?;
            panel(
                &areas[i * 2 + 1],
                path,
                &[(&tau[i], RGBColor(20, 20, 20))],
                x,
                yt,
                Some(ProfileFigure::Torque),
                format!("τ_T [N·m]: peak |τ_T| {:.2}", o.peak_sensor_torque_nm),
                &mut texts,
            )?;
        }
        root.present().map_err(|e| draw_err(path)(e.to_string()))?;
    }
    let (wf, hf) = (w as f32, h as f32);
    texts.push((
        format!(
            "{} mode: driver w_HR = {human_right}, one automation per row (seed Fig. 4.{})",
            mode.name(),
            match mode {
                InteractionMode::Neutral => 5,
                InteractionMode::Assistive => 6,
                InteractionMode::ActiveSafety => 7,
            }
        ),
        wf / 2.0,
        20.0,
        TITLE_PX,
        Anchor::Center,
        BLACK_RGB,
    ));
    texts.push((
        "left: lateral position y_V (black), r_R (blue), r_L (green), obstacle red; right: τ_T"
            .into(),
        wf / 2.0,
        42.0,
        FONT_PX,
        Anchor::Center,
        BLACK_RGB,
    ));
    let body_h = hf - 90.0;
    let n = rows.len().max(1) as f32;
    for (i, (ar, _)) in rows.iter().enumerate() {
        let yc = 60.0 + body_h * (i as f32 + 0.5) / n;
        texts.push((
            format!("automation w_AR = {ar}"),
            8.0,
            yc,
            FONT_PX,
            Anchor::Left,
            BLACK_RGB,
        ));
    }
    texts.push((
        "station from the obstacle [m]".into(),
        wf / 2.0,
        hf - 14.0,
        FONT_PX,
        Anchor::Center,
        BLACK_RGB,
    ));
    draw_texts(&mut buf, (w, h), font, &texts);
    save(path, &buf, (w, h))
}

/// The policy file `rig conventions train` writes in its output directory.
pub const POLICY_FILE: &str = "policy.safetensors";

/// `rig conventions train`: returns the files written.
pub fn train(args: &TrainArgs) -> Result<Vec<PathBuf>, SupervisorError> {
    let cfg = load_config(&args.config)?;
    let a = &cfg.conventions.adaptation;
    let episodes = args.episodes.unwrap_or(a.training_episodes as usize);
    if !(1..=100_000).contains(&episodes) {
        return Err(setup(
            format!("--episodes {episodes}"),
            "expected 1 to 100000",
        ));
    }
    let seed = args.seed.unwrap_or(a.training_seed);
    create_dir(&args.out)?;
    let parallel = args.parallel.unwrap_or(a.parallel_episodes);
    if !(1..=64).contains(&parallel) {
        return Err(setup(format!("--parallel {parallel}"), "expected 1 to 64"));
    }
    let ddpg = &a.ddpg;
    let mut envs: Vec<IntentEnv> = (0..parallel)
        .map(|_| IntentEnv::new(&cfg, ddpg.steps_per_action))
        .collect();
    let start = Instant::now();
    let tty = std::io::stderr().is_terminal();
    let mut rows = String::from(TRAINING_CSV_HEADER);
    rows.push('\n');
    // One action per M_sub steps: an encounter has ceil(steps / M_sub) of them.
    let options = TrainOptions {
        episodes,
        max_steps_per_episode: 100_000,
        seed,
    };
    let mut done = 0;
    let trained = rig_ddpg::train_parallel(&mut envs, ddpg, &options, |p| {
        let elapsed = start.elapsed().as_secs_f64();
        rows.push_str(&format!(
            "{},{},{},{},{},{elapsed:.3}\n",
            p.episode,
            p.total_reward,
            p.steps,
            p.gradient_steps,
            p.critic_loss.map_or(String::new(), |l| l.to_string())
        ));
        done += 1;
        let line = format!(
            "{} return {:.3}",
            progress_line(done, p.episodes, elapsed).replace("encounters", "episodes"),
            p.total_reward
        );
        if tty {
            eprint!("\r{line}\x1b[K");
            if done == p.episodes {
                eprintln!();
            }
        } else if done * 10 / p.episodes.max(1) > (done - 1) * 10 / p.episodes.max(1) {
            eprintln!("{line}");
        }
    })
    .map_err(|e| setup("rig conventions train", e))?;
    let policy = trained
        .policy()
        .map_err(|e| setup("rig conventions train", e))?;
    let weights = args.out.join(POLICY_FILE);
    policy
        .save(&weights)
        .map_err(|e| setup("rig conventions train", e))?;
    let config = args.out.join("config.toml");
    let text = toml::to_string(&cfg).map_err(|e| setup("rig conventions train", e))?;
    std::fs::write(&config, text).map_err(|e| setup(config.display().to_string(), e))?;
    let curve = args.out.join("training.csv");
    std::fs::write(&curve, rows).map_err(|e| setup(curve.display().to_string(), e))?;
    eprintln!(
        "rig conventions train: {episodes} episodes ({} actions, {} gradient steps) in {:.1} s, seed {seed}; wrote {}",
        trained.report.environment_steps,
        trained.report.gradient_steps,
        start.elapsed().as_secs_f64(),
        weights.display()
    );
    Ok(vec![
        weights,
        rig_ddpg::sidecar_path(&args.out.join(POLICY_FILE)),
        config,
        curve,
    ])
}

/// The CSV header of training.csv.
pub const TRAINING_CSV_HEADER: &str = "episode,return,actions,gradient_steps,critic_loss,elapsed_s";

/// Fig. 4.9's numbers of one encounter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptSummary {
    /// Hit the obstacle.
    pub hit: bool,
    /// w_AR at the end.
    pub final_weight: f64,
    /// Time (s) from which w_AR stays within ε_coop of w_HR (NaN: never).
    pub settled_s: f64,
    /// Mean |τ_T| from the settling time on (over the whole run if it never settles).
    pub mean_abs_tau_after_nm: f64,
    /// Mean |J_comp| over the same steps.
    pub mean_abs_comp_after: f64,
    /// RMS τ_T over the run.
    pub rms_tau_nm: f64,
    /// y_V at the obstacle.
    pub lateral_at_obstacle_m: f64,
}

/// The summary of `o` against the driver's `human_right` with `eps_coop`; `window_from_s`
/// overrides the window's start (to compare a held run over the adapted run's window).
pub fn adapt_summary(
    o: &Outcome,
    human_right: f64,
    eps_coop: f64,
    window_from_s: Option<f64>,
) -> AdaptSummary {
    let settled = o
        .samples
        .iter()
        .rposition(|s| (s.automation_right_weight - human_right).abs() > eps_coop)
        .map_or(0, |i| i + 1);
    let settled_s = o.samples.get(settled).map_or(f64::NAN, |s| s.t_s);
    let from = window_from_s.unwrap_or(if settled_s.is_nan() { 0.0 } else { settled_s });
    let win: Vec<_> = o.samples.iter().filter(|s| s.t_s >= from).collect();
    let n = win.len().max(1) as f64;
    AdaptSummary {
        hit: o.hit,
        final_weight: o
            .samples
            .last()
            .map_or(f64::NAN, |s| s.automation_right_weight),
        settled_s,
        mean_abs_tau_after_nm: win.iter().map(|s| s.sensor_torque_nm.abs()).sum::<f64>() / n,
        mean_abs_comp_after: win.iter().map(|s| s.nash.competitive().abs()).sum::<f64>() / n,
        rms_tau_nm: o.rms_sensor_torque_nm,
        lateral_at_obstacle_m: o.lateral_at_obstacle_m,
    }
}

/// `rig conventions adapt`: returns the files written and both summaries (held, adapted).
pub fn adapt(args: &AdaptArgs) -> Result<(Vec<PathBuf>, [AdaptSummary; 2]), SupervisorError> {
    let cfg = load_config(&args.config)?;
    let a = &cfg.conventions.adaptation;
    let hr = args.human_right.unwrap_or(a.figure_driver_right);
    let ar = args.automation_right.unwrap_or(a.figure_automation_right);
    for (name, w) in [("--human-right", hr), ("--automation-right", ar)] {
        if !(w.is_finite() && (0.0..=1.0).contains(&w)) {
            return Err(setup(format!("{name} {w}"), "expected a weight in [0, 1]"));
        }
    }
    let policy = Policy::load_for(&args.policy, OBSERVATION_DIM, ACTION_DIM)
        .map_err(|e| setup("rig conventions adapt --policy", e))?;
    create_dir(&args.out)?;
    let m_sub = a.ddpg.steps_per_action;
    let held = adapted_encounter::<rig_ddpg::PolicyError>(&cfg, m_sub, hr, ar, None)
        .map_err(|e| setup("rig conventions adapt", e))?;
    let mut act = |o: &[f32]| policy.act(o);
    let adapted = adapted_encounter(&cfg, m_sub, hr, ar, Some(&mut act))
        .map_err(|e| setup("rig conventions adapt", e))?;
    let eps = cfg.conventions.epsilon_cooperative;
    let after = adapt_summary(&adapted, hr, eps, None);
    let from = if after.settled_s.is_nan() {
        0.0
    } else {
        after.settled_s
    };
    let before = adapt_summary(&held, hr, eps, Some(from));
    let csv = args.out.join("adapt.csv");
    let mut text = String::from(
        "run,t_s,station_m,lateral_m,right_path_m,left_path_m,tau_t_nm,w_hr,w_ar,j_coop,j_comp\n",
    );
    for (name, o) in [("held", &held), ("adapted", &adapted)] {
        for s in &o.samples {
            text.push_str(&format!(
                "{name},{},{},{},{},{},{},{hr},{},{},{}\n",
                s.t_s,
                s.station_m,
                s.lateral_m,
                s.right_path_m,
                s.left_path_m,
                s.sensor_torque_nm,
                s.automation_right_weight,
                s.nash.cooperative(),
                s.nash.competitive()
            ));
        }
    }
    std::fs::write(&csv, text).map_err(|e| setup(csv.display().to_string(), e))?;
    let png = args.out.join("fig4-9-adaptation.png");
    let font = font_or_warn();
    adapt_figure(
        &png,
        &held,
        &adapted,
        hr,
        cfg.conventions.obstacle_station_m,
        font.as_ref(),
    )
    .map_err(|e| setup("rig conventions adapt", e))?;
    for (name, s) in [("held", before), ("adapted", after)] {
        eprintln!(
            "rig conventions adapt: {name}: {}, y at the obstacle {:+.2} m, final w_AR {:.2}, RMS τ_T {:.2} N·m; from t = {from:.2} s mean |τ_T| {:.3} N·m, mean |J_comp| {:.2}",
            if s.hit { "HIT" } else { "clear" },
            s.lateral_at_obstacle_m,
            s.final_weight,
            s.rms_tau_nm,
            s.mean_abs_tau_after_nm,
            s.mean_abs_comp_after
        );
    }
    eprintln!(
        "rig conventions adapt: driver w_HR = {hr}, automation from w_AR = {ar}; w_AR within ε_coop = {eps} of the driver's from t = {} s; wrote {}",
        if after.settled_s.is_nan() {
            "never".to_string()
        } else {
            format!("{:.2}", after.settled_s)
        },
        args.out.display()
    );
    Ok((vec![csv, png], [before, after]))
}

/// Fig. 4.9's analogue: y_V with r_R and r_L, τ_T, and the weights (w_AR adapted, w_AR held,
/// w_HR), against the station from the obstacle; adapted black, held grey.
pub fn adapt_figure(
    path: &Path,
    held: &Outcome,
    adapted: &Outcome,
    human_right: f64,
    obstacle_station_m: f64,
    font: Option<&FontVec>,
) -> Result<(), PlotError> {
    let (w, h) = ENCOUNTER_SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let mut texts: Texts = Vec::new();
    let rel = |s: f64| s - obstacle_station_m;
    let pick = |o: &Outcome, f: fn(&rig_conventions::Sample) -> f64| {
        line(o.samples.iter().map(|s| (rel(s.station_m), f(s))))
    };
    let y = [
        pick(adapted, |s| s.right_path_m),
        pick(adapted, |s| s.left_path_m),
        pick(held, |s| s.lateral_m),
        pick(adapted, |s| s.lateral_m),
    ];
    let tau = [
        pick(held, |s| s.sensor_torque_nm),
        pick(adapted, |s| s.sensor_torque_nm),
    ];
    let weights = [
        pick(adapted, |_| 0.0).with_value(human_right),
        pick(held, |s| s.automation_right_weight),
        pick(adapted, |s| s.automation_right_weight),
    ];
    if y.iter().chain(&tau).chain(&weights).any(|b| {
        b.points
            .iter()
            .any(|p| !(p.0.is_finite() && p.1.is_finite()))
    }) {
        return Err(PlotError::Data {
            path: path.to_path_buf(),
            reason: "an encounter has a non-finite sample".into(),
        });
    }
    let x = y[3]
        .points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
            (a.0.min(p.0), a.1.max(p.0))
        });
    let x = if x.1 > x.0 { x } else { (-1.0, 1.0) };
    let grey = RGBColor(170, 170, 170);
    let black = RGBColor(20, 20, 20);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let body = root.margin(60, 30, 20, 10);
        let areas = body.split_evenly((3, 1));
        panel(
            &areas[0],
            path,
            &[
                (&y[0], PALETTE[0]),
                (&y[1], PALETTE[1]),
                (&y[2], grey),
                (&y[3], black),
            ],
            x,
            range_of(&y.iter().collect::<Vec<_>>()),
            Some(ProfileFigure::Lateral),
            format!(
                "y_V [m]: adapted {} (black), held {} (grey); r_R blue, r_L green",
                if adapted.hit { "hits" } else { "clears" },
                if held.hit { "hits" } else { "clears" }
            ),
            &mut texts,
        )?;
        panel(
            &areas[1],
            path,
            &[(&tau[0], grey), (&tau[1], black)],
            x,
            range_of(&tau.iter().collect::<Vec<_>>()),
            Some(ProfileFigure::Torque),
            "τ_T [N·m]: adapted (black), held (grey)".into(),
            &mut texts,
        )?;
        panel(
            &areas[2],
            path,
            &[
                (&weights[0], PALETTE[2]),
                (&weights[1], grey),
                (&weights[2], black),
            ],
            x,
            (-0.05, 1.05),
            None,
            "w_AR adapted (black), held (grey); the driver's w_HR (red)".into(),
            &mut texts,
        )?;
        root.present().map_err(|e| draw_err(path)(e.to_string()))?;
    }
    let (wf, hf) = (w as f32, h as f32);
    texts.push((
        format!(
            "Intent adaptation (seed Fig. 4.9): driver w_HR = {human_right}, neutral impedances, a trained DDPG policy sets w_AR every M_sub steps"
        ),
        wf / 2.0,
        20.0,
        TITLE_PX,
        Anchor::Center,
        BLACK_RGB,
    ));
    texts.push((
        "station from the obstacle [m]".into(),
        wf / 2.0,
        hf - 14.0,
        FONT_PX,
        Anchor::Center,
        BLACK_RGB,
    ));
    draw_texts(&mut buf, (w, h), font, &texts);
    save(path, &buf, (w, h))
}

trait WithValue {
    fn with_value(self, v: f64) -> Self;
}

impl WithValue for Band {
    /// The same x with a constant y.
    fn with_value(mut self, v: f64) -> Self {
        for p in &mut self.points {
            *p = (p.0, v, v, v, p.4);
        }
        self
    }
}
