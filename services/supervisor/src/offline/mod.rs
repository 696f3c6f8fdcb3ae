//! Offline analysis, no running rig needed: `rig sim` (a scenario in one process),
//! `rig export` (and the export after `rig up --record`), `rig replay`, `rig report`; and the
//! study's files: `rig course` (courses, run plans), `rig participant` (grip calibrations);
//! chapter 4 offline: `rig conventions` (convention maps, encounters).

pub mod analysis;
pub mod conventions;
pub mod course;
pub mod metrics;
pub mod participant;
pub mod recording;
pub mod replay;
pub mod report;
pub mod sim;
pub mod study;
pub mod study_plot;
pub mod study_record;
