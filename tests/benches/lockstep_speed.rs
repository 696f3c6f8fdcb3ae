//! How many times faster than real time the lock-step rig runs: as separate processes
//! (`rig up --clock lock-step`, every step five IPC phases across six processes) next to the
//! same scenario in one process (`rig_runner::InProcessRig`, what `rig sim` runs), measured
//! in the same run, alternating.
//!
//! ```sh
//! cargo build --release --bins
//! cargo bench -p rig-tests --bench lockstep_speed
//! ```
//!
//! Each multi-process run is `target/release/rig up --domain <own> --no-socketcand --clock
//! lock-step --duration 10 --status-every 0` on a domain of its own, whose files are removed
//! afterwards. Two wall times are taken from the moments `rig`'s lines arrive: *stepping*
//! (from `rig: running:`, all services up, to `rig: final status`, the finish step done) and
//! *end to end* (process start to exit, with start-up and shutdown). `RIG_BENCH_RUNS`
//! (default 3) sets the number of runs of each kind.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{DomainFiles, Service, Stats, domain, machine, median, release_bins};
use rig_config::Scenario;
use rig_runner::InProcessRig;
use std::process::Command;
use std::time::{Duration, Instant};

const SCENARIO: &str = "uncooperative-assistive";
const SIM_S: f64 = 10.0;
const HANG: Duration = Duration::from_secs(600);

/// CPU seconds of this thread.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// User + system CPU seconds of every reaped descendant (rig reaps its services, so theirs
/// are in it once rig is reaped).
fn children_cpu_s() -> f64 {
    // SAFETY: a zeroed rusage is valid; getrusage fills it.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: a valid, writable rusage.
    unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut ru) };
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(ru.ru_utime) + t(ru.ru_stime)
}

/// (simulated s per wall s, simulated s per CPU s).
fn in_process() -> (f64, f64) {
    let mut s = Scenario::shipped(SCENARIO).expect("shipped scenario");
    s.duration_s = SIM_S;
    let mut rig = InProcessRig::new(&s).expect("in-process rig");
    let (t0, c0) = (Instant::now(), thread_cpu_s());
    let steps = rig.run(|_| {});
    let (wall, cpu) = (t0.elapsed().as_secs_f64(), thread_cpu_s() - c0);
    let sim = rig.time_ns() as f64 * 1e-9;
    assert!(steps > 0, "the in-process rig ran no step");
    (sim / wall, sim / cpu)
}

/// (stepping ratio, end-to-end ratio, CPU s of all processes per simulated s).
fn multi_process(rig: &std::path::Path, n: u32) -> (f64, f64, f64) {
    let d = domain("speed", n);
    let files = DomainFiles(d.clone());
    let mut cmd = Command::new(rig);
    cmd.args([
        "up",
        "--domain",
        &d,
        "--no-socketcand",
        "--clock",
        "lock-step",
        "--duration",
        &SIM_S.to_string(),
        "--status-every",
        "0",
    ])
    .env("RUST_LOG", "warn");
    let (t0, c0) = (Instant::now(), children_cpu_s());
    let mut p = Service::spawn("rig up", cmd);
    let lines = p.lines();
    let (mut running, mut finished, mut completed) = (None, None, false);
    let mut out = String::new();
    while let Ok((t, line)) = lines.recv_timeout(HANG) {
        if line.starts_with("rig: running:") {
            running = Some(t);
        }
        if line.starts_with("rig: final status") {
            finished = Some(t);
        }
        completed |= line.contains("lock-step run completed");
        out.push_str(&line);
        out.push('\n');
    }
    let status = p.wait(HANG).expect("rig up did not exit");
    let end = t0.elapsed().as_secs_f64();
    let cpu = children_cpu_s() - c0;
    drop(p);
    drop(files);
    assert!(
        status.success() && completed,
        "rig up failed ({status}):\n{out}"
    );
    let (Some(r), Some(f)) = (running, finished) else {
        panic!("rig up printed no `rig: running:` / `rig: final status` line:\n{out}");
    };
    (
        SIM_S / f.duration_since(r).as_secs_f64(),
        SIM_S / end,
        cpu / SIM_S,
    )
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let [rig] = release_bins(["rig"]);
    // rig up also needs the services next to it: it says so itself, but fail early.
    let _ = release_bins(["rig-emu", "sensors", "plant", "motor-driver", "modulator"]);
    let runs: u32 = std::env::var("RIG_BENCH_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3)
        .max(1);
    println!("machine: {}", machine());
    println!(
        "lock-step speed, scenario {SCENARIO}, {SIM_S} s simulated per run, {runs} runs of each (alternating)"
    );
    let (mut inp, mut inp_cpu, mut step, mut e2e, mut cpu) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for n in 0..runs {
        let (w, c) = in_process();
        inp.push(w);
        inp_cpu.push(c);
        let (s, e, u) = multi_process(&rig, n);
        step.push(s);
        e2e.push(e);
        cpu.push(u);
        println!(
            "  run {n}: in-process {w:.0}x ({c:.0}x per CPU s), multi-process stepping {s:.1}x, end to end {e:.1}x, {u:.2} CPU s per simulated s"
        );
    }
    let show = |name: &str, v: &[f64]| {
        let s = Stats::of(v).expect("runs");
        println!(
            "{name:<44} median {:>8.1}x  min {:>8.1}x  max {:>8.1}x",
            s.p50, s.min, s.max
        );
    };
    println!("simulated s per wall s:");
    show("in-process (rig_runner::InProcessRig)", &inp);
    show("in-process, per CPU s of its thread", &inp_cpu);
    show("multi-process rig up, stepping", &step);
    show("multi-process rig up, end to end", &e2e);
    let (i, s) = (median(&inp), median(&step));
    println!(
        "ratio in-process / multi-process (stepping medians): {:.1}; one lock-step step (5 phases) costs {:.1} µs in processes, {:.2} µs in one process",
        i / s,
        1e3 / s,
        1e3 / i
    );
    println!(
        "multi-process CPU use: median {:.2} CPU s (all processes, user + system) per simulated s, i.e. {:.0} % of the 2 CPUs' wall time while stepping",
        median(&cpu),
        100.0 * median(&cpu) * s
            / std::thread::available_parallelism().map_or(1.0, |n| n.get() as f64)
    );
    println!("machine after: {}", machine());
}
