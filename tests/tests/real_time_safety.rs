//! The supervisor's real-time watch over a running rig, driven by `rig inject` from a second
//! process, as an operator would: topic deadlines (a service that stops publishing), and the
//! answers `rig status` gives meanwhile. Each test runs its own rig on its own domain and
//! virtual bus. Timeouts bound a hang only; nothing asserts how fast anything ran: the
//! faults' windows are many times the supervisor's poll period and deadline, so a stalling
//! host delays the detection but cannot hide it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_contract::{FaultCode, ServiceId};
use rig_tests::{TestDomain, recorded_faults, run_rig, shm_files, start_real_time_rig};
use std::time::{Duration, Instant};

const HANG: Duration = Duration::from_secs(240);

/// The `topic-deadline` events (`active: ...` or `event: ...` lines) of a `rig status` text.
fn deadline_events(text: &str) -> Vec<&str> {
    let needle = format!("{} from rig", FaultCode::TopicDeadline.name());
    text.lines().filter(|l| l.contains(&needle)).collect()
}

/// `rig status` on `domain` until `done` holds for its text (each one listens 0.65 s),
/// bounded by [`HANG`] (a hang bound only); returns the last text, for the assertions.
fn status_until(domain: &TestDomain, done: impl Fn(&str) -> bool) -> String {
    let start = Instant::now();
    loop {
        let st = run_rig(&["status", "--domain", domain.name()]);
        assert!(st.status.success(), "rig status failed on a running rig");
        let text = String::from_utf8_lossy(&st.stdout).to_string();
        if done(&text) || start.elapsed() > HANG {
            return text;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn a_paused_service_raises_the_topic_deadline_and_it_ends_when_the_service_publishes_again() {
    let domain = TestDomain::new("rt-deadline");
    let dir = std::env::temp_dir().join(format!("rig-rt-deadline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (mut rig, pids) = start_real_time_rig(&domain, &["--record", dir.to_str().unwrap()]);
    assert_eq!(
        pids.len(),
        6,
        "the five services and the recorder: {pids:?}"
    );
    // The sensors stop for 1.2 s: more than the deadline (0.5 s in the shipped presets),
    // less than the hang bound (heartbeat silent 2 s), so the rig keeps running.
    let out = run_rig(&[
        "inject",
        "--domain",
        domain.name(),
        "--kind",
        "pause",
        "--service",
        "sensors",
        "--for",
        "1.2",
    ]);
    assert!(out.status.success(), "rig inject failed");
    // The supervisor sees the sensors publish again within its polls, on a loaded host
    // later: ask until the deadline's end is there (not a fixed sleep, which a stall outlasts).
    let text = status_until(&domain, |t| {
        let ev = deadline_events(t);
        ev.iter().any(|l| l.contains("(ended)"))
            && !ev.iter().any(|l| l.trim_start().starts_with("active:"))
    });
    let events = deadline_events(&text);
    let sensors_bit = 1u64 << (ServiceId::Sensors as u8);
    let onset = events
        .iter()
        .find(|l| l.contains("SAFETY") && !l.contains("(ended)"))
        .unwrap_or_else(|| panic!("no topic-deadline onset in rig status:\n{text}"));
    assert!(
        onset.contains(&format!("detail {sensors_bit} ")),
        "the onset must name the sensors alone (bit {sensors_bit}): {onset}"
    );
    assert!(
        events.iter().any(|l| l.contains("(ended)")),
        "the fault must end once the sensors publish again:\n{text}"
    );
    assert!(
        !events.iter().any(|l| l.trim_start().starts_with("active:")),
        "topic-deadline still active:\n{text}"
    );
    // The deadline is a safety fault: `rig status` says the rig is latched. Its latch comes
    // from the motor driver's SafetyState (last value kept), so the driver's own stall
    // timeouts on a loaded host can no longer push a `latched` message out of a history and
    // make it say "clear" (issue #11). The recording below checks the cause.
    assert!(text.contains("SAFE STATE LATCHED"), "{text}");
    assert!(!text.contains("safe-state latch: clear"), "{text}");
    // Every service is still there: a silent topic is not a hang.
    for s in ["rig-emu", "sensors", "plant", "motor-driver", "modulator"] {
        assert!(
            text.lines()
                .any(|l| l.trim_start().starts_with(s) && l.contains(" alive ")),
            "{s} not alive in status:\n{text}"
        );
    }
    let down = run_rig(&["down", "--domain", domain.name()]);
    assert!(down.status.success());
    let status = rig.wait(HANG).expect("rig exits after rig down");
    let rest = rig.rest_of_stdout();
    print!("{rest}");
    assert!(status.success(), "{status}");
    assert!(rest.contains("safe state: motor output zero"), "{rest}");
    // The deadline is a safety fault: the motor driver was latched by the time it ended
    // (by it, or by a stall's timeout before it: this host stalls; never reset meanwhile).
    let faults = recorded_faults(&dir);
    let rig_src = ServiceId::Supervisor as u8;
    let ended = faults
        .iter()
        .find(|f| f.source == rig_src && f.code == FaultCode::TopicDeadline as u8 && !f.active)
        .unwrap_or_else(|| panic!("no end of the topic deadline recorded: {faults:?}"));
    let latched = faults
        .iter()
        .find(|f| f.source == ServiceId::MotorDriver as u8 && f.code == FaultCode::Latched as u8)
        .unwrap_or_else(|| panic!("the motor driver never latched: {faults:?}"));
    assert!(latched.t_ns <= ended.t_ns, "{latched:?} {ended:?}");
    assert!(
        !faults
            .iter()
            .any(|f| f.code == FaultCode::Reset as u8 && f.t_ns >= latched.t_ns),
        "{faults:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        shm_files(domain.name()).is_empty(),
        "{:?}",
        shm_files(domain.name())
    );
    domain.finish();
}

#[test]
fn a_main_loop_that_hangs_while_its_heartbeat_lives_is_named_and_the_rig_stops_in_the_safe_state() {
    let domain = TestDomain::new("rt-hang");
    let dir = std::env::temp_dir().join(format!("rig-rt-hang-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (mut rig, pids) = start_real_time_rig(&domain, &["--record", dir.to_str().unwrap()]);
    let plant_pid = pids.iter().find(|(n, _)| n == "plant").unwrap().1;
    // The plant's main thread stops for 4 s; its heartbeat thread goes on. Longer than the
    // hang bound (heartbeat_silent_after_s = 2 s), so the supervisor must stop the rig.
    let mut inject = std::process::Command::new(rig_tests::bin_path("rig"))
        .args([
            "inject",
            "--domain",
            domain.name(),
            "--kind",
            "hang",
            "--service",
            "plant",
            "--for",
            "4",
        ])
        .spawn()
        .unwrap();
    let status = rig
        .wait(HANG)
        .expect("rig exits after the hang is detected");
    let rest = rig.rest_of_stdout();
    print!("{rest}");
    assert!(inject.wait().unwrap().success(), "rig inject failed");
    assert!(!status.success(), "a hung service must fail the run");
    assert!(
        rest.contains("service plant hung (main loop stuck: no iteration for"),
        "{rest}"
    );
    assert!(rest.contains("while its heartbeat lives"), "{rest}");
    assert!(rest.contains("safe state: motor output zero"), "{rest}");
    // The plant exited after the hang (it was not SIGKILLed as a straggler).
    assert!(!rest.contains("were killed"), "{rest}");
    // SAFETY: signal 0 only checks whether the pid exists.
    assert!(
        unsafe { libc::kill(plant_pid, 0) } != 0,
        "the plant still runs"
    );
    // On the fault topic, recorded: first the plant's topic deadline, then the hang.
    let faults = recorded_faults(&dir);
    let rig_src = ServiceId::Supervisor as u8;
    let deadline = faults
        .iter()
        .find(|f| f.source == rig_src && f.code == FaultCode::TopicDeadline as u8 && f.active)
        .unwrap_or_else(|| panic!("no topic-deadline onset: {faults:?}"));
    assert_ne!(
        deadline.detail & (1 << (ServiceId::Plant as u8)),
        0,
        "the deadline names the plant: {deadline:?}"
    );
    let hung = faults
        .iter()
        .find(|f| f.source == rig_src && f.code == FaultCode::ServiceHung as u8 && f.active)
        .unwrap_or_else(|| panic!("no service-hung: {faults:?}"));
    assert_eq!(hung.detail, ServiceId::Plant as u64, "{hung:?}");
    assert!(deadline.t_ns < hung.t_ns, "{deadline:?} {hung:?}");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        shm_files(domain.name()).is_empty(),
        "{:?}",
        shm_files(domain.name())
    );
    domain.finish();
}
