//! One IPC hop of `RigState` between two processes through `rig_contract::ipc`, and the
//! lock-step phase round trip. Prints median and p99; takes a few seconds.
//!
//! `cargo bench -p rig-contract --bench ipc_hop`
//!
//! The parent publishes a `RigState` stamped with CLOCK_MONOTONIC; the child (this binary
//! re-executed with `IPC_BENCH_ROLE`) takes it, records the one-way latency (receipt time -
//! stamp, both processes read the same clock) and echoes a `MotorCommandRequest`; the parent
//! records the round trip. "event": both sides sleep in `Reader::wait` (ppoll on the event
//! listener); "busy-poll": both spin on `try_take` (the writer still notifies).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use rig_contract::ipc::{Domain, LockstepClient, LockstepRunner};
use rig_contract::*;
use rig_core::monotonic_ns;

const ROLE: &str = "IPC_BENCH_ROLE";
const DOMAIN: &str = "IPC_BENCH_DOMAIN";
const WARMUP: usize = 500;
const HOPS: usize = 10_000;
const STEPS: usize = 5_000;
const STOP: u8 = 255;
const PHASE: &str = "IPC_BENCH_PHASE";
/// The rig's five lock-step participants, one per phase (as `rig up` runs them).
const SERVICES: [ServiceId; 5] = [
    ServiceId::Emulator,
    ServiceId::Sensors,
    ServiceId::Plant,
    ServiceId::MotorDriver,
    ServiceId::Modulator,
];

fn stats(name: &str, v: &mut [u64]) {
    v.sort_unstable();
    let q = |p: f64| v[((v.len() - 1) as f64 * p) as usize] as f64 / 1000.0;
    println!(
        "{name:<44} n={:<6} median {:>8.2} us  p99 {:>8.2} us  max {:>9.1} us",
        v.len(),
        q(0.5),
        q(0.99),
        q(1.0)
    );
}

fn spawn(role: &str, domain: &str, label: &str) -> Child {
    spawn_with(role, domain, label, &[])
}

fn spawn_with(role: &str, domain: &str, label: &str, env: &[(&str, String)]) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .envs(env.iter().map(|(k, v)| (*k, v.as_str())))
        .env(ROLE, role)
        .env("IPC_BENCH_LABEL", label)
        .env(DOMAIN, domain)
        .stdin(Stdio::null())
        .spawn()
        .unwrap()
}

fn child(role: &str, domain: &str) {
    let d = Domain::open(domain, role).unwrap();
    match role {
        "echo-event" | "echo-busy" => {
            let busy = role == "echo-busy";
            let mut rx = d.reader(RIG_STATE).unwrap();
            let mut tx = d.writer(MOTOR_REQUEST).unwrap();
            let mut one_way = Vec::with_capacity(WARMUP + HOPS);
            loop {
                let msg = if busy {
                    loop {
                        if let Some(m) = rx.try_take().unwrap() {
                            break m;
                        }
                        std::hint::spin_loop();
                    }
                } else {
                    loop {
                        if let Some(m) = rx.try_take().unwrap() {
                            break m;
                        }
                        rx.wait(Duration::from_secs(5)).unwrap();
                    }
                };
                one_way.push(monotonic_ns().saturating_sub(msg.stamp.t_ns));
                if msg.grip_level == STOP {
                    break;
                }
                tx.publish(MotorCommandRequest {
                    stamp: msg.stamp,
                    ..Default::default()
                })
                .unwrap();
            }
            let mut v = one_way[WARMUP.min(one_way.len())..].to_vec();
            v.pop();
            stats(
                &format!(
                    "RigState one-way hop, {}",
                    std::env::var("IPC_BENCH_LABEL").unwrap_or_default()
                ),
                &mut v,
            );
        }
        "ls-client" => {
            let phase: u8 = std::env::var(PHASE)
                .ok()
                .and_then(|p| p.parse().ok())
                .unwrap_or(0);
            let service = if std::env::var(PHASE).is_ok() {
                SERVICES[usize::from(phase)]
            } else {
                ServiceId::Plant
            };
            let mut c = LockstepClient::new(&d, service, phase).unwrap();
            while let Some(req) = c.next_request(Duration::from_secs(10)).unwrap() {
                c.done(&req).unwrap();
                if req.last {
                    break;
                }
            }
        }
        other => panic!("unknown role {other}"),
    }
}

/// Restricts this process (and the children it spawns from now on) to `cpus`.
fn pin(cpus: &[usize]) {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET and sched_setaffinity get a
    // valid pointer and the set's size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cpus {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

fn hop(domain: &Domain, busy: bool, label: &str) {
    let mut tx = domain.writer(RIG_STATE).unwrap();
    let mut rx = domain.reader(MOTOR_REQUEST).unwrap();
    let mut kid = spawn(
        if busy { "echo-busy" } else { "echo-event" },
        domain.name(),
        label,
    );
    let start = Instant::now();
    while (tx.readers() < 1 || rx.writers() < 1) && start.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut rtt = Vec::with_capacity(HOPS);
    for i in 0..WARMUP + HOPS {
        let t0 = monotonic_ns();
        tx.publish(RigState {
            stamp: Stamp { seq: 0, t_ns: t0 },
            ..Default::default()
        })
        .unwrap();
        loop {
            if rx.try_take().unwrap().is_some() {
                break;
            }
            if busy {
                std::hint::spin_loop();
            } else {
                rx.wait(Duration::from_secs(5)).unwrap();
            }
        }
        if i >= WARMUP {
            rtt.push(monotonic_ns() - t0);
        }
    }
    tx.publish(RigState {
        stamp: Stamp {
            seq: 0,
            t_ns: monotonic_ns(),
        },
        grip_level: STOP,
        ..Default::default()
    })
    .unwrap();
    kid.wait().unwrap();
    stats(&format!("RigState round trip (+echo), {label}"), &mut rtt);
}

fn lockstep(domain: &Domain, label: &str) {
    let mut runner = LockstepRunner::new(domain, &[(ServiceId::Plant, 0)]).unwrap();
    let mut kid = spawn("ls-client", domain.name(), label);
    runner.wait_connected(Duration::from_secs(30)).unwrap();
    let mut v = Vec::with_capacity(STEPS);
    let n = (WARMUP + STEPS) as u64;
    for step in 0..n {
        let t0 = monotonic_ns();
        if step == n - 1 {
            runner
                .run_last_phase(step, step, 0, Duration::from_secs(10))
                .unwrap();
        } else {
            runner
                .run_phase(step, step, 0, Duration::from_secs(10))
                .unwrap();
        }
        if step >= WARMUP as u64 {
            v.push(monotonic_ns() - t0);
        }
    }
    kid.wait().unwrap();
    stats(&format!("lock-step phase round trip, {label}"), &mut v);
}

/// One whole lock-step step as `rig up` runs it: five clients, one per phase, all reading
/// the one `STEP_REQUEST` topic (each is woken by every phase's request and skips the
/// others'). Returns the median step time, ns.
fn lockstep_step(domain: &Domain, label: &str) -> u64 {
    let participants: Vec<(ServiceId, u8)> = SERVICES
        .iter()
        .enumerate()
        .map(|(i, &s)| (s, i as u8))
        .collect();
    let mut runner = LockstepRunner::new(domain, &participants).unwrap();
    let mut kids: Vec<Child> = (0..SERVICES.len())
        .map(|i| spawn_with("ls-client", domain.name(), label, &[(PHASE, i.to_string())]))
        .collect();
    runner.wait_connected(Duration::from_secs(30)).unwrap();
    let mut v = Vec::with_capacity(STEPS);
    let n = (WARMUP + STEPS) as u64;
    for step in 0..n {
        let t0 = monotonic_ns();
        runner
            .run_step(step, step, step == n - 1, Duration::from_secs(10))
            .unwrap();
        if step >= WARMUP as u64 {
            v.push(monotonic_ns() - t0);
        }
    }
    for k in &mut kids {
        k.wait().unwrap();
    }
    stats(
        &format!("lock-step step (5 phases, 5 clients), {label}"),
        &mut v,
    );
    v[v.len() / 2]
}

/// Median of one single-client phase round trip, ns (for the ratio).
fn lockstep_median(domain: &Domain, label: &str) -> u64 {
    let mut runner = LockstepRunner::new(domain, &[(ServiceId::Plant, 0)]).unwrap();
    let mut kid = spawn("ls-client", domain.name(), label);
    runner.wait_connected(Duration::from_secs(30)).unwrap();
    let mut v = Vec::with_capacity(STEPS);
    let n = (WARMUP + STEPS) as u64;
    for step in 0..n {
        let t0 = monotonic_ns();
        runner
            .run_phase(step, step, 0, Duration::from_secs(10))
            .unwrap();
        if step >= WARMUP as u64 {
            v.push(monotonic_ns() - t0);
        }
    }
    runner
        .run_last_phase(n, n, 0, Duration::from_secs(10))
        .unwrap();
    kid.wait().unwrap();
    v.sort_unstable();
    v[v.len() / 2]
}

fn main() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    if let (Ok(role), Ok(domain)) = (std::env::var(ROLE), std::env::var(DOMAIN)) {
        child(&role, &domain);
        return;
    }
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let name = format!("b{}-hop", std::process::id());
    {
        let d = Domain::open(&name, "bench").unwrap();
        hop(&d, false, "event");
        hop(&d, true, "busy-poll");
        lockstep(&d, "1 client, event");
        let one = lockstep_median(&d, "1 client, event (reference)");
        let five = lockstep_step(&d, "event");
        println!(
            "ratio: a 5-phase step / 5 x one 1-client phase (medians, same run) = {:.2} ({:.1} us / {:.1} us)",
            five as f64 / (5 * one) as f64,
            five as f64 / 1e3,
            5.0 * one as f64 / 1e3
        );
        let all: Vec<usize> =
            (0..std::thread::available_parallelism().map_or(1, |n| n.get())).collect();
        pin(&[0]);
        hop(&d, false, "event, both on CPU 0");
        lockstep(&d, "1 client, event, CPU 0");
        pin(&all);
    }
    let _ = rig_can::vbus::remove_domain_files(&name);
}
