//! The course file: a course saved as TOML so that a study can fix its courses.
//!
//! ```toml
//! format_version = 1
//! seed = "1"                 # a string: TOML integers stop at 2^63 − 1, seeds are u64
//! length_m = 850.0           # the sum of the segments' lengths (checked)
//! road_width_m = 8.0
//! shoulder_width_m = 6.0
//! obstacle_diameter_m = 2.0
//! obstacle_height_m = 0.5
//! visibility_m = 40.0
//! self_clearance_m = 5.0
//! [[segments]]
//! length_m = 31.2
//! curvature_per_m = 0.0      # 0: a straight; > 0 a left turn of radius 1/κ; < 0 a right turn
//! [[obstacles]]
//! station_m = 64.8
//! ```
//!
//! Numbers are written in Rust's shortest round-trip form, so save → load gives the same
//! `f64` bits. A load checks the version first, then every field (the same checks as
//! [`Course::new`]: lengths, curvatures, stations, the band's self-intersection); every
//! error names the file and the field.

use crate::course::{Course, CourseError, CourseSpec, Obstacle, Segment};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The course file's format version this crate reads and writes.
pub const COURSE_FORMAT_VERSION: u32 = 1;

/// Tolerance of the file's `length_m` against the sum of its segments.
pub const LENGTH_TOLERANCE_M: f64 = 1e-6;

/// Why a course file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CourseFileError {
    /// The file could not be read or written.
    #[error("course file {file}: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    /// Not TOML, a mistyped value, a missing or unknown field (toml's message names it).
    #[error("course file {file}: {message}")]
    Parse { file: String, message: String },
    /// Another format version.
    #[error(
        "course file {file}: format_version = {found}: this build reads format_version = {supported}"
    )]
    Version {
        file: String,
        found: String,
        supported: u32,
    },
    /// A field's value is not a course's.
    #[error("course file {file}: {field} = {value}: {allowed}")]
    Invalid {
        file: String,
        field: String,
        value: String,
        allowed: String,
    },
    /// The segments make a road that overlaps itself.
    #[error("course file {file}: segments: {source}")]
    Geometry {
        file: String,
        #[source]
        source: CourseError,
    },
    /// The course could not be written as TOML.
    #[error("course file {file}: cannot serialise: {message}")]
    Serialize { file: String, message: String },
}

impl CourseFileError {
    /// The field the error names (`segments[2].length_m`), if it names one.
    pub fn field(&self) -> Option<&str> {
        match self {
            CourseFileError::Invalid { field, .. } => Some(field),
            CourseFileError::Version { .. } => Some("format_version"),
            CourseFileError::Geometry { .. } => Some("segments"),
            _ => None,
        }
    }
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentEntry {
    length_m: f64,
    curvature_per_m: f64,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObstacleEntry {
    station_m: f64,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CourseFile {
    format_version: u32,
    seed: String,
    length_m: f64,
    road_width_m: f64,
    shoulder_width_m: f64,
    obstacle_diameter_m: f64,
    obstacle_height_m: f64,
    visibility_m: f64,
    self_clearance_m: f64,
    segments: Vec<SegmentEntry>,
    obstacles: Vec<ObstacleEntry>,
}

/// Reads the `format_version` of a parsed file first, so that another version is reported
/// as such and not as unknown fields.
pub(crate) fn check_version(
    table: &toml::Table,
    file: &str,
    supported: u32,
) -> Result<(), (String, String)> {
    match table.get("format_version") {
        Some(toml::Value::Integer(v)) if *v == i64::from(supported) => Ok(()),
        Some(other) => Err((file.to_string(), other.to_string())),
        None => Err((file.to_string(), "(missing)".to_string())),
    }
}

/// Parses a u64 written as a decimal string (the files' `seed` fields).
pub(crate) fn parse_seed(text: &str) -> Option<u64> {
    if text.is_empty() || !text.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    text.parse().ok()
}

impl Course {
    /// The course as the text of a course file.
    pub fn to_toml_string(&self) -> Result<String, CourseFileError> {
        self.to_toml_named("(memory)")
    }

    fn to_toml_named(&self, file: &str) -> Result<String, CourseFileError> {
        let s = self.spec();
        let f = CourseFile {
            format_version: COURSE_FORMAT_VERSION,
            seed: s.seed.to_string(),
            length_m: self.length_m(),
            road_width_m: s.road_width_m,
            shoulder_width_m: s.shoulder_width_m,
            obstacle_diameter_m: s.obstacle_diameter_m,
            obstacle_height_m: s.obstacle_height_m,
            visibility_m: s.visibility_m,
            self_clearance_m: s.self_clearance_m,
            segments: s
                .segments
                .iter()
                .map(|g| SegmentEntry {
                    length_m: g.length_m,
                    curvature_per_m: g.curvature_per_m,
                })
                .collect(),
            obstacles: s
                .obstacles
                .iter()
                .map(|o| ObstacleEntry {
                    station_m: o.station_m,
                })
                .collect(),
        };
        let body = toml::to_string(&f).map_err(|e| CourseFileError::Serialize {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        Ok(format!(
            "# A course of the chapter-3 driving simulator (rig-world, docs/world.md).\n\
             # segments: straights (curvature_per_m = 0) and turns (> 0 left, < 0 right), from the\n\
             # start at the origin heading +x; obstacles: stations along the centreline.\n{body}"
        ))
    }

    /// Parses a course file's text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Course, CourseFileError> {
        let table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| CourseFileError::Parse {
                    file: origin.to_string(),
                    message: e.to_string(),
                })?;
        check_version(&table, origin, COURSE_FORMAT_VERSION).map_err(|(file, found)| {
            CourseFileError::Version {
                file,
                found,
                supported: COURSE_FORMAT_VERSION,
            }
        })?;
        let f = CourseFile::deserialize(table).map_err(|e| CourseFileError::Parse {
            file: origin.to_string(),
            message: e.to_string(),
        })?;
        let invalid = |field: &str, value: String, allowed: &str| CourseFileError::Invalid {
            file: origin.to_string(),
            field: field.to_string(),
            value,
            allowed: allowed.to_string(),
        };
        let seed = parse_seed(&f.seed).ok_or_else(|| {
            invalid(
                "seed",
                format!("{:?}", f.seed),
                "a decimal u64 in a string, e.g. \"1\"",
            )
        })?;
        let spec = CourseSpec {
            seed,
            road_width_m: f.road_width_m,
            shoulder_width_m: f.shoulder_width_m,
            obstacle_diameter_m: f.obstacle_diameter_m,
            obstacle_height_m: f.obstacle_height_m,
            visibility_m: f.visibility_m,
            self_clearance_m: f.self_clearance_m,
            segments: f
                .segments
                .iter()
                .map(|g| Segment {
                    length_m: g.length_m,
                    curvature_per_m: g.curvature_per_m,
                })
                .collect(),
            obstacles: f
                .obstacles
                .iter()
                .map(|o| Obstacle {
                    station_m: o.station_m,
                })
                .collect(),
        };
        let course = Course::new(spec).map_err(|e| match e {
            CourseError::Invalid {
                field,
                value,
                allowed,
            } => CourseFileError::Invalid {
                file: origin.to_string(),
                field,
                value,
                allowed,
            },
            other => CourseFileError::Geometry {
                file: origin.to_string(),
                source: other,
            },
        })?;
        if !(f.length_m.is_finite() && (f.length_m - course.length_m()).abs() <= LENGTH_TOLERANCE_M)
        {
            return Err(invalid(
                "length_m",
                rig_config::fmt_num(f.length_m),
                &format!(
                    "the sum of the segments' length_m = {} (within {} m)",
                    rig_config::fmt_num(course.length_m()),
                    rig_config::fmt_num(LENGTH_TOLERANCE_M)
                ),
            ));
        }
        Ok(course)
    }

    /// Reads a course file.
    pub fn load(path: &Path) -> Result<Course, CourseFileError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| CourseFileError::Io {
            file: origin.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Writes the course file.
    pub fn save(&self, path: &Path) -> Result<(), CourseFileError> {
        let origin = path.display().to_string();
        let text = self.to_toml_named(&origin)?;
        std::fs::write(path, text).map_err(|source| CourseFileError::Io {
            file: origin,
            source,
        })
    }
}
