//! `rig status` never says "clear" when the rig is latched: the latch comes from the motor
//! driver's `SafetyState` (`rig/motor/safety`, last value kept), the active faults from the
//! supervisor's board (`rig/supervisor/board`, kept since the start of the run), never from
//! the fault topic's history (the last 8 events per publisher), and a motor driver that is
//! gone makes the latch "unknown". Each test runs its own real-time rig on its own domain
//! and cleans /dev/shm. Timeouts bound hangs only.
//!
//! The "SAFE STATE LATCHED" line needs the motor driver's `SafetyState` publisher (issue
//! #11, the motor driver's side); without it `rig status` says "unknown (no safety state
//! from the motor driver)", which these tests accept nowhere it would hide a latch.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_contract::ipc::Domain;
use rig_contract::{FAULT, ServiceId};
use rig_tests::{Proc, TestDomain, run_rig, shm_files, start_real_time_rig};
use std::time::{Duration, Instant};

const HANG: Duration = Duration::from_secs(240);

fn status(domain: &TestDomain) -> String {
    let st = run_rig(&["status", "--domain", domain.name()]);
    let text = String::from_utf8_lossy(&st.stdout).to_string();
    println!("{text}");
    text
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

/// The reproduction: `rig estop`, then five short drops of the motor node's
/// MotorState frames (each a `motor-state-timeout` onset and end from the motor driver,
/// ten events, more than the fault topic keeps of it), then `rig status`: still latched
/// by the e-stop, the e-stop listed active, never "clear" or "0 active".
#[test]
fn rig_status_stays_latched_after_an_estop_and_five_short_drop_faults() {
    let domain = TestDomain::new("status-latch");
    let (rig, _) = start_real_time_rig(&domain, &[]);
    let out = run_rig(&["estop", "--domain", domain.name()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    for _ in 0..5 {
        let out = run_rig(&[
            "inject",
            "--domain",
            domain.name(),
            "--kind",
            "drop",
            "--probability",
            "1",
            "--id",
            "0x182",
            "--for",
            "0.1",
        ]);
        assert!(out.status.success());
        std::thread::sleep(Duration::from_millis(100));
    }
    // The reproduction holds: the motor driver's `latched` event has aged out of what a
    // late reader of the fault topic gets.
    let ipc = Domain::open(domain.name(), "test-late").unwrap();
    let mut late = ipc.reader(FAULT).unwrap();
    let mut history = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(500) {
        late.wait(Duration::from_millis(50)).unwrap();
        late.drain(|f| history.push(f)).unwrap();
    }
    let md_events = history
        .iter()
        .filter(|f| f.source == ServiceId::MotorDriver as u8)
        .count();
    println!("motor-driver events in the fault topic's history: {md_events}");
    drop(late);
    drop(ipc);
    let text = status(&domain);
    assert!(!text.contains("latch: clear"), "{text}");
    assert!(!text.contains("faults: 0 active"), "{text}");
    assert!(
        text.lines()
            .any(|l| l.trim_start().starts_with("active:") && l.contains("e-stop")),
        "the e-stop must be listed active (from the supervisor's board):\n{text}"
    );
    // Needs the motor driver's SafetyState (the other half of issue #11).
    // (Its cause may be a VM stall's timeout before the e-stop: not asserted.)
    assert!(text.contains("SAFE STATE LATCHED"), "{text}");
    stop(domain, rig);
}

/// A killed motor driver: while the supervisor cannot react (stopped with SIGSTOP, so the
/// rig stays as it is), `rig status` says the latch is unknown (the motor driver's safety
/// state goes stale), never clear; once the supervisor runs again it stops the rig, and no
/// `rig status` meanwhile says clear either.
#[test]
fn rig_status_says_the_latch_is_unknown_when_the_motor_driver_was_killed() {
    let domain = TestDomain::new("status-killed");
    let (mut rig, pids) = start_real_time_rig(&domain, &[]);
    let before = status(&domain);
    assert!(before.contains("safe-state latch:") || before.contains("SAFE STATE LATCHED"));
    let driver = pids
        .iter()
        .find(|(n, _)| n == "motor-driver")
        .map(|(_, p)| *p)
        .expect("motor-driver pid");
    let supervisor = Domain::list_nodes_in(domain.name())
        .unwrap()
        .into_iter()
        .find(|n| n.alive && n.name == "rig")
        .and_then(|n| n.pid)
        .expect("the supervisor's node");
    // SAFETY: kill(2) on processes this test started (the rig and its child).
    unsafe {
        libc::kill(supervisor, libc::SIGSTOP);
        libc::kill(driver, libc::SIGKILL);
    }
    std::thread::sleep(Duration::from_millis(300));
    let during = status(&domain);
    // SAFETY: as above.
    unsafe { libc::kill(supervisor, libc::SIGCONT) };
    assert!(
        during.contains("safe-state latch: unknown ("),
        "a killed motor driver: the latch is unknown:\n{during}"
    );
    assert!(!during.contains("latch: clear"), "{during}");
    // The supervisor notices the death and stops the rig; every status until then says
    // anything but clear.
    let start = Instant::now();
    while start.elapsed() < HANG {
        let text = status(&domain);
        assert!(!text.contains("latch: clear"), "{text}");
        if text.contains("no rig is running") {
            break;
        }
    }
    let st = rig
        .wait(HANG)
        .expect("the rig stops after the motor driver's death");
    let out = rig.rest_of_stdout();
    print!("{out}");
    assert!(!st.success());
    assert!(out.contains("service motor-driver died"), "{out}");
    assert!(
        shm_files(domain.name()).is_empty(),
        "{:?}",
        shm_files(domain.name())
    );
    domain.finish();
}
