//! `rig study analyze` (issue #16 item 4) from the command line: a metrics CSV with a built-in
//! scheme effect gives a report whose hit counts are the CSV's, whose ANOVA finds the effect,
//! and the CSVs beside it; a study directory is read through its metrics.csv; a missing or
//! malformed file is refused naming it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{fresh_dir, rig_ok, rig_refused};
use std::fmt::Write as _;

const HEADER: &str = "run,participant,scheme,obstacle,station_m,cooperative,grip,human_side,automation_side,hit,min_clearance_m,a_station_m,b_station_m,rms_lateral_m,approach_m,safe_approach_m,peak_excursion_m,passed_side,peak_differential_torque_nm";

/// 6 participants × 3 schemes × 2 runs × 8 obstacles (2 of each mode). Peak torque: 2 N·m
/// plus 1 for adaptive, plus a participant offset and a deterministic wobble; a hit at every
/// fourth uncooperative obstacle.
fn synthetic() -> (String, usize) {
    let mut out = format!("{HEADER}\n");
    let mut hits = 0;
    let mut k = 0u64;
    for p in 0..6 {
        for (s, scheme) in ["assistive", "adaptive", "active-safety"]
            .iter()
            .enumerate()
        {
            for run in 0..2 {
                for o in 0..8 {
                    k += 1;
                    let coop = o % 4 < 2;
                    let grip = if o % 2 == 0 { "high" } else { "low" };
                    let hit = !coop && k.is_multiple_of(4);
                    hits += usize::from(hit);
                    let wobble = ((k * 7919) % 13) as f64 / 13.0;
                    let torque = 2.0 + f64::from(u8::from(s == 1)) + 0.3 * p as f64 + wobble;
                    let rms = if hit {
                        String::new()
                    } else {
                        format!("{}", 1.5 + wobble)
                    };
                    let _ = writeln!(
                        out,
                        "r{p}-{scheme}-{run},sim-{p:03},{scheme},{o},{},{},{grip},left,right,{},0.4,1,2,{rms},20,{},{},left,{torque}",
                        100 + 45 * o,
                        u8::from(coop),
                        u8::from(hit),
                        3.0 + wobble,
                        2.0 + wobble
                    );
                }
            }
        }
    }
    (out, hits)
}

#[test]
fn analyze_writes_the_report_and_finds_the_built_in_effect() {
    let dir = fresh_dir("rig-analyze", "csv");
    let (csv, hits) = synthetic();
    let file = dir.join("pilot.csv");
    std::fs::write(&file, &csv).unwrap();
    let out = rig_ok(&["study", "analyze", file.to_str().unwrap()]);
    let adir = dir.join("pilot-analysis");
    assert!(out.contains("report.md"), "{out}");
    let report = std::fs::read_to_string(adir.join("report.md")).unwrap();
    assert!(
        report.contains("6 participants, 36 runs, 288 obstacles"),
        "{report}"
    );
    // Table 3.5's total row: the hits per scheme sum to the CSV's hits.
    let tables = std::fs::read_to_string(adir.join("tables.csv")).unwrap();
    let counted: usize = tables
        .lines()
        .filter(|l| l.starts_with("hit,total,"))
        .map(|l| l.rsplit(',').next().unwrap().parse::<usize>().unwrap())
        .sum();
    assert_eq!(counted, hits);
    // The scheme effect on the peak torque (adaptive + 1 N·m in every participant).
    let tests = std::fs::read_to_string(adir.join("tests.csv")).unwrap();
    let scheme = tests
        .lines()
        .find(|l| l.starts_with("rm-anova,peak_differential_torque_nm,scheme,"))
        .unwrap();
    let p: f64 = scheme.split(',').nth(6).unwrap().parse().unwrap();
    assert!(p < 1e-4, "{scheme}");
    assert!(tests.contains("logistic-lr,hit,intent,"), "{tests}");
    // A study directory: its metrics.csv, the analysis in DIR/analysis.
    let study = dir.join("study");
    std::fs::create_dir_all(&study).unwrap();
    std::fs::write(study.join("metrics.csv"), &csv).unwrap();
    rig_ok(&["study", "analyze", study.to_str().unwrap()]);
    assert_eq!(
        std::fs::read_to_string(study.join("analysis/tables.csv")).unwrap(),
        tables
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn analyze_refuses_missing_and_malformed_files() {
    let dir = fresh_dir("rig-analyze", "bad");
    let missing = dir.join("none.csv");
    let e = rig_refused(&["study", "analyze", missing.to_str().unwrap()]);
    assert!(e.contains("none.csv"), "{e}");
    let (csv, _) = synthetic();
    let bad = dir.join("bad.csv");
    std::fs::write(
        &bad,
        csv.replacen(",high,left,right,", ",medium,left,right,", 1),
    )
    .unwrap();
    let e = rig_refused(&["study", "analyze", bad.to_str().unwrap()]);
    assert!(
        e.contains("bad.csv line 2") && e.contains("grip") && e.contains("medium"),
        "{e}"
    );
    assert!(
        !dir.join("bad-analysis").exists(),
        "no output for refused input"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
