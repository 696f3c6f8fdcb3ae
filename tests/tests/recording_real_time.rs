//! Recording a real-time run (issue #4): `rig up --clock real-time --duration 2 --record
//! DIR` writes a recording whose loss check passes (sequence numbers and the recorder's
//! counters agree, the file ended cleanly) with messages on every periodic stream and CAN
//! frames. Nothing about timing is asserted: on this VM a stall may latch the safe state,
//! which the recording must hold too.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_recorder::{StreamId, Summary};
use rig_tests::{TestDomain, bin_path};
use std::process::Command;

#[test]
fn a_real_time_recording_passes_the_loss_check_with_messages_on_every_periodic_stream() {
    let domain = TestDomain::new("rtrec");
    let dir = std::env::temp_dir().join(format!("rig-rt-rec-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(bin_path("rig"))
        .args([
            "up",
            "--domain",
            domain.name(),
            "--clock",
            "real-time",
            "--duration",
            "2",
            "--record",
            dir.to_str().unwrap(),
            "--no-socketcand",
            "--status-every",
            "0",
        ])
        .output()
        .expect("run rig");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success());
    assert!(stdout.contains("real-time"), "the recording says its clock");
    assert!(stdout.contains("complete: no sample or frame lost"));

    let (header, s) = Summary::of_file(&dir.join("run.rigrec")).unwrap();
    assert_eq!(header.clock, "real-time");
    assert!(s.lossless(), "{s:?}");
    assert!(s.ended && s.truncation.is_none());
    assert_eq!(s.lost(), 0);
    assert_eq!(s.missing(), 0);
    assert_eq!(s.steps, 0, "no lock-step markers in real time");
    assert!(s.can_frames > 0);
    for stream in [
        StreamId::SensorSample,
        StreamId::MotorRequest,
        StreamId::MotorStatus,
        StreamId::RigState,
        StreamId::LoopTiming,
        StreamId::Impedance,
        StreamId::ServiceStatus,
    ] {
        let n: u64 = s
            .seqs
            .iter()
            .filter(|((st, _), _)| *st == stream as u8)
            .map(|(_, r)| r.messages)
            .sum();
        assert!(n > 0, "{} has messages", stream.topic());
    }
    // The exports are there too.
    assert!(dir.join("rig_state.csv").is_file());
    assert!(dir.join("can.log").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}
