//! Test support for the crates' own cross-process tests: [`Kid`], a child process that is the
//! running test binary itself, re-run with only one test (the "child" test, which reads its
//! role from the environment), talking line by line over its stdin and stdout.
//!
//! Test code: a broken child is a failed test, so this panics where a test would.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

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
