//! Course and run-plan files: save → load gives the same course bit for bit, and a
//! hand-edited bad file is an error naming the file and the field, never a panic.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{cfg, temp_dir};
use rig_world::{Course, CourseFileError, PlanFileError, RunPlan};

fn course(seed: u64) -> Course {
    Course::generate(&cfg().course, seed).unwrap()
}

#[test]
fn save_then_load_gives_the_same_course_bit_for_bit() {
    let dir = temp_dir("roundtrip");
    for seed in [0, 1, 2, 99, u64::MAX] {
        let c = course(seed);
        let path = dir.join(format!("course-{seed}.toml"));
        c.save(&path).unwrap();
        let back = Course::load(&path).unwrap();
        assert_eq!(back, c, "seed {seed}");
        assert_eq!(back.seed(), seed);
        for (a, b) in c.segments().iter().zip(back.segments()) {
            assert_eq!(a.length_m.to_bits(), b.length_m.to_bits());
            assert_eq!(a.curvature_per_m.to_bits(), b.curvature_per_m.to_bits());
        }
        for (a, b) in c.obstacles().iter().zip(back.obstacles()) {
            assert_eq!(a.station_m.to_bits(), b.station_m.to_bits());
        }
        // The derived geometry is recomputed from the same bits: the same poses.
        let s = 0.37 * c.length_m();
        assert_eq!(c.pose_at(s), back.pose_at(s));
        assert_eq!(back.to_toml_string().unwrap(), c.to_toml_string().unwrap());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Replaces the first line starting with `key =` after the `nth` occurrence of `section`
/// (or in the top level for an empty section).
fn edit(text: &str, section: &str, nth: usize, key: &str, value: &str) -> String {
    let mut out = Vec::new();
    let mut seen = 0usize;
    let mut active = section.is_empty();
    let mut done = false;
    for line in text.lines() {
        if line.trim() == section {
            active = seen == nth;
            seen += 1;
        } else if line.starts_with('[') && !section.is_empty() && line.trim() != section {
            active = false;
        }
        if !done && active && line.starts_with(&format!("{key} =")) {
            out.push(format!("{key} = {value}"));
            done = true;
        } else {
            out.push(line.to_string());
        }
    }
    assert!(done, "{section}[{nth}].{key} not found");
    out.join("\n")
}

#[test]
fn a_bad_course_file_names_the_file_and_the_field() {
    let text = course(1).to_toml_string().unwrap();
    let cases: Vec<(String, &str)> = vec![
        (edit(&text, "", 0, "format_version", "2"), "format_version"),
        (edit(&text, "", 0, "seed", "\"abc\""), "seed"),
        (edit(&text, "", 0, "length_m", "851.0"), "length_m"),
        (edit(&text, "", 0, "road_width_m", "-8.0"), "road_width_m"),
        (
            edit(&text, "", 0, "shoulder_width_m", "nan"),
            "shoulder_width_m",
        ),
        (
            edit(&text, "[[segments]]", 2, "length_m", "-5.0"),
            "segments[2].length_m",
        ),
        (
            edit(&text, "[[segments]]", 1, "curvature_per_m", "0.5"),
            "segments[1].curvature_per_m",
        ),
        (
            edit(&text, "[[segments]]", 3, "length_m", "1e308"),
            "segments[3].length_m",
        ),
        (
            edit(&text, "[[obstacles]]", 3, "station_m", "9999.0"),
            "obstacles[3].station_m",
        ),
        (
            edit(&text, "[[obstacles]]", 4, "station_m", "1.0"),
            "obstacles[4].station_m",
        ),
        (
            edit(&text, "[[obstacles]]", 0, "station_m", "\"x\""),
            "station_m",
        ),
        (text.replace("visibility_m = 40.0\n", ""), "visibility_m"),
        (
            text.replace("visibility_m = 40.0\n", "visibility_m = 40.0\ncolour = 1\n"),
            "colour",
        ),
    ];
    for (bad, field) in cases {
        let e = Course::from_toml_str(&bad, "hand-edited.toml").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("hand-edited.toml"), "{field}: {msg}");
        assert!(msg.contains(field), "{field}: {msg}");
        if let Some(f) = e.field() {
            assert_eq!(f, field, "{msg}");
        }
    }
    // A hand-made course whose road runs over itself: four left U-bends.
    let mut looped = String::from(
        "format_version = 1\nseed = \"0\"\nlength_m = 400.0\nroad_width_m = 8.0\nshoulder_width_m = 6.0\nobstacle_diameter_m = 2.0\nobstacle_height_m = 0.5\nvisibility_m = 40.0\nself_clearance_m = 5.0\nobstacles = []\n",
    );
    let r: f64 = 20.0;
    let arc = r * std::f64::consts::FRAC_PI_2;
    let straight = (400.0 - 4.0 * arc) / 4.0;
    for _ in 0..4 {
        looped.push_str(&format!("[[segments]]\nlength_m = {straight}\ncurvature_per_m = 0.0\n[[segments]]\nlength_m = {arc}\ncurvature_per_m = {}\n", 1.0 / r));
    }
    let e = Course::from_toml_str(&looped, "loop.toml").unwrap_err();
    assert!(matches!(e, CourseFileError::Geometry { .. }), "{e}");
    assert!(
        e.to_string().contains("loop.toml") && e.to_string().contains("overlaps itself"),
        "{e}"
    );
}

#[test]
fn no_truncation_or_byte_flip_of_a_course_file_panics() {
    let text = course(2).to_toml_string().unwrap();
    let bytes = text.as_bytes();
    for cut in (0..bytes.len()).step_by(17) {
        let t = String::from_utf8_lossy(&bytes[..cut]);
        let _ = Course::from_toml_str(&t, "cut.toml");
    }
    for i in (0..bytes.len()).step_by(13) {
        let mut b = bytes.to_vec();
        b[i] = if b[i] == b'9' { b'-' } else { b'9' };
        let _ = Course::from_toml_str(&String::from_utf8_lossy(&b), "flip.toml");
    }
}

#[test]
fn a_missing_file_names_it() {
    let e = Course::load(std::path::Path::new("/nonexistent/course.toml")).unwrap_err();
    assert!(matches!(e, CourseFileError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/course.toml"), "{e}");
    let e = RunPlan::load(std::path::Path::new("/nonexistent/plan.toml")).unwrap_err();
    assert!(matches!(e, PlanFileError::Io { .. }));
}

#[test]
fn save_then_load_gives_the_same_run_plan_and_bad_plans_name_their_field() {
    let c = cfg();
    let course = course(5);
    let plan = RunPlan::new(&course, &c.protocol, 77).unwrap();
    let dir = temp_dir("plan");
    let path = dir.join("plan.toml");
    plan.save(&path).unwrap();
    let back = RunPlan::load(&path).unwrap();
    assert_eq!(back, plan);
    back.check_against(&course, &c.protocol).unwrap();
    let text = plan.to_toml_string().unwrap();
    let first_coop = plan.obstacles.iter().position(|o| o.cooperative).unwrap();
    let cases: Vec<(String, &str)> = vec![
        (edit(&text, "", 0, "format_version", "7"), "format_version"),
        (edit(&text, "", 0, "run_seed", "\"-1\""), "run_seed"),
        (edit(&text, "", 0, "course_seed", "5"), "course_seed"),
        (
            edit(&text, "[[obstacles]]", 2, "index", "5"),
            "obstacles[2].index",
        ),
        (
            edit(&text, "[[obstacles]]", 3, "station_m", "-1.0"),
            "obstacles[3].station_m",
        ),
        (
            edit(&text, "[[obstacles]]", first_coop, "cooperative", "false"),
            "cooperative",
        ),
        (
            edit(&text, "[[obstacles]]", 0, "grip", "\"medium\""),
            "grip",
        ),
        (
            edit(&text, "[[obstacles]]", 0, "human_side", "\"up\""),
            "human_side",
        ),
    ];
    for (bad, field) in cases {
        let e = RunPlan::from_toml_str(&bad, "plan-edited.toml").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("plan-edited.toml") && msg.contains(field),
            "{field}: {msg}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
