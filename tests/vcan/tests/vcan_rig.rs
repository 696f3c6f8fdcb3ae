//! The rig end to end on a kernel vcan: `rig-emu` (the emulated steering, grip and motor
//! nodes), `sensors`, `plant`, `motor-driver` and `modulator` as separate processes, their CAN
//! traffic through the kernel's SocketCAN on `RIG_VCAN`, in lock-step, for a short scenario.
//!
//! The test is the lock-step supervisor itself (`rig up --hardware` refuses lock-step, and
//! does not start the emulator, since on the real rig the hardware is real): it starts every
//! process with `--clock lock-step --hardware --config FILE` (the scenario's configuration
//! with `[bus] backend = "socketcan"`) and drives the five phases of every step with
//! `rig_contract::ipc::LockstepRunner`, as `rig up` does. It records the rig-state and
//! motor-status streams in `rig up --record`'s CSV format and checks:
//!
//! * the streams equal the in-process rig's (`rig_runner::InProcessRig`, whose rows `rig sim
//!   --out` writes), row for row: the kernel's bus changes nothing. tests/tests/rig_up.rs
//!   checks the same processes on the virtual bus against the same in-process run, so the
//!   vcan run and the virtual-bus run give the same streams;
//! * the physics outcome of the virtual-bus test of `rig up` (tests/tests/rig_up.rs): no lost
//!   sample, motor commands within the limit and the motor driven, and the measured column
//!   angle and torque follow the emulated hardware's truth (so the streams are not equal by
//!   being equally wrong: a broken decoder fails here).
//!
//! Needs `RIG_VCAN` (tests/vcan/run); skips without it. Timeouts only bound a hang.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::{BusSection, IntentProfile, RigConfig, Scenario};
use rig_contract::ipc::{Domain, LockstepRunner, Participant};
use rig_contract::{MOTOR_STATUS, MotorStatus, RIG_STATE, RigState, ServiceId};
use rig_runner::InProcessRig;
use rig_supervisor::record::{csv_header, csv_row};
use rig_tests::{Proc, TestDomain, bin_path, shm_files};
use rig_vcan_tests::{HANG, vcan};
use std::path::PathBuf;
use std::process::Command;

/// The shipped scenario the run is made from: the uncooperative baseline of `rig_up.rs`.
const SCENARIO: &str = "uncooperative-assistive";

/// The two streams of a run, as CSV rows.
#[derive(Debug, Default)]
struct Streams {
    states: Vec<String>,
    motor: Vec<String>,
}

/// The short scenario of the run: `uncooperative-assistive` with the driver's and the
/// automation's Eq. 2.24 curves compressed (start at 0.05 s, 0.4 s rise, 0.2 s hold) and 0.7 s
/// long, so 700 steps exercise the whole swing to θ_H = 1 rad (the VM runs five debug
/// processes under TCG, about 30 times slower than this host).
fn scenario() -> Scenario {
    let mut s = Scenario::shipped(SCENARIO).unwrap();
    s.name = "vcan-short".into();
    s.duration_s = 0.7;
    let curve = |amplitude_rad| IntentProfile::Eq2_24 {
        delay_s: 0.05,
        transition_s: 0.4,
        hold_s: 0.2,
        amplitude_rad,
    };
    s.driver.intent = curve(1.0);
    s.automation.intent = curve(-0.9);
    s
}

/// Writes [`scenario`] to a file the processes read (`--scenario FILE`).
fn scenario_file(tag: &str) -> PathBuf {
    let s = scenario();
    let path = std::env::temp_dir().join(format!(
        "rig-vcan-{}-{tag}-scenario.toml",
        std::process::id()
    ));
    std::fs::write(&path, toml::to_string(&s).unwrap()).unwrap();
    let mut back = Scenario::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    // Where it was read from is no part of the file.
    assert_eq!(back.base_dir.as_deref(), path.parent());
    back.base_dir = None;
    assert_eq!(
        back,
        s,
        "the scenario does not survive its TOML file {}",
        path.display()
    );
    path
}

/// Writes the scenario's configuration with `bus` and `domain` to a file every process reads.
fn config_file(domain: &str, bus: BusSection, tag: &str) -> PathBuf {
    let s = scenario();
    let mut cfg = s.rig_config(&s.name).unwrap();
    cfg.rig.domain = domain.into();
    cfg.bus = bus;
    let path = std::env::temp_dir().join(format!("rig-vcan-{}-{tag}.toml", std::process::id()));
    std::fs::write(&path, cfg.to_toml_string().unwrap()).unwrap();
    let back = RigConfig::load(&path).unwrap();
    assert_eq!(
        back,
        cfg,
        "the configuration does not survive its TOML file {}",
        path.display()
    );
    path
}

/// One lock-step run of the five processes on `bus`; the test is the supervisor.
fn run_processes(bus: BusSection, tag: &str) -> Streams {
    let domain = TestDomain::new(tag);
    let d = domain.name().to_string();
    let config = config_file(&d, bus.clone(), tag);
    let scenario_path = scenario_file(tag);
    let scenario = scenario();
    let ipc = Domain::open(&d, ServiceId::Supervisor.name()).unwrap();
    // Readers before any writer, so nothing is missed.
    let mut states = ipc.reader(RIG_STATE).unwrap();
    let mut motor = ipc.reader(MOTOR_STATUS).unwrap();
    let participants: Vec<Participant> = rig_core::phase::participants(false, false);
    let mut runner = LockstepRunner::new(&ipc, &participants).unwrap();
    let mut procs: Vec<(ServiceId, Proc)> = Vec::new();
    for &(service, _) in &participants {
        let mut cmd = Command::new(bin_path(service.name()));
        cmd.args(["--domain", &d, "--scenario"])
            .arg(&scenario_path)
            .args(["--clock", "lock-step", "--hardware", "--config"])
            .arg(&config);
        if service == ServiceId::Emulator {
            cmd.args(["--no-socketcand", "--status-every", "0"]);
        }
        procs.push((service, Proc::spawn(service.name(), cmd)));
    }
    runner
        .wait_connected(HANG)
        .unwrap_or_else(|e| panic!("{tag}: the services did not connect: {e}"));
    let in_process = InProcessRig::new(&scenario).unwrap();
    let steps = in_process.steps_total();
    let step_ns = {
        let mut probe = InProcessRig::new(&scenario).unwrap();
        probe.step();
        probe.time_ns()
    };
    let mut out = Streams::default();
    let mut collect = |out: &mut Streams| {
        states.drain(|s| out.states.push(csv_row(&s))).unwrap();
        motor.drain(|m| out.motor.push(csv_row(&m))).unwrap();
    };
    for step in 0..steps {
        if let Err(e) = runner.run_step(step, step * step_ns, false, HANG) {
            let dead: Vec<String> = procs
                .iter_mut()
                .filter_map(|(s, p)| {
                    p.wait(std::time::Duration::from_millis(50))
                        .map(|st| format!("{} ({st})", s.name()))
                })
                .collect();
            panic!("{tag}: step {step} failed: {e}; exited: {dead:?}");
        }
        collect(&mut out);
    }
    runner
        .run_step(steps, steps * step_ns, true, HANG)
        .unwrap_or_else(|e| panic!("{tag}: the finish step failed: {e}"));
    for (service, p) in &mut procs {
        let status = p.wait(HANG).unwrap_or_else(|| {
            panic!(
                "{tag}: {} did not exit after the finish step",
                service.name()
            )
        });
        let rest = p.rest_of_stdout();
        print!("{rest}");
        assert!(
            status.success(),
            "{tag}: {} exited with {status}",
            service.name()
        );
    }
    collect(&mut out);
    assert_eq!(states.lost(), 0, "{tag}: the rig-state reader lost samples");
    assert_eq!(
        motor.lost(),
        0,
        "{tag}: the motor-status reader lost samples"
    );
    drop((states, motor, runner, ipc));
    let _ = std::fs::remove_file(&config);
    let _ = std::fs::remove_file(&scenario_path);
    let left = shm_files(&d);
    drop(domain);
    assert!(
        left.is_empty() || shm_files(&d).is_empty(),
        "{tag}: left in /dev/shm: {left:?}"
    );
    out
}

/// The in-process run of the same scenario (what `rig sim --out` writes), and its records.
fn run_in_process() -> (Streams, Vec<rig_runner::StepRecord>) {
    let mut rig = InProcessRig::new(&scenario()).unwrap();
    let mut out = Streams::default();
    let mut records = Vec::new();
    rig.run(|r| {
        out.states.push(csv_row(&r.state));
        out.motor.push(csv_row(&r.motor));
        records.push(*r);
    });
    (out, records)
}

/// Panics at the first row where `a` and `b` differ, naming the columns that differ.
fn assert_same_stream(
    what: &str,
    header: &str,
    a: &[String],
    a_name: &str,
    b: &[String],
    b_name: &str,
) {
    let cols: Vec<&str> = header.split(',').collect();
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        if x != y {
            let diffs: Vec<String> = cols
                .iter()
                .zip(x.split(',').zip(y.split(',')))
                .filter(|(_, (u, v))| u != v)
                .map(|(c, (u, v))| format!("{c}: {a_name} {u} vs {b_name} {v}"))
                .collect();
            panic!(
                "{what}: row {i} differs between {a_name} and {b_name}: {}",
                diffs.join("; ")
            );
        }
    }
    assert_eq!(
        a.len(),
        b.len(),
        "{what}: {a_name} has {} rows, {b_name} {}",
        a.len(),
        b.len()
    );
}

fn column(rows: &[String], header: &str, name: &str) -> Vec<f64> {
    let i = header
        .split(',')
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    rows.iter()
        .map(|r| {
            r.split(',')
                .nth(i)
                .unwrap()
                .parse::<f64>()
                .unwrap_or_else(|e| panic!("{name} in {r}: {e}"))
        })
        .collect()
}

#[test]
fn rig_on_vcan_in_lock_step_gives_the_in_process_streams_and_physics() {
    let Some((iface, _lock)) =
        vcan("rig_on_vcan_in_lock_step_gives_the_in_process_streams_and_physics")
    else {
        return;
    };
    let on_vcan = run_processes(
        BusSection::Socketcan {
            interface: iface.clone(),
        },
        "vcan",
    );
    let (in_process, records) = run_in_process();
    let vcan_name = format!("processes on {iface}");
    assert_same_stream(
        "rig state",
        &csv_header::<RigState>(),
        &on_vcan.states,
        &vcan_name,
        &in_process.states,
        "in-process rig",
    );
    // The processes publish one more motor status than there are steps: the finish step's,
    // when motor-driver commands the motor off (the in-process rig has no finish step).
    let (last, steps) = on_vcan.motor.split_last().expect("motor status rows");
    assert_same_stream(
        "motor status",
        &csv_header::<MotorStatus>(),
        steps,
        &vcan_name,
        &in_process.motor,
        "in-process rig",
    );
    let off = column(
        std::slice::from_ref(last),
        &csv_header::<MotorStatus>(),
        "commanded_duty",
    );
    assert_eq!(
        off,
        [0.0],
        "the finish step's motor status commands duty 0: {last}"
    );
    // No lost rig-state sample: sequence numbers 0..N-1, one per step.
    let seq = column(&on_vcan.states, &csv_header::<RigState>(), "seq");
    assert_eq!(seq.len(), records.len(), "one rig state per step");
    assert!(
        seq.iter().enumerate().all(|(i, s)| *s == i as f64),
        "rig-state sequence has gaps"
    );
    // Motor commands within the configured limit, and the motor was driven.
    let s = scenario();
    let limit = s.rig_config(&s.name).unwrap().host.motor_driver.duty_limit;
    let duty = column(
        &on_vcan.motor,
        &csv_header::<MotorStatus>(),
        "commanded_duty",
    );
    assert!(
        duty.iter().all(|d| d.abs() <= limit),
        "a commanded duty beyond the limit {limit}"
    );
    assert!(
        duty.iter().any(|d| d.abs() > 1e-3),
        "the motor was never driven"
    );
    // The non-adaptive uncooperative baseline (seed Fig. 2.5), as in rig_up.rs: the
    // automation's torque cancels the driver's, so θ_S stays near zero while θ_H swings. τ_H
    // and θ_H are the emulator's truth, from the in-process run (which the vcan run equals).
    let theta = column(
        &on_vcan.states,
        &csv_header::<RigState>(),
        "column_angle_rad",
    );
    let torque = column(
        &on_vcan.states,
        &csv_header::<RigState>(),
        "sensor_torque_nm",
    );
    let tau_a = column(
        &on_vcan.states,
        &csv_header::<RigState>(),
        "automation_torque_nm",
    );
    let (mut max_theta_h, mut max_theta_s, mut sum_h2, mut sum_res2) = (0.0f64, 0.0f64, 0.0, 0.0);
    for (i, r) in records.iter().enumerate() {
        max_theta_h = max_theta_h.max(r.truth.driver.intent.angle_rad.abs());
        max_theta_s = max_theta_s.max(theta[i].abs());
        let tau_h = r.truth.plant.driver_torque_nm;
        sum_h2 += tau_h * tau_h;
        sum_res2 += (tau_a[i] + tau_h).powi(2);
    }
    let cancel = (sum_res2 / sum_h2).sqrt();
    println!(
        "vcan run, {} steps: max |θ_H| {max_theta_h:.3} rad, max |θ_S| {max_theta_s:.4} rad, rms(τ_A+τ_H)/rms(τ_H) {cancel:.3}",
        records.len()
    );
    assert!(
        max_theta_h > 0.9,
        "the driver's intent reached only {max_theta_h} rad"
    );
    assert!(
        max_theta_s < 0.1 * max_theta_h,
        "θ_S {max_theta_s} is not near zero against θ_H {max_theta_h}"
    );
    assert!(cancel < 0.3, "τ_A does not cancel τ_H: residual {cancel}");
    // What the rig measured through the bus follows the emulated hardware's truth of the step
    // before (the frames of a step carry the state the previous step ended in): θ_S within one
    // encoder count (and rounding), τ_T within the sensor's noise (0.02 N·m at most here).
    let cfg = s.rig_config(&s.name).unwrap();
    let count_rad = std::f64::consts::TAU
        / (cfg.sensors.encoder_pulses_per_rev * cfg.sensors.encoder_edges_per_pulse) as f64;
    let (mut worst_angle, mut worst_torque, mut peak_torque) = (0.0f64, 0.0f64, 0.0f64);
    for i in 1..records.len() {
        let truth = &records[i - 1].truth.plant;
        worst_angle = worst_angle.max((theta[i] - truth.state.column_angle_rad).abs());
        worst_torque = worst_torque.max((torque[i] - truth.sensor_torque_nm).abs());
        peak_torque = peak_torque.max(truth.sensor_torque_nm.abs());
    }
    println!(
        "measured vs true: θ_S within {worst_angle:.2e} rad (one count {count_rad:.2e}), τ_T within {worst_torque:.3} N·m (peak {peak_torque:.3})"
    );
    assert!(
        peak_torque > 0.1,
        "the torque sensor saw only {peak_torque} N·m"
    );
    assert!(
        worst_angle <= 1.5 * count_rad,
        "measured θ_S is {worst_angle} rad off the emulated truth"
    );
    assert!(
        worst_torque < 0.05,
        "measured τ_T is {worst_torque} N·m off the emulated truth"
    );
}
