//! Helpers shared by the rig's multi-process integration tests: unique iceoryx2 domains that
//! are cleaned out of /dev/shm and /tmp/iceoryx2 afterwards (also when a test panics), the
//! workspace's binaries, and child processes that never outlive their test (nor do theirs).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

pub use rig_testkit::TestDomain;

/// The /dev/shm entries of a domain (iceoryx2 names them `rig.<domain>.…`).
pub fn shm_files(domain: &str) -> Vec<String> {
    let needle = format!("rig.{domain}.");
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.contains(&needle))
                .collect()
        })
        .unwrap_or_default()
}

/// Runs the `rig` command with `args` to its end, printing its stdout and stderr.
pub fn run_rig(args: &[&str]) -> std::process::Output {
    let out = Command::new(bin_path("rig"))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run rig {}: {e}", args.join(" ")));
    println!(
        "rig {}:\n{}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `rig up` of the default scenario in lock-step for `seconds` on `domain`, recorded into
/// `dir` (`--record`); panics if it fails. Returns its output.
pub fn record_lockstep_run(domain: &TestDomain, seconds: &str, dir: &Path) -> std::process::Output {
    let dir = dir.to_string_lossy();
    let out = run_rig(&[
        "up",
        "--domain",
        domain.name(),
        "--clock",
        "lock-step",
        "--duration",
        seconds,
        "--record",
        &dir,
        "--no-socketcand",
        "--status-every",
        "0",
    ]);
    assert!(out.status.success(), "rig up --record {dir} failed");
    out
}

/// Path of a binary of this workspace, built by `cargo test --workspace`.
pub fn bin_path(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "binary {} not found: run the tests with `cargo test --workspace` (tests/run), which builds it",
        path.display()
    );
    path
}

/// The Python interpreter of the test virtualenv (python-can, cantools), from `RIG_PYTHON`,
/// which `tests/run` sets. `None` (with the reason printed) when it is not set.
pub fn python() -> Option<PathBuf> {
    match std::env::var_os("RIG_PYTHON") {
        Some(p) if !p.is_empty() => Some(PathBuf::from(p)),
        _ => {
            eprintln!(
                "SKIPPED: RIG_PYTHON is not set; run the suite with tests/run, which makes the virtualenv"
            );
            None
        }
    }
}

/// The workspace root (for fixtures such as the DBC and the python scripts).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// One fault message of a `rig up --record DIR` run's DIR/fault.csv (`rig export`'s columns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordedFault {
    /// The publisher's sequence number.
    pub seq: u64,
    /// The detection time (the detecting service's clock).
    pub t_ns: u64,
    /// The detecting service (`ServiceId` code).
    pub source: u8,
    /// `FaultCode`.
    pub code: u8,
    /// `Severity`.
    pub severity: u8,
    /// Onset (`true`) or end.
    pub active: bool,
    /// Code-specific detail.
    pub detail: u64,
    /// The measured value.
    pub value: f64,
    /// The limit (for the motor driver's answers: the request's token).
    pub limit: f64,
}

/// Every fault message of DIR/fault.csv, by its header's column names; panics naming the
/// file and the column or line that does not parse.
pub fn recorded_faults(dir: &Path) -> Vec<RecordedFault> {
    let path = dir.join("fault.csv");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("{}: no column {name} in {header:?}", path.display()))
    };
    let cols = [
        "seq", "t_ns", "source", "code", "severity", "active", "detail", "value", "limit",
    ]
    .map(col);
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            let f = |i: usize| c.get(cols[i]).copied().unwrap_or("");
            let bad = |i: usize| -> ! { panic!("{}: bad {:?} in {l:?}", path.display(), f(i)) };
            RecordedFault {
                seq: f(0).parse().unwrap_or_else(|_| bad(0)),
                t_ns: f(1).parse().unwrap_or_else(|_| bad(1)),
                source: f(2).parse().unwrap_or_else(|_| bad(2)),
                code: f(3).parse().unwrap_or_else(|_| bad(3)),
                severity: f(4).parse().unwrap_or_else(|_| bad(4)),
                active: f(5) == "1",
                detail: f(6).parse().unwrap_or_else(|_| bad(6)),
                value: f(7).parse().unwrap_or_else(|_| bad(7)),
                limit: f(8).parse().unwrap_or_else(|_| bad(8)),
            }
        })
        .collect()
}

/// Starts `rig up` on `domain` in real time without a duration (and without socketcand or
/// a status block), plus `extra` options, and waits until it runs (bounded by 240 s, a hang
/// bound only); returns the process and the pids of the services from its "running:" line.
pub fn start_real_time_rig(domain: &TestDomain, extra: &[&str]) -> (Proc, Vec<(String, i32)>) {
    start_rig_up(
        domain,
        &[&["--clock", "real-time", "--duration", "0"], extra].concat(),
    )
}

/// [`start_real_time_rig`] for a lock-step run of `duration` simulated seconds.
pub fn start_lockstep_rig(
    domain: &TestDomain,
    duration: &str,
    extra: &[&str],
) -> (Proc, Vec<(String, i32)>) {
    start_rig_up(
        domain,
        &[&["--clock", "lock-step", "--duration", duration], extra].concat(),
    )
}

fn start_rig_up(domain: &TestDomain, args: &[&str]) -> (Proc, Vec<(String, i32)>) {
    let mut cmd = Command::new(bin_path("rig"));
    cmd.args([
        "up",
        "--domain",
        domain.name(),
        "--no-socketcand",
        "--status-every",
        "0",
    ])
    .args(args);
    let mut p = Proc::spawn("rig", cmd);
    let line = p.wait_for_line("rig: running:", Duration::from_secs(240));
    let pids = line
        .trim()
        .trim_start_matches("rig: running: ")
        .split(", ")
        .filter_map(|s| {
            let (name, rest) = s.split_once(" (pid ")?;
            Some((name.to_string(), rest.trim_end_matches(')').parse().ok()?))
        })
        .collect();
    (p, pids)
}

/// A child process that is killed, with every process it started, and reaped when dropped
/// (also while a panicking test unwinds: declare it after the test's [`TestDomain`], so that
/// it is dropped first and the domain's files are removed after its processes are gone).
#[derive(Debug)]
pub struct Proc {
    child: Child,
    stdout: Option<BufReader<ChildStdout>>,
    name: String,
}

impl Proc {
    /// Starts `cmd` with stdout piped.
    pub fn spawn(name: &str, mut cmd: Command) -> Self {
        cmd.stdout(Stdio::piped()).stdin(Stdio::null());
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdout = child.stdout.take().map(BufReader::new);
        Self {
            child,
            stdout,
            name: name.to_string(),
        }
    }

    /// Reads stdout lines until one contains `needle`, returning it; panics after `timeout`
    /// or when the process ends first. Timeouts here only bound a hang: they are not
    /// timing assertions.
    pub fn wait_for_line(&mut self, needle: &str, timeout: Duration) -> String {
        let start = Instant::now();
        let Some(out) = self.stdout.as_mut() else {
            panic!("{}: stdout already taken", self.name);
        };
        let mut line = String::new();
        loop {
            line.clear();
            let n = out.read_line(&mut line).unwrap_or(0);
            if n == 0 {
                panic!("{} ended before printing {needle:?}", self.name);
            }
            print!("[{}] {line}", self.name);
            if line.contains(needle) {
                return line;
            }
            assert!(
                start.elapsed() < timeout,
                "{}: no {needle:?} within {timeout:?}",
                self.name
            );
        }
    }

    /// Sends SIGINT and waits for the process to exit (bounded), returning its exit status.
    pub fn interrupt(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        self.signal_and_wait(libc::SIGINT, timeout)
    }

    /// Sends `sig` and waits for the process to exit (bounded), returning its exit status.
    pub fn signal_and_wait(
        &mut self,
        sig: i32,
        timeout: Duration,
    ) -> Option<std::process::ExitStatus> {
        if let Ok(None) = self.child.try_wait() {
            // SAFETY: kill(2) on our own child's pid, which we have not reaped yet.
            unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
        }
        self.wait(timeout)
    }

    /// Waits for the process to exit (bounded), returning its exit status.
    pub fn wait(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }

    /// The rest of stdout (after the process has exited).
    pub fn rest_of_stdout(&mut self) -> String {
        let mut s = String::new();
        if let Some(out) = self.stdout.as_mut() {
            let _ = std::io::Read::read_to_string(out, &mut s);
        }
        s
    }
}

/// The state letter of process `pid` in /proc (`None`: no such process).
fn proc_state(pid: i32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.get(stat.rfind(')')? + 2..)?.chars().next()
}

/// Every descendant of `pid` (children, their children, ...), from /proc.
fn descendants(pid: i32) -> Vec<i32> {
    let mut parent_of = Vec::new();
    if let Ok(dir) = std::fs::read_dir("/proc") {
        for e in dir.filter_map(Result::ok) {
            let Some(p) = e.file_name().to_str().and_then(|n| n.parse::<i32>().ok()) else {
                continue;
            };
            let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
                continue;
            };
            // "pid (comm) state ppid ...": the comm may hold spaces and parentheses.
            let ppid = stat
                .rfind(')')
                .and_then(|at| stat.get(at + 2..))
                .and_then(|rest| rest.split_whitespace().nth(1))
                .and_then(|pp| pp.parse::<i32>().ok());
            if let Some(pp) = ppid {
                parent_of.push((p, pp));
            }
        }
    }
    let mut found = vec![pid];
    let mut i = 0;
    while i < found.len() {
        let parent = found[i];
        found.extend(
            parent_of
                .iter()
                .filter(|(_, pp)| *pp == parent)
                .map(|(p, _)| *p),
        );
        i += 1;
    }
    found.remove(0);
    found
}

/// Kills a process that still runs together with every process it started: stopped first
/// (SIGSTOP, so that it neither reaps a child, whose pid could then be reused, nor starts a
/// new one), then its descendants are SIGKILLed (a `rig up`'s services, also one that is
/// stopped or traced) and waited for until they have exited, then the process itself; it is
/// reaped.
impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let pid = self.child.id() as libc::pid_t;
            // SAFETY: kill(2) on our own child, which we have not reaped.
            unsafe { libc::kill(pid, libc::SIGSTOP) };
            // Bounded: SIGSTOP takes effect within a scheduling round.
            let start = Instant::now();
            while proc_state(pid).is_some_and(|s| s != 'T' && s != 'Z')
                && start.elapsed() < Duration::from_secs(2)
            {
                std::thread::sleep(Duration::from_millis(1));
            }
            let tree = descendants(pid);
            for &d in &tree {
                // SAFETY: kill(2) on a descendant of our unreaped, stopped child: its pid
                // cannot have been reused.
                unsafe { libc::kill(d, libc::SIGKILL) };
            }
            // A SIGKILL takes effect when its target next runs, which on a loaded host is
            // not at once: wait (bounded) until each one has exited (a zombie of the stopped
            // parent, which reaps nothing).
            let start = Instant::now();
            while tree
                .iter()
                .any(|&d| proc_state(d).is_some_and(|s| s != 'Z' && s != 'X'))
                && start.elapsed() < Duration::from_secs(10)
            {
                std::thread::sleep(Duration::from_millis(1));
            }
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

/// A fresh temporary directory `<prefix>-<pid>-<tag>` (removed first if it exists).
pub fn fresh_dir(prefix: &str, tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{prefix}-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("cannot create {}: {e}", d.display()));
    d
}

/// A finished command's stdout and stderr, in that order.
pub fn output_text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `rig args`, which must exit 0; its output.
pub fn rig_ok(args: &[&str]) -> String {
    let o = run_rig(args);
    assert_eq!(
        o.status.code(),
        Some(0),
        "rig {args:?}: {}",
        output_text(&o)
    );
    output_text(&o)
}

/// `rig args`, which must exit 1 (refused input); its output.
pub fn rig_refused(args: &[&str]) -> String {
    let o = run_rig(args);
    assert_eq!(
        o.status.code(),
        Some(1),
        "rig {args:?}: {}",
        output_text(&o)
    );
    output_text(&o)
}

/// Column `name` of a CSV file (a header line, comma-separated numbers) as f64.
pub fn csv_column(path: &Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let i = header
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("no column {name} in {}", path.display()));
    lines
        .map(|l| {
            let v = l.split(',').nth(i).unwrap_or("");
            v.parse::<f64>()
                .unwrap_or_else(|e| panic!("{}: {name} = {v:?}: {e}", path.display()))
        })
        .collect()
}
