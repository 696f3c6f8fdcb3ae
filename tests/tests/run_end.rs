//! A run that did not end normally is never reported complete (issue #12, item 2). The
//! recording states how its run ended (`rig up` appends a run-end record once every service
//! stopped): a planned end reads "complete" and exits 0; a supervisor killed with SIGKILL
//! leaves no run-end record, and `rig export` and `rig report` say so and exit 2, in both
//! clocks. Logs written to a pipe carry no colour codes.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::time::Duration;

use rig_recorder::{EndHow, Summary};
use rig_tests::{TestDomain, run_rig, start_lockstep_rig, start_real_time_rig};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Waits (bounded, a hang bound only) until `rec` exists and holds more than `bytes`.
fn wait_for_data(rec: &Path, bytes: u64) {
    let start = std::time::Instant::now();
    while std::fs::metadata(rec).map_or(0, |m| m.len()) <= bytes {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "{} did not grow",
            rec.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn killed_supervisor_is_reported(clock: &str) {
    let domain = TestDomain::new(&format!("end{}", &clock[..1]));
    let root = std::env::temp_dir().join(format!("rig-run-end-{clock}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = root.join("run");
    let args = ["--record", s(&run)];
    let (mut rig, _) = if clock == "lock-step" {
        start_lockstep_rig(&domain, "600", &args)
    } else {
        start_real_time_rig(&domain, &args)
    };
    let rec = run.join("run.rigrec");
    wait_for_data(&rec, 64 * 1024);
    let status = rig.signal_and_wait(libc::SIGKILL, Duration::from_secs(30));
    assert!(status.is_some(), "the supervisor is gone");
    // The services are orphans now: `rig down` stops them (the recorder closes its file).
    let out = run_rig(&["down", "--domain", domain.name()]);
    assert!(out.status.success(), "{}", text(&out));
    let (_, summary) = Summary::of_file(&rec).unwrap();
    assert!(summary.run_end.is_none(), "{:?}", summary.run_end);
    assert!(!summary.complete());
    let out = run_rig(&["export", s(&run), "--csv", s(&root.join("csv"))]);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(2), "{t}");
    assert!(t.contains("NOT proven complete"), "{t}");
    assert!(t.contains("no run-end record"), "{t}");
    let out = run_rig(&["report", s(&run)]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let md = std::fs::read_to_string(run.join("report").join("report.md")).unwrap();
    assert!(md.contains("no run-end record"), "{md}");
    drop(rig);
    domain.finish();
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_killed_supervisor_s_lock_step_recording_is_not_complete() {
    killed_supervisor_is_reported("lock-step");
}

#[test]
fn a_killed_supervisor_s_real_time_recording_is_not_complete() {
    killed_supervisor_is_reported("real-time");
}

#[test]
fn a_planned_end_is_recorded_and_complete() {
    let domain = TestDomain::new("endok");
    let root = std::env::temp_dir().join(format!("rig-run-end-ok-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = root.join("run");
    let up = rig_tests::record_lockstep_run(&domain, "0.3", &run);
    // Its logs went to a pipe: plain text, no ANSI colour codes (issue #12, item 5).
    let logs = String::from_utf8_lossy(&up.stderr);
    assert!(logs.contains("INFO"), "the services log: {logs}");
    assert!(
        !logs.contains('\u{1b}'),
        "escape sequences in piped logs: {logs:?}"
    );
    let (header, summary) = Summary::of_file(&run.join("run.rigrec")).unwrap();
    let end = summary.run_end.clone().unwrap();
    assert_eq!(end.how, EndHow::Planned, "{end:?}");
    assert!(summary.complete(), "{:?}", summary.problems(&header));
    let out = run_rig(&["export", s(&run), "--csv", s(&root.join("csv"))]);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(0), "{t}");
    assert!(t.contains("run ended: lock-step run completed"), "{t}");
    domain.finish();
    let _ = std::fs::remove_dir_all(&root);
}
