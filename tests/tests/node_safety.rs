#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The motor node's side of the safety logic on the multi-process rig (issue #11 items 4-6,
//! docs/safety.md rows "forged commands", "node rejections", "lost heartbeats"):
//!
//! * real time: after `rig estop`, a second process on the bus forges MotorCommand frames
//!   with a correct CRC and the counter after the host's newest (sniffed), ClearFaults then
//!   Duty 0.3, for 1 s: the node stays EStopLatched with zero applied duty in every
//!   MotorState (θ_S moves with the emulated driver's hand only), and the host records
//!   `node-rejections`;
//! * lock-step: the nodes' heartbeats dropped for 1.5 s (`[[faults]] kind = "drop"`): the
//!   sensors raise `node-heartbeat-lost` (detail: the motor node) 301 ms after its last
//!   heartbeat, the driver latches in that cycle and its EStop_Host frames say
//!   HeartbeatLost; Heartbeat_Host is on the bus every 100 ms.

use rig_can::vbus::{VbusOptions, VirtualBus};
use rig_can::{CanBus, CanFrame};
use rig_config::RigConfig;
use rig_contract::{FaultCode, ServiceId, Severity};
use rig_protocol::{
    AliveCounter, EStopReason, Message, MotorCommand, MotorMode, NmtState, decode_any,
};
use rig_tests::{TestDomain, bin_path, recorded_faults, run_rig, start_real_time_rig};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const HANG: Duration = Duration::from_secs(240);
const MS: u64 = 1_000_000;
const SHIPPED: &str = include_str!("../../rig-config/scenarios/uncooperative-assistive.toml");

/// Every frame of a recording's can.log: (t_ns, id, data).
fn can_log(dir: &Path) -> Vec<(u64, u32, Vec<u8>)> {
    let text = std::fs::read_to_string(dir.join("can.log")).unwrap();
    text.lines()
        .filter_map(|line| {
            let mut w = line.split_whitespace();
            let t: f64 = w.next()?.trim_matches(['(', ')']).parse().ok()?;
            let (id, data) = w.nth(1)?.split_once('#')?;
            let id = u32::from_str_radix(id, 16).ok()?;
            let bytes = (0..data.len() / 2)
                .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16).unwrap())
                .collect();
            Some(((t * 1e9).round() as u64, id, bytes))
        })
        .collect()
}

fn decode(id: u32, data: &[u8]) -> Option<Message> {
    let f = CanFrame::standard(u16::try_from(id).ok()?, data)?;
    decode_any(f.id(), f.data()).ok().map(|(m, _)| m)
}

#[test]
fn a_forged_second_sender_cannot_move_the_wheel_while_the_host_is_latched() {
    let domain = TestDomain::new("node-forge");
    let dir = std::env::temp_dir().join(format!("rig-node-forge-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (mut rig, _) = start_real_time_rig(&domain, &["--record", dir.to_str().unwrap()]);
    let out = run_rig(&["estop", "--domain", domain.name()]);
    assert!(out.status.success(), "rig estop");

    let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
    let mut bus = VirtualBus::open_section(
        domain.name(),
        &cfg.bus,
        VbusOptions::default().node_name("forger"),
    )
    .unwrap();
    let counts_per_rev =
        (cfg.sensors.encoder_pulses_per_rev * cfg.sensors.encoder_edges_per_pulse) as f64;
    let t0 = rig_core::monotonic_ns();
    let start = Instant::now();
    let (mut forged, mut states, mut latched_states) = (0u64, 0u64, 0u64);
    let (mut max_duty, mut theta): (f64, Vec<f64>) = (0.0, Vec::new());
    while start.elapsed() < Duration::from_secs(1) {
        let Some(f) = bus.recv_timeout(Duration::from_millis(5)).unwrap() else {
            continue;
        };
        match decode(f.raw_id(), f.data()) {
            Some(Message::MotorCommand(_)) => {
                // The counter after the host's: the node takes ours, rejects the host's next.
                let next = AliveCounter::wrapping((f.data()[1] & 0x0f) + 1);
                let mode = if forged % 50 == 0 {
                    MotorMode::ClearFaults
                } else {
                    MotorMode::Duty
                };
                let raw = MotorCommand { mode, duty: 0.3 }.encode(next);
                bus.send(&CanFrame::standard(raw.raw_id(), raw.payload()).unwrap())
                    .unwrap();
                forged += 1;
            }
            Some(Message::MotorState(s)) => {
                states += 1;
                latched_states += u64::from(s.faults.estop_latched);
                max_duty = max_duty.max(s.applied_duty.abs());
            }
            Some(Message::SteeringState(s)) => {
                theta.push(f64::from(s.encoder_count) * std::f64::consts::TAU / counts_per_rev);
            }
            _ => {}
        }
    }
    drop(bus);
    println!(
        "forged {forged}, MotorState {states} (latched {latched_states}), max duty {max_duty}"
    );
    assert!(forged > 100, "the forger ran: {forged} frames");
    assert!(states > 100);
    assert_eq!(latched_states, states, "the node stayed EStopLatched");
    assert_eq!(max_duty, 0.0, "the node never applied the forged duty");
    // θ_S still follows the emulated driver's hand (its intent curve runs on); what the
    // motor adds is nothing: zero applied duty in every MotorState above. (The in-process
    // test `rig-runner --test node_safety` shows θ_S bit-identical to the run without the
    // forger.)
    let (lo, hi) = theta
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), t| (lo.min(*t), hi.max(*t)));
    println!(
        "θ_S range while forging: {} rad (the driver's hand)",
        hi - lo
    );
    assert!(!theta.is_empty());

    let st = run_rig(&["status", "--domain", domain.name()]);
    assert!(st.status.success());
    // The status block tells the truth: latched, and the node's rejections of the forged
    // (or, displaced by them, the host's) commands are counted for this run.
    let text = String::from_utf8_lossy(&st.stdout);
    assert!(text.contains("SAFE STATE LATCHED"), "{text}");
    let counts = text
        .split("rejected commands this run: ")
        .nth(1)
        .unwrap_or_else(|| panic!("no motor-node line in {text}"));
    let num = |after: &str| -> u64 {
        counts
            .split(after)
            .next()
            .and_then(|s| s.rsplit(' ').next())
            .and_then(|n| n.trim().parse().ok())
            .unwrap_or_else(|| panic!("no count before {after:?} in {counts}"))
    };
    let crc = counts
        .split(" bad CRC")
        .next()
        .and_then(|n| n.trim().parse::<u64>().ok())
        .unwrap_or_else(|| panic!("no CRC count in {counts}"));
    let seq = num(" out of sequence");
    assert!(crc + seq > 0, "no rejection counted in {text}");
    let down = run_rig(&["down", "--domain", domain.name()]);
    assert!(down.status.success());
    let status = rig.wait(HANG).expect("rig exits after rig down");
    print!("{}", rig.rest_of_stdout());
    assert!(status.success(), "{status}");

    let faults = recorded_faults(&dir);
    let w: Vec<_> = faults
        .iter()
        .filter(|f| f.code == FaultCode::NodeRejections as u8 && f.active && f.t_ns >= t0)
        .collect();
    assert!(!w.is_empty(), "no node-rejections: {faults:?}");
    assert_eq!(w[0].source, ServiceId::MotorDriver as u8);
    assert_eq!(w[0].severity, Severity::Warning as u8);
    // The latch held: no reset, and EStop_Host frames from the motor driver throughout.
    assert!(!faults.iter().any(|f| f.code == FaultCode::Reset as u8));
    let estops: Vec<u64> = can_log(&dir)
        .iter()
        .filter(|(t, id, _)| *id == 0x001 && *t >= t0 && *t < t0 + 1_000 * MS)
        .map(|(t, _, _)| *t)
        .collect();
    assert!(
        estops.len() >= 50,
        "{} EStop_Host frames in 1 s",
        estops.len()
    );
    domain.finish();
}

/// `rig up` in lock-step for `seconds` of the shipped uncooperative-assistive scenario plus
/// `faults`, recorded; returns the recording.
fn lockstep_run(tag: &str, config: &str, faults: &str, seconds: &str) -> PathBuf {
    let domain = TestDomain::new(tag);
    let root = std::env::temp_dir().join(format!("rig-node-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let text = SHIPPED.replace("[driver]", &format!("[config]\n{config}\n\n[driver]"));
    let scenario = root.join("scenario.toml");
    std::fs::write(&scenario, format!("{text}\n{faults}\n")).unwrap();
    let dir = root.join("run");
    let out = Command::new(bin_path("rig"))
        .args([
            "up",
            "--domain",
            domain.name(),
            "--scenario",
            scenario.to_str().unwrap(),
            "--clock",
            "lock-step",
            "--duration",
            seconds,
            "--record",
            dir.to_str().unwrap(),
            "--no-socketcand",
            "--status-every",
            "0",
        ])
        .output()
        .expect("run rig");
    println!(
        "rig up ({tag}):\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success());
    domain.finish();
    dir
}

#[test]
fn dropped_node_heartbeats_raise_node_heartbeat_lost_and_the_host_estop_says_why() {
    let drop = "[[faults]]\nname = \"lose-heartbeats\"\nkind = \"drop\"\nfrom_s = 0.5\nuntil_s = 2.0\nprobability = 1.0\nids = [0x702, 0x703, 0x704]\n";
    for (missed, onset_ms) in [(3u64, 703u64), (5, 903)] {
        let dir = lockstep_run(
            &format!("hb-lost-{missed}"),
            &format!("host.safety.heartbeat_missed_max = {missed}"),
            drop,
            "2.5",
        );
        let faults = recorded_faults(&dir);
        let lost: Vec<_> = faults
            .iter()
            .filter(|f| f.code == FaultCode::NodeHeartbeatLost as u8)
            .collect();
        assert!(!lost.is_empty(), "{faults:?}");
        let f = lost[0];
        assert!(f.active);
        assert_eq!(f.t_ns, onset_ms * MS, "missed = {missed}");
        assert_eq!((f.source, f.detail), (ServiceId::Sensors as u8, 2));
        assert_eq!(f.severity, Severity::Safety as u8);
        // It ends once the heartbeats are back (at 2.002 s the motor node's is).
        let end = lost.iter().find(|f| !f.active).expect("an end");
        assert_eq!(end.t_ns, 2_004 * MS, "the last node (grip) heard again");
        let latched = faults
            .iter()
            .find(|f| f.code == FaultCode::Latched as u8 && f.active)
            .unwrap();
        assert_eq!(latched.t_ns, onset_ms * MS, "latched in the cycle");
        let log = can_log(&dir);
        let estops: Vec<(u64, EStopReason, u8)> = log
            .iter()
            .filter(|(_, id, _)| *id == 0x001)
            .filter_map(|(t, id, d)| match decode(*id, d) {
                Some(Message::EStop(e)) => Some((*t, e.reason, e.detail)),
                _ => None,
            })
            .collect();
        assert_eq!(estops[0], (onset_ms * MS, EStopReason::HeartbeatLost, 2));
        for w in estops.windows(2) {
            assert_eq!(w[1].0 - w[0].0, 10 * MS, "EStop_Host every 10 ms");
        }
        // Heartbeat_Host every 100 ms from the first step, Operational.
        let hb: Vec<u64> = log
            .iter()
            .filter(|(_, id, _)| *id == 0x701)
            .map(|(t, id, d)| {
                let Some(Message::Heartbeat(h)) = decode(*id, d) else {
                    panic!("bad heartbeat");
                };
                assert_eq!(h.state, NmtState::Operational);
                *t
            })
            .collect();
        // 0.0 .. 2.4 s, and maybe one more in the run's final step (the safe-state frames).
        assert!((25..=26).contains(&hb.len()), "{hb:?}");
        for (k, t) in hb.iter().enumerate() {
            assert_eq!(*t, k as u64 * 100 * MS);
        }
    }
}
