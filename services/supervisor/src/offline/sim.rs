//! `rig sim`: a scenario in one process, in lock-step ([`rig_runner::InProcessRig`]: the
//! same step functions as the rig's processes), its streams written as CSV in the format of
//! `rig up --record`, so a multi-process lock-step run and this one can be compared file
//! for file.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use rig_config::{DEFAULT_SCENARIO, RigConfig, Scenario};
use rig_runner::InProcessRig;

use crate::SupervisorError;
use crate::record::Recorder;

/// `rig sim`'s options: a scenario, or a reproduction of the seed's results.
#[derive(Debug, Clone, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SimArgs {
    /// A reproduction instead of one scenario.
    #[command(subcommand)]
    pub reproduce: Option<Reproduce>,
    /// The scenario run.
    #[command(flatten)]
    pub run: RunArgs,
}

/// `rig sim <reproduction>`.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum Reproduce {
    /// Seed §2.4 (Fig. 2.5-2.9): adaptive NMPC against the non-adaptive baseline, CSV and PNG
    /// per case; see docs/reproduction.md.
    Chapter2(rig_repro::Args),
    /// The NMPC's robustness sweep (docs/nmpc.md §8): schemes × β_A × drivers × intents ×
    /// variants × horizon cells × seeds × start-angle perturbations, in parallel; per case
    /// the safe-state latch, Z_A's range and bound violations, ‖F‖ quantiles, fallbacks and
    /// the chapter-2 outcome measures.
    Sweep(Box<rig_repro::sweep::SweepArgs>),
}

/// `rig sim`'s options for one scenario.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// A shipped scenario (uncooperative-assistive, uncooperative-active-safety,
    /// cooperative-assistive, cooperative-active-safety, four-modes, study-run) or a scenario file.
    #[arg(long, value_name = "NAME|FILE", default_value = DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Rig configuration file (TOML) replacing the scenario's resolved configuration.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Simulated seconds to run [default: the scenario's duration].
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Write rig_state.csv, motor_status.csv, impedance.csv (and a study run's
    /// world_state.csv) into DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// The modulator's policy and scheme.
    #[command(flatten)]
    pub modulation: rig_service::ModulationArgs,
}

/// What a `rig sim` run gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSummary {
    /// Steps run.
    pub steps: u64,
    /// Simulated seconds.
    pub simulated_s: f64,
    /// Wall seconds.
    pub wall_s: f64,
    /// Largest |τ_T| (sensor torque), N·m.
    pub peak_sensor_torque_nm: f64,
    /// θ_S at the end, rad.
    pub final_column_angle_rad: f64,
}

fn cfg_err(source: rig_config::ConfigError) -> SupervisorError {
    rig_service::ServiceError::Config {
        service: "rig sim",
        source,
    }
    .into()
}

/// Runs `args`' scenario in one process.
pub fn run(args: &RunArgs) -> Result<SimSummary, SupervisorError> {
    let mut scenario = Scenario::named_or_file(&args.scenario).map_err(cfg_err)?;
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(SupervisorError::Setup {
                what: format!("--duration {d}"),
                reason: "expected a positive, finite number of seconds".into(),
            });
        }
        scenario.duration_s = d;
    }
    let mut cfg = match &args.config {
        Some(p) => RigConfig::load(p).map_err(cfg_err)?,
        None => scenario.rig_config(&scenario.name).map_err(cfg_err)?,
    };
    args.modulation.apply(&mut scenario, &mut cfg);
    scenario.check("command line").map_err(cfg_err)?;
    cfg.check("command line").map_err(cfg_err)?;
    let mut rig = InProcessRig::with_config(cfg, &scenario)?;
    let mut recorder = args.out.as_deref().map(Recorder::create).transpose()?;
    let mut err = None;
    let mut peak: f64 = 0.0;
    let mut last_angle = 0.0;
    let start = Instant::now();
    let steps = rig.run(|r| {
        peak = peak.max(r.state.sensor_torque_nm.abs());
        last_angle = r.state.column_angle_rad;
        if let Some(rec) = recorder.as_mut()
            && err.is_none()
            && let Err(e) = rec
                .state(&r.state)
                .and_then(|()| rec.motor(&r.motor))
                .and_then(|()| r.impedance.as_ref().map_or(Ok(()), |c| rec.impedance(c)))
                .and_then(|()| r.world.as_ref().map_or(Ok(()), |w| rec.world(w)))
        {
            err = Some(e);
        }
    });
    let wall_s = start.elapsed().as_secs_f64();
    if let Some(e) = err {
        return Err(e.into());
    }
    if let Some(rec) = recorder.as_mut() {
        rec.flush()?;
    }
    Ok(SimSummary {
        steps,
        simulated_s: rig.time_ns() as f64 * 1e-9,
        wall_s,
        peak_sensor_torque_nm: peak,
        final_column_angle_rad: last_angle,
    })
}

/// `rig sim`.
pub fn sim(args: &SimArgs) -> Result<ExitCode, SupervisorError> {
    match &args.reproduce {
        Some(Reproduce::Chapter2(a)) => chapter2(a),
        Some(Reproduce::Sweep(a)) => sweep(a),
        None => run_scenario(&args.run),
    }
}

fn chapter2(args: &rig_repro::Args) -> Result<ExitCode, SupervisorError> {
    let start = Instant::now();
    let report = rig_repro::chapter2(args).map_err(|e| SupervisorError::Setup {
        what: "rig sim chapter2".into(),
        reason: e.to_string(),
    })?;
    println!(
        "rig sim chapter2: {} cases in {:.1} s; {} files in {} (summary.csv lists the figures' numbers)",
        report.cases.len(),
        start.elapsed().as_secs_f64(),
        report.files.len(),
        args.out.display()
    );
    // A run that latched the safe state is not the seed's figure from then on: say so.
    for line in report.latch_lines() {
        println!("rig sim chapter2: {line}");
    }
    Ok(ExitCode::SUCCESS)
}

fn sweep(args: &rig_repro::sweep::SweepArgs) -> Result<ExitCode, SupervisorError> {
    use rig_repro::sweep;
    let setup = |reason: String| SupervisorError::Setup {
        what: "rig sim sweep".into(),
        reason,
    };
    let cases = args.cases().map_err(setup)?;
    let jobs = args.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    if jobs == 0 {
        return Err(setup("--jobs 0: expected at least one worker".into()));
    }
    let start = Instant::now();
    let results = sweep::run(
        &cases,
        args.duration,
        args.baseline,
        jobs,
        sweep::progress_bar(),
    )
    .map_err(|e| setup(e.to_string()))?;
    let write = |path: &std::path::Path, text: String| {
        std::fs::write(path, text)
            .map_err(|e| setup(format!("cannot write {}: {e}", path.display())))
    };
    if let Some(p) = &args.out {
        write(p, sweep::csv(&results))?;
    }
    let table = sweep::table(&results);
    match &args.table {
        Some(p) => write(p, table)?,
        None => print!("{table}"),
    }
    let t = sweep::totals(&results);
    println!(
        "rig sim sweep: {} cases in {:.1} s on {jobs} threads: {} latched the safe state, {} of {} updates outside the Z_A bounds, ‖F‖ ≤ tolerance in {:.2} % of the updates, {} fallback updates",
        t.cases,
        start.elapsed().as_secs_f64(),
        t.latched,
        t.out_of_bounds,
        t.updates,
        100.0 * t.within_tolerance,
        t.fallbacks
    );
    Ok(ExitCode::SUCCESS)
}

fn run_scenario(args: &RunArgs) -> Result<ExitCode, SupervisorError> {
    let s = run(args)?;
    println!(
        "rig sim: scenario {}: {} steps, {:.3} s simulated in {:.3} s ({:.0}× real time); peak |τ_T| {:.4} N·m, final θ_S {:+.4} rad{}",
        args.scenario,
        s.steps,
        s.simulated_s,
        s.wall_s,
        s.simulated_s / s.wall_s.max(1e-9),
        s.peak_sensor_torque_nm,
        s.final_column_angle_rad,
        args.out
            .as_ref()
            .map_or(String::new(), |d| format!("; streams in {}", d.display()))
    );
    Ok(ExitCode::SUCCESS)
}
