//! `rig estop` and `rig reset` from a second process against a running rig, as an operator
//! runs them: each prints the motor driver's answer to **its own** command (the answer
//! carries the command's token, printed as `[request N]` and recorded as the answer's
//! `limit`), never an older answer from the fault topic's history nor one that does not
//! come; the command is kept until the driver has read it; on a lock-step rig the e-stop's
//! quiet time passes on the driver's (simulated) clock. Each test runs its own rig on its
//! own domain and virtual bus. Timeouts and retry counts bound a hang only: nothing asserts
//! how fast anything ran.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_contract::{FaultCode, ServiceId};
use rig_tests::{
    Proc, TestDomain, bin_path, recorded_faults, run_rig, shm_files, start_real_time_rig,
};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

const HANG: Duration = Duration::from_secs(240);
const SHIPPED: &str = include_str!("../../rig-config/scenarios/uncooperative-assistive.toml");
/// Resets tried before giving up (a hang bound: each is answered or times out in 2 s).
const RESET_TRIES: usize = 100;

/// One `rig estop` / `rig reset`: its request token, whether it succeeded, its text.
#[derive(Debug, Clone)]
struct Asked {
    request: u64,
    ok: bool,
    text: String,
}

fn ask(domain: &TestDomain, what: &str, extra: &[&str]) -> Asked {
    let mut args = vec![what, "--domain", domain.name()];
    args.extend_from_slice(extra);
    let out = run_rig(&args);
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let request = text
        .rsplit_once("[request ")
        .and_then(|(_, r)| r.trim_end_matches(']').parse().ok())
        .unwrap_or_else(|| panic!("rig {what} printed no request token: {text}"));
    Asked {
        request,
        ok: out.status.success(),
        text,
    }
}

/// `rig estop`, which must be answered (`latched`, exit 0).
fn estop(domain: &TestDomain, asked: &mut Vec<(Asked, FaultCode)>) -> Asked {
    let a = ask(domain, "estop", &[]);
    assert!(a.ok, "rig estop failed: {}", a.text);
    assert!(
        a.text
            .contains("the motor driver confirms the safe state is latched (since t="),
        "{}",
        a.text
    );
    asked.push((a.clone(), FaultCode::Latched));
    a
}

/// `rig reset` until one clears the latch; every one must be answered (`refused`, exit 1,
/// or `cleared`, exit 0), none may go unanswered.
fn reset_until_cleared(domain: &TestDomain, asked: &mut Vec<(Asked, FaultCode)>) {
    for _ in 0..RESET_TRIES {
        let a = ask(domain, "reset", &[]);
        if a.ok {
            assert!(
                a.text
                    .contains("rig reset: the safe-state latch is cleared"),
                "{}",
                a.text
            );
            asked.push((a, FaultCode::Reset));
            return;
        }
        assert!(a.text.contains("rig reset: refused: "), "{}", a.text);
        asked.push((a, FaultCode::ResetRefused));
        std::thread::sleep(Duration::from_millis(300));
    }
    panic!("no reset cleared the latch in {RESET_TRIES} tries: {asked:?}");
}

/// Every printed answer is the motor driver's answer to that very command: the recording
/// holds exactly one message with the command's token, from the motor driver, of the code
/// the text said.
fn assert_each_answer_was_recorded(dir: &Path, asked: &[(Asked, FaultCode)]) {
    let faults: Vec<_> = recorded_faults(dir)
        .into_iter()
        .map(|f| (f.source, f.code, f.limit))
        .collect();
    for (a, code) in asked {
        let answers: Vec<_> = faults
            .iter()
            .filter(|(_, _, limit)| *limit == a.request as f64)
            .collect();
        assert_eq!(
            answers,
            vec![&(ServiceId::MotorDriver as u8, *code as u8, a.request as f64)],
            "the answer to {a:?} in the recording"
        );
    }
}

fn finish(domain: TestDomain, mut rig: Proc) {
    let down = run_rig(&["down", "--domain", domain.name()]);
    assert!(down.status.success());
    let status = rig.wait(HANG).expect("rig exits after rig down");
    print!("{}", rig.rest_of_stdout());
    assert!(status.success(), "{status}");
    assert!(
        shm_files(domain.name()).is_empty(),
        "{:?}",
        shm_files(domain.name())
    );
    domain.finish();
}

#[test]
fn rig_reset_and_rig_estop_print_the_motor_drivers_answer_to_their_own_command() {
    let domain = TestDomain::new("rt-safety-cmd");
    let dir = std::env::temp_dir().join(format!("rig-rt-safety-cmd-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (rig, _) = start_real_time_rig(&domain, &["--record", dir.to_str().unwrap()]);
    let mut asked = Vec::new();
    // E-stop and reset, six times: every reset is answered, and the one that says
    // "cleared" is recorded as the driver's reset (the CLI kept its command until then).
    for _ in 0..6 {
        estop(&domain, &mut asked);
        std::thread::sleep(Duration::from_millis(300));
        reset_until_cleared(&domain, &mut asked);
    }
    // `reset` events are in the fault topic's history now. A node babbling EStop_Steering
    // (100 Hz: e-stop frames, under the babble bound) refuses every reset while it lasts.
    let mut cmd = Command::new(bin_path("rig"));
    cmd.args([
        "inject",
        "--domain",
        domain.name(),
        "--kind",
        "babble",
        "--node",
        "steering",
        "--frame-id",
        "0x003",
        "--rate",
        "100",
        "--for",
        "100000",
    ]);
    // Until this test ends it (Ctrl-C): a babble of a fixed window could end, on a loaded
    // host, before the resets below were asked.
    let mut babble = Proc::spawn("rig inject", cmd);
    babble.wait_for_line("rig inject: babble: babbling", HANG);
    // The driver latches on the babbled e-stop frames (the latch was clear): ask resets
    // until one is refused for them (one asked before the driver read a frame finds the
    // latch clear, or clears one of a stall, and says so), bounded by RESET_TRIES (a hang bound only), rather than
    // sleeping a while and assuming it.
    let mut refused = false;
    for _ in 0..RESET_TRIES {
        let a = ask(&domain, "reset", &[]);
        if a.ok {
            // Before the driver read a babbled frame: nothing latched, or a latch of a stall
            // of this host cleared.
            assert!(
                a.text.contains("rig reset: nothing was latched")
                    || a.text
                        .contains("rig reset: the safe-state latch is cleared"),
                "{}",
                a.text
            );
            asked.push((a, FaultCode::Reset));
            std::thread::sleep(Duration::from_millis(100));
            continue;
        }
        assert!(
            a.text
                .contains("rig reset: refused: e-stop (EStop_Steering frames from node STEERING"),
            "{}",
            a.text
        );
        asked.push((a, FaultCode::ResetRefused));
        refused = true;
        break;
    }
    assert!(
        refused,
        "no reset was refused during the e-stop babble: {asked:?}"
    );
    for _ in 0..2 {
        let a = ask(&domain, "reset", &[]);
        assert!(
            !a.ok,
            "a reset during the e-stop babble must fail: {}",
            a.text
        );
        // The refusal names one active cause: the e-stop, or on a loaded host another one
        // that is active at the same moment (a steering timeout while the babble and a CPU
        // hog delay the frames: seen in `tests/soak`). Either way the reset is refused.
        assert!(
            a.text.contains("rig reset: refused: e-stop (EStop_Steering frames from node STEERING within the last 100 ms) is still active")
                || (a.text.contains("rig reset: refused: ") && a.text.contains(" is still active")),
            "{}",
            a.text
        );
        asked.push((a, FaultCode::ResetRefused));
    }
    // An e-stop on the latched rig: answered with the latch restated, not an old `latched`.
    estop(&domain, &mut asked);
    let status = babble
        .interrupt(HANG)
        .expect("rig inject ends the babble on SIGINT");
    print!("{}", babble.rest_of_stdout());
    assert!(status.success(), "rig inject failed: {status}");
    finish(domain, rig);
    assert_each_answer_was_recorded(&dir, &asked);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rig_reset_while_the_motor_driver_is_stopped_gets_no_answer_and_fails() {
    let domain = TestDomain::new("rt-safety-stop");
    // The supervisor's hang bound (2 s in the presets: it would stop the rig) raised, so that
    // the pause lasts until this test ends it, however long `rig reset` takes to start on a
    // loaded host: a pause of a fixed window could end before the reset gave up.
    let scenario =
        std::env::temp_dir().join(format!("rig-rt-safety-stop-{}.toml", std::process::id()));
    std::fs::write(
        &scenario,
        SHIPPED.replace(
            "[driver]",
            "[config]\nhost.supervisor.heartbeat_silent_after_s = 60.0\n\n[driver]",
        ),
    )
    .unwrap();
    let (rig, _) = start_real_time_rig(&domain, &["--scenario", scenario.to_str().unwrap()]);
    let mut asked = Vec::new();
    // A `reset` answer in the fault topic's history first.
    estop(&domain, &mut asked);
    std::thread::sleep(Duration::from_millis(300));
    reset_until_cleared(&domain, &mut asked);
    // The motor driver stopped until this test ends the pause (Ctrl-C to `rig inject`).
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
        "100000",
    ]);
    let mut pause = Proc::spawn("rig inject", cmd);
    pause.wait_for_line("SIGSTOP to motor-driver", HANG);
    let a = ask(&domain, "reset", &["--timeout", "0.3"]);
    assert!(!a.ok, "{}", a.text);
    assert!(
        a.text
            .contains("rig reset: no answer from the motor driver within 0.3 s"),
        "{}",
        a.text
    );
    assert!(!a.text.contains("cleared"), "{}", a.text);
    let status = pause
        .interrupt(HANG)
        .expect("rig inject ends the pause on SIGINT");
    let out = pause.rest_of_stdout();
    print!("{out}");
    assert!(status.success(), "rig inject failed: {status}");
    assert!(out.contains("SIGCONT to pid"), "{out}");
    // Running again: answered (the pause latched the topic deadline).
    reset_until_cleared(&domain, &mut asked);
    finish(domain, rig);
    let _ = std::fs::remove_file(scenario);
}

#[test]
fn on_a_lock_step_rig_rig_reset_clears_the_latch_of_rig_estop_once_the_estop_frames_are_quiet() {
    let domain = TestDomain::new("ls-safety-cmd");
    // Lock-step (the default clock), long enough for the test.
    let (rig, _) = rig_tests::start_lockstep_rig(&domain, "3600", &[]);
    let mut asked = Vec::new();
    for _ in 0..2 {
        estop(&domain, &mut asked);
        // The EStop_Host frames are stamped with CLOCK_MONOTONIC, the driver runs on
        // simulated time: the reset must go through once 100 ms of simulated time passed.
        reset_until_cleared(&domain, &mut asked);
    }
    // Every refusal on the way named the operator's e-stop frames: node HOST, not the
    // sensors service (ServiceId 1).
    for (a, code) in &asked {
        if *code == FaultCode::ResetRefused {
            assert!(
                a.text
                    .contains("refused: e-stop (EStop_Host frames from node HOST"),
                "{}",
                a.text
            );
        }
    }
    finish(domain, rig);
}
