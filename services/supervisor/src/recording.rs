//! The recorder in `rig up --record DIR`, and `rig export RUN`.
//!
//! `rig up --record DIR` starts the `recorder` process (rig-recorder) first, waits until it
//! runs (so its readers exist before any service publishes), and, in lock-step, makes it the
//! participant of phase 5, after every other service: the barrier then guarantees that it
//! reads every message of a step before the next step starts. A separate process rather
//! than the supervisor's own readers: the supervisor stays a small loop that watches and
//! stops the rig, a slow disk cannot stall the lock-step barrier's owner, and the same
//! recorder runs next to a rig started by hand (`recorder --out DIR --domain ...`). After
//! the run the supervisor checks the recording ([`rig_recorder::Summary`]) and exports it:
//! `DIR/<stream>.csv` (`rig_state.csv` as `rig sim --out` writes it) and `DIR/can.log`;
//! `rig export RUN --mcap FILE` also writes MCAP ([`rig_recorder::mcap`]).

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use rig_contract::ServiceId;
use rig_contract::ipc::Participant;
use rig_recorder::export::{export_candump, export_csv};
use rig_recorder::{RECORDING_FILE, Summary};

use crate::SupervisorError;

/// File name of the candump export in a run directory.
pub const CANDUMP_FILE: &str = "can.log";

/// The recorder's lock-step participation.
pub fn participant() -> Participant {
    (ServiceId::Recorder, rig_recorder::process::PHASE)
}

/// The recorder's own arguments.
pub fn child_args(dir: &Path) -> Vec<OsString> {
    vec!["--out".into(), dir.into()]
}

/// A run directory's recording, or the file itself.
pub fn recording_path(run: &Path) -> PathBuf {
    if run.is_dir() {
        run.join(RECORDING_FILE)
    } else {
        run.to_path_buf()
    }
}

fn export_err(e: impl std::fmt::Display) -> SupervisorError {
    SupervisorError::Setup {
        what: "exporting the recording".into(),
        reason: e.to_string(),
    }
}

/// Checks and describes a recording; returns its summary.
pub fn check(recording: &Path) -> Result<Summary, SupervisorError> {
    let (header, s) = Summary::of_file(recording).map_err(export_err)?;
    let c = s.counters.clone().unwrap_or_default();
    println!(
        "rig: recording {}: scenario {}, {}, {} records, {} steps, {} CAN frames; {}",
        recording.display(),
        header.scenario_name,
        header.clock,
        s.records,
        s.steps,
        s.can_frames,
        if s.lossless() {
            "complete: no sample or frame lost (sequence numbers and counters agree)".to_string()
        } else {
            format!(
                "NOT proven complete: ended {}, {}, recorder lost {} (CAN {}), sequence gaps {}",
                s.ended,
                s.truncation.map_or("not cut".into(), |t| t.to_string()),
                s.lost(),
                c.can_lost,
                s.missing()
            )
        }
    );
    Ok(s)
}

/// After `rig up --record DIR`: check the recording and export it into `DIR`.
pub fn after_run(dir: &Path) -> Result<(), SupervisorError> {
    let rec = dir.join(RECORDING_FILE);
    check(&rec)?;
    let csv = export_csv(&rec, dir).map_err(export_err)?;
    let can = export_candump(&rec, &dir.join(CANDUMP_FILE)).map_err(export_err)?;
    println!(
        "rig: exported {} CSV files and {} ({} frames) into {}",
        csv.files.len(),
        CANDUMP_FILE,
        can.files.first().map_or(0, |f| f.1),
        dir.display()
    );
    Ok(())
}

/// `rig export`'s options.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// The run: a directory holding run.rigrec, or a recording file.
    pub run: PathBuf,
    /// Write one CSV file per topic into DIR.
    #[arg(long, value_name = "DIR")]
    pub csv: Option<PathBuf>,
    /// Write the CAN traffic as a candump -L log to FILE.
    #[arg(long, value_name = "FILE")]
    pub candump: Option<PathBuf>,
    /// Write an MCAP file (a channel per topic and one of the CAN frames, JSON schemas and
    /// JSON messages: Foxglove plots it) to FILE.
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
}

/// `rig export`: checks the recording, then writes what was asked for.
pub fn export(args: &ExportArgs) -> Result<ExitCode, SupervisorError> {
    let rec = recording_path(&args.run);
    let s = check(&rec)?;
    if let Some(dir) = &args.csv {
        let r = export_csv(&rec, dir).map_err(export_err)?;
        for (p, rows) in &r.files {
            println!("rig export: {} ({rows} rows)", p.display());
        }
    }
    if let Some(file) = &args.candump {
        let r = export_candump(&rec, file).map_err(export_err)?;
        for (p, rows) in &r.files {
            println!("rig export: {} ({rows} frames)", p.display());
        }
    }
    if let Some(file) = &args.mcap {
        let r = rig_recorder::mcap::export_mcap(&rec, file).map_err(export_err)?;
        let total: u64 = r.channels.iter().map(|c| c.messages).sum();
        println!(
            "rig export: {} ({} channels, {total} messages)",
            r.path.display(),
            r.channels.len()
        );
        for c in &r.channels {
            println!(
                "rig export:   {} {} ({} messages)",
                c.topic, c.schema, c.messages
            );
        }
    }
    Ok(if s.truncation.is_some() {
        // Everything complete was exported; the exit code says the file was cut.
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    })
}
