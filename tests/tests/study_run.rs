//! A chapter-3 study run (`--scenario study-run`, seed §3.2): the same streams in one
//! process (`rig sim`) and as separate processes (`rig up`, lock-step), the recording enough
//! to reproduce the vehicle's path, the scheme in force on the impedance topic, and a
//! simulated participant alone (automation off) passing every obstacle on its instructed side.
//! Timeouts bound a hang only; nothing asserts how fast anything ran.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::Scenario;
use rig_runner::InProcessRig;
use rig_tests::{TestDomain, bin_path, shm_files};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp_dir(tag: &str) -> PathBuf {
    rig_tests::fresh_dir("rig-study", tag)
}

/// A CSV file as columns (name → values; `true`/`false` as 1/0).
fn columns(path: &Path) -> HashMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let mut cols: HashMap<String, Vec<f64>> =
        header.iter().map(|h| (h.clone(), Vec::new())).collect();
    for l in lines {
        for (h, v) in header.iter().zip(l.split(',')) {
            let x = match v {
                "true" => 1.0,
                "false" => 0.0,
                _ => v.parse::<f64>().unwrap(),
            };
            cols.get_mut(h).unwrap().push(x);
        }
    }
    cols
}

const SECONDS: &str = "20";

/// The metrics' track sample of one in-process step of a study run.
fn track_sample(r: &rig_runner::StepRecord) -> rig_study::TrackSample {
    let w = r
        .world
        .expect("a study run publishes its world every cycle");
    rig_supervisor::offline::metrics::track_sample(
        &w,
        r.state.sensor_torque_nm,
        r.sample.grip_force_n,
    )
}

/// The metrics of a track of `scenario`'s study.
fn metrics_of(
    cfg: &rig_config::RigConfig,
    scenario: &Scenario,
    track: &[rig_study::TrackSample],
) -> Vec<rig_study::ObstacleMetrics> {
    let files = rig_world::StudyFiles::load(cfg, scenario).unwrap();
    rig_study::obstacle_metrics(
        &files.course,
        &files.plan,
        &rig_study::MetricsGeometry::from_config(cfg),
        track,
    )
    .unwrap()
}

#[test]
fn a_study_run_is_bit_identical_in_one_process_and_many_and_its_recording_reproduces_the_path() {
    let domain = TestDomain::new("study");
    let (rec, sim) = (tmp_dir("study-rec"), tmp_dir("study-sim"));
    let out = Command::new(bin_path("rig"))
        .args(["up", "--domain", domain.name(), "--no-socketcand"])
        .args(["--scenario", "study-run", "--clock", "lock-step"])
        .args(["--duration", SECONDS, "--record", rec.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "rig up failed: {stdout}");
    assert!(stdout.contains("lock-step run completed"), "{stdout}");
    assert!(
        shm_files(domain.name()).is_empty(),
        "left in /dev/shm: {:?}",
        shm_files(domain.name())
    );
    let st = Command::new(bin_path("rig"))
        .args(["sim", "--scenario", "study-run", "--duration", SECONDS])
        .args(["--out", sim.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(st.success());
    for file in ["rig_state.csv", "world_state.csv"] {
        let a = std::fs::read(rec.join(file)).unwrap();
        assert_eq!(
            a,
            std::fs::read(sim.join(file)).unwrap(),
            "{file}: multi-process and in-process study runs differ"
        );
    }

    // The recording alone reproduces the vehicle's path: the plant's world stepped with the
    // recorded θ_S at the recorded times gives the recorded poses, bit for bit.
    let scenario = Scenario::shipped("study-run").unwrap();
    let cfg = scenario.rig_config(&scenario.name).unwrap();
    let files = rig_world::StudyFiles::load(&cfg, &scenario).unwrap();
    let mut world = rig_plant::world::StudyWorld::new(&cfg, files.course, files.plan).unwrap();
    let state = columns(&rec.join("rig_state.csv"));
    let w = columns(&rec.join("world_state.csv"));
    let n = w["seq"].len();
    assert_eq!(n, 20_000, "one world state per cycle");
    assert_eq!(state["seq"].len(), n);
    let mut last_t = None;
    for k in 0..n {
        let t = w["t_ns"][k];
        assert_eq!(state["t_ns"][k], t, "row {k}: the same cycle");
        let dt = last_t.map_or(0.0, |l: f64| (t - l) * 1e-9);
        last_t = Some(t);
        let s = world.step(dt, state["column_angle_rad"][k]);
        for (name, got) in [
            ("vehicle_x_m", s.pose.x),
            ("vehicle_y_m", s.pose.y),
            ("vehicle_heading_rad", s.pose.heading),
            ("station_m", s.station_m),
        ] {
            // The CSV writes shortest round-trip decimals: parsing gives the bits back.
            assert_eq!(got.to_bits(), w[name][k].to_bits(), "row {k}: {name}");
        }
    }
    // The recording replays bit-identically (the plant's world phase included).
    let replay = Command::new(bin_path("rig"))
        .args(["replay", rec.to_str().unwrap(), "--verify"])
        .output()
        .unwrap();
    assert!(
        replay.status.success(),
        "rig replay --verify: {}",
        String::from_utf8_lossy(&replay.stdout)
    );
    // The vehicle moved along the course at the configured speed.
    let travelled = w["station_m"][n - 1] - w["station_m"][0];
    let want = cfg.vehicle.speed_m_per_s * 19.999;
    // Along the road, a little less than the path (the swerves around the obstacles).
    assert!(
        travelled <= want + 0.05 && travelled > 0.95 * want,
        "travelled {travelled} m along the road, the path is {want} m"
    );
    // The scheme in force is on the impedance topic: assistive, with its weights.
    let imp = columns(&rec.join("impedance.csv"));
    let wts = cfg
        .nmpc
        .schemes
        .weights(rig_config::SharingScheme::Assistive);
    assert!(!imp["scheme"].is_empty());
    let code = f64::from(rig_contract::SchemeCode::Assistive as u8);
    assert!(imp["scheme"].iter().all(|c| *c == code), "scheme in force");
    for (col, want) in [
        ("weights[0]", wts.track_driver),
        ("weights[1]", wts.track_automation),
        ("weights[2]", wts.differential_torque),
    ] {
        assert!(imp[col].iter().all(|w| *w == want), "{col} = {want}");
    }
    // θ_A on the impedance topic is the world's pursuit (what the plant then applies).
    assert!(
        imp["intent_rad"].iter().any(|a| a.abs() > 1e-3),
        "θ_A never moved"
    );
    // `rig metrics` on the recording alone gives the metrics of the in-process run's track
    // (the same streams), row for row.
    let csv = rec.join("metrics.csv");
    let st = Command::new(bin_path("rig"))
        .args([
            "metrics",
            rec.to_str().unwrap(),
            "--out",
            csv.to_str().unwrap(),
        ])
        .status()
        .unwrap();
    assert!(st.success());
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert_eq!(rows[0], rig_study::CSV_HEADER);
    let mut rig = InProcessRig::new(&Scenario {
        duration_s: 20.0,
        ..scenario.clone()
    })
    .unwrap();
    let mut track = Vec::new();
    rig.run(|r| track.push(track_sample(r)));
    let m = metrics_of(&cfg, &scenario, &track);
    assert!(m.len() >= 3, "20 s pass {} obstacles' windows", m.len());
    assert_eq!(rows.len(), m.len() + 1);
    let name = rec.to_str().unwrap();
    for (row, o) in rows[1..].iter().zip(&m) {
        assert_eq!(*row, rig_study::csv_row(name, "sim-001", "assistive", o));
    }
    for d in [rec, sim] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// The study-run scenario with the automation switched off (a fixed zero impedance).
fn participant_alone() -> Scenario {
    let text = std::fs::read_to_string(
        rig_tests::workspace_root().join("rig-config/scenarios/study-run.toml"),
    )
    .unwrap()
    .replace(
        "host.modulator.policy = \"nmpc\"",
        "host.modulator.policy = \"fixed\"\nautomation.initial_damping_nms_per_rad = 0.0\nautomation.initial_stiffness_nm_per_rad = 0.0",
    )
    .replace(
        "automation.min_damping_nms_per_rad = 0.2",
        "automation.min_damping_nms_per_rad = 0.0",
    )
    .replace(
        "host.plant.fallback_damping_nms_per_rad = 0.2",
        "host.plant.fallback_damping_nms_per_rad = 0.0",
    );
    assert!(text.contains("initial_damping_nms_per_rad = 0.0"));
    Scenario::from_toml_str(&text, "participant-alone").unwrap()
}

#[test]
fn a_simulated_participant_alone_passes_every_obstacle_on_its_instructed_side() {
    let scenario = participant_alone();
    let cfg = scenario.rig_config(&scenario.name).unwrap();
    let files = rig_world::StudyFiles::load(&cfg, &scenario).unwrap();
    let course = files.course;
    let obstacles = course.obstacles().to_vec();
    let mut rig = InProcessRig::new(&scenario).unwrap();
    // Closest approach of the vehicle's centre of gravity to each obstacle, with the lateral
    // offset there.
    let mut closest = vec![(f64::INFINITY, 0.0); obstacles.len()];
    let mut finished = false;
    let mut track = Vec::new();
    rig.run(|r| {
        track.push(track_sample(r));
        let w = r
            .world
            .expect("a study run publishes its world every cycle");
        assert!(r.state.automation_torque_nm.abs() < 1e-12);
        for (i, o) in obstacles.iter().enumerate() {
            let c = course.point_at(o.station_m);
            let d = ((w.vehicle_x_m - c.x).powi(2) + (w.vehicle_y_m - c.y).powi(2)).sqrt();
            if d < closest[i].0 {
                closest[i] = (d, w.lateral_offset_m);
            }
        }
        finished |= w.finished;
    });
    assert!(finished, "the run reached the course's end");
    // The metrics agree: no hit, every obstacle passed on the instructed side.
    let m = metrics_of(&cfg, &scenario, &track);
    assert_eq!(m.len(), obstacles.len());
    for (o, p) in m.iter().zip(&files.plan.obstacles) {
        assert!(!o.hit, "obstacle {}: a hit", o.index);
        assert_eq!(o.passed_side(), p.human_side, "obstacle {}", o.index);
        assert!(o.rms_lateral_m.is_some() && o.safe_approach_m.is_some());
    }
    let clearance = course.obstacle_radius_m() + 0.5 * cfg.pursuit.footprint_width_m;
    for (i, p) in files.plan.obstacles.iter().enumerate() {
        let (d, lateral) = closest[i];
        println!(
            "obstacle {i}: asked {:?}, passed at {lateral:+.2} m, closest {d:.2} m",
            p.human_side
        );
        let left = lateral > 0.0;
        assert_eq!(
            left,
            p.human_side == rig_config::Side::Left,
            "obstacle {i}: passed on the other side ({lateral:+.2} m)"
        );
        assert!(
            d > clearance,
            "obstacle {i}: {d:.2} m from its centre, clearance {clearance}"
        );
    }
}

#[test]
fn an_adaptive_study_run_needs_the_participants_grip_calibration_and_then_uses_it() {
    let dir = tmp_dir("adaptive");
    let text = std::fs::read_to_string(
        rig_tests::workspace_root().join("rig-config/scenarios/study-run.toml"),
    )
    .unwrap()
    .replace("scheme = \"assistive\"", "scheme = \"adaptive\"")
    .replace("[study]\n", "[study]\ncalibrations = \"cal\"\n");
    assert!(text.contains("calibrations = \"cal\"") && text.contains("\"adaptive\""));
    let file = dir.join("adaptive.toml");
    std::fs::write(&file, &text).unwrap();
    // Without the calibration: refused, naming the participant and the store.
    let out = Command::new(bin_path("rig"))
        .args([
            "sim",
            "--scenario",
            file.to_str().unwrap(),
            "--duration",
            "1",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "ran without a calibration");
    assert!(err.contains("sim-001") && err.contains("cal"), "{err}");
    // `--scheme adaptive` on a study without a store: refused on the command line too.
    let out = Command::new(bin_path("rig"))
        .args(["sim", "--scenario", "study-run", "--scheme", "adaptive"])
        .args(["--duration", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("study.calibrations"),
        "{err}"
    );
    // Without a store at all: refused at the scenario's check.
    let no_store = text.replace("calibrations = \"cal\"\n", "");
    let e = Scenario::from_toml_str(&no_store, "adaptive-without-store").unwrap_err();
    assert!(e.to_string().contains("calibrations"), "{e}");
    // The simulated participant's calibration, stored; then the run uses it.
    let st = Command::new(bin_path("rig"))
        .args(["participant", "calibrate", "--store"])
        .arg(dir.join("cal"))
        .args(["--population", "seed-ch3", "--index", "0", "--seed", "1"])
        .status()
        .unwrap();
    assert!(st.success());
    let scenario = Scenario::load(&file).unwrap();
    let cfg = scenario.rig_config(&scenario.name).unwrap();
    let p = rig_emu::Population::shipped("seed-ch3")
        .unwrap()
        .draw_one(1, 0);
    let (relaxed, max) = p.calibration_n();
    assert_eq!(
        (cfg.grip.calibration_min_n, cfg.grip.calibration_max_n),
        (relaxed, max)
    );
    let sim = dir.join("out");
    let st = Command::new(bin_path("rig"))
        .args([
            "sim",
            "--scenario",
            file.to_str().unwrap(),
            "--duration",
            "5",
        ])
        .arg("--out")
        .arg(&sim)
        .status()
        .unwrap();
    assert!(st.success());
    let imp = columns(&sim.join("impedance.csv"));
    let code = f64::from(rig_contract::SchemeCode::Adaptive as u8);
    assert!(imp["scheme"].iter().all(|c| *c == code));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--clock real-time`: the participant steers by the world states the plant publishes on
/// the wall clock (the emulator reads the newest each cycle). What the run achieves in
/// real time depends on the host (a noisy one trips the safety timeouts, docs/safety.md):
/// only that the world flows from the plant to the participant and into the recording is
/// asserted.
#[test]
fn a_real_time_study_run_feeds_the_world_to_the_participant_and_the_recording() {
    let domain = TestDomain::new("study-rt");
    let rec = tmp_dir("study-rt");
    let out = Command::new(bin_path("rig"))
        .args(["up", "--domain", domain.name(), "--no-socketcand"])
        .args(["--scenario", "study-run", "--clock", "real-time"])
        .args(["--duration", "3", "--record", rec.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "rig up failed: {stdout}");
    assert!(stdout.contains("duration elapsed"), "{stdout}");
    // The services' own lines go to the supervisor's stderr.
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    let seen: u64 = stderr
        .split("the simulated participant saw ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no participant line: {stderr}"));
    assert!(
        seen > 100,
        "the participant saw only {seen} world states in 3 s"
    );
    let w = columns(&rec.join("world_state.csv"));
    let station = &w["station_m"];
    assert!(
        station.len() > 100,
        "{} world states recorded",
        station.len()
    );
    assert!(
        station.windows(2).all(|p| p[1] >= p[0]),
        "the vehicle went backwards"
    );
    assert!(
        station[station.len() - 1] > station[0],
        "the vehicle did not move"
    );
    assert!(
        shm_files(domain.name()).is_empty(),
        "left in /dev/shm: {:?}",
        shm_files(domain.name())
    );
    let _ = std::fs::remove_dir_all(rec);
}
