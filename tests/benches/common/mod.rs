//! What the multi-process benches share: the release binaries next to the bench, quantiles,
//! and child processes that are stopped with SIGTERM and reaped.
//!
//! Benches print numbers; nothing here asserts a timing.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// `target/release` (or whichever profile directory the bench runs from): the bench is
/// `target/<profile>/deps/<bench>-<hash>`.
pub fn bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().and_then(Path::parent).map(Path::to_path_buf))
        .unwrap_or_default()
}

/// The release binaries `names`, next to the bench; exits with a message saying how to
/// build them when one is missing.
pub fn release_bins<const N: usize>(names: [&str; N]) -> [PathBuf; N] {
    let dir = bin_dir();
    let paths = names.map(|n| dir.join(n));
    let missing: Vec<String> = paths
        .iter()
        .filter(|p| !p.is_file())
        .map(|p| p.display().to_string())
        .collect();
    if !missing.is_empty() {
        eprintln!(
            "error: binaries not found: {}\n\
             this bench runs the rig's release binaries from {}: build them first with\n\n    \
             cargo build --release --bins\n",
            missing.join(", "),
            dir.display()
        );
        std::process::exit(2);
    }
    paths
}

/// Median, tails and extremes of a sample.
#[derive(Debug, Clone, Copy)]
pub struct Stats {
    /// Sample size.
    pub n: usize,
    /// Smallest.
    pub min: f64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

impl Stats {
    /// Nearest-rank quantiles of `v` (any order); `None` for an empty sample.
    pub fn of(v: &[f64]) -> Option<Self> {
        if v.is_empty() {
            return None;
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let q = |p: f64| s[((s.len() as f64 * p).ceil() as usize).clamp(1, s.len()) - 1];
        Some(Self {
            n: s.len(),
            min: s[0],
            p50: q(0.5),
            p90: q(0.9),
            p99: q(0.99),
            p999: q(0.999),
            max: s[s.len() - 1],
        })
    }
}

/// The median of `v` (0 for an empty sample).
pub fn median(v: &[f64]) -> f64 {
    Stats::of(v).map_or(0.0, |s| s.p50)
}

/// A child process: stdout piped and read line by line with the time each line arrived;
/// stopped with SIGTERM and reaped on drop (SIGKILL after a grace period).
pub struct Service {
    name: String,
    child: Child,
    stdout: Option<BufReader<ChildStdout>>,
    status: Option<ExitStatus>,
}

impl Service {
    /// Starts `cmd` (stdin null, stdout piped, stderr inherited).
    pub fn spawn(name: &str, mut cmd: Command) -> Self {
        cmd.stdin(Stdio::null()).stdout(Stdio::piped());
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdout = child.stdout.take().map(BufReader::new);
        Self {
            name: name.into(),
            child,
            stdout,
            status: None,
        }
    }

    /// Hands stdout to a thread that forwards every line, with its arrival time, to the
    /// returned channel (so a slow reader never blocks the child).
    pub fn lines(&mut self) -> std::sync::mpsc::Receiver<(Instant, String)> {
        let (tx, rx) = std::sync::mpsc::channel();
        if let Some(out) = self.stdout.take() {
            std::thread::spawn(move || {
                for line in out.lines() {
                    let Ok(line) = line else { break };
                    if tx.send((Instant::now(), line)).is_err() {
                        break;
                    }
                }
            });
        }
        rx
    }

    /// Process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Reaps the child if it has exited.
    pub fn try_wait(&mut self) -> Option<ExitStatus> {
        if self.status.is_none()
            && let Ok(Some(s)) = self.child.try_wait()
        {
            self.status = Some(s);
        }
        self.status
    }

    /// Waits (bounded) for the child to exit.
    pub fn wait(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let start = Instant::now();
        loop {
            if let Some(s) = self.try_wait() {
                return Some(s);
            }
            if start.elapsed() >= timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Sends `sig` if the child has not been reaped.
    pub fn signal(&mut self, sig: i32) {
        if self.try_wait().is_none() {
            // SAFETY: kill(2) on our own child, not yet reaped (the pid is still ours).
            unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
        }
    }

    /// SIGTERM, a bounded wait, SIGKILL if it is still there; the exit status.
    pub fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        self.signal(libc::SIGTERM);
        if let Some(s) = self.wait(grace) {
            return Some(s);
        }
        eprintln!("{}: no exit {grace:?} after SIGTERM: SIGKILL", self.name);
        let _ = self.child.kill();
        self.child.wait().ok().inspect(|s| self.status = Some(*s))
    }

    /// The name it was started with.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        if self.try_wait().is_none() {
            self.stop(Duration::from_secs(5));
        }
    }
}

/// Removes a domain's files (after every process of it has exited); prints what is left.
pub fn remove_domain(domain: &str) {
    match rig_can::vbus::remove_domain_files(domain) {
        Ok(r) if r.alive_nodes > 0 || r.live_buses > 0 => eprintln!(
            "domain {domain}: {} live nodes, {} live buses: files left in place",
            r.alive_nodes, r.live_buses
        ),
        Ok(_) => {}
        Err(e) => eprintln!("cleaning domain {domain}: {e}"),
    }
}

/// Removes a domain's files when dropped: declare it before the bus, the readers and the
/// children of a run, so that it drops after them, on a panic too.
pub struct DomainFiles(pub String);

impl Drop for DomainFiles {
    fn drop(&mut self) {
        remove_domain(&self.0);
    }
}

/// A domain name of at most 16 chars of `[a-z0-9_-]`, unique per bench process and `n`.
pub fn domain(tag: &str, n: u32) -> String {
    let mut s = format!("b{:x}-{n:x}-{tag}", std::process::id());
    s.truncate(16);
    s
}

/// A short description of the machine: CPUs, model, kernel, load.
pub fn machine() -> String {
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "?".into());
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "?".into());
    let load = std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into());
    format!("{cpus} CPUs ({model}), kernel {kernel}, load average {load}")
}
