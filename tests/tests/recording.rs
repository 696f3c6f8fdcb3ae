//! Recording through the rig command (issue #4): `rig up --clock lock-step --record DIR`
//! records every topic and the CAN traffic without loss; the exported rig_state.csv equals
//! `rig sim`'s; `rig replay --verify` passes on the recording and names the first
//! divergence when a modulator parameter changes; cantools decodes the exported candump log
//! with the rig's DBC to the values the Rust codecs decode.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{TestDomain, python, workspace_root};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};

fn rig(args: &[&str]) -> Output {
    rig_tests::run_rig(args)
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Frame counts per message name and the SteeringState sums, decoded by rig-protocol.
fn decode_with_rust(log: &Path) -> (BTreeMap<String, u64>, i64, f64) {
    let text = std::fs::read_to_string(log).unwrap();
    let mut counts = BTreeMap::new();
    let (mut enc, mut torque) = (0i64, 0f64);
    for line in text.lines() {
        let frame = line.split_whitespace().nth(2).unwrap();
        let (id, data) = frame.split_once('#').unwrap();
        let id = u16::from_str_radix(id, 16).unwrap();
        let bytes: Vec<u8> = (0..data.len() / 2)
            .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16).unwrap())
            .collect();
        let f = rig_can::CanFrame::standard(id, &bytes).unwrap();
        let (msg, _) = rig_protocol::decode_any(f.id(), f.data()).unwrap();
        let name = match &msg {
            rig_protocol::Message::EStop(_) => "EStop_Host".to_string(),
            rig_protocol::Message::MotorState(_) => "MotorState".into(),
            rig_protocol::Message::SteeringState(s) => {
                enc += i64::from(s.encoder_count);
                torque += s.torque_nm;
                "SteeringState".into()
            }
            rig_protocol::Message::GripForce(_) => "GripForce".into(),
            rig_protocol::Message::MotorCommand(_) => "MotorCommand".into(),
            rig_protocol::Message::Heartbeat(h) => format!("Heartbeat_{:?}", h.node),
        };
        *counts.entry(name).or_insert(0u64) += 1;
    }
    (counts, enc, torque)
}

#[test]
fn a_lock_step_recording_is_lossless_exports_replays_and_decodes_with_cantools() {
    let domain = TestDomain::new("rec");
    let root = std::env::temp_dir().join(format!("rig-rec-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = root.join("run");
    let sim = root.join("sim");
    let up = rig_tests::record_lockstep_run(&domain, "1", &run);
    let text = stdout(&up);
    assert!(
        text.contains("complete: no sample or frame lost"),
        "the recording proves itself complete"
    );
    assert!(
        text.contains("1001 steps"),
        "1000 steps and the finish step"
    );

    // The exported rig state stream is the in-process run's, bit for bit.
    assert!(
        rig(&["sim", "--duration", "1", "--out", sim.to_str().unwrap()])
            .status
            .success()
    );
    let recorded = std::fs::read(run.join("rig_state.csv")).unwrap();
    let simulated = std::fs::read(sim.join("rig_state.csv")).unwrap();
    assert_eq!(recorded.len(), simulated.len());
    assert!(
        recorded == simulated,
        "rig_state.csv differs from rig sim's"
    );

    // Replay: bit-identical, then a changed parameter's first divergence.
    let v = rig(&["replay", run.to_str().unwrap(), "--verify"]);
    assert!(v.status.success());
    assert!(stdout(&v).contains("verified: 1000 steps"));
    let new = root.join("stiffer.toml");
    std::fs::write(&new, "[automation]\ninitial_stiffness_nm_per_rad = 2.0\n").unwrap();
    let out = root.join("stiffer");
    let d = rig(&[
        "replay",
        run.to_str().unwrap(),
        "--verify",
        "--modulator-config",
        new.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!d.status.success(), "a divergence fails the verification");
    assert!(
        stdout(&d).contains(
            "first divergence: rig/modulator/impedance seq 0 (step 0) field stiffness_nm_per_rad: recorded 1, replayed 2"
        ),
        "names topic, seq, step, field and both values"
    );
    // The new recording replays bit-identically to itself.
    let again = rig(&["replay", out.to_str().unwrap(), "--verify"]);
    assert!(again.status.success());

    // cantools decodes the candump log to what rig-protocol decodes.
    let log = run.join("can.log");
    let (counts, enc, torque) = decode_with_rust(&log);
    // One per step, and the emulator's last one in the finish step.
    assert!(
        counts.get("SteeringState").is_some_and(|&n| n >= 1000),
        "{counts:?}"
    );
    let Some(py) = python() else { return };
    let o = Command::new(py)
        .arg(workspace_root().join("tests/python/candump_decode.py"))
        .arg(&log)
        .arg(workspace_root().join("rig-config/dbc/rig.dbc"))
        .output()
        .expect("run python");
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    println!("{text}{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success() && text.contains("candump_decode: OK"));
    for (name, n) in &counts {
        if name.starts_with("Heartbeat") || name.starts_with("EStop") {
            continue;
        }
        assert!(
            text.contains(&format!("count {name} {n}\n")),
            "cantools counts {n} {name} frames"
        );
    }
    assert!(text.contains(&format!("encoder_sum {enc}\n")));
    let py_torque: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("torque_sum "))
        .unwrap()
        .parse()
        .unwrap();
    assert!((py_torque - torque).abs() < 1e-6, "{py_torque} vs {torque}");
    let _ = std::fs::remove_dir_all(&root);
}
