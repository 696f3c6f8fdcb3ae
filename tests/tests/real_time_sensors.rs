//! The sensors' own stream timeout in real time (docs/safety.md, the row "SteeringState
//! missing or stale"), driven by `rig inject` from a second process: SteeringState frames
//! dropped on the bus while every other 1 kHz frame (MotorState, MotorCommand) keeps waking
//! the sensors must still raise `steering-timeout` from the sensors, and the sensors must
//! keep publishing (stale samples), so their topic never goes silent. Before the fix the
//! sensors published and checked only on a SteeringState frame or a receive timeout, which
//! the other frames never let expire: no `steering-timeout`, and the supervisor's
//! `topic-deadline` named the silent sensors instead.
//!
//! Timeouts bound a hang only; nothing asserts how fast the detection was (the VM stalls):
//! only that it happened, from the sensors, after the drop began, and ended after it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_contract::{FaultCode, ServiceId};
use rig_tests::{TestDomain, recorded_faults, run_rig, shm_files, start_real_time_rig};
use std::path::Path;
use std::time::{Duration, Instant};

const HANG: Duration = Duration::from_secs(240);

/// (t_ns, steering_rx_ns, steering_stale) of every sample in DIR/sensor_sample.csv.
fn recorded_samples(dir: &Path) -> Vec<(u64, u64, bool)> {
    let text = std::fs::read_to_string(dir.join("sensor_sample.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (t, rx, stale) = (col("t_ns"), col("steering_rx_ns"), col("steering_stale"));
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                c[t].parse().unwrap(),
                c[rx].parse().unwrap(),
                c[stale] == "1",
            )
        })
        .collect()
}

/// The `t=…s` of a `rig status` event line, ns.
fn status_t_ns(line: &str) -> u64 {
    let t = line.split("t=").nth(1).unwrap().split('s').next().unwrap();
    (t.parse::<f64>().unwrap() * 1e9).round() as u64
}

#[test]
fn dropped_steering_frames_raise_the_sensors_steering_timeout_in_real_time_among_other_frames() {
    // Every SteeringState frame dropped for 1 s.
    missing_steering_frames_raise_the_sensors_steering_timeout(
        "rt-steer-drop",
        &["--kind", "drop", "--id", "0x183", "--probability", "1"],
    );
}

#[test]
fn a_silent_steering_node_raises_the_sensors_steering_timeout_in_real_time() {
    // The steering node silenced for 1 s (its SteeringState and heartbeat frames).
    missing_steering_frames_raise_the_sensors_steering_timeout(
        "rt-steer-silence",
        &["--kind", "silence", "--node", "steering"],
    );
}

/// A real-time rig, `rig inject <fault> --for 1` from a second process, then `rig status`
/// and the recording: the sensors' steering-timeout and its end, the sensors' topic never
/// silent.
fn missing_steering_frames_raise_the_sensors_steering_timeout(name: &str, fault: &[&str]) {
    let domain = TestDomain::new(name);
    let dir = std::env::temp_dir().join(format!("rig-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (mut rig, pids) = start_real_time_rig(&domain, &["--record", dir.to_str().unwrap()]);
    assert!(pids.iter().any(|(n, _)| n == "sensors"), "{pids:?}");
    // Whatever the start-up did, the drop begins after this instant (CLOCK_MONOTONIC, the
    // clock every service and the bus stamp with).
    std::thread::sleep(Duration::from_millis(500));
    let t0 = rig_core::monotonic_ns();
    // 1 s: twice the supervisor's topic deadline (0.5 s), so sensors that went silent
    // meanwhile would be named by it.
    let mut args = vec!["inject", "--domain", domain.name()];
    args.extend_from_slice(fault);
    args.extend_from_slice(&["--for", "1"]);
    let out = run_rig(&args);
    assert!(out.status.success(), "rig inject failed");
    // The frames flow again: ask `rig status` until the sensors' end of the timeout is there
    // (a loaded host delays it; a fixed sleep would be a timing assumption), bounded by
    // HANG (a hang bound only). Each `rig status` listens 0.65 s.
    let needle = format!("SAFETY {} from sensors", FaultCode::SteeringTimeout.name());
    let start = Instant::now();
    let text = loop {
        let st = run_rig(&["status", "--domain", domain.name()]);
        assert!(st.status.success(), "rig status failed on a running rig");
        let text = String::from_utf8_lossy(&st.stdout).to_string();
        let ended = text
            .lines()
            .any(|l| l.contains(&needle) && l.contains("(ended)") && status_t_ns(l) >= t0);
        if ended || start.elapsed() > HANG {
            break text;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let onset = text
        .lines()
        .filter(|l| l.contains(&needle) && !l.contains("(ended)"))
        .map(status_t_ns)
        .find(|&t| t + 1_000_000 >= t0)
        .unwrap_or_else(|| {
            panic!("no steering-timeout onset from sensors after the drop:\n{text}")
        });
    assert!(
        text.lines()
            .filter(|l| l.contains(&needle) && l.contains("(ended)"))
            .any(|l| status_t_ns(l) >= onset),
        "the steering-timeout must end once the frames flow again:\n{text}"
    );

    let down = run_rig(&["down", "--domain", domain.name()]);
    assert!(down.status.success());
    let status = rig.wait(HANG).expect("rig exits after rig down");
    let rest = rig.rest_of_stdout();
    print!("{rest}");
    assert!(status.success(), "{status}");
    assert!(rest.contains("safe state: motor output zero"), "{rest}");

    // The recording: the sensors' steering-timeout after t0, SAFETY, and its end.
    let faults = recorded_faults(&dir);
    let sensors = ServiceId::Sensors as u8;
    let steering = FaultCode::SteeringTimeout as u8;
    let onset = faults
        .iter()
        .find(|f| f.source == sensors && f.code == steering && f.active && f.t_ns >= t0)
        .unwrap_or_else(|| panic!("no steering-timeout onset from sensors after {t0}: {faults:?}"));
    let end = faults
        .iter()
        .find(|f| f.source == sensors && f.code == steering && !f.active && f.t_ns > onset.t_ns)
        .unwrap_or_else(|| panic!("no end of the steering-timeout: {faults:?}"));
    // The sensors never went silent: the supervisor's topic deadline never named them.
    let sensors_bit = 1u64 << (ServiceId::Sensors as u8);
    let deadline = faults.iter().find(|f| {
        f.source == ServiceId::Supervisor as u8
            && f.code == FaultCode::TopicDeadline as u8
            && f.active
            && f.detail & sensors_bit != 0
    });
    assert!(
        deadline.is_none(),
        "the sensors' topic went silent: {deadline:?}"
    );
    // While the timeout was active the sensors published stale samples of the last frame
    // before the drop (the deadline on their own clock, not a receive timeout).
    let samples = recorded_samples(&dir);
    let during: Vec<_> = samples
        .iter()
        .filter(|s| (onset.t_ns..end.t_ns).contains(&s.0))
        .collect();
    assert!(
        !during.is_empty(),
        "no sample between {onset:?} and {end:?}"
    );
    assert!(during.iter().all(|s| s.2 && s.1 < onset.t_ns), "{during:?}");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        shm_files(domain.name()).is_empty(),
        "{:?}",
        shm_files(domain.name())
    );
    domain.finish();
}
