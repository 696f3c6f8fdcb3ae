//! The 1 kHz loop's wake-up lateness next to cyclictest, on the same machine at the same
//! time: a real-time `rig up` (all six processes) runs, and while it does, `cyclictest`
//! measures the OS's own timer wake-up latency over the same 10 s.
//!
//! ```sh
//! cargo build --release --bins
//! apt-get install -y rt-tests     # for cyclictest; without it that column is skipped
//! cargo bench -p rig-tests --bench loop_wake
//! ```
//!
//! * rig: `target/release/rig up --domain <own> --no-socketcand --clock real-time --duration
//!   <cyclictest's run + 4 s> --status-every 0`. The plant books every cycle's wake lateness
//!   (now − absolute deadline after `clock_nanosleep(TIMER_ABSTIME)`) into a log2-µs
//!   histogram and publishes it on `rig/plant/timing` (`LOOP_TIMING`). This bench reads that
//!   topic through `rig_contract::ipc` when cyclictest starts and when it ends, and the
//!   difference is the histogram of exactly that window.
//! * cyclictest: `cyclictest -m -i 1000 -l 10000 -q -h 100000` (1 thread, SCHED_OTHER like
//!   the plant, clock_nanosleep with an absolute deadline, 1 kHz, 10 000 loops;
//!   rt-tests 2.x has no `-n`: clock_nanosleep is its default). Its µs histogram gives exact
//!   quantiles; it is also folded into the plant's log2 buckets for a like-for-like row.
//!
//! Quantiles from a log2 histogram are bucket upper edges ("p99 < 64 µs").

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{DomainFiles, Service, domain, machine, release_bins};
use rig_contract::ipc::Domain;
use rig_contract::{HISTOGRAM_BUCKETS, LOOP_TIMING, LoopTiming};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const LOOPS: u64 = 10_000;
const HIST_MAX_US: usize = 100_000;
const QS: [(f64, &str); 4] = [(0.5, "p50"), (0.99, "p99"), (0.999, "p99.9"), (1.0, "max")];

/// Exact quantiles of a µs histogram (`overflow` values beyond its end); `None` = beyond.
fn hist_quantile(hist: &[u64], overflow: u64, q: f64) -> Option<usize> {
    let total: u64 = hist.iter().sum::<u64>() + overflow;
    let target = ((q * total as f64).ceil() as u64).max(1);
    let mut acc = 0;
    for (us, n) in hist.iter().enumerate() {
        acc += n;
        if acc >= target {
            return Some(us);
        }
    }
    None
}

struct Cyclic {
    hist: Vec<u64>,
    overflow: u64,
    max_us: u64,
    avg_us: u64,
}

fn parse_cyclictest(out: &str) -> Option<Cyclic> {
    let mut hist = vec![0u64; HIST_MAX_US];
    let (mut overflow, mut max_us, mut avg_us) = (0, 0, 0);
    let field = |l: &str| {
        l.split(':')
            .nth(1)
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
    };
    let mut seen = false;
    for l in out.lines() {
        if let Some(rest) = l.strip_prefix("# ") {
            if rest.starts_with("Max Latencies") {
                max_us = field(l)?;
            } else if rest.starts_with("Avg Latencies") {
                avg_us = field(l)?;
            } else if rest.starts_with("Histogram Overflows") {
                overflow = field(l)?;
            }
            continue;
        }
        let mut it = l.split_whitespace();
        if let (Some(a), Some(b), None) = (it.next(), it.next(), it.next())
            && let (Ok(us), Ok(n)) = (a.parse::<usize>(), b.parse::<u64>())
            && us < HIST_MAX_US
        {
            hist[us] += n;
            seen = true;
        }
    }
    seen.then_some(Cyclic {
        hist,
        overflow,
        max_us,
        avg_us,
    })
}

/// The newest loop timing on the topic (waits up to `timeout` for one newer than `after`).
fn timing_after(
    reader: &mut rig_contract::ipc::Reader<LoopTiming>,
    after: u64,
    timeout: Duration,
) -> Option<LoopTiming> {
    let start = Instant::now();
    let mut newest = None;
    while start.elapsed() < timeout {
        if let Some(t) = reader.latest().expect("read loop timing") {
            newest = Some(t);
        }
        if newest.is_some_and(|t: LoopTiming| t.cycles > after) {
            return newest;
        }
        let _ = reader.wait(Duration::from_millis(50));
    }
    newest
}

fn log2_quantile(h: &[u64; HISTOGRAM_BUCKETS], q: f64) -> String {
    if h.iter().sum::<u64>() == 0 {
        return "-".into();
    }
    format!("<{}", LoopTiming::quantile_us(h, q))
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let [rig] = release_bins(["rig"]);
    let _ = release_bins(["rig-emu", "sensors", "plant", "motor-driver", "modulator"]);
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let cyclictest = Command::new("cyclictest")
        .arg("--help")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok();
    if !cyclictest {
        println!(
            "cyclictest not found: install rt-tests (`apt-get install -y rt-tests`) for the cyclictest column; it is skipped"
        );
    }
    println!("machine: {}", machine());
    let window_s = LOOPS as f64 / 1000.0;
    let d = domain("wake", 0);
    let files = DomainFiles(d.clone());
    let mut cmd = Command::new(&rig);
    cmd.args([
        "up",
        "--domain",
        &d,
        "--no-socketcand",
        "--clock",
        "real-time",
        "--duration",
        &(window_s + 4.0).to_string(),
        "--status-every",
        "0",
    ])
    .env("RUST_LOG", "warn");
    let mut up = Service::spawn("rig up", cmd);
    let lines = up.lines();
    let mut out = Vec::new();
    let mut running = false;
    while let Ok((_, l)) = lines.recv_timeout(Duration::from_secs(60)) {
        running |= l.starts_with("rig: running:");
        out.push(l);
        if running {
            break;
        }
    }
    assert!(running, "rig up did not start:\n{}", out.join("\n"));
    let ipc = Domain::open(&d, "bench").expect("iceoryx2 domain");
    let mut reader = ipc.reader(LOOP_TIMING).expect("loop timing reader");
    // Let the loop run a moment, then take the first snapshot.
    std::thread::sleep(Duration::from_millis(500));
    let before = timing_after(&mut reader, 0, Duration::from_secs(5)).expect("no LOOP_TIMING");
    let t0 = Instant::now();
    let cyc = if cyclictest {
        let o = Command::new("cyclictest")
            .args([
                "-m",
                "-i",
                "1000",
                "-l",
                &LOOPS.to_string(),
                "-q",
                "-h",
                &HIST_MAX_US.to_string(),
            ])
            .output()
            .expect("run cyclictest");
        let text = String::from_utf8_lossy(&o.stdout);
        let parsed = parse_cyclictest(&text);
        if parsed.is_none() {
            println!(
                "cyclictest gave no histogram ({}): {}",
                o.status,
                String::from_utf8_lossy(&o.stderr)
            );
        }
        parsed
    } else {
        std::thread::sleep(Duration::from_secs_f64(window_s));
        None
    };
    let window = t0.elapsed();
    let after =
        timing_after(&mut reader, before.cycles, Duration::from_secs(5)).expect("LOOP_TIMING");
    drop(reader);
    drop(ipc);
    let status = up.wait(Duration::from_secs(60));
    while let Ok((_, l)) = lines.recv_timeout(Duration::from_millis(500)) {
        out.push(l);
    }
    drop(up);
    drop(files);
    assert!(
        status.is_some_and(|s| s.success()),
        "rig up failed ({status:?}):\n{}",
        out.join("\n")
    );
    for l in out
        .iter()
        .filter(|l| l.contains("loop:") || l.contains("stopped"))
    {
        println!("  rig up | {}", l.trim());
    }

    let mut lat = [0u64; HISTOGRAM_BUCKETS];
    for (k, v) in lat.iter_mut().enumerate() {
        *v = after.lateness_us_log2[k].saturating_sub(before.lateness_us_log2[k]);
    }
    let cycles = after.cycles - before.cycles;
    let skipped = after.skipped - before.skipped;
    println!(
        "window {:.2} s: plant {} cycles ({:.1} Hz), {} skipped ticks, max lateness since start {} µs",
        window.as_secs_f64(),
        cycles,
        cycles as f64 / window.as_secs_f64(),
        skipped,
        after.max_lateness_ns / 1000
    );
    println!(
        "{:<52} {:>9} {:>9} {:>9} {:>9}",
        "wake-up lateness, µs", "p50", "p99", "p99.9", "max"
    );
    let row: Vec<String> = QS.iter().map(|&(q, _)| log2_quantile(&lat, q)).collect();
    println!(
        "{:<52} {:>9} {:>9} {:>9} {:>9}",
        "plant 1 kHz loop (log2 buckets, this window)", row[0], row[1], row[2], row[3]
    );
    if let Some(c) = &cyc {
        let mut folded = [0u64; HISTOGRAM_BUCKETS];
        for (us, n) in c.hist.iter().enumerate() {
            for _ in 0..*n {
                LoopTiming::record(&mut folded, us as u64 * 1000);
            }
        }
        // Overflows are > HIST_MAX_US: book them at the max.
        for _ in 0..c.overflow {
            LoopTiming::record(&mut folded, c.max_us * 1000);
        }
        let row: Vec<String> = QS.iter().map(|&(q, _)| log2_quantile(&folded, q)).collect();
        println!(
            "{:<52} {:>9} {:>9} {:>9} {:>9}",
            "cyclictest (same log2 buckets)", row[0], row[1], row[2], row[3]
        );
        let exact: Vec<String> = QS
            .iter()
            .map(|&(q, _)| {
                if q >= 1.0 {
                    c.max_us.to_string()
                } else {
                    hist_quantile(&c.hist, c.overflow, q)
                        .map_or(format!(">{HIST_MAX_US}"), |v| v.to_string())
                }
            })
            .collect();
        println!(
            "{:<52} {:>9} {:>9} {:>9} {:>9}",
            "cyclictest (exact µs)", exact[0], exact[1], exact[2], exact[3]
        );
        let total: u64 = c.hist.iter().sum::<u64>() + c.overflow;
        let late5: u64 = c.hist[5000.min(HIST_MAX_US)..].iter().sum::<u64>() + c.overflow;
        let plant_late: u64 = lat[12..].iter().sum(); // buckets from 4096 µs up
        println!(
            "cyclictest: {total} wake-ups, avg {} µs, {:.2} % later than 5 ms; plant: {:.2} % of cycles later than 4.1 ms (bucket edge)",
            c.avg_us,
            100.0 * late5 as f64 / total.max(1) as f64,
            100.0 * plant_late as f64 / lat.iter().sum::<u64>().max(1) as f64
        );
    } else {
        println!("cyclictest: skipped");
    }
    println!("machine after: {}", machine());
}
