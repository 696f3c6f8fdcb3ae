//! A study run's course and run plan from a scenario's `[study]` section
//! ([`rig_config::StudyPart`]): each generated from its seed or loaded from its file (relative
//! to the scenario file's directory), the plan checked against the course and `[protocol]`.
//! Every process of a study run calls [`StudyFiles::load`] with the same scenario, so all
//! see the same world.

use crate::{Course, CourseFileError, GenerateError, PlanError, PlanFileError, RunPlan};
use rig_config::{RigConfig, Scenario, StudyPart};

/// Why a study's course or plan could not be had.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The scenario has no `[study]` section.
    #[error("scenario {0} has no [study] section")]
    NotAStudy(String),
    /// Neither or both of `seed` and `file` (the scenario's validation refuses this too).
    #[error("study.{0}: give exactly one of seed and file")]
    Source(&'static str),
    /// The course could not be generated from its seed.
    #[error("study.course: {0}")]
    Generate(#[from] GenerateError),
    /// The course file could not be loaded.
    #[error("study.course: {0}")]
    CourseFile(#[from] CourseFileError),
    /// The run plan file could not be loaded.
    #[error("study.plan: {0}")]
    PlanFile(#[from] PlanFileError),
    /// The run plan does not fit the course or `[protocol]`.
    #[error("study.plan: {0}")]
    Plan(#[from] PlanError),
}

/// The course and run plan of a study run.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyFiles {
    /// The course.
    pub course: Course,
    /// The run plan.
    pub plan: RunPlan,
}

impl StudyFiles {
    /// The course and plan of `scenario`'s `[study]` under `cfg` (`[course]`, `[protocol]`).
    pub fn load(cfg: &RigConfig, scenario: &Scenario) -> Result<Self, StudyError> {
        let study = scenario
            .study
            .as_ref()
            .ok_or_else(|| StudyError::NotAStudy(scenario.name.clone()))?;
        Self::of(cfg, study, scenario.base_dir.as_deref())
    }

    /// The course and plan of `study`, its relative files under `base`.
    pub fn of(
        cfg: &RigConfig,
        study: &StudyPart,
        base: Option<&std::path::Path>,
    ) -> Result<Self, StudyError> {
        let course = match (&study.course.seed, &study.course.file) {
            (Some(seed), None) => Course::generate(&cfg.course, *seed)?,
            (None, Some(f)) => Course::load(&StudyPart::resolve(base, f))?,
            _ => return Err(StudyError::Source("course")),
        };
        let plan = match (&study.plan.seed, &study.plan.file) {
            (Some(seed), None) => RunPlan::new(&course, &cfg.protocol, *seed)?,
            (None, Some(f)) => RunPlan::load(&StudyPart::resolve(base, f))?,
            _ => return Err(StudyError::Source("plan")),
        };
        plan.check_against(&course, &cfg.protocol)?;
        Ok(Self { course, plan })
    }
}
