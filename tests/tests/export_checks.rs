//! `rig export` and `rig report` on a real lock-step recording: they never write over the
//! recording, refuse existing outputs unless `--force`, check outputs before reading; a
//! recording not proven complete (no end record, as when the recorder is killed) exports
//! and reports with exit code 2 and says what is missing (the last complete step and its
//! time); the MCAP file's log times are on the run's clock (simulated time from 0, the
//! heartbeats included).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use rig_recorder::{Record, RecordingReader};
use rig_tests::{TestDomain, run_rig};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The byte offset of the end record.
fn end_offset(rec: &Path) -> u64 {
    let mut r = RecordingReader::open(rec).unwrap();
    while let Some(x) = r.next_record().unwrap() {
        if matches!(x, Record::End(_)) {
            return r.record_offset();
        }
    }
    panic!("no end record in {}", rec.display());
}

#[test]
fn export_and_report_protect_the_recording_and_exit_2_when_it_is_not_proven_complete() {
    let domain = TestDomain::new("exc");
    let root = std::env::temp_dir().join(format!("rig-export-checks-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = root.join("run");
    rig_tests::record_lockstep_run(&domain, "0.3", &run);
    let rec = run.join("run.rigrec");
    let original = std::fs::read(&rec).unwrap();

    // Never over the recording, whatever the option or --force.
    for opt in ["--mcap", "--candump"] {
        for force in [false, true] {
            let mut args = vec!["export", s(&run), opt, s(&rec)];
            if force {
                args.push("--force");
            }
            let out = run_rig(&args);
            assert!(!out.status.success());
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(err.contains("is the recording"), "{err}");
        }
    }
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        original,
        "the recording is intact"
    );

    // An existing output: refused (naming it) unless --force.
    let can = run.join("can.log");
    let out = run_rig(&["export", s(&run), "--candump", s(&can)]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("can.log exists"));
    let out = run_rig(&["export", s(&run), "--candump", s(&can), "--force"]);
    assert!(out.status.success());

    // Outputs are checked before the recording is read: no "rig: recording" line.
    let file = root.join("a-file");
    std::fs::write(&file, "x").unwrap();
    for args in [
        vec!["export", s(&run), "--csv", s(&file)],
        vec!["report", s(&run), "--out", s(&file)],
    ] {
        let out = run_rig(&args);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("is not a directory"), "{err}");
        assert!(!err.contains("rig report: rig report"), "{err}");
        assert!(!String::from_utf8_lossy(&out.stdout).contains("rig: recording"));
    }

    // MCAP log times: simulated time from 0 for every channel (heartbeats included).
    let mcap_file = root.join("run.mcap");
    let out = run_rig(&["export", s(&run), "--mcap", s(&mcap_file)]);
    assert!(out.status.success());
    let bytes = std::fs::read(&mcap_file).unwrap();
    let mut heartbeats = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert!(
            m.log_time <= 400_000_000,
            "{} log time {} ns is not simulated time of a 0.3 s run",
            m.channel.topic,
            m.log_time
        );
        heartbeats += u64::from(m.channel.topic == "/rig/service/status");
    }
    assert!(heartbeats > 0);

    // A recording without its end record (the recorder killed): exit 2, what is missing.
    let killed = root.join("killed");
    std::fs::create_dir_all(&killed).unwrap();
    let end = end_offset(&rec) as usize;
    std::fs::write(killed.join("run.rigrec"), &original[..end]).unwrap();
    let out = run_rig(&["export", s(&killed), "--csv", s(&killed.join("csv"))]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "export of a recording without end"
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("NOT proven complete: run ended: unknown (no run-end record); no end record"),
        "{text}"
    );
    assert!(text.contains("rig: missing: no end record"), "{text}");
    assert!(text.contains("the last complete step is step"), "{text}");
    assert!(
        killed.join("csv").join("rig_state.csv").exists(),
        "still exported"
    );
    let out = run_rig(&["report", s(&killed)]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "report of a recording without end"
    );
    let md = std::fs::read_to_string(killed.join("report").join("report.md")).unwrap();
    assert!(md.contains("* no end record"), "{md}");
    assert!(md.contains("the last complete step is step"), "{md}");

    let _ = std::fs::remove_dir_all(&root);
}
