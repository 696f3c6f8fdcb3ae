//! `rig-repro`: the reproduction of seed §2.4 (Fig. 2.5-2.9).
//!
//! Each case is a shipped scenario (`rig-config/scenarios/`), run in one process in lock-step
//! ([`rig_runner::InProcessRig`]: emulated hardware, sensors, the 1 kHz loop, motor driver and
//! modulator, the same step functions as the rig's processes), twice: with the adaptive NMPC
//! (`host.modulator.policy = "nmpc"`) and with the non-adaptive baseline (`"fixed"`,
//! Z_A = Z̄_H). Monte-Carlo draws repeat both with other seeds: each seed draws the run's
//! true Z̄_H from N(Z̄_H, σ) (the emulated driver, §2.4's σ = (0.05, 0.1)) and its noise ϱ.
//!
//! [`chapter2`] writes, per case, into `OUT/<case>/`: `adaptive.csv`, `baseline.csv` (one
//! row per modulator update), `*_bands.csv` (2.5/50/97.5 % over the draws), `summary.csv`,
//! `draws.csv` (per draw: seed, safe-state latch, peak |τ_T| per segment), and `figure.png` (the four panels of the seed's figure, baseline left, adaptive right),
//! plus `OUT/summary.csv` for all cases. The supervisor embeds [`Args`] as
//! `rig sim chapter2 --case <case> --out DIR [--monte-carlo N]`.
//!
//! A run can end in the rig's safe state: a safety fault (e.g. `torque-range`, |τ_T| above
//! `host.safety.sensor_torque_limit_nm`) latches the motor driver's output to zero, and from
//! then on the wheel is limp whatever Z_A the modulator still publishes. Each run records
//! that latch ([`Latch`]: when, which fault); the CSVs (`safe_state`, `latched_at_s`,
//! `latch_cause`), the log and the figure (a red line and shading from then on) say so.

pub mod plot;
pub mod sweep;

use rig_config::host::ModulatorPolicy;
use rig_config::{IntentProfile, NmpcVariant, RigConfig, Scenario};
use rig_contract::{FallbackCode, Fault, FaultCode};
use rig_runner::{InProcessRig, RunError};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Why a reproduction failed.
#[derive(Debug, thiserror::Error)]
pub enum ReproError {
    /// The case's scenario or its configuration is invalid.
    #[error("case {case}: {source}")]
    Config {
        /// The case.
        case: &'static str,
        /// What was wrong.
        source: rig_config::ConfigError,
    },
    /// The in-process rig could not be built.
    #[error("case {case}, {policy} run (seed {seed}): {source}")]
    Run {
        /// The case.
        case: &'static str,
        /// `adaptive` or `baseline`.
        policy: &'static str,
        /// The run's seed.
        seed: u64,
        /// What failed.
        source: RunError,
    },
    /// An output file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A plot could not be drawn.
    #[error("cannot draw {path}: {message}")]
    Plot {
        /// The file.
        path: PathBuf,
        /// The error.
        message: String,
    },
    /// A run recorded no sample (zero duration).
    #[error("case {0}: the run recorded no sample")]
    Empty(&'static str),
    /// A worker thread of a sweep panicked (its results are lost).
    #[error("a sweep worker panicked")]
    WorkerPanicked,
}

/// The seed's §2.4 cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Case {
    /// Fig. 2.5: uncooperative, Z̄_H = [0.5, 1], assistive.
    UncooperativeAssistive,
    /// Fig. 2.6: uncooperative, Z̄_H = [0.1, 0.1], active safety.
    UncooperativeActiveSafety,
    /// Fig. 2.7: cooperative, Z̄_H = [0.5, 1], assistive.
    CooperativeAssistive,
    /// Fig. 2.8: cooperative, Z̄_H = [0.1, 0.1], active safety.
    CooperativeActiveSafety,
    /// Fig. 2.9: the four modes in sequence, no uncertainty in Z_H.
    FourModes,
    /// Every case above.
    All,
}

impl Case {
    /// The single cases, in the seed's figure order.
    pub const EACH: [Case; 5] = [
        Case::UncooperativeAssistive,
        Case::UncooperativeActiveSafety,
        Case::CooperativeAssistive,
        Case::CooperativeActiveSafety,
        Case::FourModes,
    ];

    /// The shipped scenario's name (also the output folder).
    pub fn name(self) -> &'static str {
        match self {
            Case::UncooperativeAssistive => "uncooperative-assistive",
            Case::UncooperativeActiveSafety => "uncooperative-active-safety",
            Case::CooperativeAssistive => "cooperative-assistive",
            Case::CooperativeActiveSafety => "cooperative-active-safety",
            Case::FourModes => "four-modes",
            Case::All => "all",
        }
    }

    /// The seed's figure.
    pub fn figure(self) -> &'static str {
        match self {
            Case::UncooperativeAssistive => "Fig. 2.5",
            Case::UncooperativeActiveSafety => "Fig. 2.6",
            Case::CooperativeAssistive => "Fig. 2.7",
            Case::CooperativeActiveSafety => "Fig. 2.8",
            Case::FourModes => "Fig. 2.9",
            Case::All => "Fig. 2.5-2.9",
        }
    }

    fn expand(self) -> Vec<Case> {
        match self {
            Case::All => Case::EACH.to_vec(),
            c => vec![c],
        }
    }
}

/// The prediction model of the adaptive runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Variant {
    /// Deterministic prediction at the estimate Z̄_H.
    Nominal,
    /// Polynomial chaos over (B_H, K_H) (seed Eq. 2.13-2.14), order `nmpc.pc_order`.
    Pc,
}

/// `rig sim chapter2`: reproduce seed §2.4.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Which case (figure) to run.
    #[arg(long, value_enum, default_value = "all")]
    pub case: Case,
    /// Output folder (created): one subfolder per case.
    #[arg(long)]
    pub out: PathBuf,
    /// Monte-Carlo draws of the driver's Z̄_H (and noise) per policy, for the 95 % bands;
    /// 0: the scenario's own seed only.
    #[arg(long, default_value_t = 0)]
    pub monte_carlo: u32,
    /// The adaptive runs' prediction model; default: the preset's `nmpc.variant`.
    #[arg(long, value_enum)]
    pub variant: Option<Variant>,
    /// Write CSV files only, no PNG.
    #[arg(long)]
    pub no_plots: bool,
}

/// Which policy a run used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    /// The NMPC (`host.modulator.policy = "nmpc"`).
    Adaptive,
    /// Z_A fixed at Z̄_H (`"fixed"`).
    Baseline,
}

impl Policy {
    /// `adaptive` / `baseline`.
    pub fn name(self) -> &'static str {
        match self {
            Policy::Adaptive => "adaptive",
            Policy::Baseline => "baseline",
        }
    }
}

/// One row: the rig at one modulator update (every `host.modulator.period_s`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Simulated time.
    pub t_s: f64,
    /// θ_H (the emulated driver's intent).
    pub theta_h: f64,
    /// θ_A the modulator published.
    pub theta_a: f64,
    /// θ_S (true column angle).
    pub theta_s: f64,
    /// τ_H (Eq. 2.2a, at the rim).
    pub tau_h: f64,
    /// τ_A at the column (motor).
    pub tau_a: f64,
    /// τ_T = K_T(θ_SW − θ_S) (Eq. 2.2c).
    pub tau_t: f64,
    /// True B_H.
    pub b_h: f64,
    /// True K_H.
    pub k_h: f64,
    /// B_A the modulator published (the loop applies it from its next cycle).
    pub b_a: f64,
    /// K_A the modulator published.
    pub k_a: f64,
    /// ‖F‖ of this update (0 for the baseline, −1 not evaluated).
    pub kkt_norm: f64,
    /// GMRES iterations of this update.
    pub iterations: u32,
    /// Wall-clock solve time of this update, ns.
    pub solve_ns: u64,
    /// Fallback code of this update ([`FallbackCode`]).
    pub fallback: u8,
    /// The motor driver's safe-state latch was set at this update: the motor output is zero
    /// (τ_A = 0), whatever B_A, K_A the modulator published.
    pub safe_state: bool,
}

/// The motor driver's safe-state latch in a run: from [`Latch::t_s`] on the motor output is
/// zero until `rig reset` (none in a simulation), so the automation is off.
#[derive(Debug, Clone, PartialEq)]
pub struct Latch {
    /// Simulated time of the 1 kHz step in which the motor driver latched.
    pub t_s: f64,
    /// The fault's code name (e.g. `torque-range`).
    pub cause: &'static str,
    /// The service that detected it (e.g. `plant`).
    pub source: &'static str,
    /// The measured value that crossed the limit.
    pub value: f64,
    /// The limit.
    pub limit: f64,
    /// The fault in one line ([`Fault::describe`]).
    pub description: String,
}

impl Latch {
    /// From the motor driver's latched fault, at step time `t_s`.
    pub fn from_fault(f: &Fault, t_s: f64) -> Self {
        Self {
            t_s,
            cause: f.fault_code().map_or("unknown", FaultCode::name),
            source: f
                .source_service()
                .map_or("?", rig_contract::ServiceId::name),
            value: f.value,
            limit: f.limit,
            description: f.describe(),
        }
    }

    /// `torque-range from plant (value -40.41, limit 40)`.
    pub fn cause_text(&self) -> String {
        format!(
            "{} from {} (value {:.2}, limit {})",
            self.cause, self.source, self.value, self.limit
        )
    }
}

/// One run.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Policy.
    pub policy: Policy,
    /// Seed.
    pub seed: u64,
    /// Rows.
    pub samples: Vec<Sample>,
    /// The safe-state latch, if the run latched it.
    pub latch: Option<Latch>,
}

/// Time windows of one interaction mode of a case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Start.
    pub start_s: f64,
    /// End.
    pub end_s: f64,
    /// The hold phase of Eq. 2.24 (θ_H = W), where the steady values are read.
    pub hold: (f64, f64),
}

/// The numbers of one run over one segment.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SegmentStats {
    /// max |τ_T| over the segment.
    pub peak_abs_tau_t: f64,
    /// max |τ_H| over the segment.
    pub peak_abs_tau_h: f64,
    /// Means over the hold window.
    pub hold_theta_h: f64,
    /// θ_A, hold mean.
    pub hold_theta_a: f64,
    /// θ_S, hold mean.
    pub hold_theta_s: f64,
    /// |τ_T|, hold mean.
    pub hold_abs_tau_t: f64,
    /// B_A, hold mean.
    pub hold_b_a: f64,
    /// K_A, hold mean.
    pub hold_k_a: f64,
    /// B_A at the segment's start.
    pub start_b_a: f64,
    /// K_A at the segment's start.
    pub start_k_a: f64,
}

/// The numbers of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStats {
    /// Per segment (one for the single cases, four for Fig. 2.9).
    pub segments: Vec<SegmentStats>,
    /// min B_A over the run.
    pub min_b_a: f64,
    /// min K_A over the run.
    pub min_k_a: f64,
    /// max ‖F‖ over the run.
    pub max_kkt_norm: f64,
    /// Updates in fallback.
    pub fallbacks: usize,
    /// Mean GMRES iterations.
    pub mean_iterations: f64,
    /// Median solve time, µs.
    pub median_solve_us: f64,
    /// Largest solve time, µs.
    pub max_solve_us: f64,
}

/// Percentile bands over Monte-Carlo draws, per sample time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Bands {
    /// Draws.
    pub draws: usize,
    /// Times.
    pub t_s: Vec<f64>,
    /// `[2.5 %, 50 %, 97.5 %]` of θ_S.
    pub theta_s: Vec<[f64; 3]>,
    /// Of τ_T.
    pub tau_t: Vec<[f64; 3]>,
    /// Of B_A.
    pub b_a: Vec<[f64; 3]>,
    /// Of K_A.
    pub k_a: Vec<[f64; 3]>,
}

/// One policy of one case.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyRun {
    /// The run at the scenario's own seed.
    pub trace: Trace,
    /// Its numbers.
    pub stats: RunStats,
    /// The peak |τ_T| of every Monte-Carlo draw (and the main run), per segment.
    pub mc_peak_abs_tau_t: Vec<Vec<f64>>,
    /// Bands over the draws (the main run included); `draws == 1` without Monte Carlo.
    pub bands: Bands,
    /// The safe-state latch of every draw (the main run first), `None` where none.
    pub mc_latch: Vec<Option<Latch>>,
}

impl PolicyRun {
    /// (draws that latched, earliest, latest latch time) over the draws (main run included).
    pub fn latch_range(&self) -> (usize, f64, f64) {
        self.mc_latch
            .iter()
            .flatten()
            .fold((0, f64::INFINITY, f64::NEG_INFINITY), |(n, lo, hi), l| {
                (n + 1, lo.min(l.t_s), hi.max(l.t_s))
            })
    }

    /// One line about the safe state of this policy's runs, e.g. `baseline (seed 1): SAFE
    /// STATE latched at t = 13.723 s …; 11/11 draws latched, at 10.2-14.0 s`; `None` if no
    /// draw latched.
    pub fn latch_line(&self) -> Option<String> {
        let (n, lo, hi) = self.latch_range();
        if n == 0 {
            return None;
        }
        let main = self.trace.latch.as_ref().map_or_else(
            || "no safe state".to_string(),
            |l| {
                format!(
                    "SAFE STATE latched at t = {:.3} s by {}: motor off from then on",
                    l.t_s,
                    l.cause_text()
                )
            },
        );
        Some(format!(
            "{} (seed {}): {main}; {n}/{} draws latched, at {lo:.2}-{hi:.2} s",
            self.trace.policy.name(),
            self.trace.seed,
            self.mc_latch.len()
        ))
    }
}

/// One case.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseReport {
    /// Which.
    pub case: Case,
    /// Its segments.
    pub segments: Vec<Segment>,
    /// The adaptive NMPC.
    pub adaptive: PolicyRun,
    /// The non-adaptive baseline.
    pub baseline: PolicyRun,
}

/// What [`chapter2`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// Per case.
    pub cases: Vec<CaseReport>,
    /// Files written.
    pub files: Vec<PathBuf>,
}

impl CaseReport {
    /// The case's safe-state lines ([`PolicyRun::latch_line`]), baseline first; empty if no
    /// run latched.
    pub fn latch_lines(&self) -> Vec<String> {
        [&self.baseline, &self.adaptive]
            .iter()
            .filter_map(|r| r.latch_line())
            .map(|l| format!("{} ({}) {l}", self.case.name(), self.case.figure()))
            .collect()
    }
}

impl Report {
    /// Every case's safe-state lines (see [`CaseReport::latch_lines`]).
    pub fn latch_lines(&self) -> Vec<String> {
        self.cases
            .iter()
            .flat_map(CaseReport::latch_lines)
            .collect()
    }
}

/// The configuration of one run of a case.
pub fn case_config(
    case: Case,
    policy: Policy,
    variant: Option<Variant>,
) -> Result<(Scenario, RigConfig), ReproError> {
    let err = |source| ReproError::Config {
        case: case.name(),
        source,
    };
    let s = Scenario::shipped(case.name()).map_err(err)?;
    let mut c = s.rig_config(case.name()).map_err(err)?;
    c.host.modulator.policy = match policy {
        Policy::Adaptive => ModulatorPolicy::Nmpc,
        Policy::Baseline => ModulatorPolicy::Fixed,
    };
    match variant {
        Some(Variant::Nominal) => c.nmpc.variant = NmpcVariant::Nominal,
        Some(Variant::Pc) => c.nmpc.variant = NmpcVariant::Pc,
        None => {}
    }
    c.check(case.name()).map_err(err)?;
    Ok((s, c))
}

/// Runs one case with one policy at one seed; one [`Sample`] per modulator update.
pub fn run_case(
    case: Case,
    policy: Policy,
    seed: u64,
    variant: Option<Variant>,
) -> Result<Trace, ReproError> {
    run_case_for(case, policy, seed, variant, None)
}

/// [`run_case`], with the scenario cut to its first `duration_s` seconds (`None`: whole).
pub fn run_case_for(
    case: Case,
    policy: Policy,
    seed: u64,
    variant: Option<Variant>,
    duration_s: Option<f64>,
) -> Result<Trace, ReproError> {
    let (mut s, c) = case_config(case, policy, variant)?;
    s.seed = seed;
    if let Some(d) = duration_s {
        s.duration_s = s.duration_s.min(d);
    }
    run_scenario(case.name(), &s, c, policy)
}

/// Runs one case with one policy at one seed, with `edit` applied to its configuration (the
/// variants of docs/reproduction.md); the result is validated again.
pub fn run_case_with(
    case: Case,
    policy: Policy,
    seed: u64,
    edit: impl FnOnce(&mut RigConfig),
) -> Result<Trace, ReproError> {
    let (mut s, mut c) = case_config(case, policy, None)?;
    s.seed = seed;
    edit(&mut c);
    c.check(case.name()).map_err(|source| ReproError::Config {
        case: case.name(),
        source,
    })?;
    run_scenario(case.name(), &s, c, policy)
}

/// Runs a scenario with a configuration (e.g. a variant of the model, docs/reproduction.md).
pub fn run_scenario(
    name: &'static str,
    s: &Scenario,
    c: RigConfig,
    policy: Policy,
) -> Result<Trace, ReproError> {
    run_scenario_from(name, s, c, policy, 0.0)
}

/// [`run_scenario`] with the emulated wheel and column starting at rest at
/// `start_angle_rad` (a perturbation of the initial state, [`InProcessRig::set_start_angle`]).
pub fn run_scenario_from(
    name: &'static str,
    s: &Scenario,
    c: RigConfig,
    policy: Policy,
    start_angle_rad: f64,
) -> Result<Trace, ReproError> {
    let seed = s.seed;
    let mut rig = InProcessRig::with_config(c, s).map_err(|source| ReproError::Run {
        case: name,
        policy: policy.name(),
        seed,
        source,
    })?;
    if start_angle_rad != 0.0 {
        rig.set_start_angle(start_angle_rad);
    }
    let mut samples = Vec::with_capacity(2048);
    let mut latch: Option<Latch> = None;
    for _ in 0..rig.steps_total() {
        let r = rig.step();
        if latch.is_none()
            && let Some(f) = rig.motor_driver().latched()
        {
            latch = Some(Latch::from_fault(&f, r.state.stamp.t_ns as f64 * 1e-9));
        }
        let Some(cmd) = r.impedance else { continue };
        let p = &r.truth.plant;
        samples.push(Sample {
            t_s: r.state.stamp.t_ns as f64 * 1e-9,
            theta_h: r.truth.driver.intent.angle_rad,
            theta_a: cmd.intent_rad,
            theta_s: p.state.column_angle_rad,
            tau_h: p.driver_torque_nm,
            tau_a: p.column_motor_torque_nm,
            tau_t: p.sensor_torque_nm,
            b_h: r.truth.driver.impedance.damping_nms_per_rad,
            k_h: r.truth.driver.impedance.stiffness_nm_per_rad,
            b_a: cmd.damping_nms_per_rad,
            k_a: cmd.stiffness_nm_per_rad,
            kkt_norm: cmd.kkt_norm,
            iterations: cmd.iterations,
            solve_ns: cmd.solve_ns,
            fallback: cmd.fallback,
            safe_state: latch.is_some(),
        });
    }
    tracing::debug!(
        case = name,
        policy = policy.name(),
        seed,
        rows = samples.len(),
        latched_at_s = latch.as_ref().map(|l| l.t_s),
        "run done"
    );
    Ok(Trace {
        policy,
        seed,
        samples,
        latch,
    })
}

/// The interaction modes of a scenario: one per segment of a sequence intent, else one; the
/// hold window is Eq. 2.24's `[T_1 + T_2, T_1 + T_2 + T_3]` (the whole segment for other
/// profiles).
pub fn segments(s: &Scenario) -> Vec<Segment> {
    let hold = |p: &IntentProfile, start: f64, end: f64| match p {
        IntentProfile::Eq2_24 {
            delay_s,
            transition_s,
            hold_s,
            ..
        } => (
            start + delay_s + transition_s,
            start + delay_s + transition_s + hold_s,
        ),
        _ => (start, end),
    };
    match &s.driver.intent {
        IntentProfile::Sequence { segments } => segments
            .iter()
            .enumerate()
            .map(|(i, seg)| {
                let end = segments.get(i + 1).map_or(s.duration_s, |n| n.start_s);
                Segment {
                    start_s: seg.start_s,
                    end_s: end,
                    hold: hold(&seg.profile, seg.start_s, end),
                }
            })
            .collect(),
        p => vec![Segment {
            start_s: 0.0,
            end_s: s.duration_s,
            hold: hold(p, 0.0, s.duration_s),
        }],
    }
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

pub(crate) fn max_abs(v: impl Iterator<Item = f64>) -> f64 {
    v.fold(0.0, |m: f64, x| m.max(x.abs()))
}

/// The numbers of one segment of a run.
pub fn segment_stats(tr: &Trace, seg: &Segment) -> SegmentStats {
    let inside: Vec<&Sample> = tr
        .samples
        .iter()
        .filter(|r| r.t_s >= seg.start_s && r.t_s < seg.end_s)
        .collect();
    let held: Vec<&Sample> = inside
        .iter()
        .copied()
        .filter(|r| r.t_s >= seg.hold.0 && r.t_s <= seg.hold.1)
        .collect();
    let first = inside.first().copied().copied().unwrap_or_default();
    SegmentStats {
        peak_abs_tau_t: max_abs(inside.iter().map(|r| r.tau_t)),
        peak_abs_tau_h: max_abs(inside.iter().map(|r| r.tau_h)),
        hold_theta_h: mean(held.iter().map(|r| r.theta_h)),
        hold_theta_a: mean(held.iter().map(|r| r.theta_a)),
        hold_theta_s: mean(held.iter().map(|r| r.theta_s)),
        hold_abs_tau_t: mean(held.iter().map(|r| r.tau_t.abs())),
        hold_b_a: mean(held.iter().map(|r| r.b_a)),
        hold_k_a: mean(held.iter().map(|r| r.k_a)),
        start_b_a: first.b_a,
        start_k_a: first.k_a,
    }
}

/// The numbers of a run.
pub fn run_stats(tr: &Trace, segs: &[Segment]) -> RunStats {
    let mut solve: Vec<f64> = tr
        .samples
        .iter()
        .map(|r| r.solve_ns as f64 * 1e-3)
        .collect();
    solve.sort_by(f64::total_cmp);
    RunStats {
        segments: segs.iter().map(|s| segment_stats(tr, s)).collect(),
        min_b_a: tr
            .samples
            .iter()
            .map(|r| r.b_a)
            .fold(f64::INFINITY, f64::min),
        min_k_a: tr
            .samples
            .iter()
            .map(|r| r.k_a)
            .fold(f64::INFINITY, f64::min),
        max_kkt_norm: tr.samples.iter().map(|r| r.kkt_norm).fold(0.0, f64::max),
        fallbacks: tr
            .samples
            .iter()
            .filter(|r| r.fallback != FallbackCode::None as u8)
            .count(),
        mean_iterations: mean(tr.samples.iter().map(|r| f64::from(r.iterations))),
        median_solve_us: solve.get(solve.len() / 2).copied().unwrap_or(0.0),
        max_solve_us: solve.last().copied().unwrap_or(0.0),
    }
}

/// The `q` quantile (0..1) of sorted values, linear between order statistics.
pub(crate) fn quantile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let pos = q.clamp(0.0, 1.0) * (n - 1) as f64;
            let lo = pos.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            let f = pos - lo as f64;
            sorted[lo] * (1.0 - f) + sorted[hi] * f
        }
    }
}

/// 2.5 / 50 / 97.5 % bands of θ_S, τ_T, B_A, K_A over traces of equal length.
pub fn bands(traces: &[Trace]) -> Bands {
    let n = traces.iter().map(|t| t.samples.len()).min().unwrap_or(0);
    let mut b = Bands {
        draws: traces.len(),
        ..Bands::default()
    };
    let band = |k: usize, f: fn(&Sample) -> f64| {
        let mut v: Vec<f64> = traces.iter().map(|t| f(&t.samples[k])).collect();
        v.sort_by(f64::total_cmp);
        [quantile(&v, 0.025), quantile(&v, 0.5), quantile(&v, 0.975)]
    };
    for k in 0..n {
        b.t_s.push(traces[0].samples[k].t_s);
        b.theta_s.push(band(k, |s| s.theta_s));
        b.tau_t.push(band(k, |s| s.tau_t));
        b.b_a.push(band(k, |s| s.b_a));
        b.k_a.push(band(k, |s| s.k_a));
    }
    b
}

fn write(path: &Path, text: &str, files: &mut Vec<PathBuf>) -> Result<(), ReproError> {
    std::fs::write(path, text).map_err(|source| ReproError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    files.push(path.to_path_buf());
    Ok(())
}

/// The CSV of a run.
pub fn trace_csv(tr: &Trace) -> String {
    let mut s = String::from(
        "t_s,theta_h_rad,theta_a_rad,theta_s_rad,tau_h_nm,tau_a_nm,tau_t_nm,b_h,k_h,b_a,k_a,\
         kkt_norm,gmres_iterations,solve_ns,fallback,safe_state\n",
    );
    for r in &tr.samples {
        let fb = FallbackCode::from_code(r.fallback).map_or("unknown", FallbackCode::name);
        let _ = writeln!(
            s,
            "{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.3e},{},{},{},{}",
            r.t_s,
            r.theta_h,
            r.theta_a,
            r.theta_s,
            r.tau_h,
            r.tau_a,
            r.tau_t,
            r.b_h,
            r.k_h,
            r.b_a,
            r.k_a,
            r.kkt_norm,
            r.iterations,
            r.solve_ns,
            fb,
            u8::from(r.safe_state)
        );
    }
    s
}

fn bands_csv(b: &Bands) -> String {
    let mut s = String::from(
        "t_s,theta_s_lo,theta_s_med,theta_s_hi,tau_t_lo,tau_t_med,tau_t_hi,b_a_lo,b_a_med,b_a_hi,\
         k_a_lo,k_a_med,k_a_hi\n",
    );
    for k in 0..b.t_s.len() {
        let _ = write!(s, "{:.3}", b.t_s[k]);
        for v in [b.theta_s[k], b.tau_t[k], b.b_a[k], b.k_a[k]] {
            let _ = write!(s, ",{:.6},{:.6},{:.6}", v[0], v[1], v[2]);
        }
        s.push('\n');
    }
    s
}

fn summary_rows(r: &CaseReport, out: &mut String) {
    for (i, seg) in r.segments.iter().enumerate() {
        for (p, run) in [("baseline", &r.baseline), ("adaptive", &r.adaptive)] {
            let st = &run.stats.segments[i];
            let mc = &run.mc_peak_abs_tau_t[i];
            let (lo, hi) = mc
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(l, h), v| (l.min(*v), h.max(*v)));
            let (latched_at, cause) =
                run.trace
                    .latch
                    .as_ref()
                    .map_or((String::new(), String::new()), |l| {
                        (
                            format!("{:.3}", l.t_s),
                            format!("{} from {}", l.cause, l.source),
                        )
                    });
            let (n_latched, l_lo, l_hi) = run.latch_range();
            let (l_lo, l_hi) = if n_latched == 0 {
                (String::new(), String::new())
            } else {
                (format!("{l_lo:.3}"), format!("{l_hi:.3}"))
            };
            let _ = writeln!(
                out,
                "{},{},{},{:.1}-{:.1},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{},{:.4},{:.4},{:.3e},{},{:.1},{:.1},{:.1},{},{},{},{},{}",
                r.case.name(),
                r.case.figure(),
                p,
                seg.start_s,
                seg.end_s,
                st.peak_abs_tau_t,
                lo,
                hi,
                st.hold_theta_h,
                st.hold_theta_a,
                st.hold_theta_s,
                st.hold_abs_tau_t,
                st.hold_b_a,
                st.hold_k_a,
                mc.len(),
                run.stats.min_b_a,
                run.stats.min_k_a,
                run.stats.max_kkt_norm,
                run.stats.fallbacks,
                run.stats.mean_iterations,
                run.stats.median_solve_us,
                run.stats.max_solve_us,
                latched_at,
                cause,
                n_latched,
                l_lo,
                l_hi,
            );
        }
    }
}

const SUMMARY_HEADER: &str = "case,figure,policy,segment_s,peak_abs_tau_t_nm,mc_peak_min,mc_peak_max,\
hold_theta_h,hold_theta_a,hold_theta_s,hold_abs_tau_t,hold_b_a,hold_k_a,draws,min_b_a,min_k_a,\
max_kkt_norm,fallbacks,mean_gmres_iterations,median_solve_us,max_solve_us,latched_at_s,latch_cause,\
mc_latched,mc_latched_at_min_s,mc_latched_at_max_s\n";

/// A case's `summary.csv`: one row per segment and policy (peak and hold numbers, the draws'
/// peak range, the run's health, its safe-state latch and the draws' latch times).
pub fn summary_csv(r: &CaseReport) -> String {
    let mut rows = String::from(SUMMARY_HEADER);
    summary_rows(r, &mut rows);
    rows
}

/// A case's `draws.csv`: one row per policy and Monte-Carlo draw (the main run first): its
/// seed, its safe-state latch (time, cause, value, limit; empty if none) and its peak |τ_T|
/// per segment.
pub fn draws_csv(r: &CaseReport) -> String {
    let mut s = String::from("policy,seed,latched_at_s,latch_cause,latch_value,latch_limit");
    for i in 0..r.segments.len() {
        let _ = write!(s, ",peak_abs_tau_t_seg{}_nm", i + 1);
    }
    s.push('\n');
    for run in [&r.baseline, &r.adaptive] {
        for (k, l) in run.mc_latch.iter().enumerate() {
            let _ = write!(
                s,
                "{},{}",
                run.trace.policy.name(),
                run.trace.seed.wrapping_add(k as u64)
            );
            match l {
                Some(l) => {
                    let _ = write!(
                        s,
                        ",{:.3},{} from {},{:.3},{}",
                        l.t_s, l.cause, l.source, l.value, l.limit
                    );
                }
                None => s.push_str(",,,,"),
            }
            for seg in &run.mc_peak_abs_tau_t {
                let _ = write!(s, ",{:.4}", seg.get(k).copied().unwrap_or(f64::NAN));
            }
            s.push('\n');
        }
    }
    s
}

fn policy_run(
    case: Case,
    policy: Policy,
    segs: &[Segment],
    base_seed: u64,
    monte_carlo: u32,
    variant: Option<Variant>,
    duration_s: Option<f64>,
) -> Result<PolicyRun, ReproError> {
    let run_case =
        |case, policy, seed, variant| run_case_for(case, policy, seed, variant, duration_s);
    let trace = run_case(case, policy, base_seed, variant)?;
    if trace.samples.is_empty() {
        return Err(ReproError::Empty(case.name()));
    }
    let stats = run_stats(&trace, segs);
    let mut draws = vec![trace.clone()];
    for k in 1..=u64::from(monte_carlo) {
        draws.push(run_case(case, policy, base_seed.wrapping_add(k), variant)?);
    }
    let mc_peak_abs_tau_t = (0..segs.len())
        .map(|i| {
            draws
                .iter()
                .map(|d| segment_stats(d, &segs[i]).peak_abs_tau_t)
                .collect()
        })
        .collect();
    let mc_latch = draws.iter().map(|d| d.latch.clone()).collect();
    let run = PolicyRun {
        trace,
        stats,
        mc_peak_abs_tau_t,
        bands: bands(&draws),
        mc_latch,
    };
    if let Some(line) = run.latch_line() {
        tracing::warn!("chapter 2 {} {line}", case.name());
    }
    Ok(run)
}

/// Runs one case (both policies, the draws).
pub fn run_one_case(
    case: Case,
    monte_carlo: u32,
    variant: Option<Variant>,
) -> Result<CaseReport, ReproError> {
    run_one_case_for(case, monte_carlo, variant, None)
}

/// [`run_one_case`] over the scenario's first `duration_s` seconds (`None`: all of it); the
/// segments that start later are dropped, the last one ends there.
pub fn run_one_case_for(
    case: Case,
    monte_carlo: u32,
    variant: Option<Variant>,
    duration_s: Option<f64>,
) -> Result<CaseReport, ReproError> {
    let (mut s, _) = case_config(case, Policy::Baseline, variant)?;
    if let Some(d) = duration_s {
        s.duration_s = s.duration_s.min(d);
    }
    let mut segs = segments(&s);
    segs.retain(|g| g.start_s < s.duration_s);
    for g in &mut segs {
        g.end_s = g.end_s.min(s.duration_s);
    }
    let duration_s = duration_s.map(|_| s.duration_s);
    tracing::info!(
        case = case.name(),
        figure = case.figure(),
        monte_carlo,
        "chapter 2 case"
    );
    let r = CaseReport {
        case,
        adaptive: policy_run(
            case,
            Policy::Adaptive,
            &segs,
            s.seed,
            monte_carlo,
            variant,
            duration_s,
        )?,
        baseline: policy_run(
            case,
            Policy::Baseline,
            &segs,
            s.seed,
            monte_carlo,
            variant,
            duration_s,
        )?,
        segments: segs,
    };
    let draws = r.baseline.mc_latch.len();
    tracing::info!(
        case = case.name(),
        "chapter 2 case done: safe state latched in {}/{draws} baseline and {}/{draws} adaptive draws",
        r.baseline.latch_range().0,
        r.adaptive.latch_range().0,
    );
    Ok(r)
}

/// `rig sim chapter2`: runs the cases, writes CSV, PNG and the summary into `args.out`.
pub fn chapter2(args: &Args) -> Result<Report, ReproError> {
    let mut files = Vec::new();
    let mkdir = |p: &Path| {
        std::fs::create_dir_all(p).map_err(|source| ReproError::Io {
            path: p.to_path_buf(),
            source,
        })
    };
    mkdir(&args.out)?;
    let mut cases = Vec::new();
    let mut summary = String::from(SUMMARY_HEADER);
    for case in args.case.expand() {
        let r = run_one_case(case, args.monte_carlo, args.variant)?;
        let dir = args.out.join(case.name());
        mkdir(&dir)?;
        for run in [&r.adaptive, &r.baseline] {
            let p = run.trace.policy.name();
            write(
                &dir.join(format!("{p}.csv")),
                &trace_csv(&run.trace),
                &mut files,
            )?;
            write(
                &dir.join(format!("{p}_bands.csv")),
                &bands_csv(&run.bands),
                &mut files,
            )?;
        }
        summary_rows(&r, &mut summary);
        write(&dir.join("summary.csv"), &summary_csv(&r), &mut files)?;
        write(&dir.join("draws.csv"), &draws_csv(&r), &mut files)?;
        if !args.no_plots {
            let png = dir.join("figure.png");
            plot::figure(&r, &png)?;
            files.push(png);
        }
        cases.push(r);
    }
    write(&args.out.join("summary.csv"), &summary, &mut files)?;
    Ok(Report { cases, files })
}
