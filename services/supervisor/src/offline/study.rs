//! `rig study`: the chapter-3 study without hardware (seed §3.2.1: participants × 3 schemes
//! × 2 runs), each run a study run in one process in lock-step ([`InProcessRig`]), the runs
//! in parallel over the cores, their metrics ([`rig_study`]) in one CSV (docs/study.md).
//!
//! The plan is a pure function of the options: participant p (0-based) of the population
//! drawn with `--population-seed`; its scheme order a Fisher-Yates shuffle of [assistive,
//! active-safety, adaptive] by SplitMix64 seeded from `--seed` and p; each scheme driven
//! `--runs-per-scheme` times in a row; run r of the study (0-based, in that order) has the
//! run plan of seed `--seed · 1 000 003 + r` on the course of `--course-seed`. The simulated
//! participant's grip calibration is stored in `OUT/calibrations` (method `simulated`), as
//! the adaptive scheme requires.
//!
//! Resumable: each finished run writes `OUT/runs/<run>.summary` (one line of `runs.csv`)
//! and then `OUT/runs/<run>.csv` (its metrics rows), each to a temporary name, then renamed;
//! a study started again skips the runs whose `.csv` exists. `--shard i/N` runs the runs r
//! with r mod N = i; `rig study merge OUT...` (or the end of an unsharded study) joins the
//! run files in plan order into `OUT/metrics.csv` and `OUT/runs.csv`, so shards merged equal
//! the unsharded study byte for byte.
//!
//! `runs.csv` says per run whether the safe state latched (and why), whether the vehicle
//! reached the course's end, how far it strayed from the centreline and how many obstacles
//! were measured: a run that left the road has fewer metrics rows, and says so there.

use super::study_record::StudyRecording;
use crate::SupervisorError;
use rig_config::calibration::{CalibrationMethod, CalibrationStore, GripCalibration};
use rig_config::{Scenario, Scheme, SchemeStep, SimulatedParticipant, StudyPart, StudySource};
use rig_emu::participant::Population;
use rig_runner::InProcessRig;
use rig_study::{
    CSV_HEADER, MetricsGeometry, PROFILE_CSV_HEADER, ProfileWindow, csv_row, profile_csv_rows,
};
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// `rig study`'s options.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct StudyArgs {
    /// `merge` (join shards) or `plot` (draw the figures).
    #[command(subcommand)]
    pub command: Option<StudyCommand>,
    /// The study's directory: runs/, calibrations/, metrics.csv (required but with `merge`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Participants (seed §3.2.1: 27).
    #[arg(long, default_value_t = 27)]
    pub participants: usize,
    /// Runs per scheme and participant (seed: 2).
    #[arg(long, default_value_t = 2)]
    pub runs_per_scheme: usize,
    /// A shipped population or a population file.
    #[arg(long, default_value = "seed-ch3")]
    pub population: String,
    /// The population's draw seed.
    #[arg(long, default_value_t = 1)]
    pub population_seed: u64,
    /// The course's seed (one course for the whole study).
    #[arg(long, default_value_t = 1)]
    pub course_seed: u64,
    /// The study's seed: scheme orders and run plans.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulated seconds per run [default: the study-run scenario's, the whole course].
    #[arg(long, allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Worker threads [default: the cores available].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run only the runs r with r mod N = i (`i/N`, 0 ≤ i < N); `rig study merge` joins them.
    #[arg(long, value_name = "i/N")]
    pub shard: Option<String>,
    /// Keep each run's recording (`OUT/recordings/<run>/run.rigrec`, which `rig metrics`,
    /// `rig export` and `rig report` read) besides its metrics.
    #[arg(long)]
    pub keep_recordings: bool,
    /// Overrides of every run's configuration, `KEY=VALUE` with a TOML value, applied after
    /// the study-run scenario's own `[config]` (a counterfactual study): `--set
    /// nmpc.horizon_steps=50`, `--set 'host.modulator.policy="fixed"'`. Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// `rig study merge`.
#[derive(Debug, clap::Subcommand)]
pub enum StudyCommand {
    /// Join the run files of one or more study directories (the shards of one study) into
    /// `--into DIR/metrics.csv`, `runs.csv` and `profiles.csv`.
    Merge {
        /// The shards' study directories.
        #[arg(required = true, value_name = "DIR")]
        dirs: Vec<PathBuf>,
        /// Where metrics.csv goes.
        #[arg(long, value_name = "DIR")]
        into: PathBuf,
        /// The study's run count (all shards' runs must be there).
        #[arg(long)]
        runs: usize,
    },
    /// The statistics of seed §3.2.6 on a study's metrics (or a `rig metrics` CSV): Tables
    /// 3.3-3.7, repeated-measures ANOVAs with Holm post-hoc tests, the hits' logistic
    /// regression, into `report.md`, `tables.csv`, `tests.csv`.
    Analyze {
        /// A study directory (its metrics.csv) or a metrics CSV.
        #[arg(value_name = "STUDY|CSV")]
        input: PathBuf,
        /// Where the analysis goes [default: STUDY/analysis, or CSV-STEM-analysis beside it].
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// Draw the obstacle-frame figures (Fig. 3.5 and 3.9's analogues) from `DIR/profiles.csv`
    /// into `--out FIGDIR` (docs/study.md).
    Plot {
        /// A study's directory (holding profiles.csv).
        #[arg(value_name = "DIR")]
        dir: PathBuf,
        /// Where the PNGs go.
        #[arg(long, value_name = "FIGDIR")]
        out: PathBuf,
    },
}

fn setup(what: impl Into<String>, reason: impl std::fmt::Display) -> SupervisorError {
    SupervisorError::Setup {
        what: what.into(),
        reason: reason.to_string(),
    }
}

/// One run of the study.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedRun {
    /// Its index in the study (0-based).
    pub index: usize,
    /// The participant's index in the population.
    pub participant: usize,
    /// The participant's id.
    pub id: String,
    /// The scheme.
    pub scheme: Scheme,
    /// Which run of that scheme (0-based).
    pub repetition: usize,
    /// The run plan's seed.
    pub plan_seed: u64,
}

impl PlannedRun {
    /// The run's name (its file's stem): `r0007-sim-002-adaptive-1`.
    pub fn name(&self) -> String {
        format!(
            "r{:04}-{}-{}-{}",
            self.index,
            self.id,
            scheme_name(self.scheme),
            self.repetition
        )
    }
}

fn scheme_name(s: Scheme) -> &'static str {
    match s {
        Scheme::Assistive => "assistive",
        Scheme::ActiveSafety => "active-safety",
        Scheme::Adaptive => "adaptive",
    }
}

fn population(arg: &str) -> Result<Population, SupervisorError> {
    let p = if rig_config::populations::names().contains(&arg) {
        Population::shipped(arg)
    } else {
        Population::load(Path::new(arg))
    };
    p.map_err(|e| setup(format!("--population {arg}"), e))
}

/// The study's runs (module docs).
pub fn plan(args: &StudyArgs, pop: &Population) -> Vec<PlannedRun> {
    let mut runs = Vec::new();
    for p in 0..args.participants {
        let id = pop.draw_one(args.population_seed, p).id;
        let mut order = [Scheme::Assistive, Scheme::ActiveSafety, Scheme::Adaptive];
        let mixed = args.seed ^ (p as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        rig_world::rng::SplitMix64::new(mixed).shuffle(&mut order);
        for scheme in order {
            for repetition in 0..args.runs_per_scheme {
                let index = runs.len();
                runs.push(PlannedRun {
                    index,
                    participant: p,
                    id: id.clone(),
                    scheme,
                    repetition,
                    plan_seed: args.seed.wrapping_mul(1_000_003).wrapping_add(index as u64),
                });
            }
        }
    }
    runs
}

fn parse_shard(s: &str) -> Result<(usize, usize), SupervisorError> {
    let bad = || {
        setup(
            format!("--shard {s}"),
            "expected i/N with 0 ≤ i < N, e.g. 0/4",
        )
    };
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (i.parse().map_err(|_| bad())?, n.parse().map_err(|_| bad())?);
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok((i, n))
}

/// The scenario of one run: `study-run` with this participant, plan, scheme and the study's
/// calibration store.
fn scenario_of(
    args: &StudyArgs,
    run: &PlannedRun,
    store: &Path,
) -> Result<Scenario, SupervisorError> {
    let mut s = Scenario::shipped("study-run").map_err(|e| setup("the study-run scenario", e))?;
    s.name = format!("study-{}", run.name());
    s.description = format!("rig study: {}", run.name());
    if let Some(d) = args.duration {
        s.duration_s = d;
    }
    s.automation.schemes = vec![SchemeStep {
        at_s: 0.0,
        scheme: run.scheme,
    }];
    s.study = Some(StudyPart {
        participant: run.id.clone(),
        course: StudySource {
            seed: Some(args.course_seed),
            file: None,
        },
        plan: StudySource {
            seed: Some(run.plan_seed),
            file: None,
        },
        simulated: Some(SimulatedParticipant {
            population: args.population.clone(),
            index: run.participant,
            seed: args.population_seed,
        }),
        calibrations: Some(store.display().to_string()),
    });
    for kv in &args.set {
        apply_set(&mut s.config, kv)?;
    }
    s.check(&s.name.clone())
        .map_err(|e| setup(format!("run {}", run.name()), e))?;
    Ok(s)
}

/// Puts `--set KEY=VALUE` into a scenario's `[config]` table (KEY dotted, VALUE TOML).
pub fn apply_set(config: &mut toml::Table, kv: &str) -> Result<(), SupervisorError> {
    let what = || format!("--set {kv}");
    let (key, value) = kv
        .split_once('=')
        .ok_or_else(|| setup(what(), "expected KEY=VALUE, e.g. nmpc.horizon_steps=50"))?;
    let (key, value) = (key.trim(), value.trim());
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| {
        p.is_empty()
            || !p
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    }) {
        return Err(setup(
            what(),
            format!(
                "`{key}` is not a dotted configuration key (letters, digits, _ and - between dots)"
            ),
        ));
    }
    let value: toml::Value = format!("v = {value}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .ok_or_else(|| {
            setup(
                what(),
                format!("`{value}` is not a TOML value (a string needs quotes: '\"fixed\"')"),
            )
        })?;
    let mut table = config;
    for (i, part) in parts.iter().enumerate() {
        if i + 1 == parts.len() {
            table.insert((*part).to_string(), value);
            return Ok(());
        }
        let entry = table
            .entry((*part).to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        table = match entry {
            toml::Value::Table(t) => t,
            _ => {
                return Err(setup(
                    what(),
                    format!("`{}` is a value, not a section", parts[..=i].join(".")),
                ));
            }
        };
    }
    Ok(())
}

/// The options that decide a study's runs, as `OUT/study.toml` records them: a study started
/// again in the same directory with other options is refused (its runs would not be one
/// study's).
fn manifest(args: &StudyArgs) -> String {
    let q = |s: &str| toml::Value::String(s.to_string()).to_string();
    let mut m =
        String::from("# rig study's options for this directory (a resume must give the same)\n");
    m.push_str(&format!("participants = {}\n", args.participants));
    m.push_str(&format!("runs_per_scheme = {}\n", args.runs_per_scheme));
    m.push_str(&format!("population = {}\n", q(&args.population)));
    m.push_str(&format!("population_seed = {}\n", args.population_seed));
    m.push_str(&format!("course_seed = {}\n", args.course_seed));
    m.push_str(&format!("seed = {}\n", args.seed));
    match args.duration {
        Some(d) => m.push_str(&format!("duration_s = {d:?}\n")),
        None => m.push_str("duration_s = \"the scenario's\"\n"),
    }
    m.push_str(&format!(
        "shard = {}\n",
        q(args.shard.as_deref().unwrap_or("none"))
    ));
    let sets: Vec<String> = args.set.iter().map(|s| q(s)).collect();
    m.push_str(&format!("set = [{}]\n", sets.join(", ")));
    m
}

/// Writes `OUT/study.toml`, or checks it against `args` when the directory has one.
fn check_manifest(out: &Path, args: &StudyArgs) -> Result<(), SupervisorError> {
    let path = out.join("study.toml");
    let want = manifest(args);
    match std::fs::read_to_string(&path) {
        Ok(have) if have == want => Ok(()),
        Ok(have) => {
            let differ: Vec<String> = have
                .lines()
                .zip(want.lines())
                .filter(|(a, b)| a != b)
                .map(|(a, b)| format!("`{a}` there, `{b}` now"))
                .collect();
            Err(setup(
                path.display().to_string(),
                format!(
                    "this directory holds a study with other options ({}): give the same options to resume it, or another --out",
                    differ.join("; ")
                ),
            ))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::write(&path, want).map_err(|e| setup(path.display().to_string(), e))
        }
        Err(e) => Err(setup(path.display().to_string(), e)),
    }
}

/// The header of `runs.csv`.
pub const RUNS_HEADER: &str = "run,participant,scheme,repetition,plan_seed,obstacles_measured,hits,latched,latch_cause,finished,max_abs_lateral_m";

/// What one run gives: its metrics rows, its `runs.csv` row and its profile rows (no
/// headers).
struct RunFiles {
    rows: String,
    summary: String,
    profile: String,
}

/// Runs one run in one process (with `--keep-recordings`, writing its recording under
/// `recordings`).
fn run_one(
    args: &StudyArgs,
    run: &PlannedRun,
    store: &Path,
    recordings: Option<&Path>,
) -> Result<RunFiles, SupervisorError> {
    let scenario = scenario_of(args, run, store)?;
    let fail = |e: &dyn std::fmt::Display| setup(format!("run {}", run.name()), e);
    let cfg = scenario.rig_config(&scenario.name).map_err(|e| fail(&e))?;
    let files = rig_world::StudyFiles::load(&cfg, &scenario).map_err(|e| fail(&e))?;
    let mut rig = InProcessRig::with_config(cfg.clone(), &scenario).map_err(|e| fail(&e))?;
    let mut track = Vec::with_capacity(usize::try_from(rig.steps_total()).unwrap_or(0));
    let mut recording = recordings
        .map(|d| StudyRecording::create(&d.join(run.name()), &cfg, &scenario))
        .transpose()?;
    let mut missing = false;
    let (mut finished, mut stray) = (false, 0.0f64);
    rig.run(|r| {
        if let Some(rec) = recording.as_mut() {
            rec.step(r);
        }
        match &r.world {
            Some(w) => {
                finished |= w.finished;
                stray = stray.max(w.lateral_offset_m.abs());
                // The sensor sample of this step is the one the plant used (its rig state's
                // sensor_seq).
                track.push(super::metrics::track_sample(
                    w,
                    r.state.sensor_torque_nm,
                    r.sample.grip_force_n,
                ));
            }
            None => missing = true,
        }
    });
    if let Some(rec) = recording {
        rec.finish()?;
    }
    if missing {
        return Err(fail(&"a study run without world states"));
    }
    let m = rig_study::obstacle_metrics(
        &files.course,
        &files.plan,
        &MetricsGeometry::from_config(&cfg),
        &track,
    )
    .map_err(|e| fail(&e))?;
    let mut rows = String::new();
    for o in &m {
        rows.push_str(&csv_row(&run.name(), &run.id, scheme_name(run.scheme), o));
        rows.push('\n');
    }
    let profiles = rig_study::obstacle_profiles(
        &files.course,
        &files.plan,
        &ProfileWindow::from_config(&cfg),
        &track,
    )
    .map_err(|e| fail(&e))?;
    let mut profile = String::new();
    for p in &profiles {
        profile.push_str(&profile_csv_rows(
            &run.name(),
            &run.id,
            scheme_name(run.scheme),
            p,
        ));
    }
    let latched = rig.motor_driver().latched();
    let summary = format!(
        "{},{},{},{},{},{},{},{},{},{},{}\n",
        run.name(),
        run.id,
        scheme_name(run.scheme),
        run.repetition,
        run.plan_seed,
        m.len(),
        m.iter().filter(|o| o.hit).count(),
        u8::from(latched.is_some()),
        latched.map_or(String::new(), |f| f
            .fault_code()
            .map_or("unknown", |c| c.name())
            .to_string()),
        u8::from(finished),
        stray,
    );
    Ok(RunFiles {
        rows,
        summary,
        profile,
    })
}

/// A run's metrics file, which marks it done.
fn run_file(dir: &Path, run: &PlannedRun) -> PathBuf {
    dir.join("runs").join(format!("{}.csv", run.name()))
}

/// The profile file beside a run's metrics file `metrics` (`<run>.csv`).
fn profile_file(metrics: &Path) -> PathBuf {
    metrics.with_extension(PROFILE_EXTENSION)
}

/// The profile files' extension after the run's name.
const PROFILE_EXTENSION: &str = "profile.csv";

/// Writes `body` to `path` through a temporary name.
fn write_atomically(path: &Path, body: &str) -> Result<(), SupervisorError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, body)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| setup(path.display().to_string(), e))
}

/// Stores every participant's calibration (simulated: its drawn relaxed and maximal grip).
fn calibrate(
    args: &StudyArgs,
    pop: &Population,
    store: &CalibrationStore,
) -> Result<(), SupervisorError> {
    for p in 0..args.participants {
        let params = pop.draw_one(args.population_seed, p);
        let (relaxed, max) = params.calibration_n();
        let cal = GripCalibration {
            participant: params.id.clone(),
            relaxed_grip_n: relaxed,
            max_grip_n: max,
            method: CalibrationMethod::Simulated,
            source: Some(format!(
                "population {} seed {} index {p} (rig study)",
                args.population, args.population_seed
            )),
        };
        store
            .save(&cal, true)
            .map_err(|e| setup("storing the participants' calibrations", e))?;
    }
    Ok(())
}

/// Joins the run files of `dirs` for runs 0..`runs` in plan order into `into/metrics.csv`,
/// `runs.csv` and `profiles.csv`; fails naming the first run missing from every directory.
pub fn merge(dirs: &[PathBuf], into: &Path, runs: usize) -> Result<usize, SupervisorError> {
    let mut files: Vec<(usize, PathBuf)> = Vec::new();
    for d in dirs {
        let rd = d.join("runs");
        let entries = std::fs::read_dir(&rd).map_err(|e| setup(format!("{}", rd.display()), e))?;
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if let Some(idx) = name
                .strip_prefix('r')
                .and_then(|s| s.get(..4))
                .and_then(|s| s.parse::<usize>().ok())
                && name.ends_with(".csv")
                && !name.ends_with(&format!(".{PROFILE_EXTENSION}"))
            {
                files.push((idx, e.path()));
            }
        }
    }
    files.sort();
    files.dedup_by(|a, b| a.0 == b.0);
    files.retain(|(_, f)| f.extension().is_some_and(|e| e == "csv"));
    for r in 0..runs {
        if files.get(r).map(|f| f.0) != Some(r) {
            return Err(setup(
                "rig study merge",
                format!(
                    "run {r} has no file in any of the directories given (a shard not run, or not finished)"
                ),
            ));
        }
    }
    let mut text = String::from(CSV_HEADER);
    text.push('\n');
    let mut summary = String::from(RUNS_HEADER);
    summary.push('\n');
    let mut profiles = String::from(PROFILE_CSV_HEADER);
    profiles.push('\n');
    let read = |f: &Path| std::fs::read_to_string(f).map_err(|e| setup(f.display().to_string(), e));
    for (_, f) in files.iter().take(runs) {
        text.push_str(&read(f)?);
        summary.push_str(&read(&f.with_extension("summary"))?);
        profiles.push_str(&read(&profile_file(f))?);
    }
    std::fs::create_dir_all(into).map_err(|e| setup(into.display().to_string(), e))?;
    for (name, body) in [
        ("metrics.csv", text),
        ("runs.csv", summary),
        ("profiles.csv", profiles),
    ] {
        let out = into.join(name);
        std::fs::write(&out, body).map_err(|e| setup(out.display().to_string(), e))?;
    }
    Ok(runs)
}

/// `rig study`.
pub fn study(args: &StudyArgs) -> Result<ExitCode, SupervisorError> {
    match &args.command {
        Some(StudyCommand::Merge { dirs, into, runs }) => {
            let n = merge(dirs, into, *runs)?;
            eprintln!(
                "rig study merge: {n} runs into {} (and runs.csv, profiles.csv)",
                into.join("metrics.csv").display()
            );
            return Ok(ExitCode::SUCCESS);
        }
        Some(StudyCommand::Plot { dir, out }) => {
            let written = super::study_plot::plot_study(dir, out)?;
            for f in &written {
                eprintln!("rig study plot: {}", f.display());
            }
            return Ok(ExitCode::SUCCESS);
        }
        Some(StudyCommand::Analyze { input, out }) => {
            let report = super::analysis::analyze(input, out.as_deref())?;
            eprintln!("rig study analyze: {}", report.display());
            return Ok(ExitCode::SUCCESS);
        }
        None => {}
    }
    let Some(out) = &args.out else {
        return Err(setup("rig study", "--out DIR is required"));
    };
    if args.participants == 0 || args.runs_per_scheme == 0 {
        return Err(setup(
            "rig study",
            "--participants and --runs-per-scheme must be at least 1",
        ));
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(setup(
            format!("--duration {d}"),
            "expected a positive number of seconds",
        ));
    }
    let pop = population(&args.population)?;
    let all = plan(args, &pop);
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    let mine: Vec<&PlannedRun> = all
        .iter()
        .filter(|r| shard.is_none_or(|(i, n)| r.index % n == i))
        .collect();
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        return Err(setup("--jobs 0", "expected at least one worker"));
    }
    // Bad --set keys or values are refused before anything is written (the first run's
    // configuration is every run's but for participant, plan and scheme; assistive, which
    // needs no calibration yet).
    if let Some(first) = all.first() {
        let probe = PlannedRun {
            scheme: Scheme::Assistive,
            ..first.clone()
        };
        let mut sc = scenario_of(args, &probe, &out.join("calibrations"))?;
        if let Some(st) = sc.study.as_mut() {
            // Checked without the participant's grip calibration: none is stored yet.
            st.calibrations = None;
        }
        sc.rig_config(&sc.name)
            .map_err(|e| setup("rig study --set", e))?;
    }
    let runs_dir = out.join("runs");
    std::fs::create_dir_all(&runs_dir).map_err(|e| setup(runs_dir.display().to_string(), e))?;
    let out_abs = std::fs::canonicalize(out).map_err(|e| setup(out.display().to_string(), e))?;
    let store_dir = out_abs.join("calibrations");
    check_manifest(out, args)?;
    let recordings_dir = args.keep_recordings.then(|| out_abs.join("recordings"));
    calibrate(args, &pop, &CalibrationStore::new(&store_dir))?;
    let todo: Vec<&PlannedRun> = mine
        .iter()
        .copied()
        .filter(|r| !run_file(out, r).exists())
        .collect();
    eprintln!(
        "rig study: {} runs{}, {} done before, {} to run on {jobs} threads",
        mine.len(),
        shard.map_or(String::new(), |(i, n)| format!(
            " (shard {i}/{n} of {})",
            all.len()
        )),
        mine.len() - todo.len(),
        todo.len()
    );
    let start = Instant::now();
    let next = AtomicUsize::new(0);
    let progress = Mutex::new(Progress::new(todo.len()));
    let first_error: Mutex<Option<SupervisorError>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(todo.len().max(1)) {
            scope.spawn(|| {
                loop {
                    if first_error.lock().map_or(true, |g| g.is_some()) {
                        return;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(run) = todo.get(k) else { return };
                    let result = run_one(args, run, &store_dir, recordings_dir.as_deref())
                        .and_then(|f| {
                            // The summary and the profile first: the metrics file marks the
                            // run done.
                            let file = run_file(out, run);
                            write_atomically(&file.with_extension("summary"), &f.summary)?;
                            write_atomically(&profile_file(&file), &f.profile)?;
                            write_atomically(&file, &f.rows)
                        });
                    match result {
                        Ok(()) => {
                            if let Ok(mut p) = progress.lock() {
                                p.done(start.elapsed().as_secs_f64(), &run.name());
                            }
                        }
                        Err(e) => {
                            if let Ok(mut g) = first_error.lock() {
                                g.get_or_insert(e);
                            }
                            return;
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().ok().flatten() {
        return Err(e);
    }
    let wall = start.elapsed().as_secs_f64();
    let simulated: f64 = todo.len() as f64
        * args
            .duration
            .unwrap_or_else(|| Scenario::shipped("study-run").map_or(0.0, |s| s.duration_s));
    eprintln!(
        "rig study: {} runs in {wall:.1} s: {simulated:.0} s of driving, {:.0}× real time",
        todo.len(),
        simulated / wall.max(1e-9)
    );
    if shard.is_none() {
        merge(std::slice::from_ref(out), out, all.len())?;
        eprintln!(
            "rig study: {} (and runs.csv, profiles.csv)",
            out.join("metrics.csv").display()
        );
    } else {
        eprintln!(
            "rig study: shard done; `rig study merge DIR... --into OUT --runs {}` joins the shards",
            all.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The progress on standard error: on a terminal one bar redrawn in place,
/// `[#####-----] n/N runs, elapsed, ETA`; otherwise (a log, a test) the same as one line per
/// finished run.
struct Progress {
    total: usize,
    done: usize,
    tty: bool,
}

impl Progress {
    fn new(total: usize) -> Self {
        Self {
            total,
            done: 0,
            tty: std::io::stderr().is_terminal(),
        }
    }

    /// One more run done, `elapsed_s` after the start.
    fn done(&mut self, elapsed_s: f64, run: &str) {
        self.done += 1;
        let line = progress_line(self.done, self.total, elapsed_s, run);
        if self.tty {
            // Cleared to the line's end: a shorter line leaves nothing of the last.
            eprint!("\r{line}\x1b[K");
            if self.done == self.total {
                eprintln!();
            }
        } else {
            eprintln!("{line}");
        }
    }
}

/// `rig study: [#####-----] n/N runs, 12 s, ETA 30 s (run)`.
fn progress_line(done: usize, total: usize, elapsed_s: f64, run: &str) -> String {
    const WIDTH: usize = 30;
    let filled = (done * WIDTH / total.max(1)).min(WIDTH);
    let bar = "#".repeat(filled) + &"-".repeat(WIDTH - filled);
    let eta = elapsed_s / done.max(1) as f64 * total.saturating_sub(done) as f64;
    format!(
        "rig study: [{bar}] {done}/{total} runs, {} elapsed, ETA {} ({run})",
        clock(elapsed_s),
        clock(eta)
    )
}

/// Seconds as `42 s`, `3 min 05 s` or `1 h 02 min`.
fn clock(s: f64) -> String {
    let s = if s.is_finite() {
        s.max(0.0).round() as u64
    } else {
        0
    };
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, s % 3600 / 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_progress_line_is_a_bar_with_counts_and_times() {
        assert_eq!(
            progress_line(3, 6, 12.4, "r0002"),
            "rig study: [###############---------------] 3/6 runs, 12 s elapsed, ETA 12 s (r0002)"
        );
        assert!(
            progress_line(6, 6, 125.0, "x")
                .contains("[##############################] 6/6 runs, 2 min 05 s elapsed, ETA 0 s")
        );
        assert_eq!(clock(3725.0), "1 h 02 min");
    }

    #[test]
    fn profile_files_sit_beside_the_metrics_files() {
        assert_eq!(
            profile_file(Path::new("o/runs/r0001-sim-000-adaptive-0.csv")),
            Path::new("o/runs/r0001-sim-000-adaptive-0.profile.csv")
        );
    }
}
