//! Offline analysis, no running rig needed: `rig sim` (a scenario in one process),
//! `rig export` (and the export after `rig up --record`), `rig replay`, `rig report`.

pub mod course;
pub mod recording;
pub mod replay;
pub mod report;
pub mod sim;
