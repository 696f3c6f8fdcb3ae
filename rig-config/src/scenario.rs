//! Scenario files: what happens during one run. A scenario names the parameter preset (with
//! optional overrides), the driver's intent and impedance profile, the automation's intent
//! and the sharing scheme in force, the duration, the seed and the clock mode.
//!
//! ```toml
//! name = "uncooperative-assistive"
//! description = "Seed §2.4, Fig. 2.5: ..."
//! preset = "seed-ch2-assistive"
//! duration_s = 15.0
//! seed = 1
//! clock = "lock-step"     # or "real-time"; `rig up --clock` overrides it
//!
//! [config]                 # optional: overrides of the preset, same keys as a config file
//! host.modulator.policy = "fixed"
//!
//! [driver]
//! intent = { kind = "eq2-24", delay_s = 1.0, transition_s = 5.0, hold_s = 2.0, amplitude_rad = 1.0 }
//! impedance = [ { at_s = 0.0, damping_nms_per_rad = 0.5, stiffness_nm_per_rad = 1.0 } ]
//!
//! [automation]
//! intent = { kind = "eq2-24", delay_s = 1.0, transition_s = 5.0, hold_s = 2.0, amplitude_rad = -0.9 }
//! schemes = [ { at_s = 0.0, scheme = "assistive" } ]
//! ```

use crate::{Checker, ConfigError, IntentProfile, RigConfig, Validate};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// How time passes in a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClockMode {
    /// The wall clock (CLOCK_MONOTONIC) drives the 1 kHz loop: the rig, and live virtual runs.
    RealTime,
    /// Simulated time drives every service in fixed steps: deterministic, independent of the
    /// machine's load, as fast as the machine allows.
    LockStep,
}

/// The sharing scheme in force (seed §2.4 and §3.2.4): which weights the NMPC uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    /// The automation yields to a sufficient driver (w1 = 0.2, w2 = 0, w3 = 0.8).
    Assistive,
    /// The automation holds its own intent (w1 = 0, w2 = 0.8, w3 = 0.2).
    ActiveSafety,
    /// The weights follow the driver's grip level (`[nmpc.schemes.adaptive]`, §3.2.4.3).
    Adaptive,
}

/// From `at_s` on, the driver's mean arm impedance Z̄_H is this.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpedanceStep {
    /// Start of this segment.
    pub at_s: f64,
    /// Mean B_H.
    pub damping_nms_per_rad: f64,
    /// Mean K_H.
    pub stiffness_nm_per_rad: f64,
}

/// From `at_s` on, this scheme is in force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SchemeStep {
    /// Start of this segment.
    pub at_s: f64,
    /// The scheme.
    pub scheme: Scheme,
}

/// The simulated driver's part of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverPart {
    /// θ_H(t) (a study run's participant steers by the course instead: leave it out there).
    #[serde(default = "still", skip_serializing_if = "is_still")]
    pub intent: IntentProfile,
    /// Mean Z̄_H over time; empty: the preset's `driver.mean_*` for the whole run.
    #[serde(default)]
    pub impedance: Vec<ImpedanceStep>,
    /// Where the emulated driver's θ_H comes from: its `intent` profile (chapters 2-3), or
    /// the driver's half of chapter 4's Nash game (`"nash"`, `[conventions.online]`; the
    /// profile is then unused).
    #[serde(default, skip_serializing_if = "DriverHigherLevel::is_profile")]
    pub higher_level: DriverHigherLevel,
}

/// The emulated driver's higher level (a scenario's `driver.higher_level`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriverHigherLevel {
    /// θ_H(t) from the scenario's intent profile.
    #[default]
    Profile,
    /// θ_H from the driver's best response in chapter 4's open-loop Nash game, re-solved
    /// every `conventions.sample_time_s` on the emulated rig's state (seed §4.4: the driver
    /// of Fig. 4.5-4.9 is such a player).
    Nash,
}

impl DriverHigherLevel {
    fn is_profile(&self) -> bool {
        *self == Self::Profile
    }
}

/// The automation's part of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AutomationPart {
    /// θ_A(t): the automation's intent (its higher level's output). A study run's θ_A is
    /// its pure pursuit on the course: leave it out there.
    #[serde(default = "still", skip_serializing_if = "is_still")]
    pub intent: IntentProfile,
    /// The scheme over time; empty: assistive for the whole run.
    #[serde(default)]
    pub schemes: Vec<SchemeStep>,
}

/// The intent of a part that gives none: the column held at 0.
fn still() -> IntentProfile {
    IntentProfile::Constant { angle_rad: 0.0 }
}

fn is_still(p: &IntentProfile) -> bool {
    *p == still()
}

impl Default for DriverPart {
    fn default() -> Self {
        Self {
            intent: still(),
            impedance: Vec::new(),
            higher_level: DriverHigherLevel::Profile,
        }
    }
}

impl Default for AutomationPart {
    fn default() -> Self {
        Self {
            intent: still(),
            schemes: Vec::new(),
        }
    }
}

/// Where a study run's course or run plan comes from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySource {
    /// Generated from this seed (`[course]`'s rules; for a plan, Table 3.2 shuffled with
    /// this run seed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Loaded from this file (`rig course generate` / `rig course plan`), relative to the
    /// scenario file's directory unless absolute.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
}

/// The simulated participant of a study run on emulated hardware.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatedParticipant {
    /// A shipped population (`seed-ch3`) or a population file (relative to the scenario
    /// file's directory unless absolute).
    pub population: String,
    /// Which participant of it (0-based).
    pub index: usize,
    /// The population's draw seed (participant `index` of a draw with this seed; the same
    /// participant in every run of the study, whatever the run's own seed).
    pub seed: u64,
}

/// A study run (seed §3.2): the chapter-3 world instead of the chapter-2 intent profiles.
///
/// ```toml
/// [study]
/// participant = "sim-001"
/// course = { seed = 1 }                 # or { file = "course-1.toml" }
/// plan = { seed = 1 }                   # or { file = "run-1.toml" }
/// simulated = { population = "seed-ch3", index = 0, seed = 1 }   # emulated hardware's participant
/// calibrations = "calibrations"         # the grip calibration store (adaptive runs)
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyPart {
    /// The participant's id (`[A-Za-z0-9_-]`, 1-32 characters): names the grip calibration
    /// and the run's records.
    pub participant: String,
    /// The course.
    pub course: StudySource,
    /// The run plan (Table 3.2).
    pub plan: StudySource,
    /// The simulated participant who drives on emulated hardware (required there; unused
    /// with `--hardware`, where a person drives).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulated: Option<SimulatedParticipant>,
    /// The grip calibration store (a directory of `<participant>.toml` files, `rig
    /// participant calibrate`), relative to the scenario file's directory unless absolute.
    /// Required by the adaptive scheme; when given, the participant's calibration replaces
    /// `grip.calibration_*`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibrations: Option<String>,
}

impl StudyPart {
    /// A path of the study (a course, plan, population or store), resolved against the
    /// scenario file's directory `base` unless absolute.
    pub fn resolve(base: Option<&Path>, file: &str) -> std::path::PathBuf {
        let p = Path::new(file);
        match base {
            Some(b) if p.is_relative() => b.join(p),
            _ => p.to_path_buf(),
        }
    }
}

fn check_source(c: &mut Checker, key: &str, s: &StudySource) {
    c.section(key, |c| {
        c.rule(
            s.seed.is_some() != s.file.is_some(),
            "seed",
            match (&s.seed, &s.file) {
                (Some(seed), Some(f)) => format!("{seed} and file = {f:?}"),
                _ => "neither seed nor file".into(),
            },
            "exactly one of seed and file",
            "a study fixes each course and run plan by its seed or its file",
        );
        if let Some(f) = &s.file {
            c.rule(
                !f.is_empty(),
                "file",
                f,
                "a path",
                "the course or plan file",
            );
        }
    });
}

/// One scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name (`[a-z0-9_-]`).
    pub name: String,
    /// What the scenario shows, and which figure of the seed it reproduces.
    pub description: String,
    /// The parameter preset the run starts from.
    pub preset: String,
    /// Overrides of the preset (same keys as a config file).
    #[serde(default)]
    pub config: toml::Table,
    /// Length of the run (`rig up --duration` overrides it).
    pub duration_s: f64,
    /// Seed of every random stream.
    pub seed: u64,
    /// Real time or lock-step, for `rig up` on emulated hardware (`--clock` overrides it; a
    /// run with `--hardware` is real time). The shipped scenarios say lock-step: on a noisy
    /// host a real-time run trips the safety timeouts (docs/safety.md), a lock-step run is
    /// deterministic and immune.
    pub clock: ClockMode,
    /// The simulated driver (a study run's participant replaces it: leave it out there).
    #[serde(default)]
    pub driver: DriverPart,
    /// The automation.
    #[serde(default)]
    pub automation: AutomationPart,
    /// A study run of seed chapter 3 (course, run plan, participant); none: a chapter-2
    /// run of the intent profiles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub study: Option<StudyPart>,
    /// The directory of the scenario file (for a study's relative paths); `None` for a
    /// shipped scenario.
    #[serde(skip)]
    pub base_dir: Option<std::path::PathBuf>,
    /// Faults injected during the run (`[[faults]]`, see [`crate::faults`]); empty: none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<crate::faults::FaultInjection>,
}

const SHIPPED: &[(&str, &str)] = &[
    (
        "uncooperative-assistive",
        include_str!("../scenarios/uncooperative-assistive.toml"),
    ),
    (
        "uncooperative-active-safety",
        include_str!("../scenarios/uncooperative-active-safety.toml"),
    ),
    (
        "cooperative-assistive",
        include_str!("../scenarios/cooperative-assistive.toml"),
    ),
    (
        "cooperative-active-safety",
        include_str!("../scenarios/cooperative-active-safety.toml"),
    ),
    ("four-modes", include_str!("../scenarios/four-modes.toml")),
    ("study-run", include_str!("../scenarios/study-run.toml")),
    (
        "conventions-held",
        include_str!("../scenarios/conventions-held.toml"),
    ),
    (
        "conventions-adapted",
        include_str!("../scenarios/conventions-adapted.toml"),
    ),
];

/// The scenario `rig up` runs when none is named.
pub const DEFAULT_SCENARIO: &str = "uncooperative-assistive";

impl Scenario {
    /// Names of the shipped scenarios (seed §2.4).
    pub fn shipped_names() -> Vec<&'static str> {
        SHIPPED.iter().map(|(n, _)| *n).collect()
    }

    /// A shipped scenario by name.
    pub fn shipped(name: &str) -> Result<Self, ConfigError> {
        let text = SHIPPED
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| ConfigError::UnknownPreset {
                file: format!("scenario:{name}"),
                name: name.to_string(),
                known: Self::shipped_names().join(", "),
            })?;
        Self::from_toml_str(text, &format!("scenario:{name}"))
    }

    /// A scenario from a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: origin.clone(),
            source,
        })?;
        let base = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| std::path::PathBuf::from("."), Path::to_path_buf);
        Self::parse(&text, &origin, Some(base))
    }

    /// A shipped scenario's name, or else a path to a scenario file.
    pub fn named_or_file(arg: &str) -> Result<Self, ConfigError> {
        if Self::shipped_names().contains(&arg) {
            return Self::shipped(arg);
        }
        let path = Path::new(arg);
        // A name without a path separator or `.toml` that is no file: most likely a
        // mistyped scenario name, so the error lists the shipped ones.
        let looks_like_a_name = !arg.contains('/') && !arg.ends_with(".toml");
        match std::fs::metadata(path) {
            Err(source) if looks_like_a_name => Err(ConfigError::UnknownScenario {
                arg: arg.to_string(),
                known: Self::shipped_names().join(", "),
                source,
            }),
            _ => Self::load(path),
        }
    }

    /// Parses and validates a scenario; `origin` names it in errors. The resolved
    /// configuration is checked too.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::parse(text, origin, None)
    }

    /// [`Scenario::from_toml_str`] of a file in directory `base` (a study's relative paths).
    fn parse(
        text: &str,
        origin: &str,
        base: Option<std::path::PathBuf>,
    ) -> Result<Self, ConfigError> {
        let mut s: Scenario = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: origin.to_string(),
            message: e.to_string(),
        })?;
        s.base_dir = base;
        let mut c = Checker::new();
        s.validate(&mut c);
        c.finish(origin)?;
        s.rig_config(origin)?;
        Ok(s)
    }

    /// The rig configuration of this run: the preset with the scenario's overrides.
    pub fn rig_config(&self, origin: &str) -> Result<RigConfig, ConfigError> {
        let mut table = toml::Table::new();
        table.insert("preset".into(), toml::Value::String(self.preset.clone()));
        for (k, v) in &self.config {
            table.insert(k.clone(), v.clone());
        }
        let text = toml::to_string(&table).map_err(|e| ConfigError::Serialize(e.to_string()))?;
        let mut cfg = RigConfig::from_toml_str(
            &text,
            &format!("{origin} (preset {} + [config])", self.preset),
        )?;
        self.apply_study(&mut cfg)?;
        Ok(cfg)
    }

    /// The scenario with its study's relative files (course, plan, population, calibration
    /// store) resolved against its directory, for a record of the run (a recording's
    /// header) that is read from elsewhere.
    pub fn with_absolute_paths(&self) -> Self {
        let mut s = self.clone();
        let base = s.base_dir.clone();
        let abs = |f: &mut String| {
            let p = StudyPart::resolve(base.as_deref(), f);
            let p = std::fs::canonicalize(&p).unwrap_or(p);
            *f = p.display().to_string();
        };
        if let Some(study) = &mut s.study {
            if let Some(f) = &mut study.course.file {
                abs(f);
            }
            if let Some(f) = &mut study.plan.file {
                abs(f);
            }
            if let Some(sim) = &mut study.simulated
                && !crate::populations::names().contains(&sim.population.as_str())
            {
                abs(&mut sim.population);
            }
            if let Some(f) = &mut study.calibrations {
                abs(f);
            }
        }
        s
    }

    /// What a study run changes in its configuration: with `study.calibrations`, the
    /// participant's grip calibration (its file in the store) replaces
    /// `grip.calibration_*` (Eq. 3.3). Idempotent; nothing for a chapter-2 scenario. Fails
    /// naming the id and the store when the calibration is missing or invalid.
    pub fn apply_study(&self, cfg: &mut RigConfig) -> Result<(), ConfigError> {
        let Some(study) = &self.study else {
            return Ok(());
        };
        if let Some(dir) = &study.calibrations {
            let store = crate::calibration::CalibrationStore::new(StudyPart::resolve(
                self.base_dir.as_deref(),
                dir,
            ));
            store.load(&study.participant)?.apply_to(&mut cfg.grip);
            cfg.check(&format!(
                "{} with the grip calibration of {}",
                self.name, study.participant
            ))?;
        }
        Ok(())
    }

    /// Checks the scenario's own rules again (after a command line changed it, e.g.
    /// `--scheme adaptive`, which a study run allows only with a calibration store).
    pub fn check(&self, origin: &str) -> Result<(), ConfigError> {
        let mut c = Checker::new();
        self.validate(&mut c);
        c.finish(origin)
    }

    /// The scheme in force at `t_s`.
    pub fn scheme_at(&self, t_s: f64) -> Scheme {
        self.automation
            .schemes
            .iter()
            .rev()
            .find(|s| s.at_s <= t_s)
            .map(|s| s.scheme)
            .unwrap_or(Scheme::Assistive)
    }
}

fn ascending(c: &mut Checker, key: &str, times: impl Iterator<Item = f64>) {
    let mut prev = f64::NEG_INFINITY;
    for (i, t) in times.enumerate() {
        let key = format!("{key}[{i}].at_s");
        c.range(&key, t, 0.0, crate::MAX_RUN_S, crate::RUN_TIME_SOURCE);
        c.require(t > prev, &key, crate::fmt_num(t), "ascending");
        prev = t;
    }
}

impl Validate for Scenario {
    fn validate(&self, c: &mut Checker) {
        c.rule(
            crate::is_identifier(&self.name, 64),
            "name",
            &self.name,
            "1-64 characters of [a-z0-9_-]",
            "names the run's files",
        );
        c.int_range(
            "seed",
            self.seed,
            0,
            u64::MAX,
            "any: the seed of every random stream of the run",
        );
        c.range(
            "duration_s",
            self.duration_s,
            1e-3,
            crate::MAX_RUN_S,
            "the §2.4 runs are 15-30 s; at most a day",
        );
        c.section("driver", |c| {
            c.section("intent", |c| self.driver.intent.validate(c));
            ascending(c, "impedance", self.driver.impedance.iter().map(|s| s.at_s));
            for (i, s) in self.driver.impedance.iter().enumerate() {
                c.section(&format!("impedance[{i}]"), |c| {
                    c.range(
                        "damping_nms_per_rad",
                        s.damping_nms_per_rad,
                        0.0,
                        crate::DAMPING_MAX_NMS_PER_RAD,
                        crate::IMPEDANCE_SOURCE,
                    );
                    c.range(
                        "stiffness_nm_per_rad",
                        s.stiffness_nm_per_rad,
                        0.0,
                        crate::STIFFNESS_MAX_NM_PER_RAD,
                        crate::IMPEDANCE_SOURCE,
                    );
                });
            }
        });
        c.section("automation", |c| {
            c.section("intent", |c| self.automation.intent.validate(c));
            ascending(c, "schemes", self.automation.schemes.iter().map(|s| s.at_s));
        });
        if self.driver.higher_level == DriverHigherLevel::Nash {
            c.rule(
                self.study.is_none(),
                "driver.higher_level",
                "nash",
                "\"profile\" in a study run (its simulated participant drives)",
                "docs/conventions.md §11",
            );
        }
        if let Some(study) = &self.study {
            c.section("study", |c| {
                c.rule(
                    crate::calibration::is_participant_id(&study.participant),
                    "participant",
                    &study.participant,
                    crate::calibration::PARTICIPANT_ID_RULE,
                    "names the grip calibration file and the run's records",
                );
                check_source(c, "course", &study.course);
                check_source(c, "plan", &study.plan);
                if let Some(sim) = &study.simulated {
                    c.section("simulated", |c| {
                        c.rule(
                            !sim.population.is_empty(),
                            "population",
                            &sim.population,
                            "a shipped population or a file",
                            "docs/participants.md",
                        );
                        c.int_range(
                            "index",
                            sim.index as u64,
                            0,
                            1_000_000,
                            "a participant of the population",
                        );
                        c.int_range(
                            "seed",
                            sim.seed,
                            0,
                            u64::MAX,
                            "any: the population's draw seed",
                        );
                    });
                }
                let adaptive = self
                    .automation
                    .schemes
                    .iter()
                    .any(|s| s.scheme == Scheme::Adaptive);
                c.rule(
                    !adaptive || study.calibrations.is_some(),
                    "calibrations",
                    "none",
                    "the grip calibration store",
                    "the adaptive scheme needs the participant's grip calibration (§3.2.3, Eq. 3.3): `rig participant calibrate`",
                );
            });
            // The study's world gives θ_A and the participant θ_H: a profile here would be
            // silently unused.
            c.rule(
                self.driver.intent == still() && self.driver.impedance.is_empty(),
                "driver",
                "an intent or impedance schedule",
                "nothing in a study run",
                "the participant steers by the course (remove [driver])",
            );
            c.rule(
                self.automation.intent == still(),
                "automation.intent",
                "a profile",
                "nothing in a study run",
                "θ_A is the automation's pure pursuit on the course (remove automation.intent)",
            );
        }
        crate::faults::check_faults(c, &self.faults);
    }
}
