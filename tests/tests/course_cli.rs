//! `rig course` (issue #15, item 1): a course generated from a seed is saved, a run plan
//! shuffled onto it, both checked and drawn as a PNG; the same seed gives the same file; a
//! plan for another course, a damaged course file and a missing file are refused, naming the
//! file and what is wrong.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{rig_ok as ok, rig_refused as refused};

fn tmp_dir(tag: &str) -> std::path::PathBuf {
    rig_tests::fresh_dir("rig-course", tag)
}

#[test]
fn a_course_and_its_run_plan_are_generated_checked_and_drawn() {
    let d = tmp_dir("ok");
    let p = |f: &str| d.join(f).display().to_string();
    let out = ok(&["course", "generate", "--seed", "7", "--out", &p("a.toml")]);
    assert!(
        out.contains("850.000 m, 5 left and 5 right turns, 10 obstacles"),
        "{out}"
    );
    ok(&["course", "generate", "--seed", "7", "--out", &p("b.toml")]);
    ok(&["course", "generate", "--seed", "8", "--out", &p("c.toml")]);
    let read = |f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(
        read("a.toml"),
        read("b.toml"),
        "same seed, same course file"
    );
    assert_ne!(read("a.toml"), read("c.toml"));

    ok(&[
        "course",
        "plan",
        "--course",
        &p("a.toml"),
        "--run-seed",
        "3",
        "--out",
        &p("plan.toml"),
    ]);
    let out = ok(&["course", "check", &p("a.toml"), "--plan", &p("plan.toml")]);
    assert!(out.contains("valid for this course"), "{out}");
    let out = ok(&[
        "course",
        "draw",
        &p("a.toml"),
        "--plan",
        &p("plan.toml"),
        "--out",
        &p("a.png"),
    ]);
    assert!(out.contains("smallest footprint-to-obstacle gap"), "{out}");
    let png = read("a.png");
    assert!(
        png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 1000,
        "a PNG"
    );

    // A course made under other dimensions than the configuration's.
    std::fs::write(
        d.join("wide.toml"),
        "preset = \"seed-ch2-assistive\"\n[course]\nroad_width_m = 9.0\n",
    )
    .unwrap();
    let out = refused(&["course", "check", &p("a.toml"), "--config", &p("wide.toml")]);
    assert!(
        out.contains("a.toml") && out.contains("road_width_m = 8") && out.contains("= 9"),
        "{out}"
    );
    // A plan made for another course.
    let out = refused(&["course", "check", &p("c.toml"), "--plan", &p("plan.toml")]);
    assert!(
        out.contains("plan.toml") && out.contains("course seed 7") && out.contains("seed 8"),
        "{out}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn damaged_or_missing_course_files_are_refused_naming_the_file() {
    let d = tmp_dir("bad");
    let p = |f: &str| d.join(f).display().to_string();
    std::fs::write(d.join("empty.toml"), "x = 1\n").unwrap();
    let out = refused(&["course", "check", &p("empty.toml")]);
    assert!(
        out.contains("empty.toml") && out.contains("format_version"),
        "{out}"
    );
    ok(&["course", "generate", "--seed", "2", "--out", &p("c.toml")]);
    let text_of = std::fs::read_to_string(d.join("c.toml")).unwrap();
    std::fs::write(d.join("cut.toml"), &text_of[..text_of.len() / 2]).unwrap();
    let out = refused(&["course", "draw", &p("cut.toml"), "--out", &p("x.png")]);
    assert!(out.contains("cut.toml"), "{out}");
    assert!(
        !d.join("x.png").exists(),
        "nothing drawn from a damaged file"
    );
    let out = refused(&["course", "draw", &p("missing.toml"), "--out", &p("x.png")]);
    assert!(out.contains("missing.toml"), "{out}");
    std::fs::remove_dir_all(&d).unwrap();
}
