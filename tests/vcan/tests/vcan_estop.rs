//! `rig estop` on a real-time `rig up --hardware` whose bus is the kernel's vcan: the rig's
//! configuration says `[bus] backend = "socketcan"` on `RIG_VCAN`, `rig-emu` (the emulated
//! nodes, started by hand as the real nodes would be there) runs on the same interface, and
//! a second process runs `rig estop`, which reads the bus from the rig's run info
//! (`rig/supervisor/info`). Checks: `rig estop`'s `EStop_Host` frames (reason
//! OperatorButton) are on the vcan, the motor node answers with `EStopLatched` in its
//! MotorState frames, and the motor driver's `MotorStatus.node_fault_bits` has bit 3. Before
//! the run info, `rig estop` opened the default scenario's virtual bus and the node-level
//! e-stop never reached the hardware.
//!
//! Needs `RIG_VCAN` (tests/vcan/run); skips without it. Timeouts only bound a hang (the VM
//! runs these debug processes under TCG, tens of times slower than a host).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_can::socketcan::CanFilter;
use rig_config::{BusSection, DEFAULT_SCENARIO, Scenario};
use rig_contract::MOTOR_STATUS;
use rig_contract::ipc::Domain;
use rig_protocol::{EStopReason, Message, Node, decode_any};
use rig_tests::{Proc, TestDomain, bin_path, run_rig, shm_files};
use rig_vcan_tests::{open, vcan};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Bounds every wait of this test (a hang bound, not a timing assertion).
const SLOW: Duration = Duration::from_secs(300);
/// MotorState byte 7 bit 3: EStopLatched.
const ESTOP_LATCHED: u8 = 1 << 3;

#[test]
fn rig_estop_latches_the_motor_node_of_a_hardware_rig_on_vcan() {
    let Some((iface, _lock)) = vcan("rig_estop_latches_the_motor_node_of_a_hardware_rig_on_vcan")
    else {
        return;
    };
    let domain = TestDomain::new("vcan-estop");
    let d = domain.name().to_string();
    let s = Scenario::shipped(DEFAULT_SCENARIO).unwrap();
    let mut cfg = s.rig_config(&s.name).unwrap();
    cfg.rig.domain = d.clone();
    cfg.bus = BusSection::Socketcan {
        interface: iface.clone(),
    };
    // Under TCG a debug process can stall for seconds: start-up and hang bounds that only
    // catch a real hang.
    cfg.host.supervisor.start_timeout_s = 240.0;
    cfg.host.supervisor.heartbeat_silent_after_s = 60.0;
    let config = std::env::temp_dir().join(format!("rig-vcan-estop-{}.toml", std::process::id()));
    std::fs::write(&config, cfg.to_toml_string().unwrap()).unwrap();
    let config_arg = config.to_str().unwrap().to_string();
    let mut bus = open(&iface);
    // The rig, on the vcan, without an emulator (--hardware).
    let mut cmd = Command::new(bin_path("rig"));
    cmd.args([
        "up",
        "--hardware",
        "--config",
        &config_arg,
        "--domain",
        &d,
        "--clock",
        "real-time",
        "--duration",
        "0",
        "--no-socketcand",
        "--status-every",
        "0",
    ]);
    let mut rig = Proc::spawn("rig", cmd);
    // The nodes: rig-emu on the same interface, once the supervisor holds the domain (it
    // refuses a domain where anything runs).
    let start = Instant::now();
    while !Domain::list_nodes_in(&d)
        .unwrap()
        .iter()
        .any(|n| n.alive && n.name == "rig")
    {
        assert!(start.elapsed() < SLOW, "rig up did not open its node");
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut cmd = Command::new(bin_path("rig-emu"));
    cmd.args(["--domain", &d, "--hardware", "--config", &config_arg])
        .args([
            "--clock",
            "real-time",
            "--no-socketcand",
            "--status-every",
            "0",
        ]);
    let mut emu = Proc::spawn("rig-emu", cmd);
    rig.wait_for_line("rig: running:", SLOW);
    let ipc = Domain::open(&d, "test-vcan-estop").unwrap();
    let mut motor = ipc.reader(MOTOR_STATUS).unwrap();
    // Only the frames this test looks at (a socket's receive queue is bounded: the whole
    // bus's traffic during a `rig estop` that takes seconds under TCG would overflow it),
    // read while `rig estop` runs.
    bus.set_filters(&[
        CanFilter::new(u32::from(rig_protocol::spec::ids::ESTOP_HOST), 0x7ff),
        CanFilter::new(u32::from(rig_protocol::spec::ids::MOTOR_STATE), 0x7ff),
    ])
    .unwrap();
    while let Ok(Some(_)) = rig_can::CanBus::try_recv(&mut bus) {}
    let mut estop = Command::new(bin_path("rig"))
        .args(["estop", "--domain", &d, "--timeout", "120"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The frames on the vcan since: rig estop's EStop_Host frames, then the node's answer.
    let mut operator_estops = 0;
    let mut node_latched = false;
    let mut estop_status = None;
    let start = Instant::now();
    while start.elapsed() < SLOW
        && !(operator_estops >= 3 && node_latched && estop_status.is_some())
    {
        if estop_status.is_none() {
            estop_status = estop.try_wait().unwrap();
        }
        match rig_can::CanBus::recv_timeout(&mut bus, Duration::from_millis(50)) {
            Ok(Some(f)) => match decode_any(f.id(), f.data()) {
                Ok((Message::EStop(e), _))
                    if e.source == Node::Host && e.reason == EStopReason::OperatorButton =>
                {
                    operator_estops += 1;
                }
                Ok((Message::MotorState(m), _))
                    if operator_estops > 0 && m.faults.estop_latched =>
                {
                    node_latched = true;
                }
                _ => {}
            },
            Ok(None) => {}
            Err(e) => panic!("reading {iface}: {e}"),
        }
    }
    let out = estop.wait_with_output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    println!("rig estop:\n{text}");
    assert!(out.status.success(), "rig estop: {text}");
    assert!(
        text.contains("the motor driver confirms the safe state is latched"),
        "{text}"
    );
    assert!(
        operator_estops >= 3,
        "rig estop's EStop_Host frames on {iface}: {operator_estops}"
    );
    assert!(
        node_latched,
        "the motor node on {iface} did not report EStopLatched"
    );
    let start = Instant::now();
    let mut bits = 0u8;
    while start.elapsed() < SLOW && bits & ESTOP_LATCHED == 0 {
        motor.wait(Duration::from_millis(200)).unwrap();
        motor
            .drain(|m| bits |= m.node_fault_bits & ESTOP_LATCHED)
            .unwrap();
    }
    assert!(
        bits & ESTOP_LATCHED != 0,
        "MotorStatus.node_fault_bits bit 3"
    );
    drop(motor);
    drop(ipc);
    let down = run_rig(&["down", "--domain", &d]);
    assert!(down.status.success(), "rig down failed");
    rig.wait(SLOW).expect("rig exits after rig down");
    print!("{}", rig.rest_of_stdout());
    emu.interrupt(SLOW).expect("rig-emu exits on SIGINT");
    // rig-emu outlived the supervisor's cleanup: what is left of the domain goes now.
    let _ = rig_can::vbus::remove_domain_files(&d);
    let _ = std::fs::remove_file(&config);
    assert!(
        shm_files(&d).is_empty(),
        "left in /dev/shm: {:?}",
        shm_files(&d)
    );
    drop(domain);
}
