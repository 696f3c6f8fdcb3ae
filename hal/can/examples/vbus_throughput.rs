//! Throughput and one-hop latency of the virtual CAN bus between two processes.
//!
//! `cargo run --release -p rig-can --example vbus_throughput [-- --help]`
//!
//! The example re-executes itself as the receiving process. Phases: paced sends at each
//! `--rates` value for `--seconds`, then an unpaced burst of `--burst` frames. The receiver
//! reports frames, measured loss (`BusStats::rx_lost`) and one-hop latency (receive time minus
//! the sender's CLOCK_MONOTONIC timestamp, so it includes the receiver's wake-up).

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use clap::Parser;
use rig_can::vbus::{VbusOptions, VirtualBus, remove_domain_files};
use rig_can::{CanBus, CanFrame};
use rig_core::monotonic_ns;

const ROLE_ENV: &str = "VBUS_BENCH_ROLE";
const END_PHASE: u16 = 0x7FF;
const END_ALL: u16 = 0x7FE;

#[derive(Parser, Debug, Clone)]
#[command(about = "vbus throughput / latency between two processes")]
struct Args {
    /// Paced rates to run, frames/s.
    #[arg(long, value_delimiter = ',', default_values_t = vec![3_100u64, 31_000, 100_000])]
    rates: Vec<u64>,
    /// Seconds per paced phase.
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
    /// Frames of the unpaced burst (0: skip).
    #[arg(long, default_value_t = 200_000)]
    burst: u64,
    /// Bus queue depth in frames.
    #[arg(long, default_value_t = 4096)]
    queue: u64,
    /// Receiver busy-polls with try_recv instead of sleeping on the bus event.
    #[arg(long)]
    poll: bool,
    /// Domain to run in (default: unique per run).
    #[arg(long)]
    domain: Option<String>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let domain = args
        .domain
        .clone()
        .unwrap_or_else(|| format!("bench{}", std::process::id()));
    if std::env::var(ROLE_ENV).is_ok() {
        return receiver(&domain, &args);
    }
    let cmdline: Vec<String> = std::env::args().collect();
    println!("command: {}", cmdline.join(" "));
    println!(
        "domain {domain}, queue {} frames, receiver {}",
        args.queue,
        if args.poll {
            "busy-polling"
        } else {
            "event-driven (sleeps on the iceoryx2 event)"
        }
    );
    let mut tx = VirtualBus::open(
        &domain,
        "bench",
        VbusOptions::default()
            .queue_frames(args.queue)
            .node_name("bench-tx"),
    )?;
    let mut child = Command::new(std::env::current_exe()?)
        .args(std::env::args().skip(1))
        .arg("--domain")
        .arg(&domain)
        .env(ROLE_ENV, "rx")
        .stdout(Stdio::piped())
        .spawn()?;
    let mut lines = BufReader::new(child.stdout.take().ok_or("no child stdout")?).lines();
    let mut next_line = || -> Result<String, Box<dyn std::error::Error>> {
        Ok(lines.next().ok_or("receiver exited")??)
    };
    if next_line()? != "READY" {
        return Err("receiver did not start".into());
    }
    let mut phases: Vec<(String, u64, f64)> = Vec::new();
    for &rate in &args.rates {
        let n = (rate as f64 * args.seconds) as u64;
        let period = Duration::from_secs_f64(1.0 / rate as f64);
        let start = Instant::now();
        for i in 0..n {
            let due = start + period.mul_f64(i as f64);
            while Instant::now() < due {
                std::hint::spin_loop();
            }
            tx.send(&frame(0x100, i))?;
        }
        let secs = start.elapsed().as_secs_f64();
        phases.push((format!("paced {rate}/s"), n, n as f64 / secs));
        end_phase(&mut tx)?;
    }
    if args.burst > 0 {
        let start = Instant::now();
        for i in 0..args.burst {
            tx.send(&frame(0x100, i))?;
        }
        let secs = start.elapsed().as_secs_f64();
        phases.push(("unpaced burst".into(), args.burst, args.burst as f64 / secs));
        end_phase(&mut tx)?;
    }
    tx.send(&CanFrame::standard(END_ALL, &[]).ok_or("frame")?)?;
    println!(
        "{:<16} {:>9} {:>12} {:>9} {:>9} {:>12} {:>10} {:>10} {:>10}",
        "phase",
        "sent",
        "send rate/s",
        "received",
        "lost",
        "recv rate/s",
        "lat p50",
        "lat p99",
        "lat max"
    );
    for (name, n, send_rate) in &phases {
        let line = next_line()?;
        let v: Vec<f64> = line
            .split_whitespace()
            .filter_map(|x| x.parse().ok())
            .collect();
        let [count, lost, recv_rate, p50, p99, max] = v[..] else {
            return Err(format!("bad receiver line {line}").into());
        };
        println!(
            "{name:<16} {n:>9} {send_rate:>12.0} {count:>9.0} {lost:>9.0} {recv_rate:>12.0} \
             {:>8.1}µs {:>8.1}µs {:>8.1}µs",
            p50 / 1e3,
            p99 / 1e3,
            max / 1e3
        );
    }
    child.wait()?;
    drop(tx);
    let r = remove_domain_files(&domain)?;
    if !r.remaining_shm_files.is_empty() {
        println!("left in /dev/shm: {:?}", r.remaining_shm_files);
    }
    Ok(())
}

fn frame(id: u16, i: u64) -> CanFrame {
    CanFrame::standard(id, &i.to_le_bytes()).unwrap_or_else(|| CanFrame::error_frame(0, [0; 8]))
}

fn end_phase(tx: &mut VirtualBus) -> Result<(), Box<dyn std::error::Error>> {
    std::thread::sleep(Duration::from_millis(200));
    tx.send(&frame(END_PHASE, 0))?;
    std::thread::sleep(Duration::from_millis(50));
    Ok(())
}

fn receiver(domain: &str, args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let mut rx = VirtualBus::open(
        domain,
        "bench",
        VbusOptions::default()
            .queue_frames(args.queue)
            .node_name("bench-rx"),
    )?;
    let out = std::io::stdout();
    writeln!(out.lock(), "READY")?;
    let mut lat: Vec<u64> = Vec::with_capacity(1 << 20);
    let mut lost0 = 0;
    let mut first: Option<Instant> = None;
    let mut last = Instant::now();
    loop {
        let f = if args.poll {
            rx.try_recv()?
        } else {
            rx.recv_timeout(Duration::from_millis(100))?
        };
        let Some(f) = f else { continue };
        let now = monotonic_ns();
        match f.raw_id() {
            id if id == u32::from(END_PHASE) || id == u32::from(END_ALL) => {
                if id == u32::from(END_ALL) {
                    return Ok(());
                }
                lat.sort_unstable();
                let q = |p: f64| -> u64 {
                    if lat.is_empty() {
                        0
                    } else {
                        lat[((lat.len() - 1) as f64 * p) as usize]
                    }
                };
                let secs = first.map(|t| (last - t).as_secs_f64()).unwrap_or(0.0);
                let lost = rx.stats().rx_lost - lost0;
                lost0 = rx.stats().rx_lost;
                let rate = if secs > 0.0 {
                    lat.len() as f64 / secs
                } else {
                    0.0
                };
                writeln!(
                    out.lock(),
                    "{} {lost} {rate:.0} {} {} {}",
                    lat.len(),
                    q(0.5),
                    q(0.99),
                    q(1.0)
                )?;
                lat.clear();
                first = None;
            }
            _ => {
                lat.push(now.saturating_sub(f.timestamp_ns));
                last = Instant::now();
                first.get_or_insert(last);
            }
        }
    }
}
