//! python-can and cantools against the emulated rig: a python-can client connects to the
//! socketcand server that `rig-emu` runs over its virtual bus, decodes SteeringState frames
//! with the rig's DBC, sends a MotorCommand that the emulated motor node accepts, and one
//! with a bad CRC that it rejects.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{Proc, TestDomain, bin_path, python, workspace_root};
use std::process::Command;
use std::time::Duration;

#[test]
fn python_can_drives_the_emulated_motor_node_through_socketcand() {
    let Some(py) = python() else { return };
    let domain = TestDomain::new("emu-py");
    let mut cmd = Command::new(bin_path("rig-emu"));
    cmd.args([
        "--domain",
        domain.name(),
        "--socketcand-port",
        "0",
        "--status-every",
        "0",
    ])
    .args(["--duration", "60", "--hold-intent", "0.2"]);
    let mut emu = Proc::spawn("rig-emu", cmd);
    let line = emu.wait_for_line("socketcand server on", Duration::from_secs(30));
    let port = line
        .split("127.0.0.1:")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse::<u16>().ok())
        .unwrap_or_else(|| panic!("no port in {line:?}"));
    let root = workspace_root();
    let out = Command::new(py)
        .arg(root.join("tests/python/emu_motor_check.py"))
        .args(["127.0.0.1", &port.to_string(), "vbus0"])
        .arg(root.join("rig-config/dbc/rig.dbc"))
        .output()
        .expect("run python");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "python check failed");
    assert!(stdout.contains("emu_motor_check: OK"));
    let status = emu
        .interrupt(Duration::from_secs(20))
        .expect("rig-emu exits on SIGINT");
    let rest = emu.rest_of_stdout();
    print!("{rest}");
    assert!(status.success(), "rig-emu exit status {status}");
    assert!(
        rest.contains("motor output zero"),
        "safe state reported on exit"
    );
}
