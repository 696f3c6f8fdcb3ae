//! The protocol of seed Table 3.2 (§3.2.4) as a run plan: per obstacle of one run, the side
//! the automation takes, the side and the grip asked of the driver, and whether the two
//! intents agree.
//!
//! # Reading Table 3.2
//!
//! "Direction" is the side shown to the driver (§3.2.4: "a sign asking the driver to take to
//! the right or left side"); "Same intents" means the automation's path takes the same side,
//! "Reverse intents" the other one. The table's cells (`[protocol].cells` in the presets):
//!
//! | intent | grip | driver's side | count | automation's side |
//! |---|---|---|---|---|
//! | same | high | right | 1 | right |
//! | same | high | left | 1 | left |
//! | same | low | right | 1 | right |
//! | same | low | left | 1 | left |
//! | reverse | high | right | 1 | left |
//! | reverse | high | left | 2 | right |
//! | reverse | low | right | 2 | left |
//! | reverse | low | left | 1 | right |
//!
//! Totals: 4 same and 6 reverse (§3.2.4: "reverse directions for six obstacles, and the other
//! four the same"), 5 high and 5 low grip ("high impedance for 5 ... low for the other
//! five"), the driver asked 5 × right and 5 × left, and the automation left at 1+1+2+1 = 5
//! and right at 1+1+2+1 = 5 ("from the left side for 5 of these obstacles and the right
//! side for the other 5"). The table and the text agree.
//!
//! # The plan
//!
//! The cells are expanded in their listed order into one entry per obstacle, shuffled with
//! SplitMix64 from the run's seed (Fisher-Yates, [`crate::rng`]), and assigned to the
//! course's obstacles in station order.

use crate::course::Course;
use crate::file::{check_version, parse_seed};
use crate::rng::SplitMix64;
use rig_config::{GripRequest, ProtocolCell, ProtocolSection, Side};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The run-plan file's format version this crate reads and writes.
pub const PLAN_FORMAT_VERSION: u32 = 1;

/// What one obstacle of a run asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannedObstacle {
    /// Index of the obstacle in the course (0 = the first along the road).
    pub index: u32,
    /// Station of the obstacle, as the course has it (bits, for the file's round trip).
    #[serde(with = "f64_field")]
    pub station_m: F64Bits,
    /// The side the automation's path takes.
    pub automation_side: Side,
    /// The side asked of the driver (Table 3.2's "Direction").
    pub human_side: Side,
    /// The grip asked of the driver.
    pub grip: GripRequest,
    /// Same intent (the two sides agree).
    pub cooperative: bool,
}

/// An `f64` compared and hashed by its bits (a station in a plan).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct F64Bits(pub u64);

impl F64Bits {
    /// From a value.
    pub fn new(v: f64) -> Self {
        Self(v.to_bits())
    }

    /// The value.
    pub fn get(self) -> f64 {
        f64::from_bits(self.0)
    }
}

mod f64_field {
    use super::F64Bits;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &F64Bits, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(v.get())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<F64Bits, D::Error> {
        f64::deserialize(d).map(F64Bits::new)
    }
}

/// One run's plan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunPlan {
    /// The seed of the course the plan is for.
    pub course_seed: u64,
    /// The seed of the run's order.
    pub run_seed: u64,
    /// One entry per obstacle, in station order.
    pub obstacles: Vec<PlannedObstacle>,
}

/// Why a run cannot be planned, or a plan does not fit a course and a protocol.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlanError {
    /// The protocol's cells do not give one entry per obstacle.
    #[error(
        "protocol.cells add up to {entries} obstacles, the course has {obstacles} (one protocol entry per obstacle)"
    )]
    CountMismatch { entries: u64, obstacles: usize },
    /// The plan was made for another course.
    #[error("the plan is for course seed {plan}, the course has seed {course}")]
    OtherCourse { plan: u64, course: u64 },
    /// An entry's station is not the course's obstacle's.
    #[error(
        "obstacles[{index}].station_m = {plan} is not the course's obstacle {index} at {course}"
    )]
    Station {
        index: usize,
        plan: String,
        course: String,
    },
    /// The entries do not have the protocol's counts.
    #[error("the plan has {found} obstacle(s) of kind {kind}, the protocol asks for {expected}")]
    Counts {
        kind: String,
        found: u64,
        expected: u64,
    },
}

/// Why a plan file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum PlanFileError {
    /// The file could not be read or written.
    #[error("run plan {file}: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    /// Not TOML, a mistyped value, a missing or unknown field (toml's message names it).
    #[error("run plan {file}: {message}")]
    Parse { file: String, message: String },
    /// Another format version.
    #[error(
        "run plan {file}: format_version = {found}: this build reads format_version = {supported}"
    )]
    Version {
        file: String,
        found: String,
        supported: u32,
    },
    /// A field's value is not a plan's.
    #[error("run plan {file}: {field} = {value}: {allowed}")]
    Invalid {
        file: String,
        field: String,
        value: String,
        allowed: String,
    },
    /// The plan could not be written as TOML.
    #[error("run plan {file}: cannot serialise: {message}")]
    Serialize { file: String, message: String },
}

impl PlanFileError {
    /// The field the error names, if any.
    pub fn field(&self) -> Option<&str> {
        match self {
            PlanFileError::Invalid { field, .. } => Some(field),
            PlanFileError::Version { .. } => Some("format_version"),
            _ => None,
        }
    }
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanFile {
    format_version: u32,
    course_seed: String,
    run_seed: String,
    obstacles: Vec<PlannedObstacle>,
}

fn kind(c: &ProtocolCell) -> String {
    format!(
        "{} / {:?} grip / driver {:?}",
        if c.cooperative { "same" } else { "reverse" },
        c.grip,
        c.human_side
    )
    .to_lowercase()
}

impl RunPlan {
    /// The plan of one run: the protocol's entries shuffled with `run_seed` onto `course`'s
    /// obstacles.
    pub fn new(
        course: &Course,
        protocol: &ProtocolSection,
        run_seed: u64,
    ) -> Result<Self, PlanError> {
        let entries = protocol.total();
        // Equal to the course's obstacle count, so the shuffle below allocates no more than
        // the course has obstacles (an unvalidated protocol's huge counts cannot pass).
        if entries != course.obstacles().len() as u64 {
            return Err(PlanError::CountMismatch {
                entries,
                obstacles: course.obstacles().len(),
            });
        }
        let mut cells: Vec<&ProtocolCell> = protocol
            .cells
            .iter()
            .flat_map(|c| std::iter::repeat_n(c, c.count as usize))
            .collect();
        SplitMix64::new(run_seed).shuffle(&mut cells);
        let obstacles = course
            .obstacles()
            .iter()
            .zip(cells)
            .enumerate()
            .map(|(i, (o, c))| PlannedObstacle {
                index: i as u32,
                station_m: F64Bits::new(o.station_m),
                automation_side: c.automation_side(),
                human_side: c.human_side,
                grip: c.grip,
                cooperative: c.cooperative,
            })
            .collect();
        Ok(Self {
            course_seed: course.seed(),
            run_seed,
            obstacles,
        })
    }

    /// The automation's side at each obstacle, in station order.
    pub fn automation_sides(&self) -> Vec<Side> {
        self.obstacles.iter().map(|o| o.automation_side).collect()
    }

    /// The driver's requested side at each obstacle, in station order.
    pub fn human_sides(&self) -> Vec<Side> {
        self.obstacles.iter().map(|o| o.human_side).collect()
    }

    /// Checks that the plan is for `course` (seed and stations, bit for bit) and has the
    /// counts of `protocol`'s cells.
    pub fn check_against(
        &self,
        course: &Course,
        protocol: &ProtocolSection,
    ) -> Result<(), PlanError> {
        if self.course_seed != course.seed() {
            return Err(PlanError::OtherCourse {
                plan: self.course_seed,
                course: course.seed(),
            });
        }
        if self.obstacles.len() != course.obstacles().len() {
            return Err(PlanError::CountMismatch {
                entries: self.obstacles.len() as u64,
                obstacles: course.obstacles().len(),
            });
        }
        for (i, (p, o)) in self.obstacles.iter().zip(course.obstacles()).enumerate() {
            if p.station_m != F64Bits::new(o.station_m) {
                return Err(PlanError::Station {
                    index: i,
                    plan: rig_config::fmt_num(p.station_m.get()),
                    course: rig_config::fmt_num(o.station_m),
                });
            }
        }
        for c in &protocol.cells {
            let found = self
                .obstacles
                .iter()
                .filter(|o| {
                    o.cooperative == c.cooperative
                        && o.grip == c.grip
                        && o.human_side == c.human_side
                })
                .count() as u64;
            if found != c.count {
                return Err(PlanError::Counts {
                    kind: kind(c),
                    found,
                    expected: c.count,
                });
            }
        }
        Ok(())
    }

    /// The plan as the text of a run-plan file.
    pub fn to_toml_string(&self) -> Result<String, PlanFileError> {
        self.to_toml_named("(memory)")
    }

    fn to_toml_named(&self, file: &str) -> Result<String, PlanFileError> {
        let f = PlanFile {
            format_version: PLAN_FORMAT_VERSION,
            course_seed: self.course_seed.to_string(),
            run_seed: self.run_seed.to_string(),
            obstacles: self.obstacles.clone(),
        };
        let body = toml::to_string(&f).map_err(|e| PlanFileError::Serialize {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        Ok(format!(
            "# A run plan of the chapter-3 protocol (seed Table 3.2; rig-world, docs/world.md).\n\
             # human_side: the side asked of the driver; cooperative: the automation takes it too.\n{body}"
        ))
    }

    /// Parses a run-plan file's text; `origin` names it in errors. Checks the version, the
    /// seeds, each entry's index (its position), station (finite, ≥ 0, ascending) and that
    /// `cooperative` says whether the two sides agree.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, PlanFileError> {
        let table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| PlanFileError::Parse {
                    file: origin.to_string(),
                    message: e.to_string(),
                })?;
        check_version(&table, origin, PLAN_FORMAT_VERSION).map_err(|(file, found)| {
            PlanFileError::Version {
                file,
                found,
                supported: PLAN_FORMAT_VERSION,
            }
        })?;
        let f = PlanFile::deserialize(table).map_err(|e| PlanFileError::Parse {
            file: origin.to_string(),
            message: e.to_string(),
        })?;
        let invalid = |field: String, value: String, allowed: &str| PlanFileError::Invalid {
            file: origin.to_string(),
            field,
            value,
            allowed: allowed.to_string(),
        };
        let seed = |field: &str, text: &str| {
            parse_seed(text).ok_or_else(|| {
                invalid(
                    field.to_string(),
                    format!("{text:?}"),
                    "a decimal u64 in a string, e.g. \"1\"",
                )
            })
        };
        let course_seed = seed("course_seed", &f.course_seed)?;
        let run_seed = seed("run_seed", &f.run_seed)?;
        let mut prev = f64::NEG_INFINITY;
        for (i, o) in f.obstacles.iter().enumerate() {
            if o.index as usize != i {
                return Err(invalid(
                    format!("obstacles[{i}].index"),
                    o.index.to_string(),
                    &format!("{i}: the entry's position (entries in station order)"),
                ));
            }
            let s = o.station_m.get();
            if !(s.is_finite() && s >= 0.0 && s > prev) {
                return Err(invalid(
                    format!("obstacles[{i}].station_m"),
                    rig_config::fmt_num(s),
                    "finite, ≥ 0 and above the previous entry's (ascending)",
                ));
            }
            prev = s;
            if o.cooperative != (o.automation_side == o.human_side) {
                return Err(invalid(
                    format!("obstacles[{i}].cooperative"),
                    o.cooperative.to_string(),
                    "true exactly when automation_side = human_side (same intent)",
                ));
            }
        }
        Ok(Self {
            course_seed,
            run_seed,
            obstacles: f.obstacles,
        })
    }

    /// Reads a run-plan file.
    pub fn load(path: &Path) -> Result<Self, PlanFileError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| PlanFileError::Io {
            file: origin.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Writes the run-plan file.
    pub fn save(&self, path: &Path) -> Result<(), PlanFileError> {
        let origin = path.display().to_string();
        let text = self.to_toml_named(&origin)?;
        std::fs::write(path, text).map_err(|source| PlanFileError::Io {
            file: origin,
            source,
        })
    }
}
