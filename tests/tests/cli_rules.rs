//! The command line's rules for inputs and empty domains (issue #12, item 5):
//!
//! - "Nothing runs here": `rig down` exits 0 (what it asks for, no rig on the domain, holds);
//!   `rig status`, `rig estop`, `rig reset` and `rig inject` exit 1 (they need a rig).
//! - A lock-step `rig up --duration` shorter than one cycle, or longer than a day, is refused
//!   with a sentence before anything starts.
//! - `rig config check` names the file, the key, the value and the range of a bad value.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{TestDomain, run_rig};

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn on_an_empty_domain_down_succeeds_and_the_commands_that_need_a_rig_fail() {
    let d = TestDomain::new("empty");
    let out = run_rig(&["down", "--domain", d.name()]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    for args in [
        vec!["status", "--domain", d.name()],
        vec!["estop", "--domain", d.name(), "--timeout", "0.2"],
        vec!["reset", "--domain", d.name(), "--timeout", "0.2"],
        vec![
            "inject",
            "--domain",
            d.name(),
            "--kind",
            "kill",
            "--service",
            "plant",
        ],
    ] {
        let out = run_rig(&args);
        assert_eq!(
            out.status.code(),
            Some(1),
            "rig {}: {}",
            args[0],
            text(&out)
        );
        assert!(
            text(&out).contains(d.name()),
            "rig {} names the domain: {}",
            args[0],
            text(&out)
        );
    }
    d.finish();
}

#[test]
fn a_duration_shorter_than_a_cycle_or_longer_than_a_day_is_refused_before_the_start() {
    let d = TestDomain::new("dur");
    for (dur, says) in [
        ("1e-9", "shorter than one lock-step cycle"),
        ("1e30", "at most 86400 s"),
    ] {
        let out = run_rig(&[
            "up",
            "--domain",
            d.name(),
            "--clock",
            "lock-step",
            "--duration",
            dur,
        ]);
        let t = text(&out);
        assert!(!out.status.success(), "--duration {dur}: {t}");
        assert!(t.contains(says), "--duration {dur}: {t}");
        assert!(!t.contains("rig: starting"), "nothing started: {t}");
    }
    d.finish();
}

#[test]
fn config_check_names_file_key_value_and_range() {
    let dir = std::env::temp_dir().join(format!("rig-cli-rules-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("lab.toml");
    std::fs::write(
        &file,
        "preset = \"seed-ch2-assistive\"\n[vehicle]\nmass_kg = 1e308\n",
    )
    .unwrap();
    let out = run_rig(&["config", "check", file.to_str().unwrap()]);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    for part in ["lab.toml", "vehicle.mass_kg", "1e308", "in [100, 50000]"] {
        assert!(t.contains(part), "names {part}: {t}");
    }
    std::fs::write(&file, "preset = \"seed-ch2-assistive\"\n").unwrap();
    let out = run_rig(&["config", "check", file.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let _ = std::fs::remove_dir_all(&dir);
}
