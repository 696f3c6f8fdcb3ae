//! A participant's grip calibration (seed §3.2.3, Eq. 3.3; issue #15 item 4): the relaxed
//! grip G_f,min and the maximal grip G_f,max that normalise the measured grip force,
//! G_f,n = (G_f − G_f,min) / (G_f,max − G_f,min), stored with the participant's id.
//!
//! One file per participant ([`GripCalibration`]) in one directory ([`CalibrationStore`]),
//! named `<id>.toml`:
//!
//! ```toml
//! format_version = 1
//! participant = "p07"
//! relaxed_grip_n = 4.5
//! max_grip_n = 62.0
//! method = "entered"
//! source = "trial tests of 2024-05-02"
//! ```
//!
//! An adaptive run needs its participant's calibration: [`CalibrationStore::load`] finds it
//! by id, checks that the file is the one of that participant, and
//! [`GripCalibration::apply_to`] sets `[grip]`'s `calibration_min_n` / `calibration_max_n`
//! from it. `rig participant calibrate` writes one, `rig participant show` prints it
//! (docs/participants.md).

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{Checker, Validate, fmt_num};
use crate::{ConfigError, GRIP_FORCE_MAX_N, Grip, Issue};

/// The format version of a calibration file that this build reads and writes.
pub const CALIBRATION_FORMAT_VERSION: u32 = 1;

/// Longest participant id (it is also a file name).
pub const MAX_PARTICIPANT_ID_LEN: usize = 32;

/// What a participant id is, in words (for error messages).
pub const PARTICIPANT_ID_RULE: &str =
    "1 to 32 characters, each a letter A-Z or a-z, a digit, '_' or '-'";

const CALIBRATION_SOURCE: &str = "a grip force the rig measures, as [grip].calibration_*_n: a hand's grip on a wheel rim stays below 500 N; the TAL220 reads 98 N (Table 3.1)";

/// `true` if `id` is a participant id: [`PARTICIPANT_ID_RULE`]. Such an id is safe as a
/// file name (no `.`, no `/`).
pub fn is_participant_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= MAX_PARTICIPANT_ID_LEN
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// How a calibration was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CalibrationMethod {
    /// Measured with the rig's grip sensor (the trial tests of §3.2.3).
    Measured,
    /// Typed in by the experimenter.
    Entered,
    /// A simulated participant's parameters (`ParticipantParams::calibration_n`).
    Simulated,
}

impl CalibrationMethod {
    /// The name as written in the file.
    pub fn as_str(self) -> &'static str {
        match self {
            CalibrationMethod::Measured => "measured",
            CalibrationMethod::Entered => "entered",
            CalibrationMethod::Simulated => "simulated",
        }
    }
}

impl fmt::Display for CalibrationMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One participant's grip calibration: G_f,min and G_f,max of Eq. 3.3, in N.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripCalibration {
    /// The participant's id ([`PARTICIPANT_ID_RULE`]); the file is `<id>.toml` in a store.
    pub participant: String,
    /// G_f,min: the relaxed grip (hands resting on the rim), N.
    pub relaxed_grip_n: f64,
    /// G_f,max: the maximal grip, N.
    pub max_grip_n: f64,
    /// How the two were obtained.
    pub method: CalibrationMethod,
    /// Free text: where the numbers come from (a session, a population file and index, ...).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
}

/// The file as written: the version first, then the calibration's fields in order.
#[derive(Serialize)]
struct FileOut<'a> {
    format_version: u32,
    participant: &'a str,
    relaxed_grip_n: f64,
    max_grip_n: f64,
    method: CalibrationMethod,
    #[serde(skip_serializing_if = "Option::is_none")]
    source: Option<&'a str>,
}

/// Why a calibration cannot be read, checked, written or found. Every variant names the
/// file (or the store and the id).
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("grip calibration {file}: cannot read: {source}")]
    Read {
        file: String,
        #[source]
        source: std::io::Error,
    },
    /// The file (or its directory) could not be written.
    #[error("grip calibration {file}: cannot write: {source}")]
    Write {
        file: String,
        #[source]
        source: std::io::Error,
    },
    /// Not TOML, a mistyped value, a missing or unknown field (toml's message names it).
    #[error("grip calibration {file}: {message}")]
    Parse { file: String, message: String },
    /// Another format version, or none.
    #[error(
        "grip calibration {file}: format_version = {found}: this build reads format_version = {CALIBRATION_FORMAT_VERSION}"
    )]
    Version { file: String, found: String },
    /// Parsed, but values are out of range.
    #[error("grip calibration {file}: {} invalid value(s): {}", issues.len(), issues.iter().map(Issue::to_string).collect::<Vec<_>>().join("; "))]
    Invalid { file: String, issues: Vec<Issue> },
    /// An id that is not a participant id (it would not be a safe file name).
    #[error("participant id {id:?}: expected {PARTICIPANT_ID_RULE}")]
    BadId { id: String },
    /// The store has no calibration for this participant.
    #[error(
        "no grip calibration for participant {id} in the store {dir} (no file {file}{}); make one with `rig participant calibrate --store {dir} --id {id} --relaxed-n N --max-n N` (a simulated participant's: `--population NAME --index I --seed S`)",
        if *dir_missing { ", and the store's directory does not exist" } else { "" }
    )]
    Missing {
        id: String,
        dir: String,
        file: String,
        dir_missing: bool,
    },
    /// The file `<id>.toml` holds another participant's calibration.
    #[error(
        "grip calibration {file}: participant = {participant:?}, but the file name is the one of participant {id:?} (a calibration is stored under its own participant's id)"
    )]
    IdMismatch {
        file: String,
        id: String,
        participant: String,
    },
    /// Saving without overwriting, and the file exists.
    #[error(
        "grip calibration {file}: exists already, not overwritten (`rig participant calibrate ... --force` replaces it)"
    )]
    Exists { file: String },
}

impl CalibrationError {
    /// The invalid values, if this is a range error.
    pub fn issues(&self) -> &[Issue] {
        match self {
            CalibrationError::Invalid { issues, .. } => issues,
            _ => &[],
        }
    }
}

impl From<CalibrationError> for ConfigError {
    fn from(e: CalibrationError) -> Self {
        match e {
            CalibrationError::Read { file, source } => ConfigError::Io { file, source },
            CalibrationError::Invalid { file, issues } => ConfigError::Invalid { file, issues },
            CalibrationError::Parse { ref file, .. }
            | CalibrationError::Version { ref file, .. }
            | CalibrationError::Write { ref file, .. }
            | CalibrationError::IdMismatch { ref file, .. }
            | CalibrationError::Exists { ref file } => ConfigError::Parse {
                file: file.clone(),
                message: e.to_string(),
            },
            CalibrationError::Missing { ref dir, .. } => ConfigError::Parse {
                file: dir.clone(),
                message: e.to_string(),
            },
            CalibrationError::BadId { ref id } => ConfigError::Parse {
                file: id.clone(),
                message: e.to_string(),
            },
        }
    }
}

impl Validate for GripCalibration {
    fn validate(&self, c: &mut Checker) {
        c.rule(
            is_participant_id(&self.participant),
            "participant",
            format!("{:?}", self.participant),
            PARTICIPANT_ID_RULE,
            "the id is the file's name in the store",
        );
        c.range(
            "relaxed_grip_n",
            self.relaxed_grip_n,
            0.0,
            GRIP_FORCE_MAX_N,
            CALIBRATION_SOURCE,
        );
        c.range(
            "max_grip_n",
            self.max_grip_n,
            0.0,
            GRIP_FORCE_MAX_N,
            CALIBRATION_SOURCE,
        );
        c.require(
            self.max_grip_n > self.relaxed_grip_n,
            "max_grip_n",
            fmt_num(self.max_grip_n),
            &format!(
                "above relaxed_grip_n = {} (Eq. 3.3 divides by their difference)",
                fmt_num(self.relaxed_grip_n)
            ),
        );
    }
}

impl GripCalibration {
    /// Checks every field; `origin` names the source in the error.
    pub fn check(&self, origin: &str) -> Result<(), CalibrationError> {
        let mut c = Checker::new();
        self.validate(&mut c);
        if c.issues().is_empty() {
            Ok(())
        } else {
            Err(CalibrationError::Invalid {
                file: origin.to_string(),
                issues: c.issues().to_vec(),
            })
        }
    }

    /// Parses and checks a calibration file's text; `origin` names it in errors. The
    /// version is checked first.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, CalibrationError> {
        let parse = |message: String| CalibrationError::Parse {
            file: origin.to_string(),
            message,
        };
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| parse(e.to_string()))?;
        match table.remove("format_version") {
            Some(toml::Value::Integer(v)) if v == i64::from(CALIBRATION_FORMAT_VERSION) => {}
            found => {
                return Err(CalibrationError::Version {
                    file: origin.to_string(),
                    found: found.map_or_else(|| "(missing)".to_string(), |v| v.to_string()),
                });
            }
        }
        let cal = GripCalibration::deserialize(table).map_err(|e| parse(e.to_string()))?;
        cal.check(origin)?;
        Ok(cal)
    }

    /// The file's text (reads back to the same value).
    pub fn to_toml_string(&self) -> Result<String, CalibrationError> {
        toml::to_string(&FileOut {
            format_version: CALIBRATION_FORMAT_VERSION,
            participant: &self.participant,
            relaxed_grip_n: self.relaxed_grip_n,
            max_grip_n: self.max_grip_n,
            method: self.method,
            source: self.source.as_deref(),
        })
        .map_err(|e| CalibrationError::Parse {
            file: self.participant.clone(),
            message: format!("cannot be written as TOML: {e}"),
        })
    }

    /// Reads and checks a calibration file.
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Read {
            file: origin.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Checks the calibration and writes it to `path`. An existing file is refused
    /// ([`CalibrationError::Exists`]) unless `overwrite`; then it is replaced whole (written
    /// next to it and renamed over it).
    pub fn save(&self, path: &Path, overwrite: bool) -> Result<(), CalibrationError> {
        let file = path.display().to_string();
        self.check(&file)?;
        let text = self.to_toml_string()?;
        let write_err = |source| CalibrationError::Write {
            file: file.clone(),
            source,
        };
        if overwrite {
            let mut tmp = path.as_os_str().to_owned();
            tmp.push(format!(".tmp-{}", std::process::id()));
            let tmp = PathBuf::from(tmp);
            std::fs::write(&tmp, &text).map_err(write_err)?;
            std::fs::rename(&tmp, path).map_err(|e| {
                let _ = std::fs::remove_file(&tmp);
                write_err(e)
            })
        } else {
            let mut f = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(path)
                .map_err(|e| {
                    if e.kind() == std::io::ErrorKind::AlreadyExists {
                        CalibrationError::Exists { file: file.clone() }
                    } else {
                        write_err(e)
                    }
                })?;
            f.write_all(text.as_bytes()).map_err(write_err)
        }
    }

    /// Sets `[grip]`'s calibration (`calibration_min_n`, `calibration_max_n`) from this one.
    pub fn apply_to(&self, grip: &mut Grip) {
        grip.calibration_min_n = self.relaxed_grip_n;
        grip.calibration_max_n = self.max_grip_n;
    }
}

/// A directory of grip calibrations, one file `<id>.toml` per participant.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CalibrationStore {
    dir: PathBuf,
}

impl CalibrationStore {
    /// The store in `dir` (nothing is read or created yet).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// Its directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file of participant `id`: `<dir>/<id>.toml`. Refused if `id` is not a
    /// participant id.
    pub fn path_for(&self, id: &str) -> Result<PathBuf, CalibrationError> {
        if !is_participant_id(id) {
            return Err(CalibrationError::BadId { id: id.to_string() });
        }
        Ok(self.dir.join(format!("{id}.toml")))
    }

    /// The calibration of participant `id`: its file must exist, be valid and name the
    /// same participant.
    pub fn load(&self, id: &str) -> Result<GripCalibration, CalibrationError> {
        let path = self.path_for(id)?;
        if !path.exists() {
            return Err(CalibrationError::Missing {
                id: id.to_string(),
                dir: self.dir.display().to_string(),
                file: path.display().to_string(),
                dir_missing: !self.dir.is_dir(),
            });
        }
        let cal = GripCalibration::load(&path)?;
        if cal.participant != id {
            return Err(CalibrationError::IdMismatch {
                file: path.display().to_string(),
                id: id.to_string(),
                participant: cal.participant,
            });
        }
        Ok(cal)
    }

    /// Writes `cal` as its participant's file (creating the directory); refuses to replace
    /// an existing file unless `overwrite`. Returns the file's path.
    pub fn save(
        &self,
        cal: &GripCalibration,
        overwrite: bool,
    ) -> Result<PathBuf, CalibrationError> {
        let path = self.path_for(&cal.participant)?;
        cal.check(&path.display().to_string())?;
        std::fs::create_dir_all(&self.dir).map_err(|source| CalibrationError::Write {
            file: self.dir.display().to_string(),
            source,
        })?;
        cal.save(&path, overwrite)?;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "rig-config-calibration-{}-{tag}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn cal(id: &str) -> GripCalibration {
        GripCalibration {
            participant: id.to_string(),
            relaxed_grip_n: 4.5,
            max_grip_n: 62.25,
            method: CalibrationMethod::Entered,
            source: Some("trial tests, session 1".into()),
        }
    }

    fn keys(e: &CalibrationError) -> Vec<&str> {
        e.issues().iter().map(|i| i.key.as_str()).collect()
    }

    #[test]
    fn participant_ids() {
        for ok in ["p07", "sim-001", "A_b-9", &"x".repeat(32)] {
            assert!(is_participant_id(ok), "{ok}");
        }
        for bad in ["", "a.b", "../x", "a/b", "é", "a b", &"x".repeat(33)] {
            assert!(!is_participant_id(bad), "{bad}");
        }
    }

    #[test]
    fn a_store_round_trips_and_applies_to_grip() {
        let d = tmp_dir("round");
        let store = CalibrationStore::new(d.join("store"));
        for c in [
            cal("p07"),
            GripCalibration {
                method: CalibrationMethod::Simulated,
                source: None,
                relaxed_grip_n: 0.1 + 0.2,
                ..cal("sim-001")
            },
            GripCalibration {
                method: CalibrationMethod::Measured,
                ..cal("M_1")
            },
        ] {
            let path = store.save(&c, false).unwrap();
            assert_eq!(
                path,
                d.join("store").join(format!("{}.toml", c.participant))
            );
            assert_eq!(store.path_for(&c.participant).unwrap(), path);
            let back = store.load(&c.participant).unwrap();
            assert_eq!(back, c);
            assert_eq!(back.relaxed_grip_n.to_bits(), c.relaxed_grip_n.to_bits());
            let text = std::fs::read_to_string(&path).unwrap();
            assert!(text.starts_with("format_version = 1\n"), "{text}");
            assert!(
                text.contains(&format!("method = \"{}\"", c.method)),
                "{text}"
            );
        }
        let mut grip = crate::RigConfig::preset(crate::presets::DEFAULT)
            .unwrap()
            .grip;
        cal("p07").apply_to(&mut grip);
        assert_eq!(
            (grip.calibration_min_n, grip.calibration_max_n),
            (4.5, 62.25)
        );
        let mut c = Checker::new();
        grip.validate(&mut c);
        assert!(c.issues().is_empty(), "{:?}", c.issues());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn saving_over_an_existing_file_needs_overwrite() {
        let d = tmp_dir("exists");
        let store = CalibrationStore::new(&d);
        store.save(&cal("p1"), false).unwrap();
        let e = store
            .save(
                &GripCalibration {
                    max_grip_n: 80.0,
                    ..cal("p1")
                },
                false,
            )
            .unwrap_err();
        assert!(matches!(e, CalibrationError::Exists { .. }), "{e}");
        assert!(e.to_string().contains("p1.toml") && e.to_string().contains("--force"));
        assert_eq!(store.load("p1").unwrap().max_grip_n, 62.25, "unchanged");
        store
            .save(
                &GripCalibration {
                    max_grip_n: 80.0,
                    ..cal("p1")
                },
                true,
            )
            .unwrap();
        assert_eq!(store.load("p1").unwrap().max_grip_n, 80.0);
        let names: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names, ["p1.toml"], "no temporary file left");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn bad_values_are_refused_naming_the_file_and_the_field() {
        let d = tmp_dir("bad");
        let store = CalibrationStore::new(&d);
        for (c, want) in [
            (
                GripCalibration {
                    relaxed_grip_n: -1.0,
                    ..cal("p1")
                },
                vec!["relaxed_grip_n"],
            ),
            (
                GripCalibration {
                    max_grip_n: 501.0,
                    ..cal("p1")
                },
                vec!["max_grip_n"],
            ),
            (
                GripCalibration {
                    max_grip_n: f64::NAN,
                    ..cal("p1")
                },
                vec!["max_grip_n", "max_grip_n"],
            ),
            (
                GripCalibration {
                    relaxed_grip_n: 30.0,
                    max_grip_n: 30.0,
                    ..cal("p1")
                },
                vec!["max_grip_n"],
            ),
        ] {
            let e = c.check("f.toml").unwrap_err();
            assert_eq!(keys(&e), want, "{e}");
            assert!(e.to_string().contains("f.toml"), "{e}");
            let e = store.save(&c, false).unwrap_err();
            assert_eq!(keys(&e), want, "{e}");
            assert!(e.to_string().contains("p1.toml"), "{e}");
        }
        assert!(!d.join("p1.toml").exists(), "nothing written");
        let e = cal("bad id").check("f.toml").unwrap_err();
        assert_eq!(keys(&e), ["participant"], "{e}");

        // The same in a file.
        let path = d.join("p2.toml");
        std::fs::write(
            &path,
            "format_version = 1\nparticipant = \"p2\"\nrelaxed_grip_n = 50.0\nmax_grip_n = 20.0\nmethod = \"entered\"\n",
        )
        .unwrap();
        let e = store.load("p2").unwrap_err();
        assert_eq!(keys(&e), ["max_grip_n"], "{e}");
        let t = e.to_string();
        assert!(
            t.contains("p2.toml")
                && t.contains("max_grip_n = 20")
                && t.contains("relaxed_grip_n = 50"),
            "{t}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn damaged_files_are_refused_naming_the_file_and_the_field() {
        let d = tmp_dir("damaged");
        let store = CalibrationStore::new(&d);
        let good = cal("p1").to_toml_string().unwrap();
        for (text, says) in [
            (good.replace("format_version = 1\n", ""), "(missing)"),
            (
                good.replace("format_version = 1", "format_version = 2"),
                "= 2",
            ),
            (good.replace("entered", "guessed"), "method"),
            (format!("{good}colour = \"red\"\n"), "colour"),
            (good.replace("max_grip_n = 62.25\n", ""), "max_grip_n"),
            (good.replace("62.25", "\"62\""), "max_grip_n"),
            ("not toml [".to_string(), "p1.toml"),
            (good[..good.len() / 2].to_string(), "p1.toml"),
        ] {
            std::fs::write(d.join("p1.toml"), &text).unwrap();
            let e = store.load("p1").unwrap_err();
            let t = e.to_string();
            assert!(t.contains("p1.toml") && t.contains(says), "{text:?}: {t}");
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_missing_calibration_names_the_id_the_store_and_the_command() {
        let d = tmp_dir("missing");
        let store = CalibrationStore::new(&d);
        store.save(&cal("p1"), false).unwrap();
        let e = store.load("p2").unwrap_err();
        assert!(matches!(e, CalibrationError::Missing { .. }), "{e}");
        let t = e.to_string();
        assert!(
            t.contains("participant p2")
                && t.contains(&d.display().to_string())
                && t.contains("rig participant calibrate")
                && !t.contains("does not exist"),
            "{t}"
        );
        let e = CalibrationStore::new(d.join("nowhere"))
            .load("p1")
            .unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_file_of_another_participant_is_refused_naming_both() {
        let d = tmp_dir("mismatch");
        let store = CalibrationStore::new(&d);
        let path = store.save(&cal("p1"), false).unwrap();
        std::fs::copy(&path, d.join("p2.toml")).unwrap();
        let e = store.load("p2").unwrap_err();
        assert!(matches!(e, CalibrationError::IdMismatch { .. }), "{e}");
        let t = e.to_string();
        assert!(
            t.contains("p2.toml") && t.contains("\"p1\"") && t.contains("\"p2\""),
            "{t}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn ids_that_are_no_file_names_are_refused() {
        let store = CalibrationStore::new("/nonexistent");
        for id in ["", "../etc/passwd", "a.b", "a/b"] {
            let e = store.load(id).unwrap_err();
            assert!(matches!(e, CalibrationError::BadId { .. }), "{id}: {e}");
            assert!(e.to_string().contains(&format!("{id:?}")), "{e}");
            assert!(store.path_for(id).is_err());
        }
    }

    #[test]
    fn errors_convert_into_config_errors() {
        let c = GripCalibration {
            relaxed_grip_n: -1.0,
            ..cal("p1")
        };
        let e: ConfigError = c.check("f.toml").unwrap_err().into();
        assert_eq!(e.issues().len(), 1);
        assert!(e.to_string().contains("f.toml") && e.to_string().contains("relaxed_grip_n"));
        let e: ConfigError = CalibrationStore::new("/nonexistent")
            .load("p1")
            .unwrap_err()
            .into();
        assert!(e.to_string().contains("participant p1"), "{e}");
    }
}
