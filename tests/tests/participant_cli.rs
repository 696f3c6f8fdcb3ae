//! `rig participant` (issue #15, item 4): a participant's grip calibration (G_f,min and
//! G_f,max of seed Eq. 3.3) is stored with the participant's id, entered by the experimenter
//! or taken from a simulated participant, and shown; an existing calibration is kept unless
//! `--force`; bad values are refused naming the field, a missing calibration naming the id
//! and the store, a file holding another participant's calibration naming both ids.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::{CalibrationMethod, CalibrationStore};
use rig_emu::participant::Population;
use rig_tests::run_rig;

use rig_tests::{output_text as text, rig_ok as ok, rig_refused as refused};

/// `rig participant calibrate --store STORE --population P --index I --seed S`, plus `extra`.
fn simulated<'a>(
    store: &'a str,
    population: &'a str,
    index: &'a str,
    seed: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut v = vec![
        "participant",
        "calibrate",
        "--store",
        store,
        "--population",
        population,
        "--index",
        index,
        "--seed",
        seed,
    ];
    v.extend_from_slice(extra);
    v
}

/// Enters a calibration of 5 N and 60 N for `id` into the store `s`.
fn enter(s: &str, id: &str) -> String {
    ok(&[
        "participant",
        "calibrate",
        "--store",
        s,
        "--id",
        id,
        "--relaxed-n",
        "5",
        "--max-n",
        "60",
    ])
}

fn tmp_dir(tag: &str) -> std::path::PathBuf {
    rig_tests::fresh_dir("rig-participant", tag)
}

#[test]
fn entered_and_simulated_calibrations_are_written_and_shown() {
    let d = tmp_dir("ok");
    let store_dir = d.join("store");
    let s = store_dir.display().to_string();
    let store = CalibrationStore::new(&store_dir);

    // Entered by the experimenter.
    let out = ok(&[
        "participant",
        "calibrate",
        "--store",
        &s,
        "--id",
        "P07",
        "--relaxed-n",
        "4.5",
        "--max-n",
        "62.25",
        "--source",
        "trial tests, session 1",
    ]);
    assert!(out.contains("wrote") && out.contains("P07.toml"), "{out}");
    let c = store.load("P07").unwrap();
    assert_eq!(
        (c.relaxed_grip_n, c.max_grip_n, c.method),
        (4.5, 62.25, CalibrationMethod::Entered)
    );
    assert_eq!(c.source.as_deref(), Some("trial tests, session 1"));
    let out = ok(&["participant", "show", "--store", &s, "--id", "P07"]);
    for want in [
        "participant P07",
        "G_f,min = 4.5 N",
        "G_f,max = 62.25 N",
        "method: entered",
        "source: trial tests, session 1",
    ] {
        assert!(out.contains(want), "{want}: {out}");
    }

    // A simulated participant: the drawn participant's id and calibration, bit for bit.
    let drawn = Population::shipped("seed-ch3").unwrap().draw_one(7, 2);
    assert_eq!(drawn.id, "sim-003");
    let (relaxed, max) = drawn.calibration_n();
    let out = ok(&simulated(&s, "seed-ch3", "2", "7", &[]));
    assert!(out.contains("sim-003.toml"), "{out}");
    let c = store.load("sim-003").unwrap();
    assert_eq!(c.method, CalibrationMethod::Simulated);
    assert_eq!(c.relaxed_grip_n.to_bits(), relaxed.to_bits());
    assert_eq!(c.max_grip_n.to_bits(), max.to_bits());
    let src = c.source.unwrap();
    assert!(
        src.contains("seed-ch3") && src.contains("seed 7") && src.contains("index 2"),
        "{src}"
    );
    let out = ok(&["participant", "show", "--store", &s, "--id", "sim-003"]);
    assert!(
        out.contains("method: simulated")
            && out.contains(&format!("G_f,min = {} N", rig_config::fmt_num(relaxed))),
        "{out}"
    );

    // From a population file, with the drawn id given: the same participant.
    let pop_file = d.join("pop.toml");
    Population::shipped("seed-ch3")
        .unwrap()
        .save(&pop_file)
        .unwrap();
    let p = pop_file.display().to_string();
    ok(&simulated(
        &d.join("other").display().to_string(),
        &p,
        "2",
        "7",
        &["--id", "sim-003"],
    ));
    let c = CalibrationStore::new(d.join("other"))
        .load("sim-003")
        .unwrap();
    assert_eq!(c.max_grip_n.to_bits(), max.to_bits());
    assert!(c.source.unwrap().contains("pop.toml"));
    // Another --id than the drawn participant's is refused, naming both.
    let out = refused(&simulated(&s, &p, "2", "7", &["--id", "p1"]));
    assert!(out.contains("--id p1") && out.contains("sim-003"), "{out}");
    assert!(!store_dir.join("p1.toml").exists());

    // A second calibration of the same participant: refused without --force, file kept.
    let before = std::fs::read(store_dir.join("P07.toml")).unwrap();
    let again = [
        "participant",
        "calibrate",
        "--store",
        &s,
        "--id",
        "P07",
        "--relaxed-n",
        "5",
        "--max-n",
        "70",
    ];
    let out = refused(&again);
    assert!(
        out.contains("P07.toml") && out.contains("exists already") && out.contains("--force"),
        "{out}"
    );
    assert_eq!(std::fs::read(store_dir.join("P07.toml")).unwrap(), before);
    let out = refused(&simulated(&s, "seed-ch3", "2", "8", &[]));
    assert!(
        out.contains("sim-003.toml") && out.contains("exists already"),
        "{out}"
    );
    let mut forced = again.to_vec();
    forced.push("--force");
    ok(&forced);
    let c = store.load("P07").unwrap();
    assert_eq!((c.relaxed_grip_n, c.max_grip_n), (5.0, 70.0));
    assert_eq!(c.source, None);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn bad_values_are_refused_naming_the_field() {
    let d = tmp_dir("bad");
    let s = d.display().to_string();
    for (relaxed, max, says) in [
        ("-1", "60", vec!["relaxed_grip_n = -1", "in [0, 500]"]),
        ("5", "501", vec!["max_grip_n = 501", "in [0, 500]"]),
        ("5", "NaN", vec!["max_grip_n = NaN"]),
        ("5", "inf", vec!["max_grip_n = inf"]),
        (
            "30",
            "20",
            vec!["max_grip_n = 20", "above relaxed_grip_n = 30"],
        ),
    ] {
        let out = refused(&[
            "participant",
            "calibrate",
            "--store",
            &s,
            "--id",
            "p1",
            "--relaxed-n",
            relaxed,
            "--max-n",
            max,
        ]);
        for w in says {
            assert!(out.contains(w), "{relaxed} {max}: {w}: {out}");
        }
    }
    for id in ["a/b", "../x", "", "p.1", &"x".repeat(33)] {
        let out = refused(&[
            "participant",
            "calibrate",
            "--store",
            &s,
            "--id",
            id,
            "--relaxed-n",
            "5",
            "--max-n",
            "60",
        ]);
        assert!(
            out.contains(&format!("--id {id:?}")) && out.contains("1 to 32 characters"),
            "{out}"
        );
    }
    let out = refused(&simulated(&s, "nobody", "0", "1", &[]));
    assert!(
        out.contains("--population nobody") && out.contains("seed-ch3"),
        "{out}"
    );
    // Neither way of calibrating, or half of one: a usage error (exit 2).
    for args in [
        vec!["participant", "calibrate", "--store", &s, "--id", "p1"],
        vec![
            "participant",
            "calibrate",
            "--store",
            &s,
            "--id",
            "p1",
            "--relaxed-n",
            "5",
        ],
        vec![
            "participant",
            "calibrate",
            "--store",
            &s,
            "--population",
            "seed-ch3",
            "--index",
            "0",
        ],
    ] {
        let o = run_rig(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
    }
    let left: Vec<_> = std::fs::read_dir(&d).unwrap().collect();
    assert!(left.is_empty(), "nothing written: {left:?}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_missing_calibration_is_refused_naming_the_id_and_the_store() {
    let d = tmp_dir("missing");
    let s = d.display().to_string();
    enter(&s, "p1");
    let out = refused(&["participant", "show", "--store", &s, "--id", "p2"]);
    assert!(
        out.contains("no grip calibration for participant p2")
            && out.contains(&format!("in the store {s}"))
            && out.contains(&format!("rig participant calibrate --store {s} --id p2")),
        "{out}"
    );
    let nowhere = d.join("nowhere").display().to_string();
    let out = refused(&["participant", "show", "--store", &nowhere, "--id", "p1"]);
    assert!(
        out.contains(&nowhere) && out.contains("does not exist"),
        "{out}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_file_holding_another_participants_calibration_is_refused() {
    let d = tmp_dir("mismatch");
    let s = d.display().to_string();
    enter(&s, "p1");
    std::fs::copy(d.join("p1.toml"), d.join("p2.toml")).unwrap();
    let out = refused(&["participant", "show", "--store", &s, "--id", "p2"]);
    assert!(
        out.contains("p2.toml") && out.contains("participant = \"p1\"") && out.contains("\"p2\""),
        "{out}"
    );
    // A damaged file is refused naming the file and the field.
    let t = std::fs::read_to_string(d.join("p1.toml")).unwrap();
    std::fs::write(d.join("p1.toml"), t.replace("60.0", "6.0e3")).unwrap();
    let out = refused(&["participant", "show", "--store", &s, "--id", "p1"]);
    assert!(
        out.contains("p1.toml") && out.contains("max_grip_n = 6000"),
        "{out}"
    );
    std::fs::write(
        d.join("p1.toml"),
        t.replace("method = \"entered\"", "method = \"guessed\""),
    )
    .unwrap();
    let out = refused(&["participant", "show", "--store", &s, "--id", "p1"]);
    assert!(out.contains("p1.toml") && out.contains("method"), "{out}");
    std::fs::remove_dir_all(&d).unwrap();
}
