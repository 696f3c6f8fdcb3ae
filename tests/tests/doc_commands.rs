//! The external-tool command lines of README.md and docs/*.md, exactly as written there,
//! against a live rig: every inline or fenced snippet that starts with `cantools`,
//! `candump`, `cansend` or `python3 -m can.` (or pipes into `cantools`) is extracted from the
//! docs, so a doc edit that breaks a line breaks this test; a documented tool line this
//! test has no check for fails it too.
//!
//! The rig: `rig up --clock real-time --duration 0` on the test's own domain with its
//! socketcand server on a free port; the lines' `port=29536` is replaced by that port,
//! `DIR/` and `/tmp/` by a temporary directory. The tools are the test virtualenv's
//! (`RIG_PYTHON`'s directory goes first on PATH); without `RIG_PYTHON` the test is
//! skipped, saying so.
//!
//! Checks: `cantools monitor` runs on a pseudo-terminal (`tests/python/run_tty.py`) for a
//! few seconds without a usage error and shows decoded `SteeringState` and `MotorState`;
//! a `-i socketcan` line (the real rig's `can0`) is parsed by cantools' own argument parser
//! (`tests/python/cantools_args.py`) and then run with its bus arguments swapped for the
//! live socketcand server; `python3 -m can.logger` writes a candump log of the live bus;
//! `cantools decode` decodes it (and the codecs' sample frames); `cantools dump` loads the
//! DBC. `candump`/`cansend` (can-utils, kernel SocketCAN) run only where `candump` is
//! installed; otherwise the test prints `NOT RUN` with the line.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_tests::{Proc, TestDomain, bin_path, python, workspace_root};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// Where a command line was found.
#[derive(Debug, Clone)]
struct DocLine {
    file: String,
    line: usize,
    text: String,
}

/// A tool's command line (not just its name in prose, like `cantools monitor`).
fn is_tool_line(s: &str) -> bool {
    let words = s.split_whitespace().count();
    (s.starts_with("cantools ") && words >= 3)
        || ((s.starts_with("candump ") || s.starts_with("cansend ")) && words >= 2)
        || s.starts_with("python3 -m can.")
        || s.contains("| cantools ")
}

/// Every tool command line in README.md and docs/*.md: inline code spans and lines of
/// fenced blocks.
fn doc_lines(root: &Path) -> Vec<DocLine> {
    let mut files = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    let mut found = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let name = f.strip_prefix(root).unwrap().display().to_string();
        let mut fenced = false;
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.starts_with("```") {
                fenced = !fenced;
                continue;
            }
            let mut candidates = Vec::new();
            if fenced {
                candidates.push(line.to_string());
            } else {
                // Inline code spans: every odd piece between backticks.
                candidates.extend(line.split('`').skip(1).step_by(2).map(str::to_string));
            }
            for c in candidates {
                let c = c.trim().to_string();
                if is_tool_line(&c) {
                    found.push(DocLine {
                        file: name.clone(),
                        line: i + 1,
                        text: c,
                    });
                }
            }
        }
    }
    found
}

struct Env {
    root: PathBuf,
    venv_bin: PathBuf,
    python: PathBuf,
    port: u16,
    tmp: PathBuf,
}

impl Env {
    /// The line with the live server's port and the temporary directory in.
    fn substitute(&self, line: &str) -> String {
        let tmp = self.tmp.display();
        line.replace("port=29536", &format!("port={}", self.port))
            .replace("DIR/", &format!("{tmp}/"))
            .replace("/tmp/", &format!("{tmp}/"))
    }

    fn bash(&self, line: &str) -> Command {
        let path = format!(
            "{}:{}",
            self.venv_bin.display(),
            std::env::var("PATH").unwrap_or_default()
        );
        let mut c = Command::new("timeout");
        c.args(["600", "bash", "-c", line])
            .current_dir(&self.root)
            .env("PATH", path);
        c
    }

    /// Runs `line` on a pseudo-terminal for `seconds`; (still running at the end, screen).
    fn on_tty(&self, line: &str, seconds: &str) -> (bool, String) {
        // No `timeout` in between: the tool must be the terminal's foreground job
        // (run_tty.py bounds the run).
        let mut c = Command::new(&self.python);
        c.arg(self.root.join("tests/python/run_tty.py"))
            .arg(seconds)
            .args(["bash", "-c", line]);
        let path = format!(
            "{}:{}",
            self.venv_bin.display(),
            std::env::var("PATH").unwrap_or_default()
        );
        let out = c
            .current_dir(&self.root)
            .env("PATH", path)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(out.status.success(), "run_tty.py failed: {stdout}");
        (stdout.starts_with("STILL RUNNING"), stdout)
    }
}

fn check_monitor(env: &Env, doc: &DocLine, line: &str) {
    let (running, screen) = env.on_tty(line, "5");
    let shown: String = screen.chars().take(3000).collect();
    assert!(
        running && !screen.contains("usage:") && !screen.contains("error:"),
        "{}:{}: `{}` did not keep running:\n{shown}",
        doc.file,
        doc.line,
        doc.text
    );
    for name in ["SteeringState", "MotorState"] {
        assert!(
            screen.contains(name),
            "{}:{}: `{}` shows no decoded {name}:\n{shown}",
            doc.file,
            doc.line,
            doc.text
        );
    }
    println!(
        "OK {}:{}: {line}: decodes SteeringState and MotorState",
        doc.file, doc.line
    );
}

#[test]
fn external_tool_command_lines_of_the_docs_work_as_written() {
    let Some(py) = python() else {
        println!(
            "SKIPPED external_tool_command_lines_of_the_docs_work_as_written: RIG_PYTHON is not set"
        );
        return;
    };
    let root = workspace_root();
    let lines = doc_lines(&root);
    for l in &lines {
        println!("found {}:{}: {}", l.file, l.line, l.text);
    }
    assert!(
        lines
            .iter()
            .any(|l| l.file == "README.md" && l.text.starts_with("cantools monitor")),
        "README.md gives a cantools monitor line"
    );

    let domain = TestDomain::new("doc-cmds");
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let mut cmd = Command::new(bin_path("rig"));
    cmd.args(["up", "--domain", domain.name(), "--clock", "real-time"])
        .args(["--duration", "0", "--status-every", "0"])
        .args(["--socketcand-port", &port.to_string()]);
    let mut rig = Proc::spawn("rig", cmd);
    rig.wait_for_line("rig: running:", Duration::from_secs(240));

    let tmp = std::env::temp_dir().join(format!("doc-commands-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let env = Env {
        venv_bin: py.parent().unwrap().to_path_buf(),
        python: py.clone(),
        root: root.clone(),
        port,
        tmp: tmp.clone(),
    };
    // A candump log of the live bus, for `cantools decode ... < FILE` lines that come
    // before (or without) a documented logger line.
    let mut logs: Vec<PathBuf> = Vec::new();
    let live_log = tmp.join("live.log");
    let logger = format!(
        "python3 -m can.logger -i socketcand -c vbus0 --bus-kwargs host=127.0.0.1 port={port} -f {}",
        live_log.display()
    );
    let (running, out) = env.on_tty(&logger, "3");
    assert!(running, "{out}");
    logs.push(live_log);

    let mut not_run = Vec::new();
    // Loggers first: the decode lines read what they wrote.
    let mut ordered: Vec<&DocLine> = lines
        .iter()
        .filter(|l| l.text.starts_with("python3 -m can.logger"))
        .collect();
    ordered.extend(
        lines
            .iter()
            .filter(|l| !l.text.starts_with("python3 -m can.logger")),
    );
    for doc in ordered {
        let text = doc.text.as_str();
        let line = env.substitute(text);
        let at = format!("{}:{}: `{text}`", doc.file, doc.line);
        if text.starts_with("cantools monitor") {
            if text.contains("-i socketcand") {
                assert!(
                    text.contains("-c vbus0")
                        && text.contains("--bus-kwargs host=127.0.0.1 port=29536"),
                    "{at}: not the rig's bus (vbus0 on 127.0.0.1:29536)"
                );
                check_monitor(&env, doc, &line);
            } else if text.contains("-i socketcan ") {
                let args = text.trim_start_matches("cantools ");
                let out = Command::new(&py)
                    .arg(root.join("tests/python/cantools_args.py"))
                    .args(args.split_whitespace())
                    .current_dir(&root)
                    .output()
                    .unwrap();
                let stdout = String::from_utf8_lossy(&out.stdout);
                assert!(
                    out.status.success()
                        && stdout.contains(
                            "ARGS interface=socketcan channel=can0 database=rig-config/dbc/rig.dbc"
                        ),
                    "{at}: cantools does not parse it: {stdout}{}",
                    String::from_utf8_lossy(&out.stderr)
                );
                println!("OK {at}: cantools parses it ({})", stdout.trim());
                let live = line.replace(
                    "-i socketcan -c can0",
                    &format!("-i socketcand -c vbus0 --bus-kwargs host=127.0.0.1 port={port}"),
                );
                assert_ne!(live, line, "{at}: expected `-i socketcan -c can0`");
                check_monitor(&env, doc, &live);
            } else {
                panic!("{at}: cantools monitor without `-i socketcand` or `-i socketcan`");
            }
        } else if text.starts_with("python3 -m can.logger") {
            let file = line
                .split(" -f ")
                .nth(1)
                .and_then(|s| s.split_whitespace().next())
                .unwrap_or_else(|| panic!("{at}: no `-f FILE`"));
            let (running, out) = env.on_tty(&line, "3");
            let data = std::fs::read_to_string(file).unwrap_or_default();
            assert!(
                running && data.contains(" vbus0 183#") && data.contains(" vbus0 182#"),
                "{at}: no candump log of the bus in {file}: {out}\n{data:.500}"
            );
            println!("OK {at}: {} lines logged", data.lines().count());
            logs.insert(0, PathBuf::from(file));
        } else if text.starts_with("cantools decode") && text.contains(" < ") {
            // The documented input, or the live log where the docs name a recording's.
            let (cmd, input) = line.split_once(" < ").unwrap();
            let input = Path::new(input.trim());
            let input = if input.exists() {
                input.to_path_buf()
            } else {
                logs[0].clone()
            };
            let out = env
                .bash(&format!("{cmd} < {}", input.display()))
                .output()
                .unwrap();
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(
                out.status.success()
                    && stdout.contains("SteeringState(")
                    && stdout.contains("MotorState("),
                "{at}: {stdout:.1000}{}",
                String::from_utf8_lossy(&out.stderr)
            );
            println!("OK {at}: decodes {}", input.display());
        } else if text.starts_with("cantools dump") || text.contains("| cantools decode") {
            let out = env.bash(&line).output().unwrap();
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(
                out.status.success() && stdout.contains("SteeringState"),
                "{at}: {stdout:.1000}{}",
                String::from_utf8_lossy(&out.stderr)
            );
            println!("OK {at}");
        } else if text.starts_with("candump ") || text.starts_with("cansend ") {
            // can-utils on kernel SocketCAN (the real rig's bring-up).
            let have = Command::new("sh")
                .args(["-c", "command -v candump"])
                .output()
                .is_ok_and(|o| o.status.success());
            assert!(text.contains("can0"), "{at}: expected the rig's can0");
            if have {
                let out = env
                    .bash(&format!("{line} -T 500 2>&1 || true"))
                    .output()
                    .unwrap();
                let s = String::from_utf8_lossy(&out.stdout);
                assert!(
                    !s.contains("invalid option") && !s.contains("Usage:"),
                    "{at}: {s}"
                );
            }
            if !have {
                not_run.push(format!("{at} (can-utils are not installed here)"));
            }
        } else {
            panic!("{at}: a documented tool line this test has no check for");
        }
    }
    for n in &not_run {
        println!("NOT RUN {n}");
    }
    let status = rig
        .interrupt(Duration::from_secs(60))
        .expect("rig up stops on SIGINT");
    println!("{}", rig.rest_of_stdout());
    assert!(
        status.code().is_some(),
        "rig up ended by a signal: {status}"
    );
    let _ = std::fs::remove_dir_all(&tmp);
    domain.finish();
}
