//! `rig sim sweep`: the NMPC modulator's robustness sweep outside the seed's nominal cases
//! (docs/nmpc.md §8).
//!
//! Every case is a 15 s run of the whole rig in one process in lock-step (as
//! [`crate::run_scenario`]: emulated hardware, sensors, the 1 kHz loop, the motor driver and
//! the adaptive NMPC), built from the shipped `uncooperative-active-safety` scenario (Eq. 2.24
//! intents, W = 1 rad, θ_A = ∓0.9 θ_H) with these axes changed:
//!
//! * **scheme**: assistive, active safety, a switch from active safety to assistive at 5 s
//!   (a change of the scheme in force), or chapter 3's adaptive scheme (the weights follow
//!   the plant's grip level, seed §3.2.4.3, `[nmpc.schemes.adaptive]`);
//! * **β_A**: `automation.beta_*` (Table 2.1: 0.1 assistive, 1 active safety; Table 4.1: 1);
//! * **driver**: Z̄_H of Table 2.1 (assistive [0.5, 1], active safety [0.1, 0.1]), of Table 4.1
//!   (assistive [0.5, 3], active safety [0.2, 0.5]), or a drift from [0.5, 1] to [0.1, 0.1] at
//!   5 s (Eq. 2.3a's memory makes the step a drift); Z_A(0) = Z̄_H(0), the baseline of §2.4;
//! * **intent**: cooperative (θ_A = 0.9 θ_H) or uncooperative (θ_A = −0.9 θ_H);
//! * **variant**: nominal or PC (order `nmpc.pc_order`);
//! * **cell**: the horizon `N` and iteration budget `k_max` (Table 2.2's grid or Table 2.1's 10 × 12);
//! * **seed**: the emulated driver's draw of Z̄_H and its noise, the sensors' noise;
//! * **perturbation**: the wheel's start angle (0, or a tiny offset: −1e-10 rad already moves
//!   the floor-quantised encoder by one count).
//!
//! Per case it reports: the safe-state latch (when, which fault), the published Z_A's range
//! and the updates outside `automation.min_*/max_*`, ‖F‖ quantiles and the share of updates at
//! or below the solver's tolerance `nmpc.kkt_tolerance`, fallback updates and episodes, and the
//! chapter-2 outcome measures over Eq. 2.24's hold window (θ_S − θ_H, θ_S − θ_A, peak |τ_T|).

use std::io::IsTerminal as _;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use rig_config::host::ModulatorPolicy;
use rig_config::{
    ImpedanceStep, IntentProfile, NmpcVariant, RigConfig, Scenario, Scheme, SchemeStep,
};
use rig_contract::FallbackCode;

use crate::{
    Latch, Policy, ReproError, Sample, Trace, max_abs, quantile, run_scenario_from, segment_stats,
    segments,
};

/// The scheme axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum SchemeCase {
    /// Assistive weights throughout.
    Assistive,
    /// Active-safety weights throughout.
    ActiveSafety,
    /// Active safety until 5 s, then assistive.
    Switch,
    /// Chapter 3's adaptive scheme: the weights follow the grip level (seed §3.2.4.3).
    Adaptive,
}

/// The driver axis: Z̄_H of the emulated driver (and the NMPC's estimate).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum DriverCase {
    /// Table 2.1 assistive: [0.5, 1].
    Ch2Assistive,
    /// Table 2.1 active safety: [0.1, 0.1].
    Ch2ActiveSafety,
    /// Table 4.1 assistive: [0.5, 3].
    Ch4Assistive,
    /// Table 4.1 active safety: [0.2, 0.5].
    Ch4ActiveSafety,
    /// [0.5, 1] until 5 s, then [0.1, 0.1] (a strong driver weakening).
    Drift,
}

/// The intent axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum IntentCase {
    /// θ_A = 0.9 θ_H.
    Cooperative,
    /// θ_A = −0.9 θ_H.
    Uncooperative,
}

/// The prediction model axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum VariantCase {
    /// Deterministic prediction.
    Nominal,
    /// Polynomial chaos over (B_H, K_H).
    Pc,
}

impl SchemeCase {
    /// Its name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Assistive => "assistive",
            Self::ActiveSafety => "active-safety",
            Self::Switch => "switch",
            Self::Adaptive => "adaptive",
        }
    }
}

impl DriverCase {
    /// Its name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ch2Assistive => "ch2-assistive",
            Self::Ch2ActiveSafety => "ch2-active-safety",
            Self::Ch4Assistive => "ch4-assistive",
            Self::Ch4ActiveSafety => "ch4-active-safety",
            Self::Drift => "drift",
        }
    }

    /// The impedance schedule `[(from s, [B̄_H, K̄_H])]`.
    pub fn schedule(self) -> Vec<(f64, [f64; 2])> {
        match self {
            Self::Ch2Assistive => vec![(0.0, [0.5, 1.0])],
            Self::Ch2ActiveSafety => vec![(0.0, [0.1, 0.1])],
            Self::Ch4Assistive => vec![(0.0, [0.5, 3.0])],
            Self::Ch4ActiveSafety => vec![(0.0, [0.2, 0.5])],
            Self::Drift => vec![(0.0, [0.5, 1.0]), (5.0, [0.1, 0.1])],
        }
    }
}

impl IntentCase {
    /// Its name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cooperative => "cooperative",
            Self::Uncooperative => "uncooperative",
        }
    }
}

impl VariantCase {
    /// Its name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Nominal => "nominal",
            Self::Pc => "pc",
        }
    }
}

/// A horizon cell `N × k_max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Cell {
    /// `nmpc.horizon_steps` (and `control_horizon_steps`).
    pub horizon: u64,
    /// `nmpc.max_iterations`.
    pub iterations: u64,
}

impl std::str::FromStr for Cell {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?}: expected NxK, e.g. 10x12 (N = horizon steps, K = k_max)");
        let (n, k) = s.split_once(['x', 'X']).ok_or_else(bad)?;
        let horizon: u64 = n.trim().parse().map_err(|_| bad())?;
        let iterations: u64 = k.trim().parse().map_err(|_| bad())?;
        if !(1..=1000).contains(&horizon) || !(1..=200).contains(&iterations) {
            return Err(format!(
                "{s:?}: N must be in [1, 1000] and K in [1, 200] (nmpc.horizon_steps, nmpc.max_iterations)"
            ));
        }
        Ok(Self {
            horizon,
            iterations,
        })
    }
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.horizon, self.iterations)
    }
}

/// Table 2.2's grid: N ∈ {10, 20, 30} × k_max ∈ {10, 15, 20}.
pub fn table_2_2_cells() -> Vec<Cell> {
    let mut v = Vec::new();
    for horizon in [10, 20, 30] {
        for iterations in [10, 15, 20] {
            v.push(Cell {
                horizon,
                iterations,
            });
        }
    }
    v
}

/// One case of the sweep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepCase {
    /// Scheme.
    pub scheme: SchemeCase,
    /// β_A (both gains).
    pub beta: f64,
    /// Driver.
    pub driver: DriverCase,
    /// Intent.
    pub intent: IntentCase,
    /// Variant.
    pub variant: VariantCase,
    /// Horizon cell.
    pub cell: Cell,
    /// Seed.
    pub seed: u64,
    /// Start angle of the wheel, rad.
    pub perturbation_rad: f64,
}

impl SweepCase {
    /// The case's group: every axis but seed and perturbation.
    pub fn group(&self) -> String {
        format!(
            "{} | {} | {} | {} | {} | {}",
            self.scheme.name(),
            rig_config::fmt_num(self.beta),
            self.driver.name(),
            self.intent.name(),
            self.variant.name(),
            self.cell
        )
    }
}

/// `rig sim sweep`'s options. Every axis takes a comma-separated list; the sweep is their
/// product.
#[derive(Debug, Clone, clap::Args)]
pub struct SweepArgs {
    /// Schemes.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "assistive,active-safety,switch,adaptive"
    )]
    pub schemes: Vec<SchemeCase>,
    /// β_A values (`automation.beta_damping` = `beta_stiffness`).
    #[arg(long, value_delimiter = ',', default_value = "0.1,1")]
    pub betas: Vec<f64>,
    /// Drivers.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "ch2-assistive,ch2-active-safety,ch4-assistive,ch4-active-safety,drift"
    )]
    pub drivers: Vec<DriverCase>,
    /// Intents.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "cooperative,uncooperative"
    )]
    pub intents: Vec<IntentCase>,
    /// Prediction models.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "nominal,pc")]
    pub variants: Vec<VariantCase>,
    /// Horizon cells `NxK` (`table-2-2`: the nine cells of Table 2.2).
    #[arg(long, value_delimiter = ',', default_value = "10x12")]
    pub cells: Vec<String>,
    /// Seeds per case (1 … N).
    #[arg(long, default_value_t = 10)]
    pub seeds: u64,
    /// Start angles of the wheel, rad.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        default_value = "0,-1e-10"
    )]
    pub perturbations: Vec<f64>,
    /// Simulated seconds per case.
    #[arg(long, default_value_t = 15.0)]
    pub duration: f64,
    /// Worker threads (default: the CPUs this process may use).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Write one CSV row per case here.
    #[arg(long, value_name = "FILE")]
    pub out: Option<std::path::PathBuf>,
    /// Write the table per group (Markdown) here.
    #[arg(long, value_name = "FILE")]
    pub table: Option<std::path::PathBuf>,
    /// Also run the non-adaptive baseline (Z_A = Z̄_H(0) fixed) of every case, for its outcome
    /// measures beside the NMPC's.
    #[arg(long)]
    pub baseline: bool,
}

impl SweepArgs {
    /// The cases, in a fixed order; `Err` names a bad option.
    pub fn cases(&self) -> Result<Vec<SweepCase>, String> {
        let mut cells = Vec::new();
        for c in &self.cells {
            if c == "table-2-2" {
                cells.extend(table_2_2_cells());
            } else {
                cells.push(c.parse::<Cell>().map_err(|e| format!("--cells {e}"))?);
            }
        }
        if let Some(b) = self
            .betas
            .iter()
            .find(|b| !(b.is_finite() && **b > 0.0 && **b <= 100.0))
        {
            return Err(format!(
                "--betas {b}: expected β_A in (0, 100] (automation.beta_*)"
            ));
        }
        if let Some(p) = self
            .perturbations
            .iter()
            .find(|p| !(p.is_finite() && p.abs() <= 1.0))
        {
            return Err(format!(
                "--perturbations {p}: expected a start angle within ±1 rad"
            ));
        }
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 600.0) {
            return Err(format!("--duration {}: expected (0, 600] s", self.duration));
        }
        if !(1..=10_000).contains(&self.seeds) {
            return Err(format!("--seeds {}: expected 1 … 10000", self.seeds));
        }
        let mut v = Vec::new();
        for &scheme in &self.schemes {
            for &beta in &self.betas {
                for &driver in &self.drivers {
                    for &intent in &self.intents {
                        for &variant in &self.variants {
                            for &cell in &cells {
                                for seed in 1..=self.seeds {
                                    for &perturbation_rad in &self.perturbations {
                                        v.push(SweepCase {
                                            scheme,
                                            beta,
                                            driver,
                                            intent,
                                            variant,
                                            cell,
                                            seed,
                                            perturbation_rad,
                                        });
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        if v.is_empty() {
            return Err("the sweep has no case (an empty axis)".into());
        }
        Ok(v)
    }
}

/// What one case gave.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseResult {
    /// The case.
    pub case: SweepCase,
    /// The safe-state latch, if any.
    pub latch: Option<Latch>,
    /// Modulator updates.
    pub updates: usize,
    /// Smallest published `[B_A, K_A]`.
    pub z_min: [f64; 2],
    /// Largest published `[B_A, K_A]`.
    pub z_max: [f64; 2],
    /// Updates whose published Z_A lay outside `automation.min_*/max_*`, or whose policy
    /// output the modulator replaced for lying outside them (`FallbackCode::OutOfBounds`).
    pub out_of_bounds: usize,
    /// Updates with an evaluated ‖F‖.
    pub evaluated: usize,
    /// ‖F‖ median, 99th percentile and maximum over the evaluated updates.
    pub kkt: [f64; 3],
    /// Share of the evaluated updates with ‖F‖ ≤ `nmpc.kkt_tolerance`.
    pub within_tolerance: f64,
    /// Updates whose output was a fallback.
    pub fallbacks: usize,
    /// Fallback episodes (runs of consecutive fallback updates).
    pub fallback_episodes: usize,
    /// Mean θ_S − θ_H over Eq. 2.24's hold window.
    pub hold_error_driver: f64,
    /// Mean θ_S − θ_A over the hold window.
    pub hold_error_automation: f64,
    /// Peak |τ_T| over the run.
    pub peak_abs_tau_t: f64,
    /// The baseline's outcome measures of the same case, when it was run.
    pub baseline: Option<Outcome>,
}

/// The chapter-2 outcome measures of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Mean θ_S − θ_H over the hold window.
    pub hold_error_driver: f64,
    /// Mean θ_S − θ_A over the hold window.
    pub hold_error_automation: f64,
    /// Peak |τ_T|.
    pub peak_abs_tau_t: f64,
    /// The safe-state latch, if any.
    pub latch: Option<Latch>,
}

fn outcome(s: &Scenario, tr: &Trace) -> Outcome {
    let st = segments(s)
        .first()
        .map(|g| segment_stats(tr, g))
        .unwrap_or_default();
    Outcome {
        hold_error_driver: st.hold_theta_s - st.hold_theta_h,
        hold_error_automation: st.hold_theta_s - st.hold_theta_a,
        peak_abs_tau_t: max_abs(tr.samples.iter().map(|r| r.tau_t)),
        latch: tr.latch.clone(),
    }
}

fn err(case: &SweepCase, source: rig_config::ConfigError) -> ReproError {
    tracing::debug!(case = %case.group(), "sweep case rejected");
    ReproError::Config {
        case: "sweep",
        source,
    }
}

/// The scenario and configuration of one case.
pub fn case_config(case: &SweepCase, duration_s: f64) -> Result<(Scenario, RigConfig), ReproError> {
    let mut s = Scenario::shipped("uncooperative-active-safety").map_err(|e| err(case, e))?;
    s.name = "sweep".into();
    s.seed = case.seed;
    s.duration_s = duration_s;
    let sign = match case.intent {
        IntentCase::Cooperative => 0.9,
        IntentCase::Uncooperative => -0.9,
    };
    if let IntentProfile::Eq2_24 {
        delay_s,
        transition_s,
        hold_s,
        amplitude_rad,
    } = s.driver.intent
    {
        s.automation.intent = IntentProfile::Eq2_24 {
            delay_s,
            transition_s,
            hold_s,
            amplitude_rad: sign * amplitude_rad,
        };
    }
    s.automation.schemes = match case.scheme {
        SchemeCase::Assistive => vec![SchemeStep {
            at_s: 0.0,
            scheme: Scheme::Assistive,
        }],
        SchemeCase::ActiveSafety => vec![SchemeStep {
            at_s: 0.0,
            scheme: Scheme::ActiveSafety,
        }],
        SchemeCase::Switch => vec![
            SchemeStep {
                at_s: 0.0,
                scheme: Scheme::ActiveSafety,
            },
            SchemeStep {
                at_s: 5.0,
                scheme: Scheme::Assistive,
            },
        ],
        SchemeCase::Adaptive => vec![SchemeStep {
            at_s: 0.0,
            scheme: Scheme::Adaptive,
        }],
    };
    let schedule = case.driver.schedule();
    s.driver.impedance = schedule
        .iter()
        .map(|(at_s, z)| ImpedanceStep {
            at_s: *at_s,
            damping_nms_per_rad: z[0],
            stiffness_nm_per_rad: z[1],
        })
        .collect();
    let mut c = s.rig_config("sweep").map_err(|e| err(case, e))?;
    c.host.modulator.policy = ModulatorPolicy::Nmpc;
    c.nmpc.variant = match case.variant {
        VariantCase::Nominal => NmpcVariant::Nominal,
        VariantCase::Pc => NmpcVariant::Pc,
    };
    c.nmpc.horizon_steps = case.cell.horizon;
    c.nmpc.control_horizon_steps = case.cell.horizon;
    c.nmpc.max_iterations = case.cell.iterations;
    c.automation.beta_damping = case.beta;
    c.automation.beta_stiffness = case.beta;
    let z0 = schedule.first().map_or([0.1, 0.1], |(_, z)| *z);
    c.driver.mean_damping_nms_per_rad = z0[0];
    c.driver.mean_stiffness_nm_per_rad = z0[1];
    // §2.4's baseline: Z_A(0) = Z̄_H(0), also the NMPC's fallback.
    c.automation.initial_damping_nms_per_rad = z0[0];
    c.automation.initial_stiffness_nm_per_rad = z0[1];
    c.nmpc.fallback_damping_nms_per_rad = z0[0];
    c.nmpc.fallback_stiffness_nm_per_rad = z0[1];
    c.check("sweep").map_err(|e| err(case, e))?;
    Ok((s, c))
}

/// The numbers of one run of a case.
pub fn summarise(case: SweepCase, s: &Scenario, c: &RigConfig, tr: &Trace) -> CaseResult {
    let (lo, hi) = (c.automation.impedance_min(), c.automation.impedance_max());
    let tol = c.nmpc.kkt_tolerance;
    let z = |r: &Sample| [r.b_a, r.k_a];
    let mut z_min = [f64::INFINITY; 2];
    let mut z_max = [f64::NEG_INFINITY; 2];
    let mut out_of_bounds = 0;
    let mut kkt = Vec::with_capacity(tr.samples.len());
    let mut fallbacks = 0;
    let mut episodes = 0;
    let mut in_fallback = false;
    for r in &tr.samples {
        let v = z(r);
        for ((lo_i, hi_i), v_i) in z_min.iter_mut().zip(z_max.iter_mut()).zip(v) {
            *lo_i = lo_i.min(v_i);
            *hi_i = hi_i.max(v_i);
        }
        // Published outside the bounds, or replaced by the modulator because the policy's
        // Z_A was outside them (what the published value alone would hide).
        if !rig_config::impedance_within(v, lo, hi) || r.fallback == FallbackCode::OutOfBounds as u8
        {
            out_of_bounds += 1;
        }
        if r.kkt_norm >= 0.0 {
            kkt.push(r.kkt_norm);
        }
        let fb = r.fallback != FallbackCode::None as u8;
        fallbacks += usize::from(fb);
        episodes += usize::from(fb && !in_fallback);
        in_fallback = fb;
    }
    kkt.sort_by(f64::total_cmp);
    let within = if kkt.is_empty() {
        f64::NAN
    } else {
        kkt.iter().filter(|v| **v <= tol).count() as f64 / kkt.len() as f64
    };
    let o = outcome(s, tr);
    CaseResult {
        case,
        latch: tr.latch.clone(),
        updates: tr.samples.len(),
        z_min,
        z_max,
        out_of_bounds,
        evaluated: kkt.len(),
        kkt: [
            quantile(&kkt, 0.5),
            quantile(&kkt, 0.99),
            kkt.last().copied().unwrap_or(f64::NAN),
        ],
        within_tolerance: within,
        fallbacks,
        fallback_episodes: episodes,
        hold_error_driver: o.hold_error_driver,
        hold_error_automation: o.hold_error_automation,
        peak_abs_tau_t: o.peak_abs_tau_t,
        baseline: None,
    }
}

/// Runs one case (and its baseline with `baseline`).
pub fn run_case(
    case: SweepCase,
    duration_s: f64,
    baseline: bool,
) -> Result<CaseResult, ReproError> {
    let (s, c) = case_config(&case, duration_s)?;
    let tr = run_scenario_from(
        "sweep",
        &s,
        c.clone(),
        Policy::Adaptive,
        case.perturbation_rad,
    )?;
    let mut r = summarise(case, &s, &c, &tr);
    if baseline {
        let mut b = c;
        b.host.modulator.policy = ModulatorPolicy::Fixed;
        let tb = run_scenario_from("sweep", &s, b, Policy::Baseline, case.perturbation_rad)?;
        r.baseline = Some(outcome(&s, &tb));
    }
    Ok(r)
}

/// Runs `cases` on `jobs` threads (at least 1); `progress(done, total, latched)` after each.
/// The results are in the order of `cases`; the first error stops the sweep.
pub fn run(
    cases: &[SweepCase],
    duration_s: f64,
    baseline: bool,
    jobs: usize,
    progress: impl Fn(usize, usize, usize) + Sync,
) -> Result<Vec<CaseResult>, ReproError> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let latched = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<CaseResult>>> = Mutex::new(vec![None; cases.len()]);
    let failure: Mutex<Option<ReproError>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, cases.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(case) = cases.get(i) else { break };
                    if failure.lock().is_ok_and(|f| f.is_some()) || failure.is_poisoned() {
                        break;
                    }
                    match run_case(*case, duration_s, baseline) {
                        Ok(r) => {
                            if r.latch.is_some() {
                                latched.fetch_add(1, Ordering::Relaxed);
                            }
                            if let Ok(mut v) = results.lock() {
                                v[i] = Some(r);
                            }
                        }
                        Err(e) => {
                            if let Ok(mut f) = failure.lock() {
                                f.get_or_insert(e);
                            }
                            break;
                        }
                    }
                    let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                    progress(d, cases.len(), latched.load(Ordering::Relaxed));
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    let v = results
        .into_inner()
        .map_err(|_| ReproError::WorkerPanicked)?;
    Ok(v.into_iter().flatten().collect())
}

/// A progress bar on stderr: redrawn in place on a terminal, a line per 10 % otherwise.
pub fn progress_bar() -> impl Fn(usize, usize, usize) + Sync {
    let tty = std::io::stderr().is_terminal();
    move |done, total, latched| {
        let width = 30;
        let filled = done * width / total.max(1);
        let bar: String = "#".repeat(filled) + &".".repeat(width - filled);
        let line = format!("rig sim sweep: [{bar}] {done}/{total} cases, {latched} latched");
        if tty {
            eprint!("\r{line}");
            if done == total {
                eprintln!();
            }
        } else if done == total || (done * 10 / total.max(1)) != ((done - 1) * 10 / total.max(1)) {
            eprintln!("{line}");
        }
    }
}

fn num(v: f64) -> String {
    rig_config::fmt_num(v)
}

/// One CSV row per case.
pub fn csv(results: &[CaseResult]) -> String {
    let mut out = String::from(
        "scheme,beta_a,driver,intent,variant,horizon_steps,max_iterations,seed,start_angle_rad,\
latched_at_s,latch_cause,updates,b_a_min,b_a_max,k_a_min,k_a_max,out_of_bounds,kkt_p50,kkt_p99,\
kkt_max,within_tolerance,fallbacks,fallback_episodes,hold_error_driver_rad,\
hold_error_automation_rad,peak_abs_tau_t_nm,baseline_latched_at_s,baseline_hold_error_driver_rad,\
baseline_hold_error_automation_rad,baseline_peak_abs_tau_t_nm\n",
    );
    for r in results {
        let c = &r.case;
        let (at, cause) = r
            .latch
            .as_ref()
            .map_or((String::new(), String::new()), |l| {
                (num(l.t_s), l.cause.to_string())
            });
        let base = r.baseline.as_ref().map_or(",,,".to_string(), |b| {
            format!(
                "{},{},{},{}",
                b.latch.as_ref().map_or(String::new(), |l| num(l.t_s)),
                num(b.hold_error_driver),
                num(b.hold_error_automation),
                num(b.peak_abs_tau_t)
            )
        });
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{at},{cause},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{base}\n",
            c.scheme.name(),
            num(c.beta),
            c.driver.name(),
            c.intent.name(),
            c.variant.name(),
            c.cell.horizon,
            c.cell.iterations,
            c.seed,
            num(c.perturbation_rad),
            r.updates,
            num(r.z_min[0]),
            num(r.z_max[0]),
            num(r.z_min[1]),
            num(r.z_max[1]),
            r.out_of_bounds,
            num(r.kkt[0]),
            num(r.kkt[1]),
            num(r.kkt[2]),
            num(r.within_tolerance),
            r.fallbacks,
            r.fallback_episodes,
            num(r.hold_error_driver),
            num(r.hold_error_automation),
            num(r.peak_abs_tau_t),
        ));
    }
    out
}

/// The totals of a sweep.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Totals {
    /// Cases.
    pub cases: usize,
    /// Cases that latched the safe state.
    pub latched: usize,
    /// Updates outside the bounds, over all cases.
    pub out_of_bounds: usize,
    /// Updates, over all cases.
    pub updates: usize,
    /// Share of the evaluated updates with ‖F‖ ≤ tolerance, over all cases.
    pub within_tolerance: f64,
    /// Fallback updates, over all cases.
    pub fallbacks: usize,
}

/// Totals over `results`.
pub fn totals(results: &[CaseResult]) -> Totals {
    let mut t = Totals {
        cases: results.len(),
        ..Totals::default()
    };
    let mut within = 0.0;
    let mut evaluated = 0;
    for r in results {
        t.latched += usize::from(r.latch.is_some());
        t.out_of_bounds += r.out_of_bounds;
        t.updates += r.updates;
        t.fallbacks += r.fallbacks;
        if r.within_tolerance.is_finite() {
            within += r.within_tolerance * r.evaluated as f64;
            evaluated += r.evaluated;
        }
    }
    t.within_tolerance = within / evaluated.max(1) as f64;
    t
}

/// A Markdown table with one row per group (every axis but seed and perturbation).
pub fn table(results: &[CaseResult]) -> String {
    let mut groups: Vec<(String, Vec<&CaseResult>)> = Vec::new();
    for r in results {
        let g = r.case.group();
        match groups.iter_mut().find(|(k, _)| *k == g) {
            Some((_, v)) => v.push(r),
            None => groups.push((g, vec![r])),
        }
    }
    let mut out = String::from(
        "| scheme | β_A | driver | intent | variant | N×k | runs | latched | B_A range | K_A range | out of bounds | ‖F‖ p50 / p99 / max | ≤ tol | fallbacks (episodes) | θ_S − θ_H | θ_S − θ_A | peak \\|τ_T\\| | baseline θ_S − θ_A (latched) |\n\
|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (g, v) in groups {
        let t = totals(&v.iter().map(|r| (*r).clone()).collect::<Vec<_>>());
        let lo = |i: usize| v.iter().map(|r| r.z_min[i]).fold(f64::INFINITY, f64::min);
        let hi = |i: usize| {
            v.iter()
                .map(|r| r.z_max[i])
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let med = |f: &dyn Fn(&CaseResult) -> f64| {
            let mut x: Vec<f64> = v.iter().map(|r| f(r)).filter(|x| x.is_finite()).collect();
            x.sort_by(f64::total_cmp);
            quantile(&x, 0.5)
        };
        let worst = |f: &dyn Fn(&CaseResult) -> f64| {
            v.iter()
                .map(|r| f(r))
                .filter(|x| x.is_finite())
                .fold(f64::NAN, f64::max)
        };
        let latch_times: Vec<f64> = v
            .iter()
            .filter_map(|r| r.latch.as_ref().map(|l| l.t_s))
            .collect();
        let latched = if latch_times.is_empty() {
            "0".to_string()
        } else {
            let a = latch_times.iter().copied().fold(f64::INFINITY, f64::min);
            let b = latch_times
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            format!("**{}** ({:.1}-{:.1} s)", latch_times.len(), a, b)
        };
        let episodes: usize = v.iter().map(|r| r.fallback_episodes).sum();
        let base: Vec<&Outcome> = v.iter().filter_map(|r| r.baseline.as_ref()).collect();
        let base = if base.is_empty() {
            "—".to_string()
        } else {
            let mut e: Vec<f64> = base
                .iter()
                .map(|b| b.hold_error_automation)
                .filter(|x| x.is_finite())
                .collect();
            e.sort_by(f64::total_cmp);
            format!(
                "{:+.3} ({})",
                quantile(&e, 0.5),
                base.iter().filter(|b| b.latch.is_some()).count()
            )
        };
        out.push_str(&format!(
            "| {g} | {} | {latched} | {:.3}-{:.3} | {:.3}-{:.3} | {} | {:.1e} / {:.1e} / {:.1e} | {:.2} % | {} ({episodes}) | {:+.3} | {:+.3} | {:.3} | {base} |\n",
            v.len(),
            lo(0),
            hi(0),
            lo(1),
            hi(1),
            t.out_of_bounds,
            med(&|r| r.kkt[0]),
            med(&|r| r.kkt[1]),
            worst(&|r| r.kkt[2]),
            100.0 * t.within_tolerance,
            t.fallbacks,
            med(&|r| r.hold_error_driver),
            med(&|r| r.hold_error_automation),
            med(&|r| r.peak_abs_tau_t),
        ));
    }
    out
}
