//! `rig sim`: the in-process runs of the `rig` command, as a user types them.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::bin_path;
use std::process::Command;

fn tmp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rig-sim-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn rig_sim_chapter2_writes_the_cases_csv_and_summary() {
    let out = tmp_dir("ch2");
    let o = Command::new(bin_path("rig"))
        .args([
            "sim",
            "chapter2",
            "--case",
            "uncooperative-assistive",
            "--no-plots",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success());
    assert!(stdout.contains("rig sim chapter2: 1 cases"), "{stdout}");
    let case = out.join("uncooperative-assistive");
    for f in ["adaptive.csv", "baseline.csv", "summary.csv"] {
        let text = std::fs::read_to_string(case.join(f)).unwrap();
        assert!(text.lines().count() > 1, "{f} is empty");
    }
    assert!(
        !case.join("figure.png").exists(),
        "--no-plots wrote a figure"
    );
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert!(summary.contains("uncooperative-assistive"), "{summary}");
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn rig_sim_rejects_bad_input_naming_it() {
    for (args, needle) in [
        (vec!["sim", "--scenario", "no-such-case"], "no-such-case"),
        (vec!["sim", "--duration=-2"], "--duration -2"),
        (
            vec!["sim", "chapter2", "--case", "fig-99", "--out", "/tmp/x"],
            "fig-99",
        ),
    ] {
        let o = Command::new(bin_path("rig")).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}
