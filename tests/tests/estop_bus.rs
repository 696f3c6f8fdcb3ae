//! `rig estop` and `rig inject` act on the bus the running rig runs on, which they read
//! from the rig's own run info (`rig/supervisor/info`), never from the default scenario:
//! a rig on the virtual bus `vbus1` (its configuration's `[bus]`), e-stopped and injected
//! into from a second process. Each test runs its own rig on its own domain and cleans
//! /dev/shm. Timeouts bound hangs only: nothing asserts how fast anything ran.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_can::CanBus;
use rig_can::vbus::{VbusOptions, VirtualBus};
use rig_config::{BusSection, DEFAULT_SCENARIO, Scenario};
use rig_contract::ipc::Domain;
use rig_contract::{FAULT, FaultCode, MOTOR_STATUS, ServiceId};
use rig_core::MonotonicClock;
use rig_protocol::{Message, decode_any};
use rig_tests::{Proc, TestDomain, bin_path, run_rig, shm_files, start_real_time_rig};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

const HANG: Duration = Duration::from_secs(240);
/// The rig's bus: not the default scenario's `vbus0`.
const BUS: &str = "vbus1";
/// MotorState byte 7 bit 3 (`MotorStatus::node_fault_bits`): EStopLatched.
const ESTOP_LATCHED: u8 = 1 << 3;

/// The default scenario's configuration on virtual bus [`BUS`], as a file for `--config`.
fn config_on_vbus1(tag: &str) -> PathBuf {
    let s = Scenario::shipped(DEFAULT_SCENARIO).unwrap();
    let mut cfg = s.rig_config(&s.name).unwrap();
    cfg.bus = BusSection::Virtual {
        name: BUS.into(),
        reader_queue_frames: rig_can::vbus::DEFAULT_QUEUE_FRAMES,
    };
    let path =
        std::env::temp_dir().join(format!("rig-estop-bus-{}-{tag}.toml", std::process::id()));
    std::fs::write(&path, cfg.to_toml_string().unwrap()).unwrap();
    path
}

fn stop(domain: TestDomain, mut rig: Proc) {
    let down = run_rig(&["down", "--domain", domain.name()]);
    assert!(down.status.success(), "rig down failed");
    rig.wait(HANG).expect("rig exits after rig down");
    print!("{}", rig.rest_of_stdout());
    assert!(
        shm_files(domain.name()).is_empty(),
        "{:?}",
        shm_files(domain.name())
    );
    domain.finish();
}

/// `rig estop` on a real-time rig on vbus1 while its motor driver is stopped (SIGSTOP by
/// `rig inject --kind pause`, itself routed by the run info): the only EStop_Host frames on
/// the bus in that window are `rig estop`'s, and the motor node (rig-emu) answers them with
/// EStopLatched in its MotorState frames; once the driver runs again it answers the
/// command and its MotorStatus carries the node's bit. Before the run info, `rig estop` sent
/// its frames to vbus0, where no node is.
#[test]
fn rig_estop_reaches_the_motor_node_on_the_rigs_own_virtual_bus() {
    let domain = TestDomain::new("estop-vbus1");
    let config = config_on_vbus1("estop");
    let (rig, _) = start_real_time_rig(&domain, &["--config", config.to_str().unwrap()]);
    // `rig status` names the rig's bus, from its info.
    let st = run_rig(&["status", "--domain", domain.name()]);
    let text = String::from_utf8_lossy(&st.stdout).to_string();
    assert!(
        text.contains(&format!("virtual bus {BUS}")) || text.contains(BUS),
        "{text}"
    );
    // A listener on the rig's bus, and the rig's motor status.
    let mut bus = VirtualBus::open(
        domain.name(),
        BUS,
        VbusOptions::default()
            .node_name("test-listener")
            .queue_frames(65_536)
            .clock(Arc::new(MonotonicClock)),
    )
    .unwrap();
    let ipc = Domain::open(domain.name(), "test-estop").unwrap();
    let mut motor = ipc.reader(MOTOR_STATUS).unwrap();
    // Stop the motor driver for 1.5 s (under the 2 s hang bound: the rig keeps running).
    let mut cmd = Command::new(bin_path("rig"));
    cmd.args([
        "inject",
        "--domain",
        domain.name(),
        "--kind",
        "pause",
        "--service",
        "motor-driver",
        "--for",
        "1.5",
    ]);
    let mut pause = Proc::spawn("rig inject", cmd);
    pause.wait_for_line("SIGSTOP to motor-driver", HANG);
    while let Ok(Some(_)) = bus.try_recv() {}
    // Read while `rig estop` runs: the listener's queue keeps the newest frames only.
    let mut estop = Command::new(bin_path("rig"))
        .args(["estop", "--domain", domain.name(), "--timeout", "20"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Everything the bus carried meanwhile: e-stop frames only from `rig estop` (the motor
    // driver, the one other sender of EStop_Host, was stopped until after them).
    let mut host_estops = 0;
    let mut node_latched_after = false;
    let mut estop_status = None;
    let start = Instant::now();
    while start.elapsed() < HANG
        && !(node_latched_after && host_estops >= 3 && estop_status.is_some())
    {
        if estop_status.is_none() {
            estop_status = estop.try_wait().unwrap();
        }
        match bus.recv_timeout(Duration::from_millis(20)) {
            Ok(Some(f)) => match decode_any(f.id(), f.data()) {
                Ok((Message::EStop(e), _)) if e.source == rig_protocol::Node::Host => {
                    host_estops += 1;
                }
                Ok((Message::MotorState(m), _)) if host_estops > 0 && m.faults.estop_latched => {
                    node_latched_after = true;
                }
                _ => {}
            },
            Ok(None) => {}
            Err(e) => panic!("reading {BUS}: {e}"),
        }
    }
    let estop = estop.wait_with_output().unwrap();
    let estop_text = String::from_utf8_lossy(&estop.stdout).to_string();
    println!("{estop_text}{}", String::from_utf8_lossy(&estop.stderr));
    assert!(
        host_estops >= 3,
        "rig estop's EStop_Host frames must be on the rig's bus {BUS}: {host_estops} seen; rig estop said: {estop_text}"
    );
    assert!(
        node_latched_after,
        "the motor node on {BUS} must report EStopLatched after rig estop's frames"
    );
    assert!(estop.status.success(), "rig estop: {estop_text}");
    assert!(
        estop_text.contains("the motor driver confirms the safe state is latched"),
        "{estop_text}"
    );
    // The motor driver runs again: its MotorStatus carries the node's bit.
    let start = Instant::now();
    let mut bits = 0u8;
    while start.elapsed() < HANG && bits & ESTOP_LATCHED == 0 {
        motor.wait(Duration::from_millis(100)).unwrap();
        motor
            .drain(|m| {
                if m.node_fault_bits & ESTOP_LATCHED != 0 {
                    bits = m.node_fault_bits;
                }
            })
            .unwrap();
    }
    assert!(
        bits & ESTOP_LATCHED != 0,
        "MotorStatus.node_fault_bits bit 3"
    );
    assert!(pause.wait(HANG).expect("rig inject ends").success());
    drop(motor);
    drop(ipc);
    drop(bus);
    stop(domain, rig);
    let _ = std::fs::remove_file(&config);
}

/// `rig inject --kind drop` on a real-time rig on vbus1 drops the rig's steering frames:
/// the sensors raise `steering-timeout` (onset and end). Before the run info the fault was
/// configured on vbus0 and nothing happened.
#[test]
fn rig_inject_drops_frames_on_the_rigs_own_virtual_bus() {
    let domain = TestDomain::new("inject-vbus1");
    let config = config_on_vbus1("inject");
    let (rig, _) = start_real_time_rig(&domain, &["--config", config.to_str().unwrap()]);
    let ipc = Domain::open(domain.name(), "test-inject").unwrap();
    let mut faults = ipc.reader(FAULT).unwrap();
    // The fault topic's history (a latch of a VM stall, ...) is not what this test is about.
    std::thread::sleep(Duration::from_millis(300));
    faults.drain(|_| {}).unwrap();
    let out = run_rig(&[
        "inject",
        "--domain",
        domain.name(),
        "--kind",
        "drop",
        "--probability",
        "1",
        "--id",
        "0x183",
        "--for",
        "0.3",
    ]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "rig inject: {text}");
    let timeout = |f: &rig_contract::Fault| {
        f.code == FaultCode::SteeringTimeout as u8 && f.source == ServiceId::Sensors as u8
    };
    let mut seen = Vec::new();
    let start = Instant::now();
    while start.elapsed() < HANG && !(seen.iter().any(|a: &bool| *a) && seen.iter().any(|a| !*a)) {
        faults.wait(Duration::from_millis(100)).unwrap();
        faults
            .drain(|f| {
                if timeout(&f) {
                    seen.push(f.active);
                }
            })
            .unwrap();
    }
    assert!(
        seen.contains(&true) && seen.contains(&false),
        "steering-timeout onset and end from the sensors on {BUS}: {seen:?}; rig inject said: {text}"
    );
    drop(faults);
    drop(ipc);
    stop(domain, rig);
    let _ = std::fs::remove_file(&config);
}

/// Without a rig, or on a domain whose live nodes publish no run info, `rig estop` and
/// `rig inject` refuse with an error that says so, and send nothing.
#[test]
fn commands_on_a_domain_without_rig_info_refuse_and_say_why() {
    let domain = TestDomain::new("no-rig-info");
    // No node at all.
    let out = run_rig(&["estop", "--domain", domain.name(), "--timeout", "0.5"]);
    assert!(!out.status.success());
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(
        text.contains(&format!("no rig is running on domain {}", domain.name())),
        "{text}"
    );
    // A live node that is no rig (as a rig of an older `rig up` would look).
    let ipc = Domain::open(domain.name(), "not-a-rig").unwrap();
    for args in [
        vec!["estop", "--domain", domain.name(), "--timeout", "0.5"],
        vec!["reset", "--domain", domain.name(), "--timeout", "0.5"],
        vec![
            "inject",
            "--domain",
            domain.name(),
            "--kind",
            "drop",
            "--probability",
            "1",
            "--for",
            "0.1",
        ],
    ] {
        let out = run_rig(&args);
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(
            err.contains(&format!(
                "the rig on domain {} publishes no run info on rig/supervisor/info",
                domain.name()
            )) && err.contains("started by an older rig"),
            "{args:?}: {err}"
        );
        assert!(!String::from_utf8_lossy(&out.stdout).contains("frames sent"));
    }
    drop(ipc);
    let _ = rig_can::vbus::remove_domain_files(domain.name());
    domain.finish();
}
