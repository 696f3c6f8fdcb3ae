//! `rig study` (issue #16 item 2-3): the same options give the same metrics and profiles
//! byte for byte (with or without `--keep-recordings`); shards merged give the unsharded
//! study's files; a killed study, started again, runs only what it had not finished and ends
//! with the same files; a kept recording gives its run's metrics under `rig metrics`, and
//! `rig study analyze` of all of them the study's tables and tests;
//! `rig study plot` draws the figures and the tables' bar charts and refuses a missing or
//! malformed profiles.csv (or a missing metrics.csv) naming it; bad options are refused
//! naming them. Timeouts bound a hang only; the speed is `rig study`'s own report, not
//! asserted.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{bin_path, fresh_dir, rig_refused};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// A small study: 2 participants × 3 schemes × 1 run, 10 s each (past the first obstacle's
/// window).
const SMALL: [&str; 6] = [
    "--participants",
    "2",
    "--runs-per-scheme",
    "1",
    "--duration",
    "10",
];

/// `rig study --out OUT` of [`SMALL`] on 2 threads, plus `extra`; its standard error.
fn study(out: &Path, extra: &[&str]) -> String {
    let o = Command::new(bin_path("rig"))
        .arg("study")
        .arg("--out")
        .arg(out)
        .args(SMALL)
        .args(["--jobs", "2"])
        .args(extra)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "rig study: {err}");
    err
}

fn metrics(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("metrics.csv")).unwrap()
}

fn profiles(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("profiles.csv")).unwrap()
}

#[test]
fn a_study_is_deterministic_and_its_shards_merge_into_the_same_file() {
    let d = fresh_dir("rig-study-cli", "det");
    let (a, b) = (d.join("a"), d.join("b"));
    study(&a, &["--keep-recordings"]);
    study(&b, &[]);
    let m = metrics(&a);
    assert_eq!(m, metrics(&b), "the same options, another file");
    let p = profiles(&a);
    assert_eq!(p, profiles(&b), "the same options, other profiles");
    assert!(!b.join("recordings").exists(), "no recordings unless asked");
    let rows: Vec<&str> = m.lines().collect();
    assert_eq!(rows[0], rig_study::CSV_HEADER);
    // 6 runs, 2 per scheme; a run's rows are the obstacles it measured (runs.csv says).
    let runs = std::fs::read_to_string(a.join("runs.csv")).unwrap();
    let summary: Vec<Vec<&str>> = runs
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(summary.len(), 6, "{runs}");
    for scheme in ["assistive", "active-safety", "adaptive"] {
        assert_eq!(
            summary.iter().filter(|r| r[2] == scheme).count(),
            2,
            "{runs}"
        );
    }
    let measured: usize = summary.iter().map(|r| r[5].parse::<usize>().unwrap()).sum();
    assert_eq!(rows.len() - 1, measured, "{m}\n{runs}");
    assert!(measured >= 4, "10 s runs pass the first obstacle: {runs}");
    assert_eq!(runs, std::fs::read_to_string(b.join("runs.csv")).unwrap());
    // The profiles: every measured obstacle's, at offsets from -25 m to 25 m every 0.5 m.
    let prow: Vec<Vec<&str>> = p.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(p.lines().next(), Some(rig_study::PROFILE_CSV_HEADER));
    for r in rows.iter().skip(1) {
        let c: Vec<&str> = r.split(',').collect();
        let of: Vec<&Vec<&str>> = prow
            .iter()
            .filter(|q| q[0] == c[0] && q[3] == c[3])
            .collect();
        assert!(
            !of.is_empty() && of.len() <= 101,
            "run {} obstacle {}: {} profile rows",
            c[0],
            c[3],
            of.len()
        );
        assert_eq!(of.last().unwrap()[7], "25");
        // The plan's cells as in metrics.csv (cooperative, grip, the participant's side).
        assert!(
            of.iter()
                .all(|q| q[4] == c[5] && q[5] == c[6] && q[6] == c[7]),
            "{r}"
        );
    }
    let pairs: std::collections::BTreeSet<(&str, &str)> =
        prow.iter().map(|q| (q[0], q[3])).collect();
    assert_eq!(pairs.len(), measured, "profiled obstacles = measured ones");
    // A kept recording gives its run's metrics rows (the run column aside: rig metrics
    // names the run by its path).
    let first = &summary[0][0];
    let rec = a.join("recordings").join(first);
    let o = Command::new(bin_path("rig"))
        .arg("metrics")
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let tail = |l: &str| l.split_once(',').unwrap().1.to_string();
    let got: Vec<String> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .skip(1)
        .map(tail)
        .collect();
    let want: Vec<String> = rows
        .iter()
        .skip(1)
        .filter(|l| l.starts_with(&format!("{first},")))
        .map(|l| tail(l))
        .collect();
    assert!(!want.is_empty());
    assert_eq!(got, want, "rig metrics on the kept recording of {first}");
    // The analysis of every kept recording's `rig metrics` (as of real runs) is the study's:
    // the same tables and tests.
    let recorded = d.join("recorded.csv");
    let o = Command::new(bin_path("rig"))
        .arg("metrics")
        .args(summary.iter().map(|r| a.join("recordings").join(r[0])))
        .arg("--out")
        .arg(&recorded)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let analyze = |input: &Path, out: &Path| {
        let o = Command::new(bin_path("rig"))
            .args(["study", "analyze"])
            .arg(input)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (from_study, from_recordings) = (d.join("an-study"), d.join("an-recorded"));
    analyze(&a, &from_study);
    analyze(&recorded, &from_recordings);
    for f in ["tables.csv", "tests.csv"] {
        let (x, y) = (
            std::fs::read_to_string(from_study.join(f)).unwrap(),
            std::fs::read_to_string(from_recordings.join(f)).unwrap(),
        );
        assert!(x.lines().count() > 10, "{f}: {x}");
        assert_eq!(
            x, y,
            "{f} of the recordings' metrics differs from the study's"
        );
    }
    // The figures.
    let figs = d.join("figs");
    let st = Command::new(bin_path("rig"))
        .args(["study", "plot"])
        .arg(&a)
        .arg("--out")
        .arg(&figs)
        .status()
        .unwrap();
    assert!(st.success());
    for f in ["fig3-5-lateral.png", "fig3-9-torque.png"] {
        let img = image::open(figs.join(f)).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (1600, 1200), "{f}");
        assert!(
            img.pixels().filter(|p| p.0 != [255, 255, 255]).count() > 10_000,
            "{f} is blank"
        );
    }
    // And the tables' bar charts, from metrics.csv.
    for f in [
        "table3-3-rms-lateral-m.png",
        "table3-4-peak-differential-torque-nm.png",
        "table3-5-hits.png",
        "table3-6-safe-approach-m.png",
        "table3-7-peak-excursion-m.png",
    ] {
        let img = image::open(figs.join(f)).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (900, 600), "{f}");
        assert!(
            img.pixels().filter(|p| p.0 != [255, 255, 255]).count() > 5_000,
            "{f} is blank"
        );
    }
    // Shards 0/2 and 1/2, merged.
    let (s0, s1, merged) = (d.join("s0"), d.join("s1"), d.join("merged"));
    study(&s0, &["--shard", "0/2"]);
    study(&s1, &["--shard", "1/2"]);
    assert!(
        !s0.join("metrics.csv").exists(),
        "a shard writes no metrics.csv"
    );
    let st = Command::new(bin_path("rig"))
        .args(["study", "merge"])
        .args([&s0, &s1])
        .arg("--into")
        .arg(&merged)
        .args(["--runs", "6"])
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(
        metrics(&merged),
        m,
        "shards merged differ from the unsharded study"
    );
    assert_eq!(
        std::fs::read_to_string(merged.join("runs.csv")).unwrap(),
        runs
    );
    assert_eq!(
        profiles(&merged),
        p,
        "shards' profiles merged differ from the unsharded study's"
    );
    // One shard alone cannot be merged into the whole study.
    let o = rig_refused(&[
        "study",
        "merge",
        s0.to_str().unwrap(),
        "--into",
        merged.to_str().unwrap(),
        "--runs",
        "6",
    ]);
    assert!(o.contains("run 1 has no file"), "{o}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_killed_study_resumes_where_it_stopped_and_ends_the_same() {
    let d = fresh_dir("rig-study-cli", "kill");
    let (whole, killed) = (d.join("whole"), d.join("killed"));
    study(&whole, &[]);
    // One worker, killed (SIGKILL) once its first run is written.
    let mut child = Command::new(bin_path("rig"))
        .arg("study")
        .arg("--out")
        .arg(&killed)
        .args(SMALL)
        .args(["--jobs", "1"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let runs = killed.join("runs");
    let count = || {
        std::fs::read_dir(&runs).map_or(0, |e| {
            e.flatten()
                .filter(|f| {
                    let n = f.file_name().to_string_lossy().to_string();
                    n.ends_with(".csv") && !n.ends_with(".profile.csv")
                })
                .count()
        })
    };
    let t0 = Instant::now();
    while count() == 0 && t0.elapsed() < Duration::from_secs(240) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = count();
    assert!((1..6).contains(&before), "killed after {before} of 6 runs");
    assert!(!killed.join("metrics.csv").exists());
    let err = study(&killed, &[]);
    assert!(
        err.contains(&format!("{before} done before, {} to run", 6 - before)),
        "{err}"
    );
    assert_eq!(
        metrics(&killed),
        metrics(&whole),
        "the resumed study differs"
    );
    assert_eq!(
        profiles(&killed),
        profiles(&whole),
        "the resumed study's profiles differ"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn study_plot_refuses_a_missing_or_malformed_profiles_file_naming_it() {
    let d = fresh_dir("rig-study-cli", "plot");
    let figs = d.join("figs");
    let (dir, figs_s) = (d.to_str().unwrap(), figs.to_str().unwrap());
    let o = rig_refused(&["study", "plot", dir, "--out", figs_s]);
    assert!(o.contains("profiles.csv"), "{o}");
    std::fs::write(
        d.join("profiles.csv"),
        format!(
            "{}\nr0000-sim-000-assistive-0,sim-000,assistive,0,1,high,left,-25,0.1,0.2,3\nr0000-sim-000-assistive-0,sim-000,assistive,0,1,high,right,-24.5,NaN,0.2,3\n",
            rig_study::PROFILE_CSV_HEADER
        ),
    )
    .unwrap();
    let o = rig_refused(&["study", "plot", dir, "--out", figs_s]);
    assert!(
        o.contains("profiles.csv line 3") && o.contains("lateral_m"),
        "{o}"
    );
    std::fs::write(d.join("profiles.csv"), "run,offset_m\n1,2\n").unwrap();
    let o = rig_refused(&["study", "plot", dir, "--out", figs_s]);
    assert!(
        o.contains("profiles.csv line 1") && o.contains("header"),
        "{o}"
    );
    assert!(!o.contains("panicked"), "{o}");
    // Good profiles, but no metrics.csv for the tables' charts.
    std::fs::write(
        d.join("profiles.csv"),
        format!(
            "{}\nr0000-sim-000-assistive-0,sim-000,assistive,0,1,high,left,-25,0.1,0.2,3\n",
            rig_study::PROFILE_CSV_HEADER
        ),
    )
    .unwrap();
    let o = rig_refused(&["study", "plot", dir, "--out", figs_s]);
    assert!(o.contains("metrics.csv"), "{o}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn bad_study_options_are_refused_naming_them() {
    let d = fresh_dir("rig-study-cli", "bad");
    let out = d.join("o");
    let o = out.to_str().unwrap();
    for (args, needle) in [
        (vec!["study", "--out", o, "--shard", "2/2"], "--shard 2/2"),
        (vec!["study", "--out", o, "--shard", "x"], "--shard x"),
        (
            vec!["study", "--out", o, "--duration", "-1"],
            "--duration -1",
        ),
        (
            vec!["study", "--out", o, "--participants", "0"],
            "--participants",
        ),
        (
            vec!["study", "--out", o, "--population", "nobody"],
            "--population nobody",
        ),
        (vec!["study", "--out", o, "--jobs", "0"], "--jobs 0"),
        (vec!["study", "--out", o, "--set", "nmpc"], "--set nmpc"),
        (
            vec!["study", "--out", o, "--set", "nmpc.horizon_stepz=20"],
            "horizon_stepz",
        ),
        (
            vec!["study", "--out", o, "--set", "nmpc.horizon_steps=fast"],
            "not a TOML value",
        ),
        (
            vec!["study", "--out", o, "--set", "nmpc.horizon_steps=0"],
            "nmpc.horizon_steps = 0",
        ),
    ] {
        let text = rig_refused(&args);
        assert!(text.contains(needle), "{args:?}: {text}");
        assert!(!text.contains("panicked"), "{args:?}: {text}");
    }
    // A refused option wrote nothing.
    assert!(!out.exists(), "a refused study left {}", out.display());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn set_changes_every_run_and_a_resume_with_other_options_is_refused() {
    let d = fresh_dir("rig-study-cli", "set");
    let (base, cf) = (d.join("base"), d.join("cf"));
    study(&base, &[]);
    // Another NMPC horizon: the same plan, other metrics; study.toml records it.
    let set = [
        "--set",
        "nmpc.horizon_steps=20",
        "--set",
        "nmpc.control_horizon_steps=20",
    ];
    study(&cf, &set);
    let (mb, mc) = (metrics(&base), metrics(&cf));
    assert_ne!(mb, mc, "--set changed nothing");
    let key = |m: &str| -> Vec<String> {
        m.lines()
            .map(|l| l.split(',').take(9).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(key(&mb), key(&mc), "--set changed the plan");
    let manifest = std::fs::read_to_string(cf.join("study.toml")).unwrap();
    assert!(
        manifest.contains(r#"set = ["nmpc.horizon_steps=20", "nmpc.control_horizon_steps=20"]"#),
        "{manifest}"
    );
    // The same directory with other options is refused naming study.toml, and the study
    // in it is left as it was.
    let cf_s = cf.to_str().unwrap();
    let mut args = vec!["study", "--out", cf_s];
    args.extend(SMALL);
    let text = rig_refused(&args);
    assert!(
        text.contains("study.toml") && text.contains("other options"),
        "{text}"
    );
    assert_eq!(metrics(&cf), mc);
    // ... and with the same options it resumes (nothing to run).
    let err = study(&cf, &set);
    assert!(err.contains("6 done before, 0 to run"), "{err}");
    std::fs::remove_dir_all(&d).unwrap();
}
