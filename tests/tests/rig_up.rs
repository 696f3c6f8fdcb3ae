//! The rig as separate processes under `rig up`, on a private virtual bus and domain:
//! lock-step runs (deterministic, equal to the in-process run), a real-time run, the
//! supervisor's reaction to Ctrl-C, SIGTERM and a killed service, and `rig status`/`rig down`.
//! Timeouts here bound a hang only; nothing asserts how fast anything ran.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::Scenario;
use rig_runner::InProcessRig;
use rig_tests::{Proc, TestDomain, bin_path, shm_files, start_real_time_rig};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const HANG: Duration = Duration::from_secs(240);

fn rig() -> Command {
    Command::new(bin_path("rig"))
}

/// `rig up` on `domain` with `args`, waits for its exit; (success, stdout).
fn rig_up(domain: &TestDomain, args: &[&str]) -> (bool, String) {
    let out = rig()
        .args(["up", "--domain", domain.name(), "--no-socketcand"])
        .args(args)
        .output()
        .expect("run rig up");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    println!("{stdout}");
    (out.status.success(), stdout)
}

fn tmp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rig-test-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn column(path: &Path, name: &str) -> Vec<f64> {
    rig_tests::csv_column(path, name)
}

fn assert_no_shm(domain: &TestDomain) {
    let left = shm_files(domain.name());
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

#[test]
fn lockstep_run_is_deterministic_equals_in_process_and_behaves_as_the_baseline_model() {
    let domain = TestDomain::new("ls-det");
    let (a, b, sim) = (tmp_dir("ls-a"), tmp_dir("ls-b"), tmp_dir("ls-sim"));
    let seconds = "10";
    for dir in [&a, &b] {
        let (ok, out) = rig_up(
            &domain,
            &[
                "--clock",
                "lock-step",
                "--duration",
                seconds,
                "--record",
                dir.to_str().unwrap(),
            ],
        );
        assert!(ok, "rig up failed");
        assert!(out.contains("lock-step run completed"), "{out}");
        // Every service answered every phase of every step (else the run stops with an
        // error naming the service); the final status still hears every heartbeat.
        for s in ["rig-emu", "sensors", "plant", "motor-driver", "modulator"] {
            assert!(
                out.lines()
                    .any(|l| l.trim_start().starts_with(s) && l.contains(" alive ")),
                "{s} not alive at the end: {out}"
            );
        }
        assert!(out.contains("gaps 0, reader losses: rig state 0"), "{out}");
        assert_no_shm(&domain);
    }
    // No lost rig-state sample: 10 s at 1 kHz, sequence numbers 0..N-1.
    let seq = column(&a.join("rig_state.csv"), "seq");
    assert_eq!(seq.len(), 10_000);
    assert!(seq.iter().enumerate().all(|(i, s)| *s == i as f64));
    // Two runs: bit-identical streams.
    let ra = std::fs::read(a.join("rig_state.csv")).unwrap();
    assert_eq!(ra, std::fs::read(b.join("rig_state.csv")).unwrap());
    // The multi-process run equals the in-process one (`rig sim`, the same step functions).
    let st = rig()
        .args(["sim", "--duration", seconds, "--out", sim.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(
        ra,
        std::fs::read(sim.join("rig_state.csv")).unwrap(),
        "multi-process and in-process rig-state streams differ"
    );
    // Motor commands within the configured limit.
    let scenario = Scenario::shipped("uncooperative-assistive").unwrap();
    let cfg = scenario.rig_config(&scenario.name).unwrap();
    let limit = cfg.host.motor_driver.duty_limit;
    let duty = column(&a.join("motor_status.csv"), "commanded_duty");
    assert!(duty.iter().all(|d| d.abs() <= limit), "duty beyond {limit}");
    assert!(duty.iter().any(|d| d.abs() > 1e-3), "the motor was driven");
    // The non-adaptive uncooperative baseline (seed Fig. 2.5): the automation's torque
    // cancels the driver's, so θ_S stays near zero while θ_H swings to 1 rad. τ_H is the
    // emulator's truth; the in-process run gives it for the same (bit-identical) run.
    let mut rig = InProcessRig::new(&Scenario {
        duration_s: 10.0,
        ..scenario
    })
    .unwrap();
    let (mut max_theta_h, mut max_theta_s) = (0.0f64, 0.0f64);
    let (mut sum_h2, mut sum_res2) = (0.0, 0.0);
    let mut states = Vec::new();
    rig.run(|r| {
        max_theta_h = max_theta_h.max(r.truth.driver.intent.angle_rad.abs());
        max_theta_s = max_theta_s.max(r.state.column_angle_rad.abs());
        let tau_h = r.truth.plant.driver_torque_nm;
        sum_h2 += tau_h * tau_h;
        let res = r.state.automation_torque_nm + tau_h;
        sum_res2 += res * res;
        states.push(r.state.column_angle_rad);
    });
    let cancel = (sum_res2 / sum_h2).sqrt();
    println!(
        "baseline: max |θ_H| {max_theta_h:.3} rad, max |θ_S| {max_theta_s:.4} rad, rms(τ_A+τ_H)/rms(τ_H) {cancel:.3}"
    );
    let csv_theta = column(&a.join("rig_state.csv"), "column_angle_rad");
    assert_eq!(
        csv_theta, states,
        "the in-process check ran the same stream"
    );
    assert!(
        max_theta_h > 0.9,
        "the driver's intent reached {max_theta_h}"
    );
    assert!(
        max_theta_s < 0.1 * max_theta_h,
        "θ_S {max_theta_s} is not near zero against θ_H {max_theta_h}"
    );
    assert!(cancel < 0.3, "τ_A does not cancel τ_H: residual {cancel}");
    for d in [a, b, sim] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn real_time_run_works_and_prints_its_timing() {
    let domain = TestDomain::new("rt");
    let (ok, out) = rig_up(
        &domain,
        &[
            "--clock",
            "real-time",
            "--duration",
            "3",
            "--status-every",
            "1",
        ],
    );
    assert!(ok, "rig up failed");
    assert!(out.contains("duration elapsed"), "{out}");
    for s in ["rig-emu", "sensors", "plant", "motor-driver", "modulator"] {
        assert!(
            out.lines()
                .any(|l| l.trim_start().starts_with(s) && l.contains(" alive ")),
            "{s} not alive: {out}"
        );
    }
    let loop_line = out
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with("loop:"))
        .expect("loop timing printed");
    println!("timing (not asserted): {loop_line}");
    let received: u64 = out
        .split("rig states received ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .expect("rig states received");
    assert!(received > 100, "only {received} rig states in 3 s");
    assert!(out.contains("safe state: motor output zero"), "{out}");
    assert_no_shm(&domain);
}

fn start_rig(domain: &TestDomain) -> (Proc, Vec<(String, i32)>) {
    start_real_time_rig(domain, &[])
}

fn signal_stops_the_rig_in_the_safe_state(sig: i32, tag: &str) {
    let domain = TestDomain::new(tag);
    let (mut p, pids) = start_rig(&domain);
    assert_eq!(pids.len(), 5);
    std::thread::sleep(Duration::from_millis(500));
    let status = p.signal_and_wait(sig, HANG).expect("rig exits");
    let rest = p.rest_of_stdout();
    print!("{rest}");
    assert!(status.success(), "exit status {status}");
    assert!(rest.contains("safe state: motor output zero"), "{rest}");
    assert!(rest.contains("stopped by signal"), "{rest}");
    for (name, pid) in pids {
        // SAFETY: signal 0 only checks whether the pid exists.
        let exists = unsafe { libc::kill(pid, 0) } == 0;
        assert!(!exists, "{name} (pid {pid}) still runs");
    }
    assert_no_shm(&domain);
}

#[test]
fn sigint_ends_in_the_safe_state_and_a_clean_exit() {
    signal_stops_the_rig_in_the_safe_state(libc::SIGINT, "sigint");
}

#[test]
fn sigterm_ends_in_the_safe_state_and_a_clean_exit() {
    signal_stops_the_rig_in_the_safe_state(libc::SIGTERM, "sigterm");
}

#[test]
fn a_killed_service_is_named_and_the_rig_stops_in_the_safe_state() {
    // rig-emu is the hardware: killing it is a power loss, no motor node to confirm.
    for victim in ["plant", "motor-driver", "sensors", "modulator"] {
        let domain = TestDomain::new(&format!("kill-{victim}"));
        let (mut p, pids) = start_rig(&domain);
        let pid = pids.iter().find(|(n, _)| n == victim).unwrap().1;
        std::thread::sleep(Duration::from_millis(300));
        // SAFETY: kill(2) on a service of this test's rig.
        unsafe { libc::kill(pid, libc::SIGKILL) };
        let status = p.wait(HANG).expect("rig exits");
        let rest = p.rest_of_stdout();
        print!("{rest}");
        assert!(!status.success(), "a dead service must fail the run");
        assert!(
            rest.contains(&format!(
                "service {victim} died (killed by signal 9 (SIGKILL))"
            )),
            "{rest}"
        );
        assert!(rest.contains("safe state: motor output zero"), "{rest}");
        assert_no_shm(&domain);
    }
}

#[test]
fn status_and_down_talk_to_a_running_rig() {
    let domain = TestDomain::new("down");
    let (mut p, _) = start_rig(&domain);
    // A second rig on the same domain is refused.
    let (ok, _) = rig_up(&domain, &["--clock", "real-time", "--duration", "1"]);
    assert!(!ok, "a second rig on a running domain must be refused");
    let st = rig()
        .args(["status", "--domain", domain.name()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&st.stdout);
    println!("{text}");
    assert!(st.status.success());
    for s in ["rig-emu", "sensors", "plant", "motor-driver", "modulator"] {
        assert!(
            text.lines()
                .any(|l| l.trim_start().starts_with(s) && l.contains(" alive ")),
            "{s} not in status: {text}"
        );
    }
    let down = rig()
        .args(["down", "--domain", domain.name()])
        .output()
        .unwrap();
    println!("{}", String::from_utf8_lossy(&down.stdout));
    assert!(down.status.success());
    let status = p.wait(HANG).expect("rig exits after rig down");
    let rest = p.rest_of_stdout();
    print!("{rest}");
    assert!(status.success());
    assert!(rest.contains("safe state: motor output zero"), "{rest}");
    assert_no_shm(&domain);
    // Nothing runs any more: status says so and fails.
    let st = rig()
        .args(["status", "--domain", domain.name()])
        .status()
        .unwrap();
    assert!(!st.success());
}

#[test]
fn after_a_killed_supervisor_the_next_rig_up_starts_clean() {
    let domain = TestDomain::new("crash");
    let (mut p, pids) = start_rig(&domain);
    p.signal_and_wait(libc::SIGKILL, HANG).expect("rig killed");
    // The services get SIGTERM as their parent-death signal and stop themselves.
    for (name, pid) in &pids {
        let mut gone = false;
        for _ in 0..2000 {
            // SAFETY: signal 0 only checks whether the pid exists.
            if unsafe { libc::kill(*pid, 0) } != 0 {
                gone = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(gone, "{name} outlived its supervisor");
    }
    let (ok, out) = rig_up(&domain, &["--clock", "lock-step", "--duration", "0.5"]);
    assert!(ok, "rig up after a crash failed: {out}");
    assert_no_shm(&domain);
}

#[test]
fn start_up_failures_name_the_service_or_the_input() {
    let domain = TestDomain::new("bad");
    // A missing binary: named, with the command that builds it.
    let empty = tmp_dir("empty-bin");
    std::fs::create_dir_all(&empty).unwrap();
    let out = rig()
        .args(["up", "--domain", domain.name(), "--bin-dir"])
        .arg(&empty)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("the binary of service rig-emu is missing"),
        "{err}"
    );
    assert!(err.contains("cargo build"), "{err}");
    // A negative duration reaches the range check (not clap's "unexpected argument").
    for (opt, v) in [("--duration", "-1"), ("--status-every", "-2")] {
        let out = rig()
            .args(["up", "--domain", domain.name(), opt, v])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(
            err.contains(&format!(
                "{opt} {v}: expected a non-negative, finite number of seconds"
            )),
            "{err}"
        );
    }
    // A bad scenario name.
    let out = rig()
        .args([
            "up",
            "--domain",
            domain.name(),
            "--scenario",
            "no-such-case",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("no-such-case"), "{err}");
    // … with the shipped names to choose from.
    assert!(err.contains("known: uncooperative-assistive"), "{err}");
    // A service that exits during start-up: an unusable config file for everyone... is
    // rejected before anything starts; a bad --duration too.
    let out = rig()
        .args(["up", "--domain", domain.name(), "--duration=-1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("--duration -1"), "{err}");
    // --hardware with the scenario's virtual-bus configuration: no hardware is there.
    let out = rig()
        .args(["up", "--domain", domain.name(), "--hardware"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("--hardware") && err.contains("virtual bus"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(empty);
    assert_no_shm(&domain);
}

#[test]
fn the_nmpc_modulator_runs_inside_rig_up_with_the_scheme_chosen_and_equals_in_process() {
    let domain = TestDomain::new("nmpc");
    let (rec, sim) = (tmp_dir("nmpc-rec"), tmp_dir("nmpc-sim"));
    let opts = [
        "--policy",
        "nmpc",
        "--scheme",
        "assistive",
        "--duration",
        "4",
    ];
    let (ok, out) = rig_up(
        &domain,
        &[
            &["--clock", "lock-step", "--record", rec.to_str().unwrap()][..],
            &opts[..],
        ]
        .concat(),
    );
    assert!(ok, "rig up failed: {out}");
    let st = rig()
        .arg("sim")
        .args(opts)
        .args(["--out", sim.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(st.success());
    let recorded = std::fs::read(rec.join("rig_state.csv")).unwrap();
    assert_eq!(
        recorded,
        std::fs::read(sim.join("rig_state.csv")).unwrap(),
        "multi-process and in-process NMPC runs differ"
    );
    // Uncooperative, driver impedance sufficient, assistive weights (seed Fig. 2.5): the
    // adaptive automation lowers its impedance from the preset's [0.5, 1] and the wheel
    // follows the driver instead of staying at zero.
    let b = column(&rec.join("rig_state.csv"), "automation_damping_nms_per_rad");
    let k = column(
        &rec.join("rig_state.csv"),
        "automation_stiffness_nm_per_rad",
    );
    let theta = column(&rec.join("rig_state.csv"), "column_angle_rad");
    let (b_end, k_end, th_end) = (b[b.len() - 1], k[k.len() - 1], theta[theta.len() - 1]);
    println!("NMPC at 4 s: B_A {b_end:.4}, K_A {k_end:.4}, θ_S {th_end:.4}");
    assert!(
        b_end < 0.25 && k_end < 0.5,
        "Z_A did not go down: {b_end}, {k_end}"
    );
    assert!(b.iter().chain(&k).all(|v| *v >= 0.0), "negative impedance");
    assert!(th_end > 0.1, "θ_S {th_end} did not follow the driver");
    for d in [rec, sim] {
        let _ = std::fs::remove_dir_all(d);
    }
}
