//! Test support shared by the workspace's tests:
//! * [`TestDomain`]: a rig domain no other test (in this or another process) uses, whose
//!   files (in /dev/shm and its iceoryx2 root under /tmp/iceoryx2) are removed when it is
//!   dropped, also when the test panics, and [`TestDomain::finish`], which checks that
//!   nothing was left behind;
//! * [`Kid`]: a child process that is the running test binary itself, re-run with only one
//!   test (the "child" test, which reads its role from the environment), talking line by
//!   line over its stdin and stdout;
//! * [`alloc::Counting`]: a counting global allocator for "no allocation" claims.
//!
//! Test code: a broken child is a failed test, so this panics where a test would.

#![allow(clippy::unwrap_used, clippy::expect_used)]

pub mod alloc;

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

static NEXT_DOMAIN: AtomicU32 = AtomicU32::new(0);

/// How long dropping a [`TestDomain`] waits for the domain's processes to be gone (it never
/// removes the files of a live process). It bounds the wait for processes that were just
/// killed: their iceoryx2 nodes die at once, but a bus participant counts as alive until its
/// zombie is reaped, which init does only every few seconds on this VM. A hang bound, not a
/// timing assertion.
pub const CLEAN_WAIT: Duration = Duration::from_secs(30);

/// A fresh domain for one test: `t<pid hex>-<n hex>-<tag>`, cut to
/// [`rig_config::MAX_DOMAIN_LEN`] characters of `[a-z0-9_-]` (pid and counter keep it
/// unique).
///
/// Dropping it removes the domain's files: the /dev/shm files (`rig.<domain>.…`) and the
/// iceoryx2 root directory ([`rig_core::domain_root`], `/tmp/iceoryx2/rig.<domain>`),
/// once no node and no bus participant of the domain is alive, waiting up to
/// [`CLEAN_WAIT`] for that. Drop runs while a panicking test unwinds, so a failed test
/// leaves nothing behind either. Declare it **before** the processes and endpoints of the
/// domain (`rig_tests::Proc`, readers, writers): locals drop in reverse order, so they are
/// killed and closed first.
#[derive(Debug)]
pub struct TestDomain {
    name: String,
}

impl TestDomain {
    /// A domain no other test uses; `tag` (lower-cased, `[a-z0-9-]` kept) names it.
    pub fn new(tag: &str) -> Self {
        let n = NEXT_DOMAIN.fetch_add(1, Ordering::Relaxed);
        let tag: String = tag
            .chars()
            .map(|c| c.to_ascii_lowercase())
            .filter(|c| c.is_ascii_alphanumeric() || *c == '-')
            .collect();
        let mut name = format!("t{:x}-{n:x}-{tag}", std::process::id());
        name.truncate(rig_config::MAX_DOMAIN_LEN);
        Self { name }
    }

    /// The domain's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Removes the domain's files and checks that nothing of it was alive or left: no node,
    /// no /dev/shm file, no root directory. Every endpoint must have been dropped before.
    pub fn finish(self) {
        let r = rig_can::vbus::remove_domain_files(&self.name).unwrap();
        assert_eq!(r.alive_nodes, 0, "{r:?}");
        assert!(r.remaining_shm_files.is_empty(), "left in /dev/shm: {r:?}");
        assert!(
            !rig_core::domain_root(&self.name).exists(),
            "root dir of {} left",
            self.name
        );
    }
}

impl TestDomain {
    /// Removes the domain's files once nothing of it is alive, waiting up to `wait`; says on
    /// stderr what it could not remove.
    fn clean(&self, wait: Duration) {
        let start = Instant::now();
        loop {
            match rig_can::vbus::remove_domain_files(&self.name) {
                Ok(r) if r.alive_nodes == 0 && r.live_buses == 0 => {
                    if !r.remaining_shm_files.is_empty() {
                        eprintln!("cleaning domain {}: left {r:?}", self.name);
                    }
                    return;
                }
                Ok(r) if start.elapsed() >= wait => {
                    eprintln!(
                        "cleaning domain {}: still alive after {wait:?}, files left: {r:?}",
                        self.name
                    );
                    return;
                }
                Ok(_) => std::thread::sleep(Duration::from_millis(20)),
                Err(e) => {
                    eprintln!("cleaning domain {}: {e}", self.name);
                    return;
                }
            }
        }
    }
}

impl Drop for TestDomain {
    fn drop(&mut self) {
        self.clean(CLEAN_WAIT);
    }
}

/// How long [`Kid::expect`] waits for a line: it bounds a hang, it is not a timing assertion.
pub const LINE_TIMEOUT: Duration = Duration::from_secs(120);

/// A child test process; killed and reaped when dropped.
#[derive(Debug)]
pub struct Kid {
    child: Child,
    stdin: ChildStdin,
    lines: mpsc::Receiver<String>,
}

impl Kid {
    /// Re-runs this test binary with only the test `child_test`, the variables `env` set.
    /// Lines of its stdout that contain `marker` (e.g. `"VBUS "`) are its messages: the text
    /// after the marker is what [`Kid::expect`] returns (libtest may print
    /// "test child ... " on the same line first).
    pub fn spawn(child_test: &str, marker: &'static str, env: &[(&str, String)]) -> Kid {
        let exe = std::env::current_exe().unwrap();
        let mut cmd = Command::new(exe);
        cmd.args(["--exact", child_test, "--nocapture", "--test-threads=1"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().unwrap();
        let stdin = child.stdin.take().unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Some(at) = line.find(marker) {
                    let _ = tx.send(line[at + marker.len()..].to_owned());
                }
            }
        });
        Kid {
            child,
            stdin,
            lines,
        }
    }

    /// The child's next message, which must start with `what`.
    pub fn expect(&mut self, what: &str) -> String {
        let line = self.lines.recv_timeout(LINE_TIMEOUT).unwrap_or_else(|_| {
            let _ = self.child.kill();
            panic!("child did not say {what}")
        });
        assert!(line.starts_with(what), "expected {what}, got {line}");
        line
    }

    /// The child's `RESULT k=v k=v ...` message as a map.
    pub fn result(&mut self) -> HashMap<String, u64> {
        let line = self.expect("RESULT");
        line.split_whitespace()
            .skip(1)
            .filter_map(|kv| kv.split_once('='))
            .map(|(k, v)| (k.to_owned(), v.parse().unwrap()))
            .collect()
    }

    /// Sends the child a line.
    pub fn say(&mut self, what: &str) {
        let _ = writeln!(self.stdin, "{what}");
        let _ = self.stdin.flush();
    }

    /// Waits for the child, which must succeed.
    pub fn wait(mut self) {
        let status = self.child.wait().unwrap();
        assert!(status.success(), "child failed: {status}");
    }

    /// The child's process.
    pub fn child_mut(&mut self) -> &mut Child {
        &mut self.child
    }
}

impl Drop for Kid {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
