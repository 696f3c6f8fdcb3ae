//! `rig up` and `rig-emu` with the socketcand port taken (README: `rig up --clock real-time`
//! serves the virtual bus over socketcand on 127.0.0.1:29536, `--socketcand-port` /
//! `--no-socketcand` change that):
//! * `rig up` refuses before it starts anything: a clear error naming the port and both ways
//!   around it, a nonzero exit, nothing in /dev/shm;
//! * `rig-emu` alone names the port and the options, and leaves nothing in /dev/shm;
//! * if the port is taken only after `rig up`'s check (here: a wrapper hands `rig-emu` a
//!   taken port), the failure is named as `rig-emu`'s, not the supervisor's.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{TestDomain, bin_path, shm_files};
use std::net::TcpListener;
use std::process::Command;

fn taken_port() -> (TcpListener, u16) {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    (l, port)
}

fn text(out: &std::process::Output) -> (String, String) {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    println!("stdout:\n{stdout}\nstderr:\n{stderr}");
    (stdout, stderr)
}

#[test]
fn rig_up_refuses_a_taken_socketcand_port_before_starting_anything() {
    let (_hold, port) = taken_port();
    let domain = TestDomain::new("scd-port-up");
    let p = port.to_string();
    let out = Command::new(bin_path("rig"))
        .args(["up", "--domain", domain.name(), "--clock", "real-time"])
        .args([
            "--duration",
            "0",
            "--status-every",
            "0",
            "--socketcand-port",
            &p,
        ])
        .output()
        .unwrap();
    let (stdout, stderr) = text(&out);
    assert!(!out.status.success(), "rig up must fail");
    assert!(
        stderr.contains(&format!(
            "rig: socketcand port 127.0.0.1:{port} (--socketcand-port {port})"
        )) && stderr.contains("--no-socketcand")
            && stderr.contains("--socketcand-port PORT")
            && stderr.contains("Nothing was started"),
        "{stderr}"
    );
    assert!(!stdout.contains("rig: starting"), "{stdout}");
    assert!(
        !stderr.contains("(pid "),
        "no service was started: {stderr}"
    );
    assert!(
        shm_files(domain.name()).is_empty(),
        "{:?}",
        shm_files(domain.name())
    );
    domain.finish();
}

#[test]
fn rig_up_in_lock_step_or_without_socketcand_does_not_need_the_port() {
    // Lock-step runs have no socketcand server; --no-socketcand has none either.
    let (_hold, port) = taken_port();
    let p = port.to_string();
    for extra in [
        &["--clock", "lock-step", "--duration", "0.05"][..],
        &[
            "--clock",
            "real-time",
            "--duration",
            "0.5",
            "--no-socketcand",
        ][..],
    ] {
        let domain = TestDomain::new("scd-port-free");
        let out = Command::new(bin_path("rig"))
            .args(["up", "--domain", domain.name(), "--status-every", "0"])
            .args(["--socketcand-port", &p])
            .args(extra)
            .output()
            .unwrap();
        let (_, stderr) = text(&out);
        assert!(
            !stderr.contains("rig: socketcand port"),
            "{extra:?}: {stderr}"
        );
        // The run itself may latch on a loaded host in real time; it must have started.
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("rig: running:"),
            "{extra:?}"
        );
        domain.finish();
    }
}

#[test]
fn rig_emu_alone_names_the_taken_port_and_leaves_nothing() {
    let (_hold, port) = taken_port();
    let domain = TestDomain::new("scd-port-emu");
    let out = Command::new(bin_path("rig-emu"))
        .args(["--domain", domain.name(), "--status-every", "0"])
        .args(["--duration", "5", "--socketcand-port", &port.to_string()])
        .output()
        .unwrap();
    let (_, stderr) = text(&out);
    assert!(!out.status.success());
    assert!(
        stderr.contains(&format!(
            "rig-emu: cannot serve the bus over socketcand on 127.0.0.1:{port} ("
        )) && stderr.contains("--no-socketcand")
            && stderr.contains("--socketcand-port PORT"),
        "{stderr}"
    );
    assert!(
        shm_files(domain.name()).is_empty(),
        "{:?}",
        shm_files(domain.name())
    );
    domain.finish();
}

#[test]
fn rig_emu_failing_to_listen_after_the_check_is_named_as_rig_emu() {
    let (_hold, taken) = taken_port();
    // A port that is free for rig up's check.
    let free = taken_port().1;
    let real = bin_path("rig-emu");
    let dir = std::env::temp_dir().join(format!("scd-port-bins-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["sensors", "plant", "motor-driver", "modulator", "recorder"] {
        std::os::unix::fs::symlink(bin_path(name), dir.join(name)).unwrap();
    }
    // rig-emu, with the port rig up hands it replaced by the taken one.
    let wrapper = dir.join("rig-emu");
    std::fs::write(
        &wrapper,
        format!(
            "#!/usr/bin/env bash\na=()\nfor x in \"$@\"; do if [ \"$x\" = {free} ]; then a+=({taken}); else a+=(\"$x\"); fi; done\nexec {} \"${{a[@]}}\"\n",
            real.display()
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    let domain = TestDomain::new("scd-port-late");
    let out = Command::new(bin_path("rig"))
        .args(["up", "--domain", domain.name(), "--clock", "real-time"])
        .args(["--duration", "0", "--status-every", "0"])
        .args(["--socketcand-port", &free.to_string()])
        .arg("--bin-dir")
        .arg(&dir)
        .output()
        .unwrap();
    let (_, stderr) = text(&out);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(!out.status.success(), "rig up must fail");
    assert!(
        stderr.contains(&format!(
            "rig-emu: cannot serve the bus over socketcand on 127.0.0.1:{taken} ("
        )),
        "rig-emu names itself and the port: {stderr}"
    );
    assert!(
        stderr.contains("rig: service rig-emu failed to start"),
        "the supervisor names rig-emu: {stderr}"
    );
    assert!(
        shm_files(domain.name()).is_empty(),
        "{:?}",
        shm_files(domain.name())
    );
    domain.finish();
}
