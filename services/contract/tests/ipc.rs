//! Tests of the IPC layer (`rig_contract::ipc`). Every test runs on its own domain and removes
//! the domain's files at the end. The cross-process tests re-execute this test binary
//! (`--exact xproc_child`) with `IPC_TEST_ROLE` telling the child what to do.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::BufRead;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use rig_contract::ipc::{
    Domain, FdWaitable, IpcError, LockstepClient, LockstepRunner, Reader, Stamped, Waitable,
    Writer, wait_any,
};
use rig_contract::*;
use rig_testkit::{Kid, TestDomain};

// ---------------------------------------------------------------- helpers

/// Opens a node of `td`.
fn node(td: &TestDomain, name: &str) -> Domain {
    Domain::open(td.name(), name).unwrap()
}

/// Deterministic, distinct content per type and index (every field that matters set,
/// including the last one, so a layout mismatch shows).
trait Gen: Stamped + PartialEq {
    fn make(i: u64) -> Self;
}

fn f(i: u64, k: u64) -> f64 {
    (i * 10 + k) as f64 * 0.125
}

impl Gen for SensorSample {
    fn make(i: u64) -> Self {
        SensorSample {
            stamp: Stamp {
                seq: 0,
                t_ns: 1000 + i,
            },
            steering_rx_ns: 7 + i,
            column_angle_rad: f(i, 1),
            encoder_count: -(i as i64),
            sensor_torque_nm: f(i, 2),
            steering_status_bits: 3,
            steering_stale: i.is_multiple_of(2),
            grip_status_bits: 5,
            grip_stale: true,
            reserved: [0; 4],
            grip_rx_ns: 9 + i,
            grip_force_n: f(i, 3),
            grip_raw_count: 77 + i as i64,
            steering: StreamCounters {
                ok: i,
                lost: 1,
                ..Default::default()
            },
            grip: StreamCounters {
                undecodable: 100 + i,
                ..Default::default()
            },
        }
    }
}

impl Gen for MotorCommandRequest {
    fn make(i: u64) -> Self {
        MotorCommandRequest {
            stamp: Stamp {
                seq: 0,
                t_ns: 2000 + i,
            },
            duty: 0.01 * i as f64,
            column_torque_nm: f(i, 4),
            mode: MotorModeCode::Duty as u8,
            reserved: [0; 7],
        }
    }
}

impl Gen for MotorStatus {
    fn make(i: u64) -> Self {
        MotorStatus {
            stamp: Stamp {
                seq: 0,
                t_ns: 3000 + i,
            },
            motor_rx_ns: i,
            applied_duty: f(i, 5),
            current_a: f(i, 6),
            bus_voltage_v: 12.0,
            commanded_duty: f(i, 7),
            node_fault_bits: 0x81,
            node_mode: 2,
            request_stale: true,
            motor_state_stale: false,
            limited: true,
            reserved: [0; 3],
            motor_state: StreamCounters {
                corrupt: i,
                ..Default::default()
            },
            commands_sent: 5000 + i,
        }
    }
}

impl Gen for ImpedanceCommand {
    fn make(i: u64) -> Self {
        ImpedanceCommand {
            stamp: Stamp {
                seq: 0,
                t_ns: 4000 + i,
            },
            damping_nms_per_rad: f(i, 1),
            stiffness_nm_per_rad: f(i, 2),
            intent_rad: f(i, 3),
            intent_rate_rad_per_s: f(i, 4),
            intent_accel_rad_per_s2: f(i, 5),
            gamma: [f(i, 6), f(i, 7)],
            kkt_norm: f(i, 8),
            solve_ns: 123 + i,
            iterations: 4 + i as u32,
            policy: PolicyCode::NmpcPc as u8,
            fallback: FallbackCode::StaleInput as u8,
            scheme: rig_contract::SchemeCode::Adaptive as u8,
            reserved: [0; 1],
            weights: [f(i, 9), f(i, 10), f(i, 11)],
        }
    }
}

impl Gen for RigState {
    fn make(i: u64) -> Self {
        RigState {
            stamp: Stamp {
                seq: 0,
                t_ns: 5000 + i,
            },
            column_angle_rad: f(i, 1),
            duty: f(i, 2),
            vehicle_distance_m: f(i, 3),
            grip_level: 4,
            sensors_stale: true,
            motor_stale: true,
            sensor_seq: 600 + i,
            impedance_seq: 700 + i,
            ..Default::default()
        }
    }
}

impl Gen for LoopTiming {
    fn make(i: u64) -> Self {
        let mut t = LoopTiming {
            stamp: Stamp {
                seq: 0,
                t_ns: 6000 + i,
            },
            cycles: i,
            skipped: 1,
            overruns: 2,
            max_lateness_ns: 3,
            max_compute_ns: 4,
            ..Default::default()
        };
        t.lateness_us_log2[0] = i;
        t.compute_us_log2[HISTOGRAM_BUCKETS - 1] = 800 + i;
        t
    }
}

impl Gen for StepRequest {
    fn make(i: u64) -> Self {
        StepRequest {
            stamp: Stamp {
                seq: 0,
                t_ns: 7000 + i,
            },
            phase: 2,
            last: i % 2 == 1,
            reserved: [0; 6],
        }
    }
}

impl Gen for StepDone {
    fn make(i: u64) -> Self {
        StepDone {
            stamp: Stamp {
                seq: 0,
                t_ns: 8000 + i,
            },
            step: 900 + i,
            phase: 1,
            service: 3,
            reserved: [0; 6],
        }
    }
}

impl Gen for ServiceStatus {
    fn make(i: u64) -> Self {
        ServiceStatus {
            stamp: Stamp {
                seq: 0,
                t_ns: 9000 + i,
            },
            service: ServiceId::Plant as u8,
            state: ServiceStateCode::Degraded as u8,
            reserved: [0; 6],
            iterations: i,
            published: 2 * i,
            rejected: 3,
            pid: 4242,
        }
    }
}

fn expected<T: Gen>(i: u64) -> T {
    let mut m = T::make(i);
    m.stamp_mut().seq = i;
    m
}

// ---------------------------------------------------------------- cross-process plumbing

const ROLE_ENV: &str = "IPC_TEST_ROLE";
const DOMAIN_ENV: &str = "IPC_TEST_DOMAIN";

/// A child in `role` on `domain` (the test binary re-run as `xproc_child`).
fn kid(role: &str, domain: &str, env: &[(&str, String)]) -> Kid {
    let mut e = vec![
        (ROLE_ENV, role.to_string()),
        (DOMAIN_ENV, domain.to_string()),
    ];
    e.extend_from_slice(env);
    Kid::spawn("xproc_child", "IPC ", &e)
}

/// Fewer than the smallest subscriber buffer (STEP_REQUEST: 16), so none is lost.
const N_EACH: u64 = 12;

fn publish_n<T: Gen>(w: &mut Writer<T>) {
    for i in 0..N_EACH {
        // The writer overwrites whatever seq the caller put in.
        let mut m = T::make(i);
        m.stamp_mut().seq = 12345;
        assert_eq!(w.publish(m).unwrap(), i);
    }
}

/// The child side: does nothing unless started by a cross-process test.
#[test]
fn xproc_child() {
    let Ok(role) = std::env::var(ROLE_ENV) else {
        return;
    };
    let domain = std::env::var(DOMAIN_ENV).unwrap();
    let go = Arc::new(AtomicBool::new(false));
    let stop = Arc::new(AtomicBool::new(false));
    {
        let (go, stop) = (Arc::clone(&go), Arc::clone(&stop));
        std::thread::spawn(move || {
            for line in std::io::stdin().lock().lines().map_while(Result::ok) {
                match line.trim() {
                    "GO" => go.store(true, Ordering::Release),
                    "STOP" => stop.store(true, Ordering::Release),
                    _ => {}
                }
            }
            stop.store(true, Ordering::Release);
        });
    }
    let wait_flag = |flag: &AtomicBool| {
        while !flag.load(Ordering::Acquire) {
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    let d = Domain::open(&domain, &role).unwrap();
    match role.as_str() {
        "write-all" => {
            let mut w1 = d.writer(SENSOR_SAMPLE).unwrap();
            let mut w2 = d.writer(MOTOR_REQUEST).unwrap();
            let mut w3 = d.writer(MOTOR_STATUS).unwrap();
            let mut w4 = d.writer(RIG_STATE).unwrap();
            let mut w5 = d.writer(LOOP_TIMING).unwrap();
            let mut w6 = d.writer(IMPEDANCE).unwrap();
            let mut w7 = d.writer(SERVICE_STATUS).unwrap();
            let mut w8 = d.writer(STEP_REQUEST).unwrap();
            let mut w9 = d.writer(STEP_DONE).unwrap();
            println!("IPC READY");
            wait_flag(&go);
            publish_n(&mut w1);
            publish_n(&mut w2);
            publish_n(&mut w3);
            publish_n(&mut w4);
            publish_n(&mut w5);
            publish_n(&mut w6);
            publish_n(&mut w7);
            publish_n(&mut w8);
            publish_n(&mut w9);
            println!("IPC RESULT published={}", 9 * N_EACH);
            wait_flag(&stop);
        }
        "dead-writer" => {
            let mut w = d.writer(RIG_STATE).unwrap();
            w.publish(RigState::make(0)).unwrap();
            println!("IPC READY pid={}", std::process::id());
            // Killed by the parent.
            loop {
                std::thread::sleep(Duration::from_secs(1));
            }
        }
        "ls-p0" | "ls-p1" => {
            let mut sensors_w = (role == "ls-p0").then(|| d.writer(SENSOR_SAMPLE).unwrap());
            let mut sensors_r = (role == "ls-p1").then(|| d.reader(SENSOR_SAMPLE).unwrap());
            let mut state_w = (role == "ls-p1").then(|| d.writer(RIG_STATE).unwrap());
            let (service, phase) = if role == "ls-p0" {
                (ServiceId::Sensors, 0)
            } else {
                (ServiceId::Plant, 1)
            };
            let mut client = LockstepClient::new(&d, service, phase).unwrap();
            println!("IPC READY");
            let (mut steps, mut bad, mut next) = (0u64, 0u64, 0u64);
            loop {
                let Some(req) = client.next_request(Duration::from_secs(60)).unwrap() else {
                    bad += 1_000_000;
                    break;
                };
                let step = req.stamp.seq;
                if step != next || req.phase != phase {
                    bad += 1;
                }
                next = step + 1;
                if let Some(w) = &mut sensors_w {
                    let mut s = SensorSample::make(step);
                    s.stamp.t_ns = req.stamp.t_ns;
                    s.encoder_count = step as i64;
                    w.publish(s).unwrap();
                }
                if let (Some(r), Some(w)) = (&mut sensors_r, &mut state_w) {
                    // Phase 0 of this step must have run before phase 1.
                    match r.latest().unwrap() {
                        Some(s) if s.encoder_count == step as i64 => {}
                        _ => bad += 1,
                    }
                    w.publish(RigState {
                        stamp: Stamp {
                            seq: 0,
                            t_ns: req.stamp.t_ns,
                        },
                        sensor_seq: step,
                        ..Default::default()
                    })
                    .unwrap();
                }
                client.done(&req).unwrap();
                steps += 1;
                if req.last {
                    break;
                }
            }
            let lost = sensors_r.as_ref().map_or(0, Reader::lost);
            println!("IPC RESULT steps={steps} bad={bad} lost={lost}");
            wait_flag(&stop);
        }
        other => panic!("unknown role {other}"),
    }
}

/// Receives `N_EACH` samples of one type and checks content and sequence numbers.
fn check_received<T: Gen>(r: &mut Reader<T>, got: &mut u64) -> bool {
    while let Some(m) = r.try_take().unwrap() {
        let i = m.stamp().seq;
        assert_eq!(m, expected::<T>(i), "{}", r.spec().name);
        assert_eq!(i, r.received() - 1, "{}: in order from 0", r.spec().name);
        *got += 1;
    }
    r.received() == N_EACH
}

// ---------------------------------------------------------------- tests

#[test]
fn every_message_type_crosses_processes() {
    let td = TestDomain::new("alltypes");
    {
        let d = node(&td, "parent");
        let mut r1 = d.reader(SENSOR_SAMPLE).unwrap();
        let mut r2 = d.reader(MOTOR_REQUEST).unwrap();
        let mut r3 = d.reader(MOTOR_STATUS).unwrap();
        let mut r4 = d.reader(RIG_STATE).unwrap();
        let mut r5 = d.reader(LOOP_TIMING).unwrap();
        let mut r6 = d.reader(IMPEDANCE).unwrap();
        let mut r7 = d.reader(SERVICE_STATUS).unwrap();
        let mut r8 = d.reader(STEP_REQUEST).unwrap();
        let mut r9 = d.reader(STEP_DONE).unwrap();
        let mut kid = kid("write-all", td.name(), &[]);
        kid.expect("READY");
        assert_eq!(r4.writers(), 1);
        kid.say("GO");
        let mut got = 0u64;
        let start = Instant::now();
        loop {
            let done = [
                check_received(&mut r1, &mut got),
                check_received(&mut r2, &mut got),
                check_received(&mut r3, &mut got),
                check_received(&mut r4, &mut got),
                check_received(&mut r5, &mut got),
                check_received(&mut r6, &mut got),
                check_received(&mut r7, &mut got),
                check_received(&mut r8, &mut got),
                check_received(&mut r9, &mut got),
            ];
            if done.iter().all(|&d| d) {
                break;
            }
            assert!(start.elapsed() < Duration::from_secs(60), "got only {got}");
            let w: [&dyn Waitable; 9] = [&r1, &r2, &r3, &r4, &r5, &r6, &r7, &r8, &r9];
            wait_any(&w, Duration::from_millis(100)).unwrap();
        }
        assert_eq!(got, 9 * N_EACH);
        assert_eq!(kid.result()["published"], 9 * N_EACH);
        for lost in [r1.lost(), r4.lost(), r7.lost(), r9.lost()] {
            assert_eq!(lost, 0);
        }
        kid.say("STOP");
        kid.wait();
    }
    td.finish();
}

#[test]
fn writer_sets_sequence_numbers() {
    let td = TestDomain::new("seq");
    {
        let d = node(&td, "seq");
        let mut r = d.reader(MOTOR_REQUEST).unwrap();
        let mut w = d.writer(MOTOR_REQUEST).unwrap();
        for i in 0..5u64 {
            let mut m = MotorCommandRequest::make(i);
            m.stamp.seq = 999 - i;
            assert_eq!(w.publish(m).unwrap(), i);
        }
        assert_eq!(w.next_seq(), 5);
        let mut seqs = Vec::new();
        assert_eq!(
            r.drain(|m| seqs.push((m.stamp.seq, m.stamp.t_ns))).unwrap(),
            5
        );
        assert_eq!(seqs, (0..5).map(|i| (i, 2000 + i)).collect::<Vec<_>>());
        assert_eq!(r.lost(), 0);
        assert_eq!(r.last_stamp().map(|s| s.seq), Some(4));
        assert!(r.try_take().unwrap().is_none());
        assert!(r.latest().unwrap().is_none());
        w.publish(MotorCommandRequest::make(7)).unwrap();
        w.publish(MotorCommandRequest::make(8)).unwrap();
        assert_eq!(r.latest().unwrap().map(|m| m.stamp.t_ns), Some(2008));
        assert_eq!(r.received(), 7);
    }
    td.finish();
}

#[test]
fn exact_loss_when_reader_falls_behind() {
    let td = TestDomain::new("loss");
    {
        let d = node(&td, "loss");
        let mut r = d.reader(RIG_STATE).unwrap();
        let mut w = d.writer(RIG_STATE).unwrap();
        let buffer = RIG_STATE.spec.subscriber_buffer as u64;
        w.publish(RigState::make(0)).unwrap();
        assert_eq!(r.try_take().unwrap().unwrap().stamp.seq, 0);
        let n = buffer + 476;
        for i in 1..=n {
            w.publish(RigState::make(i)).unwrap();
        }
        let mut seqs = Vec::new();
        r.drain(|m| seqs.push(m.stamp.seq)).unwrap();
        assert_eq!(seqs.len() as u64, buffer);
        assert_eq!(seqs[0], n - buffer + 1);
        assert_eq!(*seqs.last().unwrap(), n);
        assert!(seqs.windows(2).all(|p| p[1] == p[0] + 1));
        assert_eq!(r.lost(), 476);
        // A second gap adds up; no loss afterwards.
        for i in 0..(buffer + 10) {
            w.publish(RigState::make(i)).unwrap();
        }
        r.drain(|_| {}).unwrap();
        assert_eq!(r.lost(), 486);
        w.publish(RigState::make(0)).unwrap();
        r.drain(|_| {}).unwrap();
        assert_eq!(r.lost(), 486);
    }
    td.finish();
}

#[test]
fn several_writers_on_one_topic_count_no_false_loss() {
    let td = TestDomain::new("multi");
    {
        let d = node(&td, "multi");
        let mut r = d.reader(SERVICE_STATUS).unwrap();
        let mut a = d.writer(SERVICE_STATUS).unwrap();
        let mut b = d.writer(SERVICE_STATUS).unwrap();
        for i in 0..50 {
            a.publish(ServiceStatus::make(i)).unwrap();
            b.publish(ServiceStatus::make(i)).unwrap();
        }
        assert_eq!(r.drain(|_| {}).unwrap(), 100);
        assert_eq!(r.lost(), 0);
        // A restarted writer starts again at 0: a new publisher, no loss.
        drop(b);
        let mut c = d.writer(SERVICE_STATUS).unwrap();
        c.publish(ServiceStatus::make(0)).unwrap();
        assert_eq!(r.drain(|_| {}).unwrap(), 1);
        assert_eq!(r.lost(), 0);
    }
    td.finish();
}

#[test]
fn second_writer_of_a_single_writer_topic_is_refused() {
    let td = TestDomain::new("maxpub");
    {
        let d = node(&td, "maxpub");
        let _w = d.writer(RIG_STATE).unwrap();
        let e = d.writer(RIG_STATE).unwrap_err();
        assert!(matches!(e, IpcError::Open { topic, .. } if topic == RIG_STATE.spec.name));
        let msg = e.to_string();
        assert!(
            msg.contains(td.name()) && msg.contains("rig/plant/state"),
            "{msg}"
        );
    }
    td.finish();
}

fn thread_cpu() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid timespec pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

#[test]
fn wait_wakes_on_publish_and_times_out_without_spinning() {
    let td = TestDomain::new("wait");
    {
        let d = node(&td, "wait");
        let mut r = d.reader(RIG_STATE).unwrap();
        let w = d.writer(RIG_STATE).unwrap();
        // Timeouts: only lower bounds (the VM stalls).
        for timeout in [
            Duration::ZERO,
            Duration::from_micros(300),
            Duration::from_millis(30),
        ] {
            let t0 = Instant::now();
            assert!(!r.wait(timeout).unwrap());
            assert!(t0.elapsed() >= timeout);
        }
        // No busy waiting: 300 ms asleep cost far less CPU.
        let (t0, c0) = (Instant::now(), thread_cpu());
        assert!(!r.wait(Duration::from_millis(300)).unwrap());
        let (wall, cpu) = (t0.elapsed(), thread_cpu() - c0);
        assert!(cpu < wall / 4, "wait used {cpu:?} CPU in {wall:?}");
        // Woken by a publish from another thread.
        let mut w = w;
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            w.publish(RigState::make(1)).unwrap();
            w
        });
        assert!(r.wait(Duration::from_secs(60)).unwrap());
        assert_eq!(r.try_take().unwrap().unwrap().stamp.t_ns, 5001);
        let mut w = t.join().unwrap();
        // A stale notification (sample already taken) does not make wait return true.
        w.publish(RigState::make(2)).unwrap();
        assert!(r.try_take().unwrap().is_some());
        assert!(!r.wait(Duration::from_millis(20)).unwrap());
        // Data already there: true at once, also with a zero timeout.
        w.publish(RigState::make(3)).unwrap();
        assert!(r.wait(Duration::ZERO).unwrap());
        assert!(r.wait(Duration::from_secs(1)).unwrap());
    }
    td.finish();
}

#[test]
fn wait_any_over_readers_and_a_plain_fd() {
    let td = TestDomain::new("waitany");
    {
        let d = node(&td, "waitany");
        let ra = d.reader(SENSOR_SAMPLE).unwrap();
        let rb = d.reader(IMPEDANCE).unwrap();
        let mut wb = d.writer(IMPEDANCE).unwrap();
        let mut fds = [0; 2];
        // SAFETY: valid array of two fds.
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        let pipe = FdWaitable(fds[0]);
        {
            let items: [&dyn Waitable; 3] = [&ra, &rb, &pipe];
            assert!(!wait_any(&items, Duration::from_millis(5)).unwrap().any());
        }
        wb.publish(ImpedanceCommand::make(0)).unwrap();
        {
            let items: [&dyn Waitable; 3] = [&ra, &rb, &pipe];
            let ready = wait_any(&items, Duration::from_secs(10)).unwrap();
            assert_eq!(ready.iter().collect::<Vec<_>>(), vec![1]);
        }
        // SAFETY: writing one byte from a valid buffer to the pipe's write end.
        assert_eq!(unsafe { libc::write(fds[1], [1u8].as_ptr().cast(), 1) }, 1);
        {
            let items: [&dyn Waitable; 3] = [&ra, &rb, &pipe];
            let ready = wait_any(&items, Duration::from_secs(10)).unwrap();
            assert!(ready.is_ready(1) && ready.is_ready(2) && !ready.is_ready(0));
        }
        // SAFETY: closing the two fds this test opened.
        unsafe {
            libc::close(fds[0]);
            libc::close(fds[1]);
        }
    }
    td.finish();
}

#[test]
fn two_domains_with_the_same_topic_never_see_each_other() {
    let (ta, tb) = (TestDomain::new("isoa"), TestDomain::new("isob"));
    {
        let (da, db) = (node(&ta, "a"), node(&tb, "b"));
        // One writer per topic and domain: both exist, so the services are distinct.
        let mut ra = da.reader(RIG_STATE).unwrap();
        let mut rb = db.reader(RIG_STATE).unwrap();
        let mut wa = da.writer(RIG_STATE).unwrap();
        let mut wb = db.writer(RIG_STATE).unwrap();
        for i in 0..3 {
            wa.publish(RigState::make(i)).unwrap();
        }
        for i in 100..105 {
            wb.publish(RigState::make(i)).unwrap();
        }
        let (mut ga, mut gb) = (Vec::new(), Vec::new());
        ra.drain(|m| ga.push(m.stamp.t_ns)).unwrap();
        rb.drain(|m| gb.push(m.stamp.t_ns)).unwrap();
        assert_eq!(ga, vec![5000, 5001, 5002]);
        assert_eq!(gb, (5100..5105).collect::<Vec<_>>());
        assert_eq!(ra.writers(), 1);
        let names_a: Vec<_> = da
            .list_nodes()
            .unwrap()
            .into_iter()
            .map(|n| n.name)
            .collect();
        assert_eq!(names_a, vec!["a".to_owned()]);
    }
    ta.finish();
    tb.finish();
}

#[test]
fn silent_writer_is_reported_after_the_deadline() {
    let td = TestDomain::new("deadline");
    {
        let d = node(&td, "deadline");
        let mut r = d.reader(RIG_STATE).unwrap();
        let mut w = d.writer(RIG_STATE).unwrap();
        let deadline = RIG_STATE.spec.deadline_ns;
        let t0 = r.last_receive_ns();
        assert_eq!(r.silent_for(t0 + deadline), None);
        assert_eq!(
            r.silent_for(t0 + deadline + 1),
            Some(Duration::from_nanos(deadline + 1))
        );
        w.publish(RigState::make(0)).unwrap();
        r.try_take().unwrap().unwrap();
        let t1 = r.last_receive_ns();
        assert!(t1 >= t0);
        assert_eq!(r.silent_for(t1 + deadline), None);
        assert!(r.silent_for(t1 + 2 * deadline).is_some());
        // A topic without a deadline is never silent.
        let s = d.reader(SERVICE_STATUS).unwrap();
        assert_eq!(s.silent_for(u64::MAX), None);
    }
    td.finish();
}

#[test]
fn dead_writer_process_is_listed_dead_then_cleaned_up() {
    let td = TestDomain::new("dead");
    {
        // Opened before the child dies, so its creation does not clean up the dead node.
        let d = node(&td, "observer");
        let mut r = d.reader(RIG_STATE).unwrap();
        let mut kid = kid("dead-writer", td.name(), &[]);
        let pid: i32 = kid
            .expect("READY")
            .trim_start_matches("READY pid=")
            .parse()
            .unwrap();
        assert!(r.wait(Duration::from_secs(30)).unwrap());
        assert_eq!(r.try_take().unwrap().unwrap().stamp.seq, 0);
        let nodes = d.list_nodes().unwrap();
        let child = nodes.iter().find(|n| n.name == "dead-writer").unwrap();
        assert!(child.alive);
        assert_eq!(child.pid, Some(pid));
        assert!(nodes.iter().any(|n| n.name == "observer" && n.alive));
        // SIGKILL, and reap it (a zombie counts as alive).
        kid.child_mut().kill().unwrap();
        kid.child_mut().wait().unwrap();
        let nodes = d.list_nodes().unwrap();
        let child = nodes.iter().find(|n| n.name == "dead-writer").unwrap();
        assert!(!child.alive, "{nodes:?}");
        assert_eq!(Domain::list_nodes_in(td.name()).unwrap().len(), 2);
        assert!(d.cleanup_dead_nodes() >= 1);
        let nodes = d.list_nodes().unwrap();
        assert!(nodes.iter().all(|n| n.name != "dead-writer"), "{nodes:?}");
        assert_eq!(r.writers(), 0);
        // The single writer slot is free again.
        let mut w = d.writer(RIG_STATE).unwrap();
        w.publish(RigState::make(5)).unwrap();
        assert_eq!(r.try_take().unwrap().unwrap().stamp.t_ns, 5005);
        assert_eq!(r.lost(), 0);
    }
    td.finish();
}

#[test]
fn lockstep_three_phases_across_processes() {
    let td = TestDomain::new("lockstep");
    const STEPS: u64 = 1000;
    {
        let d = node(&td, "runner");
        let participants = [
            (ServiceId::Sensors, 0),
            (ServiceId::Plant, 1),
            (ServiceId::Modulator, 2),
        ];
        let mut runner = LockstepRunner::new(&d, &participants).unwrap();
        assert_eq!(runner.phases(), vec![0, 1, 2]);
        let mut p0 = kid("ls-p0", td.name(), &[]);
        let mut p1 = kid("ls-p1", td.name(), &[]);
        // Phase 2 runs on a thread of this process, with a node of its own.
        let name = td.name().to_owned();
        let (ready_tx, ready_rx) = mpsc::channel();
        let p2 = std::thread::spawn(move || {
            let d = Domain::open(&name, "ls-p2").unwrap();
            let mut state = d.reader(RIG_STATE).unwrap();
            let mut client = LockstepClient::new(&d, ServiceId::Modulator, 2).unwrap();
            ready_tx.send(()).unwrap();
            let (mut steps, mut bad) = (0u64, 0u64);
            while let Some(req) = client.next_request(Duration::from_secs(60)).unwrap() {
                match state.latest().unwrap() {
                    Some(s) if s.sensor_seq == req.stamp.seq => {}
                    _ => bad += 1,
                }
                client.done(&req).unwrap();
                steps += 1;
                if req.last {
                    break;
                }
            }
            (steps, bad)
        });
        p0.expect("READY");
        p1.expect("READY");
        ready_rx.recv().unwrap();
        runner.wait_connected(Duration::from_secs(30)).unwrap();
        let mut times = Vec::with_capacity(STEPS as usize);
        for step in 0..STEPS {
            let t0 = Instant::now();
            runner
                .run_step(
                    step,
                    step * 1_000_000,
                    step == STEPS - 1,
                    Duration::from_secs(30),
                )
                .unwrap();
            times.push(t0.elapsed());
        }
        times.sort();
        println!(
            "lock-step, 3 phases over 2 processes + 1 thread: per step median {:?}, p99 {:?}",
            times[times.len() / 2],
            times[times.len() * 99 / 100]
        );
        let (steps2, bad2) = p2.join().unwrap();
        assert_eq!((steps2, bad2), (STEPS, 0));
        for kid in [&mut p0, &mut p1] {
            let r = kid.result();
            assert_eq!((r["steps"], r["bad"], r["lost"]), (STEPS, 0, 0), "{r:?}");
            kid.say("STOP");
        }
        p0.wait();
        p1.wait();
        assert_eq!(runner.lost_answers(), 0);
    }
    td.finish();
}

#[test]
fn lockstep_timeout_names_the_missing_participant() {
    let td = TestDomain::new("lstimeout");
    {
        let d = node(&td, "runner");
        let mut runner =
            LockstepRunner::new(&d, &[(ServiceId::Sensors, 0), (ServiceId::Supervisor, 0)])
                .unwrap();
        let name = td.name().to_owned();
        let (ready_tx, ready_rx) = mpsc::channel();
        let client = std::thread::spawn(move || {
            let d = Domain::open(&name, "sensors").unwrap();
            let mut c = LockstepClient::new(&d, ServiceId::Sensors, 0).unwrap();
            ready_tx.send(()).unwrap();
            let mut answered = 0;
            while let Some(req) = c.next_request(Duration::from_secs(30)).unwrap() {
                c.done(&req).unwrap();
                answered += 1;
                if req.last {
                    break;
                }
            }
            answered
        });
        ready_rx.recv().unwrap();
        let e = runner
            .run_phase(0, 0, 0, Duration::from_millis(300))
            .unwrap_err();
        match &e {
            IpcError::LockstepTimeout {
                missing,
                step,
                phase,
                ..
            } => {
                assert_eq!(missing, &vec!["rig"]);
                assert_eq!((*step, *phase), (0, 0));
            }
            other => panic!("{other:?}"),
        }
        let msg = e.to_string();
        assert!(msg.contains("rig") && msg.contains(td.name()), "{msg}");
        // The one that is there ends its run; repeats of step 0 were not run twice.
        assert!(
            LockstepRunner::new(&d, &[(ServiceId::Sensors, 0)]).is_err(),
            "the request topic has one writer"
        );
        runner.set_resend_after(None);
        let e = runner
            .run_last_phase(1, 1, 0, Duration::from_millis(300))
            .unwrap_err();
        assert!(e.to_string().contains("rig"));
        assert_eq!(client.join().unwrap(), 2);
    }
    td.finish();
}

#[test]
fn a_lockstep_watch_abandons_a_step_early_and_lets_answered_steps_through() {
    let td = TestDomain::new("lswatch");
    {
        let d = node(&td, "runner");
        // The supervisor (ServiceId::Supervisor) never answers: only the watch can end it
        // before the (long) phase timeout.
        let mut runner = LockstepRunner::new(&d, &[(ServiceId::Supervisor, 0)]).unwrap();
        let mut calls = 0;
        let mut watch = || {
            calls += 1;
            if calls == 3 {
                Err("plant exited (killed by signal 9 (SIGKILL))".to_string())
            } else {
                Ok(())
            }
        };
        let e = runner
            .run_step_watched(
                7,
                7_000_000,
                false,
                Duration::from_secs(600),
                Duration::from_millis(20),
                &mut watch,
            )
            .unwrap_err();
        match &e {
            IpcError::LockstepAborted {
                step,
                phase,
                reason,
                ..
            } => {
                assert_eq!((*step, *phase), (7, 0));
                assert!(reason.contains("plant exited"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(calls, 3, "the watch ran until it said stop, then no more");
        assert!(e.to_string().contains(td.name()), "{e}");
    }
    {
        // A participant that answers: the watch never ends the step.
        let d = node(&td, "runner2");
        let name = td.name().to_owned();
        let (ready_tx, ready_rx) = mpsc::channel();
        let client = std::thread::spawn(move || {
            let d = Domain::open(&name, "sensors").unwrap();
            let mut c = LockstepClient::new(&d, ServiceId::Sensors, 0).unwrap();
            ready_tx.send(()).unwrap();
            while let Some(req) = c.next_request(Duration::from_secs(30)).unwrap() {
                c.done(&req).unwrap();
                if req.last {
                    break;
                }
            }
        });
        ready_rx.recv().unwrap();
        let mut runner = LockstepRunner::new(&d, &[(ServiceId::Sensors, 0)]).unwrap();
        runner.wait_connected(Duration::from_secs(30)).unwrap();
        let mut watch = || Err::<(), String>("must not be asked to stop".into());
        for step in 0..20 {
            // A watch that would abort is only asked after `every` without an answer.
            runner
                .run_step_watched(
                    step,
                    step * 1_000_000,
                    step == 19,
                    Duration::from_secs(600),
                    Duration::from_secs(60),
                    &mut watch,
                )
                .unwrap();
        }
        client.join().unwrap();
    }
    td.finish();
}
