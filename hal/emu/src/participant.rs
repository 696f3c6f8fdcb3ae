//! Simulated participants of seed chapter 3's study (§3.2.1-3.2.4, docs/participants.md).
//!
//! A [`Participant`] drives the obstacle course the way §3.2.4 instructs a person to: follow
//! the centreline, pass each obstacle on the side the sign asks ("human side" of the run
//! plan), hold the wheel tightly or loosely as asked. It replaces the chapter-2
//! [`SimDriver`](crate::SimDriver)'s sample in a lock-step loop: [`Participant::step`] takes
//! the simulated time, the step and what the participant sees ([`WorldView`]) and returns
//! θ_H, θ̇_H, Z_H and the grip force ([`ParticipantSample`]).
//!
//! # Steering
//!
//! ```text
//! u(t)   = r_sw · δ_pp(view at t)          pure pursuit (rig-world) on its own reference path
//! u_d(t) = u(t − τ_d)                      reaction delay (ring buffer, linear interpolation)
//! τ_n θ̇ = u_d + n − θ                      neuromuscular lag (exact step, input held)
//! θ_H = θ,  θ̇_H = (u_d + n − θ) / τ_n      (τ_n = 0: θ_H = u_d + n, θ̇_H a backward difference)
//! ```
//!
//! The reference path is rig-world's [`ReferencePath::around_obstacles`] with the
//! participant's **own** sides (the plan's `human_side`) and `[pursuit]`'s arc geometry
//! (§3.2.1: "the reference path for each participant is clearly defined graphically": the
//! participant follows the drawn path, with its own look-ahead). An obstacle enters the path
//! only once it is visible (`course.visibility_m` before it, §3.2.4): the visible obstacles
//! are always a prefix of the course's (they are seen in station order), so the participant
//! keeps one path per prefix, built at construction. n is an Ornstein-Uhlenbeck process
//! (stationary sd `steering_noise_rad`, correlation time `steering_noise_time_constant_s`),
//! entering before the lag so that θ_H stays smooth and θ̇_H defined.
//!
//! # Grip and impedance
//!
//! The request in force is that of the last obstacle that became visible (the sign shown
//! with it, §3.2.4), taking effect `τ_d` after the obstacle became visible; before the first
//! obstacle it is [`ParticipantOptions::initial_grip`]. One activation a ∈ [0, 1] (0: low,
//! 1: high) follows the request with first-order dynamics, the noise-free form of Eq. 2.3a
//! that [`SimDriver`](crate::SimDriver) integrates, ȧ = α (a − a*) with α = −1/τ_Z
//! (`impedance_transition_s`), stepped exactly; Z_H and the grip force are blends of the
//! participant's two levels by a:
//!
//! ```text
//! Z_H = Z_low + a (Z_high − Z_low),   F = F_low + a (F_high − F_low) + n_F,   F ≥ 0
//! F_level = F_relaxed + g_level (F_max − F_relaxed)
//! ```
//!
//! so that Eq. 3.3 with the participant's calibration (F_relaxed, F_max) gives back g_level
//! once the transition has settled, up to the grip noise n_F (another OU process). A
//! population keeps g_high inside the top grip level and g_low inside the lowest
//! ([`Population::check_against_grip`]).
//!
//! # Populations
//!
//! [`Population`] is a TOML file (format version [`POPULATION_FORMAT_VERSION`]) with one
//! [`Distribution`] per parameter, validated on load with errors naming the file and the
//! field. [`Population::draw`] draws participant i from its own generator, seeded by
//! SplitMix64's i-th output for the population seed: drawing n participants gives the first
//! n of any larger draw.
//!
//! Deterministic: the same parameters and the same views give bit-identical samples (the
//! Gaussian draws use the platform's `ln`, as [`Rng`] documents). No allocation in
//! [`Participant::step`].

use crate::driver::{DriverSample, Impedance, Intent};
use crate::rng::{Rng, SplitMix64};
use rig_config::{Grip, GripRequest, PursuitSection, Side, Vehicle, fmt_num};
use rig_world::{
    Course, CourseError, PathError, Pose, PurePursuit, PursuitError, ReferencePath, RunPlan,
    is_visible,
};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// The population file's format version this crate reads and writes.
pub const POPULATION_FORMAT_VERSION: u32 = 1;

/// Largest number of participants one draw gives.
pub const MAX_PARTICIPANTS: usize = 100_000;

/// Half-width of the station window the participant's projection searches around the view's
/// station (the view's station is exact; the window only guards against a stale one).
const PROJECTION_WINDOW_M: f64 = 10.0;

/// Rejections of a truncated normal before the last draw is clamped into its bounds.
const NORMAL_TRIES: usize = 64;

// ---------------------------------------------------------------------------------------
// Distributions and the population file
// ---------------------------------------------------------------------------------------

/// How one parameter is distributed over the population.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "dist", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Distribution {
    /// Every participant has `value`.
    Fixed {
        /// The value.
        value: f64,
    },
    /// Uniform in [min, max).
    Uniform {
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// Normal N(mean, sd²) truncated to [min, max]: redrawn up to 64 times while outside,
    /// then the last draw is clamped into the bounds.
    Normal {
        /// Mean of the untruncated normal.
        mean: f64,
        /// Standard deviation of the untruncated normal.
        sd: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
}

impl Distribution {
    /// The smallest and largest value a draw can have.
    pub fn bounds(&self) -> (f64, f64) {
        match *self {
            Distribution::Fixed { value } => (value, value),
            Distribution::Uniform { min, max } | Distribution::Normal { min, max, .. } => {
                (min, max)
            }
        }
    }

    /// One draw (uniform: one `u64`; normal: normals until one is inside, at most 64).
    pub fn draw(&self, rng: &mut Rng) -> f64 {
        match *self {
            Distribution::Fixed { value } => value,
            Distribution::Uniform { min, max } => {
                let x = min + (max - min) * rng.uniform();
                // max/min, not clamp: an unvalidated min > max must not panic.
                x.max(min).min(max)
            }
            Distribution::Normal { mean, sd, min, max } => {
                let mut x = mean;
                for _ in 0..NORMAL_TRIES {
                    x = rng.gaussian(mean, sd);
                    if (min..=max).contains(&x) {
                        return x;
                    }
                }
                x.max(min).min(max)
            }
        }
    }

    /// Checks the distribution's own numbers and that its bounds lie in `[lo, hi]`.
    fn validate(&self, field: &str, lo: f64, hi: f64, why: &str, issues: &mut Vec<FieldIssue>) {
        let range = format!("in [{}, {}] ({why})", fmt_num(lo), fmt_num(hi));
        let within = |issues: &mut Vec<FieldIssue>, name: &str, v: f64| {
            if !(v.is_finite() && v >= lo && v <= hi) {
                issues.push(FieldIssue::new(format!("{field}.{name}"), v, range.clone()));
            }
        };
        let bounds = |issues: &mut Vec<FieldIssue>, min: f64, max: f64| {
            within(issues, "min", min);
            within(issues, "max", max);
            if min > max {
                issues.push(FieldIssue::new(
                    format!("{field}.min"),
                    min,
                    format!("at most max = {}", fmt_num(max)),
                ));
            }
        };
        match *self {
            Distribution::Fixed { value } => within(issues, "value", value),
            Distribution::Uniform { min, max } => bounds(issues, min, max),
            Distribution::Normal { mean, sd, min, max } => {
                bounds(issues, min, max);
                if !(mean.is_finite() && mean >= min && mean <= max) {
                    issues.push(FieldIssue::new(
                        format!("{field}.mean"),
                        mean,
                        format!(
                            "finite, in [min, max] = [{}, {}]",
                            fmt_num(min),
                            fmt_num(max)
                        ),
                    ));
                }
                if !(sd.is_finite() && (0.0..=hi - lo).contains(&sd)) {
                    issues.push(FieldIssue::new(
                        format!("{field}.sd"),
                        sd,
                        format!("finite, in [0, {}]", fmt_num(hi - lo)),
                    ));
                }
            }
        }
    }
}

/// One invalid value of a population file or of a participant's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldIssue {
    /// The field, as the file spells it (`reaction_delay_s.sd`).
    pub field: String,
    /// The value.
    pub value: String,
    /// What is allowed.
    pub allowed: String,
}

impl FieldIssue {
    fn new(field: String, value: f64, allowed: String) -> Self {
        Self {
            field,
            value: fmt_num(value),
            allowed,
        }
    }
}

impl fmt::Display for FieldIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} = {}: allowed {}",
            self.field, self.value, self.allowed
        )
    }
}

fn join(issues: &[FieldIssue]) -> String {
    issues
        .iter()
        .map(FieldIssue::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

/// Why a population cannot be read, checked or drawn from. Every variant names the file
/// (`origin`) and, where there is one, the field.
#[derive(Debug, thiserror::Error)]
pub enum PopulationError {
    /// The file could not be read or written.
    #[error("population {file}: {message}")]
    Io { file: String, message: String },
    /// Not TOML.
    #[error("population {file}: not TOML: {message}")]
    Parse { file: String, message: String },
    /// Another format version (or none).
    #[error("population {file}: format_version = {found}: this build reads version {expected}")]
    Version {
        file: String,
        found: String,
        expected: u32,
    },
    /// A field is missing, unknown or of the wrong shape.
    #[error("population {file}: field {field}: {message}")]
    Field {
        file: String,
        field: String,
        message: String,
    },
    /// Parsed, but values are out of range.
    #[error("population {file}: {} invalid value(s): {}", issues.len(), join(issues))]
    Invalid {
        file: String,
        issues: Vec<FieldIssue>,
    },
    /// More participants than [`MAX_PARTICIPANTS`].
    #[error("population {file}: {n} participants asked, at most {max}")]
    TooMany { file: String, n: usize, max: usize },
}

impl PopulationError {
    /// The fields the error names (empty for I/O, parse and version errors).
    pub fn fields(&self) -> Vec<&str> {
        match self {
            PopulationError::Field { field, .. } => vec![field.as_str()],
            PopulationError::Invalid { issues, .. } => {
                issues.iter().map(|i| i.field.as_str()).collect()
            }
            _ => Vec::new(),
        }
    }
}

/// A population of simulated participants: one [`Distribution`] per parameter.
///
/// The parameters and their allowed ranges (every distribution's bounds must lie inside):
/// see [`Population::FIELDS`]; docs/participants.md gives their sources.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Population {
    /// [`POPULATION_FORMAT_VERSION`].
    pub format_version: u32,
    /// Name of the population (recorded with its participants).
    pub name: String,
    /// Participant ids are `{id_prefix}-{i:03}`, i from 1.
    pub id_prefix: String,
    /// τ_d: reaction delay from a view to the steering command it causes, s.
    pub reaction_delay_s: Distribution,
    /// τ_n: neuromuscular lag, first-order time constant, s.
    pub neuromuscular_lag_s: Distribution,
    /// Stationary sd of the steering noise at the wheel (column angle), rad.
    pub steering_noise_rad: Distribution,
    /// Correlation time of the steering noise, s.
    pub steering_noise_time_constant_s: Distribution,
    /// Look-ahead distance of the participant's own pursuit, m.
    pub look_ahead_m: Distribution,
    /// τ_Z: time constant of a change of grip level (Z_H and grip force), s.
    pub impedance_transition_s: Distribution,
    /// B_H when holding the wheel tightly, N·m·s/rad.
    pub high_grip_damping_nms_per_rad: Distribution,
    /// K_H when holding the wheel tightly, N·m/rad.
    pub high_grip_stiffness_nm_per_rad: Distribution,
    /// B_H when holding the wheel loosely, N·m·s/rad.
    pub low_grip_damping_nms_per_rad: Distribution,
    /// K_H when holding the wheel loosely, N·m/rad.
    pub low_grip_stiffness_nm_per_rad: Distribution,
    /// Calibration G_f,min: grip force with the hands resting on the rim, N.
    pub relaxed_grip_n: Distribution,
    /// Calibration G_f,max: the participant's maximal grip force, N.
    pub max_grip_n: Distribution,
    /// Normalised grip (Eq. 3.3) of a "high" grip.
    pub high_grip_normalised: Distribution,
    /// Normalised grip (Eq. 3.3) of a "low" grip.
    pub low_grip_normalised: Distribution,
    /// Stationary sd of the grip force's fluctuation, N.
    pub grip_noise_n: Distribution,
    /// Correlation time of the grip force's fluctuation, s.
    pub grip_noise_time_constant_s: Distribution,
}

macro_rules! population_fields {
    ($m:ident) => {
        $m!(
            reaction_delay_s,
            neuromuscular_lag_s,
            steering_noise_rad,
            steering_noise_time_constant_s,
            look_ahead_m,
            impedance_transition_s,
            high_grip_damping_nms_per_rad,
            high_grip_stiffness_nm_per_rad,
            low_grip_damping_nms_per_rad,
            low_grip_stiffness_nm_per_rad,
            relaxed_grip_n,
            max_grip_n,
            high_grip_normalised,
            low_grip_normalised,
            grip_noise_n,
            grip_noise_time_constant_s
        )
    };
}

impl Population {
    /// Every parameter with its allowed range and why, in the order of the draw.
    pub const FIELDS: &'static [(&'static str, f64, f64, &'static str)] = &[
        (
            "reaction_delay_s",
            0.0,
            2.0,
            "a human steering delay is 0.1-0.5 s",
        ),
        ("neuromuscular_lag_s", 0.0, 1.0, "McRuer's T_N is ~0.1 s"),
        (
            "steering_noise_rad",
            0.0,
            0.5,
            "at the wheel; 0.5 rad is 7° at the road wheels",
        ),
        (
            "steering_noise_time_constant_s",
            0.001,
            10.0,
            "> 0: an OU process",
        ),
        ("look_ahead_m", 0.5, 100.0, "as pursuit.look_ahead_m"),
        (
            "impedance_transition_s",
            0.0,
            10.0,
            "a grip change takes 0.1-1 s",
        ),
        (
            "high_grip_damping_nms_per_rad",
            0.0,
            100.0,
            "as the configuration's B bounds",
        ),
        (
            "high_grip_stiffness_nm_per_rad",
            0.0,
            1000.0,
            "as the configuration's K bounds",
        ),
        (
            "low_grip_damping_nms_per_rad",
            0.0,
            100.0,
            "as the configuration's B bounds",
        ),
        (
            "low_grip_stiffness_nm_per_rad",
            0.0,
            1000.0,
            "as the configuration's K bounds",
        ),
        ("relaxed_grip_n", 0.0, 1000.0, "a grip force, N"),
        ("max_grip_n", 0.0, 1000.0, "a grip force, N"),
        ("high_grip_normalised", 0.0, 1.0, "Eq. 3.3's G_f,n"),
        ("low_grip_normalised", 0.0, 1.0, "Eq. 3.3's G_f,n"),
        ("grip_noise_n", 0.0, 100.0, "a grip force, N"),
        (
            "grip_noise_time_constant_s",
            0.001,
            10.0,
            "> 0: an OU process",
        ),
    ];

    /// Parses and validates a population from TOML text; `origin` names it in errors. The
    /// version is checked first, then each field on its own (so that an error names it),
    /// then every value ([`Population::validate`]).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, PopulationError> {
        let file = origin.to_string();
        let mut table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| PopulationError::Parse {
                    file: file.clone(),
                    message: e.to_string(),
                })?;
        match table.get("format_version") {
            Some(toml::Value::Integer(v)) if *v == i64::from(POPULATION_FORMAT_VERSION) => {}
            other => {
                return Err(PopulationError::Version {
                    file,
                    found: other.map_or_else(|| "(missing)".to_string(), ToString::to_string),
                    expected: POPULATION_FORMAT_VERSION,
                });
            }
        }
        table.remove("format_version");
        fn take<T: serde::de::DeserializeOwned>(
            table: &mut toml::Table,
            key: &str,
            file: &str,
        ) -> Result<T, PopulationError> {
            let v = table.remove(key).ok_or_else(|| PopulationError::Field {
                file: file.to_string(),
                field: key.to_string(),
                message: "missing".to_string(),
            })?;
            v.try_into()
                .map_err(|e: toml::de::Error| PopulationError::Field {
                    file: file.to_string(),
                    field: key.to_string(),
                    message: e.message().to_string(),
                })
        }
        let name: String = take(&mut table, "name", origin)?;
        let id_prefix: String = take(&mut table, "id_prefix", origin)?;
        macro_rules! build {
            ($($f:ident),*) => {
                Population {
                    format_version: POPULATION_FORMAT_VERSION,
                    name,
                    id_prefix,
                    $($f: take(&mut table, stringify!($f), origin)?,)*
                }
            };
        }
        let pop = population_fields!(build);
        if let Some(key) = table.keys().next() {
            return Err(PopulationError::Field {
                file,
                field: key.clone(),
                message: "unknown field".to_string(),
            });
        }
        pop.validate(origin)?;
        Ok(pop)
    }

    /// Reads a population file.
    pub fn load(path: &Path) -> Result<Self, PopulationError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| PopulationError::Io {
            file: origin.clone(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// A shipped population (`rig_config::populations`), by name.
    pub fn shipped(name: &str) -> Result<Self, PopulationError> {
        let origin = format!("population:{name}");
        let text =
            rig_config::populations::population_text(name).ok_or_else(|| PopulationError::Io {
                file: origin.clone(),
                message: format!(
                    "no shipped population of this name; known: {}",
                    rig_config::populations::names().join(", ")
                ),
            })?;
        Self::from_toml_str(text, &origin)
    }

    /// The population as TOML (loads back to the same value).
    pub fn to_toml_string(&self) -> Result<String, PopulationError> {
        toml::to_string(self).map_err(|e| PopulationError::Io {
            file: self.name.clone(),
            message: e.to_string(),
        })
    }

    /// Writes the population to `path`.
    pub fn save(&self, path: &Path) -> Result<(), PopulationError> {
        let text = self.to_toml_string()?;
        std::fs::write(path, text).map_err(|e| PopulationError::Io {
            file: path.display().to_string(),
            message: e.to_string(),
        })
    }

    fn distributions(&self) -> [(&'static str, &Distribution); 16] {
        macro_rules! list {
            ($($f:ident),*) => { [$((stringify!($f), &self.$f)),*] };
        }
        population_fields!(list)
    }

    /// Checks every value: each distribution inside its field's range
    /// ([`Population::FIELDS`]), and the rules between fields (every relaxed grip below
    /// every maximal one, every low grip below every high one, in normalised grip, B and K).
    /// `origin` names the file in the error.
    pub fn validate(&self, origin: &str) -> Result<(), PopulationError> {
        let mut issues = Vec::new();
        if self.format_version != POPULATION_FORMAT_VERSION {
            return Err(PopulationError::Version {
                file: origin.to_string(),
                found: self.format_version.to_string(),
                expected: POPULATION_FORMAT_VERSION,
            });
        }
        if !rig_config::is_identifier(&self.id_prefix, 32) {
            issues.push(FieldIssue {
                field: "id_prefix".into(),
                value: format!("{:?}", self.id_prefix),
                allowed: "1-32 characters of [a-z0-9_-]".into(),
            });
        }
        if self.name.is_empty() || self.name.len() > 64 {
            issues.push(FieldIssue {
                field: "name".into(),
                value: format!("{:?}", self.name),
                allowed: "1-64 characters".into(),
            });
        }
        for ((name, d), (fname, lo, hi, why)) in self.distributions().iter().zip(Self::FIELDS) {
            debug_assert_eq!(name, fname);
            d.validate(name, *lo, *hi, why, &mut issues);
        }
        let mut below =
            |low_field: &str, low: &Distribution, high_field: &str, high: &Distribution| {
                let (_, low_max) = low.bounds();
                let (high_min, _) = high.bounds();
                if low_max.is_finite() && high_min.is_finite() && low_max >= high_min {
                    issues.push(FieldIssue::new(
                        format!("{high_field}.min"),
                        high_min,
                        format!("above {low_field}'s largest value {}", fmt_num(low_max)),
                    ));
                }
            };
        below(
            "relaxed_grip_n",
            &self.relaxed_grip_n,
            "max_grip_n",
            &self.max_grip_n,
        );
        below(
            "low_grip_normalised",
            &self.low_grip_normalised,
            "high_grip_normalised",
            &self.high_grip_normalised,
        );
        below(
            "low_grip_damping_nms_per_rad",
            &self.low_grip_damping_nms_per_rad,
            "high_grip_damping_nms_per_rad",
            &self.high_grip_damping_nms_per_rad,
        );
        below(
            "low_grip_stiffness_nm_per_rad",
            &self.low_grip_stiffness_nm_per_rad,
            "high_grip_stiffness_nm_per_rad",
            &self.high_grip_stiffness_nm_per_rad,
        );
        if issues.is_empty() {
            Ok(())
        } else {
            Err(PopulationError::Invalid {
                file: origin.to_string(),
                issues,
            })
        }
    }

    /// Checks that every high grip lies strictly inside the top level of `grip` and every
    /// low grip inside the lowest (an exact boundary belongs to the lower level, as the
    /// plant's `grip.rs` decides): then a settled, noise-free grip maps to the level asked.
    pub fn check_against_grip(&self, grip: &Grip, origin: &str) -> Result<(), PopulationError> {
        let mut issues = Vec::new();
        let n = grip.levels.len();
        if let (Some(first), Some(last)) = (grip.levels.first(), grip.levels.last()) {
            let below_top = if n >= 2 {
                grip.levels[n - 2].upper
            } else {
                0.0
            };
            let (hmin, hmax) = self.high_grip_normalised.bounds();
            if !(hmin > below_top && hmax <= last.upper) {
                issues.push(FieldIssue::new(
                    "high_grip_normalised.min".into(),
                    hmin,
                    format!(
                        "within grip level {:?}: ({}, {}]",
                        last.name,
                        fmt_num(below_top),
                        fmt_num(last.upper)
                    ),
                ));
            }
            let (_, lmax) = self.low_grip_normalised.bounds();
            if lmax > first.upper || (n == 1 && lmax > 0.0) {
                issues.push(FieldIssue::new(
                    "low_grip_normalised.max".into(),
                    lmax,
                    format!(
                        "within grip level {:?}: [0, {}]",
                        first.name,
                        fmt_num(first.upper)
                    ),
                ));
            }
        }
        if issues.is_empty() {
            Ok(())
        } else {
            Err(PopulationError::Invalid {
                file: origin.to_string(),
                issues,
            })
        }
    }

    /// The seed of participant `index` for population seed `seed`: SplitMix64's
    /// `index`-th output (from 0) for state `seed`.
    pub fn participant_seed(seed: u64, index: usize) -> u64 {
        let steps = (index as u64).wrapping_add(1);
        let mut sm = SplitMix64::new(
            seed.wrapping_add(steps.wrapping_sub(1).wrapping_mul(0x9E37_79B9_7F4A_7C15)),
        );
        sm.next_u64()
    }

    /// Draws participant `index` (from 0) of the population seeded with `seed`: one
    /// generator seeded with [`Population::participant_seed`], one draw per field in the
    /// order of [`Population::FIELDS`]; the participant's noise seed is the generator's
    /// next `u64`.
    pub fn draw_one(&self, seed: u64, index: usize) -> ParticipantParams {
        let mut rng = Rng::new(Self::participant_seed(seed, index));
        let d = self.distributions();
        let mut v = [0.0; 16];
        for (x, (_, dist)) in v.iter_mut().zip(d.iter()) {
            *x = dist.draw(&mut rng);
        }
        ParticipantParams {
            id: format!("{}-{:03}", self.id_prefix, index + 1),
            population: self.name.clone(),
            index: index as u64,
            noise_seed: rng.next_u64(),
            reaction_delay_s: v[0],
            neuromuscular_lag_s: v[1],
            steering_noise_rad: v[2],
            steering_noise_time_constant_s: v[3],
            look_ahead_m: v[4],
            impedance_transition_s: v[5],
            high_grip_damping_nms_per_rad: v[6],
            high_grip_stiffness_nm_per_rad: v[7],
            low_grip_damping_nms_per_rad: v[8],
            low_grip_stiffness_nm_per_rad: v[9],
            relaxed_grip_n: v[10],
            max_grip_n: v[11],
            high_grip_normalised: v[12],
            low_grip_normalised: v[13],
            grip_noise_n: v[14],
            grip_noise_time_constant_s: v[15],
        }
    }

    /// Draws `n` participants with the population seed `seed` (participant i as
    /// [`Population::draw_one`]`(seed, i)`).
    pub fn draw(&self, n: usize, seed: u64) -> Result<Vec<ParticipantParams>, PopulationError> {
        if n > MAX_PARTICIPANTS {
            return Err(PopulationError::TooMany {
                file: self.name.clone(),
                n,
                max: MAX_PARTICIPANTS,
            });
        }
        Ok((0..n).map(|i| self.draw_one(seed, i)).collect())
    }
}

// ---------------------------------------------------------------------------------------
// One participant's parameters
// ---------------------------------------------------------------------------------------

/// One participant, as drawn (or written by hand). Serialisable, so that a run can record
/// who drove it; the calibration ([`ParticipantParams::calibration_n`]) is what issue #15
/// stores with the participant's id for the adaptive scheme.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticipantParams {
    /// The participant's id (`sim-001`).
    pub id: String,
    /// The population it was drawn from.
    pub population: String,
    /// Its index in the draw (0 = the first).
    pub index: u64,
    /// Seed of its steering and grip noise.
    pub noise_seed: u64,
    /// τ_d, s.
    pub reaction_delay_s: f64,
    /// τ_n, s.
    pub neuromuscular_lag_s: f64,
    /// Stationary sd of the steering noise, rad at the wheel.
    pub steering_noise_rad: f64,
    /// Its correlation time, s.
    pub steering_noise_time_constant_s: f64,
    /// Look-ahead of its pursuit, m.
    pub look_ahead_m: f64,
    /// τ_Z, s.
    pub impedance_transition_s: f64,
    /// B_H at a high grip.
    pub high_grip_damping_nms_per_rad: f64,
    /// K_H at a high grip.
    pub high_grip_stiffness_nm_per_rad: f64,
    /// B_H at a low grip.
    pub low_grip_damping_nms_per_rad: f64,
    /// K_H at a low grip.
    pub low_grip_stiffness_nm_per_rad: f64,
    /// Calibration G_f,min, N.
    pub relaxed_grip_n: f64,
    /// Calibration G_f,max, N.
    pub max_grip_n: f64,
    /// G_f,n of its high grip.
    pub high_grip_normalised: f64,
    /// G_f,n of its low grip.
    pub low_grip_normalised: f64,
    /// Stationary sd of its grip force's fluctuation, N.
    pub grip_noise_n: f64,
    /// Its correlation time, s.
    pub grip_noise_time_constant_s: f64,
}

impl ParticipantParams {
    /// Its arm impedance Z_H at a grip level.
    pub fn impedance(&self, grip: GripRequest) -> Impedance {
        match grip {
            GripRequest::High => Impedance {
                damping_nms_per_rad: self.high_grip_damping_nms_per_rad,
                stiffness_nm_per_rad: self.high_grip_stiffness_nm_per_rad,
            },
            GripRequest::Low => Impedance {
                damping_nms_per_rad: self.low_grip_damping_nms_per_rad,
                stiffness_nm_per_rad: self.low_grip_stiffness_nm_per_rad,
            },
        }
    }

    /// Its settled, noise-free grip force at a level: F_relaxed + g (F_max − F_relaxed).
    pub fn grip_force_n(&self, grip: GripRequest) -> f64 {
        let g = match grip {
            GripRequest::High => self.high_grip_normalised,
            GripRequest::Low => self.low_grip_normalised,
        };
        self.relaxed_grip_n + g * (self.max_grip_n - self.relaxed_grip_n)
    }

    /// Its grip calibration (G_f,min, G_f,max) of Eq. 3.3: relaxed and maximal grip, N.
    pub fn calibration_n(&self) -> (f64, f64) {
        (self.relaxed_grip_n, self.max_grip_n)
    }

    /// Checks every value against [`Population::FIELDS`]'s ranges and max > relaxed grip.
    pub fn check(&self) -> Result<(), ParticipantError> {
        let v = [
            self.reaction_delay_s,
            self.neuromuscular_lag_s,
            self.steering_noise_rad,
            self.steering_noise_time_constant_s,
            self.look_ahead_m,
            self.impedance_transition_s,
            self.high_grip_damping_nms_per_rad,
            self.high_grip_stiffness_nm_per_rad,
            self.low_grip_damping_nms_per_rad,
            self.low_grip_stiffness_nm_per_rad,
            self.relaxed_grip_n,
            self.max_grip_n,
            self.high_grip_normalised,
            self.low_grip_normalised,
            self.grip_noise_n,
            self.grip_noise_time_constant_s,
        ];
        let mut issues = Vec::new();
        for (x, (name, lo, hi, why)) in v.iter().zip(Population::FIELDS) {
            if !(x.is_finite() && x >= lo && x <= hi) {
                issues.push(FieldIssue::new(
                    (*name).to_string(),
                    *x,
                    format!("in [{}, {}] ({why})", fmt_num(*lo), fmt_num(*hi)),
                ));
            }
        }
        if self.max_grip_n <= self.relaxed_grip_n {
            issues.push(FieldIssue::new(
                "max_grip_n".into(),
                self.max_grip_n,
                format!(
                    "above relaxed_grip_n = {} (Eq. 3.3 divides by their difference)",
                    fmt_num(self.relaxed_grip_n)
                ),
            ));
        }
        if issues.is_empty() {
            Ok(())
        } else {
            Err(ParticipantError::Params {
                id: self.id.clone(),
                issues,
            })
        }
    }
}

// ---------------------------------------------------------------------------------------
// The participant in the loop
// ---------------------------------------------------------------------------------------

/// What the participant sees at one instant (the lock-step emulator fills it from the
/// vehicle model).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WorldView {
    /// The time the view is of, s (the delay line stamps the command computed from it with
    /// this time).
    pub t_s: f64,
    /// The rear axle's pose: x, y (m) and heading (rad, counterclockwise), as rig-world's
    /// [`PurePursuit`] takes it.
    pub rear_axle: Pose,
    /// The rear axle's centreline station, m (the projection's hint, and what the
    /// visibility rule measures).
    pub station_m: f64,
    /// Its lateral offset from the centreline, m, left positive (recorded, not steered on:
    /// the pursuit projects the pose itself).
    pub lateral_m: f64,
}

/// What the participant does at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParticipantSample {
    /// θ_H and θ̇_H: the intent (column angle, rad, left positive) and its rate.
    pub intent: Intent,
    /// Z_H = [B_H, K_H] now.
    pub impedance: Impedance,
    /// Grip force on the rim's load cell, N.
    pub grip_force_n: f64,
    /// The pursuit command u(t) computed from this view, before the delay, lag and noise.
    pub desired_rad: f64,
    /// The grip level in force (the activation's target).
    pub grip: GripRequest,
    /// The activation a ∈ [0, 1] between the low (0) and high (1) levels.
    pub grip_activation: f64,
    /// Obstacles visible so far (the first `visible` of the course).
    pub visible: usize,
}

impl ParticipantSample {
    /// The chapter-2 driver's sample (θ_H, θ̇_H, Z_H, grip force), for the emulator's
    /// plant inputs.
    pub fn driver_sample(&self) -> DriverSample {
        DriverSample {
            intent: self.intent,
            impedance: self.impedance,
            grip_force_n: self.grip_force_n,
        }
    }

    /// Writes θ_H, θ̇_H, B_H and K_H into the plant's inputs, as
    /// [`DriverSample::apply_to`].
    pub fn apply_to(&self, inputs: &mut crate::physics::PlantInputs) {
        self.driver_sample().apply_to(inputs);
    }
}

/// Why a participant cannot be set up for a run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParticipantError {
    /// A parameter out of range.
    #[error("participant {id}: {} invalid value(s): {}", issues.len(), join(issues))]
    Params { id: String, issues: Vec<FieldIssue> },
    /// An option out of range.
    #[error("participant options: {0}")]
    Options(FieldIssue),
    /// The plan does not fit the course.
    #[error(
        "the run plan has {plan} obstacles (course seed {plan_seed}), the course {course} (seed {course_seed})"
    )]
    Plan {
        plan: usize,
        course: usize,
        plan_seed: u64,
        course_seed: u64,
    },
    /// The plan's obstacle i is not the course's.
    #[error(
        "run plan obstacles[{index}].station_m = {plan} is not the course's obstacle at {course}"
    )]
    Station {
        index: usize,
        plan: String,
        course: String,
    },
    /// A prefix course could not be built.
    #[error("course: {0}")]
    Course(#[from] CourseError),
    /// Its reference path cannot be built.
    #[error("the participant's reference path: {0}")]
    Path(#[from] PathError),
    /// Its pursuit cannot be built.
    #[error("the participant's pursuit: {0}")]
    Pursuit(#[from] PursuitError),
}

/// What a run gives the participant: the course, the plan (its sides and grips) and the
/// configuration it steers with.
#[derive(Debug, Clone, Copy)]
pub struct RunSetup<'a> {
    /// The course.
    pub course: &'a Course,
    /// The run plan: per obstacle the side and grip asked of the driver.
    pub plan: &'a RunPlan,
    /// `[pursuit]`: the arc geometry of the drawn path (its look-ahead is replaced by the
    /// participant's).
    pub pursuit: &'a PursuitSection,
    /// `[vehicle]`: wheelbase and steering ratio.
    pub vehicle: &'a Vehicle,
}

/// Options of a participant's run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParticipantOptions {
    /// The smallest step `step` will be called with, s: sizes the delay line (⌈τ_d /
    /// min_step_s⌉ + 2 samples). Smaller steps still work; the delay then saturates at the
    /// oldest sample kept.
    pub min_step_s: f64,
    /// The grip asked before the first obstacle is visible (not in seed: the seed's signs
    /// come with the obstacles).
    pub initial_grip: GripRequest,
}

impl Default for ParticipantOptions {
    /// 1 ms (the rig's lock-step period) and a low grip.
    fn default() -> Self {
        Self {
            min_step_s: 1e-3,
            initial_grip: GripRequest::Low,
        }
    }
}

/// A delay line of (time, value) samples in a ring buffer allocated once.
#[derive(Debug, Clone, PartialEq)]
struct DelayLine {
    buf: Vec<(f64, f64)>,
    /// Index of the oldest sample.
    head: usize,
    len: usize,
}

impl DelayLine {
    fn new(capacity: usize) -> Self {
        Self {
            buf: vec![(0.0, 0.0); capacity.max(2)],
            head: 0,
            len: 0,
        }
    }

    fn get(&self, i: usize) -> (f64, f64) {
        self.buf[(self.head + i) % self.buf.len()]
    }

    /// Appends a sample; a time not after the newest one replaces the line's content
    /// (same time: the newest value; earlier: time went back, the history is dropped).
    fn push(&mut self, t: f64, v: f64) {
        if self.len > 0 {
            let newest = self.get(self.len - 1);
            if t <= newest.0 {
                if t == newest.0 {
                    let i = (self.head + self.len - 1) % self.buf.len();
                    self.buf[i] = (t, v);
                    return;
                }
                self.len = 0;
                self.head = 0;
            }
        }
        if self.len == self.buf.len() {
            self.head = (self.head + 1) % self.buf.len();
            self.len -= 1;
        }
        let i = (self.head + self.len) % self.buf.len();
        self.buf[i] = (t, v);
        self.len += 1;
    }

    /// The value at time `t`: linear between the samples around it, the newest for a time
    /// at or after it, the oldest for one before it (0 when empty).
    fn at(&self, t: f64) -> f64 {
        if self.len == 0 {
            return 0.0;
        }
        let newest = self.get(self.len - 1);
        if t >= newest.0 || t.is_nan() {
            return newest.1;
        }
        let oldest = self.get(0);
        if t <= oldest.0 {
            return oldest.1;
        }
        // Binary search for the last sample at or before t (the first one is).
        let (mut lo, mut hi) = (0usize, self.len - 1);
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if self.get(mid).0 <= t {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let (t0, v0) = self.get(lo);
        let (t1, v1) = self.get(hi);
        if t == t0 || t1 <= t0 {
            return v0;
        }
        v0 + (v1 - v0) * ((t - t0) / (t1 - t0))
    }
}

/// An Ornstein-Uhlenbeck process with stationary sd `sd` and correlation time `tau`,
/// stepped exactly: x' = φ x + sd √(1 − φ²) N(0, 1), φ = e^{−dt/τ}; it starts at a
/// stationary draw. `sd` = 0: always 0, no draws.
#[derive(Debug, Clone, PartialEq)]
struct Ou {
    sd: f64,
    tau: f64,
    x: f64,
    started: bool,
    rng: Rng,
}

impl Ou {
    fn new(sd: f64, tau: f64, rng: Rng) -> Self {
        Self {
            sd,
            tau,
            x: 0.0,
            started: false,
            rng,
        }
    }

    fn value(&mut self) -> f64 {
        if self.sd == 0.0 {
            return 0.0;
        }
        if !self.started {
            self.x = self.sd * self.rng.normal();
            self.started = true;
        }
        self.x
    }

    fn advance(&mut self, dt: f64) {
        if self.sd == 0.0 || !self.started {
            return;
        }
        let phi = (-dt / self.tau).exp();
        let gain = (-(-2.0 * dt / self.tau).exp_m1()).max(0.0).sqrt();
        self.x = phi * self.x + self.sd * gain * self.rng.normal();
    }
}

/// First-order step toward `target` with time constant `tau` over `dt` (exact; τ = 0 jumps).
fn relax(x: f64, target: f64, tau: f64, dt: f64) -> f64 {
    if tau <= 0.0 {
        return target;
    }
    target + (x - target) * (-dt / tau).exp()
}

/// Why a study run's simulated participant cannot be set up ([`Participant::for_scenario`]).
#[derive(Debug, thiserror::Error)]
pub enum StudyParticipantError {
    /// The scenario's `[study]` has no `simulated` participant (emulated hardware needs one).
    #[error(
        "scenario {0}: a study run on emulated hardware needs study.simulated = {{ population = \"seed-ch3\", index = 0, seed = 1 }} (who drives)"
    )]
    NotSimulated(String),
    /// The population could not be had.
    #[error("study.simulated.population: {0}")]
    Population(#[from] PopulationError),
    /// The drawn participant is not the one `study.participant` names.
    #[error(
        "study.participant = {named:?}, but study.simulated (population {population}, index {index}) is {drawn:?}"
    )]
    WrongId {
        /// `study.participant`.
        named: String,
        /// The drawn participant's id.
        drawn: String,
        /// The population.
        population: String,
        /// The index.
        index: usize,
    },
    /// The course or plan could not be had.
    #[error(transparent)]
    Study(#[from] rig_world::StudyError),
    /// The participant could not be built for the run.
    #[error(transparent)]
    Participant(#[from] ParticipantError),
}

/// A simulated participant driving one run (see the module docs).
#[derive(Debug, Clone)]
pub struct Participant {
    params: ParticipantParams,
    /// `paths[k]`: the drawn path with the first k obstacles' arcs.
    paths: Vec<ReferencePath>,
    stations: Vec<f64>,
    grips: Vec<GripRequest>,
    sides: Vec<Side>,
    visibility_m: f64,
    pursuit: PurePursuit,
    delay: DelayLine,
    steer_noise: Ou,
    grip_noise: Ou,
    /// θ of the lag (valid once `started`).
    theta: f64,
    /// The previous output θ_H and its time (for τ_n = 0's rate).
    prev_out: Option<(f64, f64)>,
    /// The previous pursuit command (held for a non-finite view).
    last_command: f64,
    started: bool,
    visible: usize,
    request: GripRequest,
    pending: Option<(GripRequest, f64)>,
    activation: f64,
}

fn activation_of(g: GripRequest) -> f64 {
    match g {
        GripRequest::High => 1.0,
        GripRequest::Low => 0.0,
    }
}

impl Participant {
    /// A participant for one run: checks its parameters and the plan against the course,
    /// builds its pursuit (its own look-ahead, `[vehicle]`'s wheelbase and steering ratio)
    /// and one reference path per prefix of visible obstacles (its sides, `[pursuit]`'s
    /// arcs), sizes its delay line. Z_H starts at the initial grip's level, settled.
    pub fn new(
        params: &ParticipantParams,
        run: &RunSetup<'_>,
        opts: ParticipantOptions,
    ) -> Result<Self, ParticipantError> {
        params.check()?;
        if !(opts.min_step_s.is_finite() && opts.min_step_s >= 1e-6 && opts.min_step_s <= 1.0) {
            return Err(ParticipantError::Options(FieldIssue::new(
                "min_step_s".into(),
                opts.min_step_s,
                "in [1e-6, 1] s".into(),
            )));
        }
        let course = run.course;
        let obstacles = course.obstacles();
        if run.plan.obstacles.len() != obstacles.len() || run.plan.course_seed != course.seed() {
            return Err(ParticipantError::Plan {
                plan: run.plan.obstacles.len(),
                course: obstacles.len(),
                plan_seed: run.plan.course_seed,
                course_seed: course.seed(),
            });
        }
        for (i, (p, o)) in run.plan.obstacles.iter().zip(obstacles).enumerate() {
            if p.station_m.get().to_bits() != o.station_m.to_bits() {
                return Err(ParticipantError::Station {
                    index: i,
                    plan: fmt_num(p.station_m.get()),
                    course: fmt_num(o.station_m),
                });
            }
        }
        let sides = run.plan.human_sides();
        let grips: Vec<GripRequest> = run.plan.obstacles.iter().map(|o| o.grip).collect();
        let mut paths = Vec::with_capacity(obstacles.len() + 1);
        paths.push(ReferencePath::centreline(course));
        for k in 1..=obstacles.len() {
            let prefix = course.with_first_obstacles(k);
            paths.push(ReferencePath::around_obstacles(
                &prefix,
                &sides[..k],
                run.pursuit,
            )?);
        }
        let mut own = run.pursuit.clone();
        own.look_ahead_m = params.look_ahead_m;
        let pursuit = PurePursuit::from_config(&own, run.vehicle)?;
        let capacity = (params.reaction_delay_s / opts.min_step_s).ceil() as usize + 2;
        let steer_rng = Rng::stream(params.noise_seed, 1);
        let grip_rng = Rng::stream(params.noise_seed, 2);
        Ok(Self {
            params: params.clone(),
            paths,
            stations: obstacles.iter().map(|o| o.station_m).collect(),
            grips,
            sides,
            visibility_m: course.spec().visibility_m,
            pursuit,
            delay: DelayLine::new(capacity),
            steer_noise: Ou::new(
                params.steering_noise_rad,
                params.steering_noise_time_constant_s,
                steer_rng,
            ),
            grip_noise: Ou::new(
                params.grip_noise_n,
                params.grip_noise_time_constant_s,
                grip_rng,
            ),
            theta: 0.0,
            prev_out: None,
            last_command: 0.0,
            started: false,
            visible: 0,
            request: opts.initial_grip,
            pending: None,
            activation: activation_of(opts.initial_grip),
        })
    }

    /// The simulated participant of `scenario`'s `[study]` (`None` for a chapter-2 scenario):
    /// participant `index` of the population (shipped name, else a file relative to the
    /// scenario's directory) drawn with its seed, on the study's course and plan, stepped
    /// every `nodes.fast_cycle_s`.
    pub fn for_scenario(
        cfg: &rig_config::RigConfig,
        scenario: &rig_config::Scenario,
    ) -> Result<Option<Self>, StudyParticipantError> {
        let Some(study) = &scenario.study else {
            return Ok(None);
        };
        let sim = study
            .simulated
            .as_ref()
            .ok_or_else(|| StudyParticipantError::NotSimulated(scenario.name.clone()))?;
        let population = if rig_config::populations::names().contains(&sim.population.as_str()) {
            Population::shipped(&sim.population)?
        } else {
            Population::load(&rig_config::StudyPart::resolve(
                scenario.base_dir.as_deref(),
                &sim.population,
            ))?
        };
        let params = population.draw_one(sim.seed, sim.index);
        if params.id != study.participant {
            return Err(StudyParticipantError::WrongId {
                named: study.participant.clone(),
                drawn: params.id,
                population: sim.population.clone(),
                index: sim.index,
            });
        }
        let files = rig_world::StudyFiles::load(cfg, scenario)?;
        let run = RunSetup {
            course: &files.course,
            plan: &files.plan,
            pursuit: &cfg.pursuit,
            vehicle: &cfg.vehicle,
        };
        let opts = ParticipantOptions {
            min_step_s: cfg.nodes.fast_cycle_s,
            ..ParticipantOptions::default()
        };
        Ok(Some(Self::new(&params, &run, opts)?))
    }

    /// The participant's parameters.
    pub fn params(&self) -> &ParticipantParams {
        &self.params
    }

    /// Its sides (the plan's `human_side`), in station order.
    pub fn sides(&self) -> &[Side] {
        &self.sides
    }

    /// Its reference path once every obstacle is visible.
    pub fn full_path(&self) -> &ReferencePath {
        // paths always holds the centreline at least.
        &self.paths[self.paths.len() - 1]
    }

    /// Its pursuit law (its own look-ahead).
    pub fn pursuit(&self) -> &PurePursuit {
        &self.pursuit
    }

    /// What the participant does at `t_s`, having seen `view`; then advances its lag, noise
    /// and grip by `dt_s` (a non-finite or non-positive `dt_s` advances nothing). Consecutive
    /// calls should have ascending `t_s`; no allocation.
    pub fn step(&mut self, t_s: f64, dt_s: f64, view: &WorldView) -> ParticipantSample {
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        // What is visible: a prefix of the obstacles, growing (once seen, always seen).
        while self.visible < self.stations.len()
            && view.station_m.is_finite()
            && is_visible(
                self.stations[self.visible],
                view.station_m,
                self.visibility_m,
            )
        {
            let g = self.grips[self.visible];
            // A view without a finite time takes effect at the step's own time.
            let seen = if view.t_s.is_finite() { view.t_s } else { t_s };
            self.pending = Some((g, seen + self.params.reaction_delay_s));
            self.visible += 1;
        }
        if let Some((g, at)) = self.pending
            && t_s >= at
        {
            self.request = g;
            self.pending = None;
        }
        // The pursuit command from this view, through the delay line.
        let pose_ok = view.rear_axle.x.is_finite()
            && view.rear_axle.y.is_finite()
            && view.rear_axle.heading.is_finite();
        let hint = if view.station_m.is_finite() {
            view.station_m
        } else {
            0.0
        };
        let mut command = self.last_command;
        if pose_ok {
            let path = &self.paths[self.visible.min(self.paths.len() - 1)];
            let c = self
                .pursuit
                .steer(path, view.rear_axle, hint, PROJECTION_WINDOW_M)
                .column_angle_rad;
            if c.is_finite() {
                command = c;
            }
        }
        self.last_command = command;
        if view.t_s.is_finite() {
            self.delay.push(view.t_s, command);
        }
        let delayed = if self.params.reaction_delay_s == 0.0 {
            command
        } else {
            self.delay.at(t_s - self.params.reaction_delay_s)
        };
        let input = delayed + self.steer_noise.value();
        // The neuromuscular lag.
        let tau_n = self.params.neuromuscular_lag_s;
        let (theta, rate) = if tau_n == 0.0 {
            let rate = match self.prev_out {
                Some((tp, xp)) if t_s > tp => (input - xp) / (t_s - tp),
                _ => 0.0,
            };
            (input, rate)
        } else {
            if !self.started {
                self.theta = input;
            }
            (self.theta, (input - self.theta) / tau_n)
        };
        self.started = true;
        self.prev_out = Some((t_s, theta));
        // Grip and impedance.
        let target = activation_of(self.request);
        let tau_z = self.params.impedance_transition_s;
        if tau_z == 0.0 {
            self.activation = target;
        }
        let a = self.activation;
        let p = &self.params;
        let lerp = |lo: f64, hi: f64| lo + a * (hi - lo);
        let impedance = Impedance {
            damping_nms_per_rad: lerp(
                p.low_grip_damping_nms_per_rad,
                p.high_grip_damping_nms_per_rad,
            ),
            stiffness_nm_per_rad: lerp(
                p.low_grip_stiffness_nm_per_rad,
                p.high_grip_stiffness_nm_per_rad,
            ),
        };
        let force = lerp(
            p.grip_force_n(GripRequest::Low),
            p.grip_force_n(GripRequest::High),
        ) + self.grip_noise.value();
        let sample = ParticipantSample {
            intent: Intent {
                angle_rad: theta,
                rate_rad_per_s: rate,
            },
            impedance,
            grip_force_n: force.max(0.0),
            desired_rad: command,
            grip: self.request,
            grip_activation: a,
            visible: self.visible,
        };
        // Advance to t + dt with the inputs held.
        if dt > 0.0 {
            if tau_n > 0.0 {
                self.theta = relax(self.theta, input, tau_n, dt);
            }
            self.activation = relax(self.activation, target, tau_z, dt);
            self.steer_noise.advance(dt);
            self.grip_noise.advance(dt);
        }
        sample
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_delay_line_interpolates_and_saturates() {
        let mut d = DelayLine::new(4);
        assert_eq!(d.at(1.0), 0.0);
        for k in 0..6 {
            d.push(k as f64, 10.0 * k as f64);
        }
        // Keeps the last four: t = 2..5.
        assert_eq!(d.at(5.0), 50.0);
        assert_eq!(d.at(9.0), 50.0);
        assert_eq!(d.at(3.0), 30.0);
        assert!((d.at(3.25) - 32.5).abs() < 1e-12);
        assert_eq!(d.at(0.0), 20.0);
        d.push(5.0, 7.0);
        assert_eq!(d.at(5.0), 7.0);
        d.push(1.0, 1.0);
        assert_eq!(d.at(5.0), 1.0);
        assert_eq!(d.at(0.0), 1.0);
    }

    #[test]
    fn the_ou_process_has_its_stationary_sd() {
        let mut ou = Ou::new(0.5, 0.2, Rng::new(3));
        let (mut s, mut s2) = (0.0, 0.0);
        let n = 200_000;
        for _ in 0..n {
            let x = ou.value();
            s += x;
            s2 += x * x;
            ou.advance(0.01);
        }
        let m = s / n as f64;
        let sd = (s2 / n as f64 - m * m).sqrt();
        assert!(m.abs() < 0.02, "{m}");
        assert!((sd / 0.5 - 1.0).abs() < 0.05, "{sd}");
    }

    #[test]
    fn participant_seeds_are_splitmix64_outputs() {
        let mut sm = SplitMix64::new(99);
        for i in 0..5 {
            assert_eq!(Population::participant_seed(99, i), sm.next_u64());
        }
    }
}
