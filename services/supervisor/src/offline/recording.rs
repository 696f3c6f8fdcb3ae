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

use rig_recorder::export::{
    check_output, check_output_dir, csv_name, export_candump_with, export_csv_with,
};
use rig_recorder::{RECORDING_FILE, Summary};

use crate::SupervisorError;

/// File name of the candump export in a run directory.
pub const CANDUMP_FILE: &str = "can.log";

/// The recorder's own arguments.
pub fn child_args(dir: &Path) -> Vec<OsString> {
    vec!["--out".into(), dir.into()]
}

/// Before `rig up --record DIR` starts any process: DIR must be a directory or absent, and
/// hold no recording (`DIR/run.rigrec`) nor exports of one (`DIR/can.log`, `DIR/<stream>.csv`)
/// unless `force` (they are replaced). The error names the file.
pub fn prepare_record_dir(dir: &Path, force: bool) -> Result<(), SupervisorError> {
    let refuse = |reason: String| SupervisorError::Setup {
        what: format!("--record {}", dir.display()),
        reason,
    };
    match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => {
            return Err(refuse(
                "is not a directory (--record takes the folder to record into)".into(),
            ));
        }
        Ok(_) => {}
        Err(_) => return Ok(()),
    }
    if force {
        return Ok(());
    }
    let mut names = vec![RECORDING_FILE.to_string(), CANDUMP_FILE.to_string()];
    names.extend(
        rig_recorder::all_streams()
            .iter()
            .map(|s| csv_name(s.id, &s.topic)),
    );
    for n in names {
        let p = dir.join(&n);
        if p.exists() {
            return Err(refuse(format!(
                "{} exists (a recording or its exports): not overwriting it; record into a new \
                 folder, or pass --force to replace it",
                p.display()
            )));
        }
    }
    Ok(())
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

/// Checks and describes a recording; returns its summary. A recording not proven
/// complete gets one `rig: missing: ...` line per problem ([`Summary::problems`]).
pub fn check(recording: &Path) -> Result<Summary, SupervisorError> {
    let (header, s) = Summary::of_file(recording).map_err(|e| SupervisorError::Setup {
        what: "reading the recording".into(),
        reason: e.to_string(),
    })?;
    let c = s.counters.clone().unwrap_or_default();
    println!(
        "rig: recording {}: scenario {}, {}, {} records, {} steps, {} CAN frames; {}",
        recording.display(),
        header.scenario_name,
        header.clock,
        s.records,
        s.steps,
        s.can_frames,
        if s.complete() {
            format!(
                "complete: no sample or frame lost (sequence numbers and counters agree); run ended: {}",
                s.end_in_words()
            )
        } else {
            format!(
                "NOT proven complete: run ended: {}; {}, {}, recorder lost {} (CAN {}), sequence gaps {}",
                s.end_in_words(),
                if s.ended {
                    "ended cleanly"
                } else {
                    "no end record"
                },
                match (s.truncation, s.damages.len()) {
                    (Some(t), 0) => t.to_string(),
                    (None, 0) => "not cut".into(),
                    (Some(t), n) => format!("{t}, {n} damaged byte range(s)"),
                    (None, n) => format!("{n} damaged byte range(s) skipped"),
                },
                s.lost(),
                c.can_lost,
                s.missing()
            )
        }
    );
    for p in s.problems(&header) {
        println!("rig: missing: {p}");
    }
    Ok(s)
}

/// The exit code of a command that wrote what it could of a recording: 2 unless it is
/// proven complete (cut, damaged, no end record, sequence gaps, losses, a run that did not
/// end normally).
pub fn exit_code(s: &Summary) -> ExitCode {
    if s.complete() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    }
}

/// After `rig up --record DIR`: check the recording and export it into `DIR`.
pub fn after_run(dir: &Path) -> Result<(), SupervisorError> {
    let rec = dir.join(RECORDING_FILE);
    check(&rec)?;
    // The recording is this run's (`prepare_record_dir` refused an old one): its exports
    // replace whatever is there.
    let csv = export_csv_with(&rec, dir, true).map_err(export_err)?;
    let can = export_candump_with(&rec, &dir.join(CANDUMP_FILE), true).map_err(export_err)?;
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
    /// Replace existing output files (never the recording itself).
    #[arg(long)]
    pub force: bool,
}

/// `rig export`: checks every output, then the recording, then writes what was asked for.
/// Exit code 2 if the recording is not proven complete (everything readable is exported).
pub fn export(args: &ExportArgs) -> Result<ExitCode, SupervisorError> {
    let rec = recording_path(&args.run);
    if let Some(dir) = &args.csv {
        check_output_dir(dir).map_err(export_err)?;
    }
    for file in [&args.candump, &args.mcap].into_iter().flatten() {
        check_output(&rec, file, args.force).map_err(export_err)?;
    }
    if let (Some(a), Some(b)) = (&args.candump, &args.mcap)
        && a == b
    {
        return Err(export_err(format!(
            "--candump and --mcap both name {}",
            a.display()
        )));
    }
    let s = check(&rec)?;
    if let Some(dir) = &args.csv {
        let r = export_csv_with(&rec, dir, args.force).map_err(export_err)?;
        for (p, rows) in &r.files {
            println!("rig export: {} ({rows} rows)", p.display());
        }
    }
    if let Some(file) = &args.candump {
        let r = export_candump_with(&rec, file, args.force).map_err(export_err)?;
        for (p, rows) in &r.files {
            println!("rig export: {} ({rows} frames)", p.display());
        }
    }
    if let Some(file) = &args.mcap {
        let r = rig_recorder::mcap::export_mcap_with(&rec, file, args.force).map_err(export_err)?;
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
    // Everything readable was exported; the exit code says whether it is all of the run.
    Ok(exit_code(&s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prepare_record_dir_refuses_an_old_recording_unless_forced_and_a_file() {
        let d = std::env::temp_dir().join(format!("rig-prepare-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        assert!(
            prepare_record_dir(&d, false).is_ok(),
            "absent: created later"
        );
        std::fs::create_dir_all(&d).unwrap();
        assert!(prepare_record_dir(&d, false).is_ok(), "empty folder");
        std::fs::write(d.join(RECORDING_FILE), "x").unwrap();
        let e = prepare_record_dir(&d, false).unwrap_err().to_string();
        assert!(
            e.contains(&d.join(RECORDING_FILE).display().to_string()),
            "{e}"
        );
        assert!(e.contains("--force"), "{e}");
        assert!(prepare_record_dir(&d, true).is_ok());
        std::fs::remove_file(d.join(RECORDING_FILE)).unwrap();
        std::fs::write(d.join("rig_state.csv"), "x").unwrap();
        assert!(
            prepare_record_dir(&d, false).is_err(),
            "an export of a recording"
        );
        let f = d.join("rig_state.csv");
        let e = prepare_record_dir(&f, true).unwrap_err().to_string();
        assert!(e.contains("is not a directory"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
