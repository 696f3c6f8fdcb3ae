//! `rig replay` on real lock-step recordings (`rig up --record`): it never destroys its
//! input or an existing output and writes its new recording under its final name only when
//! it is whole; `--modulator-config` takes only the modulator's tables and its new recording
//! verifies; `--verify` compares complete steps only and says when a recording (cut, or of
//! a killed `rig up`) is incomplete (exit 2), a divergence exits 1; the default output is
//! `RUN-replay` beside the run, whatever the path's spelling; one "rig replay:" prefix.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use rig_recorder::{RECORDING_FILE, Record, RecordingReader};
use rig_tests::{Proc, TestDomain, bin_path, record_lockstep_run, run_rig};

fn rig(args: &[&str]) -> Output {
    run_rig(args)
}

fn out(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A scratch directory removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("rig-replay-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A 1 s lock-step recording (1000 steps and the finish step) in `root/run`.
fn record(tag: &str, root: &Path) -> PathBuf {
    let domain = TestDomain::new(tag);
    let run = root.join("run");
    record_lockstep_run(&domain, "1", &run);
    domain.finish();
    run
}

fn stiffer(root: &Path) -> PathBuf {
    let f = root.join("stiffer.toml");
    std::fs::write(&f, "[automation]\ninitial_stiffness_nm_per_rad = 2.0\n").unwrap();
    f
}

/// The files in `dir` (names).
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// One "rig replay: " prefix on every error line, never "rig: rig replay".
fn assert_one_prefix(o: &Output) {
    let e = err(o);
    assert!(!e.contains("rig: rig replay"), "repeated prefix: {e}");
    assert!(!e.contains("rig replay: replay"), "repeated prefix: {e}");
    assert!(
        e.lines().any(|l| l.starts_with("rig replay: ")),
        "no 'rig replay: ' error line: {e}"
    );
}

#[test]
fn replay_never_overwrites_its_input_and_refuses_an_existing_output_without_force() {
    let root = Scratch::new("out");
    let run = record("rpout", &root.0);
    let input = run.join(RECORDING_FILE);
    let original = std::fs::read(&input).unwrap();
    let new = stiffer(&root.0);

    // --out the run itself: refused (with and without --force, the directory or the file
    // given), the input byte for byte untouched.
    for (src, force) in [(&run, false), (&run, true), (&input, false), (&input, true)] {
        let mut args = vec![
            "replay",
            s(src),
            "--modulator-config",
            s(&new),
            "--out",
            s(&run),
        ];
        if force {
            args.push("--force");
        }
        let o = rig(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        assert!(
            err(&o).contains(&format!(
                "{} is the recording being replayed",
                input.display()
            )),
            "names the file: {}",
            err(&o)
        );
        assert_one_prefix(&o);
        assert!(
            std::fs::read(&input).unwrap() == original,
            "the input changed ({args:?})"
        );
        assert!(
            !names(&run).iter().any(|n| n.contains("partial")),
            "{:?}",
            names(&run)
        );
    }

    // An output folder: written once; then refused, naming its run.rigrec, unless --force.
    let other = root.0.join("other");
    let first = rig(&[
        "replay",
        s(&run),
        "--modulator-config",
        s(&new),
        "--out",
        s(&other),
    ]);
    assert_eq!(first.status.code(), Some(0), "{}", err(&first));
    let written = other.join(RECORDING_FILE);
    assert_eq!(names(&other), vec![RECORDING_FILE.to_string()]);
    std::fs::write(&written, b"an earlier result").unwrap();
    let again = rig(&[
        "replay",
        s(&run),
        "--modulator-config",
        s(&new),
        "--out",
        s(&other),
    ]);
    assert_eq!(again.status.code(), Some(1));
    assert!(
        err(&again).contains(&format!("{} exists", written.display()))
            && err(&again).contains("--force"),
        "{}",
        err(&again)
    );
    assert_one_prefix(&again);
    assert_eq!(std::fs::read(&written).unwrap(), b"an earlier result");
    let forced = rig(&[
        "replay",
        s(&run),
        "--modulator-config",
        s(&new),
        "--out",
        s(&other),
        "--force",
    ]);
    assert_eq!(forced.status.code(), Some(0), "{}", err(&forced));
    assert_eq!(names(&other), vec![RECORDING_FILE.to_string()]);
    assert!(std::fs::metadata(&written).unwrap().len() > 100_000);
    assert!(std::fs::read(&input).unwrap() == original);

    // The default output is RUN-replay beside the run, with or without a trailing slash.
    let slash = format!("{}/", run.display());
    let d = rig(&["replay", &slash, "--modulator-config", s(&new)]);
    assert_eq!(d.status.code(), Some(0), "{}", err(&d));
    let default = root.0.join("run-replay");
    assert!(default.join(RECORDING_FILE).is_file(), "{}", out(&d));
    assert!(
        !run.join("-replay").exists(),
        "wrote into the run folder: {}",
        out(&d)
    );
    assert!(out(&d).contains(&format!(
        "new recording {}",
        default.join(RECORDING_FILE).display()
    )));
    assert!(std::fs::read(&input).unwrap() == original);
}

#[test]
fn a_failed_replay_leaves_no_file_under_the_final_name() {
    let root = Scratch::new("fail");
    let run = record("rpfail", &root.0);
    let new = stiffer(&root.0);
    let mut bytes = std::fs::read(run.join(RECORDING_FILE)).unwrap();
    // A valid record that does not fit its stream's schema, in the middle (a damaged byte
    // is skipped, so it would not fail the replay): the replay fails there after writing
    // half.
    let mid = {
        let mut r = RecordingReader::new(&bytes[..], Path::new("x")).unwrap();
        let mut offsets = Vec::new();
        while r.next_record().unwrap().is_some() {
            offsets.push(r.record_offset() as usize);
        }
        offsets[offsets.len() / 2]
    };
    let frame = rig_recorder::format::encode_frame(&Record::Message {
        stream: rig_recorder::StreamId::RigState as u8,
        rx_ns: 0,
        values: Vec::new(),
    })
    .unwrap();
    bytes.splice(mid..mid, frame);
    let bad = root.0.join("bad.rigrec");
    std::fs::write(&bad, &bytes).unwrap();
    let dir = root.0.join("bad-out");
    let o = rig(&[
        "replay",
        s(&bad),
        "--modulator-config",
        s(&new),
        "--out",
        s(&dir),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(names(&dir).is_empty(), "left behind: {:?}", names(&dir));
    assert!(err(&o).contains("RigState has"), "{}", err(&o));
    assert_one_prefix(&o);
}

#[test]
fn a_killed_replay_leaves_no_file_under_the_final_name() {
    let root = Scratch::new("kill");
    let run = record("rpkill", &root.0);
    let new = stiffer(&root.0);
    let bytes = std::fs::read(run.join(RECORDING_FILE)).unwrap();
    // The replay reads a FIFO: it has replayed the first half and waits for the rest when
    // it is killed.
    let fifo = root.0.join("fifo.rigrec");
    let c = std::ffi::CString::new(s(&fifo)).unwrap();
    // SAFETY: mkfifo(3) with a NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let dir = root.0.join("killed-out");
    let mut cmd = Command::new(bin_path("rig"));
    cmd.args([
        "replay",
        s(&fifo),
        "--modulator-config",
        s(&new),
        "--out",
        s(&dir),
    ]);
    let mut p = Proc::spawn("rig replay", cmd);
    let mut w = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
    std::io::Write::write_all(&mut w, &bytes[..bytes.len() / 2]).unwrap();
    let start = Instant::now();
    while !names(&dir).iter().any(|n| n.contains("partial")) {
        assert!(start.elapsed() < Duration::from_secs(60), "no file written");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        !dir.join(RECORDING_FILE).exists(),
        "the final name exists before the end"
    );
    let status = p.signal_and_wait(libc::SIGKILL, Duration::from_secs(30));
    assert!(status.is_some(), "not killed");
    drop(w);
    assert!(
        !dir.join(RECORDING_FILE).exists(),
        "a killed replay left {}",
        dir.join(RECORDING_FILE).display()
    );
}

#[test]
fn modulator_config_takes_only_the_modulators_tables_and_its_recording_verifies() {
    let root = Scratch::new("cfg");
    let run = record("rpcfg", &root.0);
    let refused = [
        ("plant", "[host.plant]\nperiod_s = 0.002\n", "[host.plant]"),
        (
            "sensors",
            "[sensors]\nangle_offset_rad = 0.1\n",
            "[sensors]",
        ),
        ("rig", "[rig]\nname = \"x\"\n", "[rig] (rig.name)"),
        ("empty", "", "changes nothing"),
        ("empty-table", "[automation]\n", "changes nothing"),
        (
            "same",
            "[automation]\ninitial_stiffness_nm_per_rad = 1.0\n",
            "changes nothing",
        ),
        (
            "inertia",
            "[automation]\nvoltage_feedback_inertia = 0.01\n",
            "automation.voltage_feedback_inertia",
        ),
        (
            "period",
            "[host.modulator]\nperiod_s = 0.0125\n",
            "host.modulator.period_s = 0.0125: allowed a whole multiple of host.plant.period_s",
        ),
        ("unknown", "[nmpc]\nno_such_key = 1\n", "no_such_key"),
    ];
    for (name, text, says) in refused {
        let f = root.0.join(format!("{name}.toml"));
        std::fs::write(&f, text).unwrap();
        let dir = root.0.join(format!("{name}-out"));
        let o = rig(&[
            "replay",
            s(&run),
            "--modulator-config",
            s(&f),
            "--out",
            s(&dir),
        ]);
        assert_eq!(o.status.code(), Some(1), "{name} accepted: {}", out(&o));
        assert!(err(&o).contains(says), "{name}: {}", err(&o));
        assert_one_prefix(&o);
        assert!(!dir.exists(), "{name}: wrote {}", dir.display());
    }

    // Accepted: the automation's gains and the modulator's period (a multiple of the
    // plant's); each new recording verifies bit for bit and is complete (exit 0).
    let accepted = [
        (
            "gains",
            "[automation]\ninitial_stiffness_nm_per_rad = 2.0\ninitial_damping_nms_per_rad = 0.3\n",
        ),
        ("slower", "[host.modulator]\nperiod_s = 0.02\n"),
    ];
    for (name, text) in accepted {
        let f = root.0.join(format!("{name}.toml"));
        std::fs::write(&f, text).unwrap();
        let dir = root.0.join(format!("{name}-out"));
        let o = rig(&[
            "replay",
            s(&run),
            "--modulator-config",
            s(&f),
            "--out",
            s(&dir),
        ]);
        assert_eq!(o.status.code(), Some(0), "{name}: {}", err(&o));
        assert!(out(&o).contains("1000 steps; new recording"), "{}", out(&o));
        let v = rig(&["replay", s(&dir), "--verify"]);
        assert_eq!(v.status.code(), Some(0), "{name}: {}{}", out(&v), err(&v));
        assert!(out(&v).contains("verified: 1000 steps"), "{}", out(&v));
        let e = rig(&["export", s(&dir)]);
        assert_eq!(e.status.code(), Some(0), "{name}: {}", out(&e));
        assert!(out(&e).contains("complete: no sample or frame lost"));
    }
}

/// Byte offsets of the step markers (and whether each is the finish marker), and the
/// offset of the end record, and the offset of every record after the header.
fn records(file: &Path) -> (Vec<(u64, bool)>, u64, Vec<u64>) {
    let mut r = RecordingReader::open(file).unwrap();
    r.header().unwrap();
    let (mut v, mut end, mut all) = (Vec::new(), 0, Vec::new());
    while let Some(rec) = r.next_record().unwrap() {
        all.push(r.record_offset());
        match rec {
            Record::Step { last, .. } => v.push((r.record_offset(), last)),
            Record::End(_) => end = r.record_offset(),
            _ => {}
        }
    }
    (v, end, all)
}

#[test]
fn verify_compares_complete_steps_only_and_says_a_cut_recording_is_incomplete() {
    let root = Scratch::new("cut");
    let run = record("rpcut", &root.0);
    let file = run.join(RECORDING_FILE);
    let bytes = std::fs::read(&file).unwrap();
    let (steps, end, all) = records(&file);
    assert_eq!(steps.len(), 1001);
    assert!(steps[1000].1 && end > steps[1000].0);
    // A cut inside a message of step 300 (not at a record's boundary, whatever the sizes).
    let in_300: Vec<u64> = all
        .iter()
        .copied()
        .filter(|o| *o > steps[300].0 && *o < steps[301].0)
        .collect();
    assert!(in_300.len() >= 2, "step 300 has messages");
    let inside_300 = in_300[in_300.len() / 2] + 3;

    let whole = rig(&["replay", s(&run), "--verify"]);
    assert_eq!(whole.status.code(), Some(0));
    assert!(out(&whole).contains("verified: 1000 steps"));

    // Cuts: inside the first message after step 600's marker (where `head -c 1000000` cut
    // the reviewer's run: the partial step was replayed and reported a false divergence),
    // inside a step's messages, exactly at a step marker, inside a marker, inside the end
    // record, just before the end record.
    let cuts: [(u64, u64, &str); 6] = [
        (steps[600].0 + 40, 600, "the file is cut"),
        (inside_300, 300, "the file is cut"),
        (steps[700].0, 699, "the run did not finish"),
        (steps[450].0 + 3, 449, "the file is cut"),
        (end - 1, 1000, "the file is cut"),
        (end, 1000, "no end record"),
    ];
    for (at, complete, why) in cuts {
        let cut = root.0.join(format!("cut-{at}.rigrec"));
        std::fs::write(&cut, &bytes[..at as usize]).unwrap();
        let o = rig(&["replay", s(&cut), "--verify"]);
        let text = out(&o);
        assert_eq!(o.status.code(), Some(2), "cut at {at}: {text}");
        assert!(!text.contains("divergence"), "cut at {at}: {text}");
        assert!(
            text.contains(&format!(
                "verified {complete} complete steps (t = {:.3} s); the recording is incomplete: ",
                (complete.max(1) - 1) as f64 * 1e-3
            )),
            "cut at {at}: {text}"
        );
        assert!(text.contains(why), "cut at {at}: {text}");
        if complete < 1000 {
            assert!(
                text.contains(&format!("step {complete} (t = ")),
                "names the step not compared: {text}"
            );
        }
    }

    // A divergence still exits 1, on a cut recording too.
    let cut = root.0.join(format!("cut-{}.rigrec", steps[600].0 + 40));
    let new = stiffer(&root.0);
    let o = rig(&[
        "replay",
        s(&cut),
        "--verify",
        "--modulator-config",
        s(&new),
        "--out",
        s(&root.0.join("cut-new")),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(out(&o).contains("first divergence: rig/modulator/impedance seq 0 (step 0)"));
    // ... and its new recording holds the 600 complete steps and verifies (exit 0).
    let v = rig(&["replay", s(&root.0.join("cut-new")), "--verify"]);
    assert_eq!(v.status.code(), Some(0), "{}", out(&v));
    assert!(out(&v).contains("verified: 600 steps"), "{}", out(&v));
}

/// Whether process `pid` runs (a zombie, not yet reaped by whoever adopted it, does not).
fn alive(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|st| {
        st.rsplit_once(')')
            .is_some_and(|(_, rest)| !rest.trim_start().starts_with('Z'))
    })
}

#[test]
fn verify_of_a_killed_rig_up_reports_the_unfinished_step_not_a_divergence() {
    let root = Scratch::new("killed");
    let domain = TestDomain::new("rpkilled");
    let run = root.0.join("run");
    let (mut p, pids) = rig_tests::start_lockstep_rig(&domain, "60", &["--record", s(&run)]);
    let pids: Vec<i32> = pids.into_iter().map(|(_, pid)| pid).collect();
    assert!(!pids.is_empty());
    // Let it run some steps, then kill the supervisor: the services stop by PDEATHSIG.
    let file = run.join(RECORDING_FILE);
    let start = Instant::now();
    while std::fs::metadata(&file).map_or(0, |m| m.len()) < 300_000 {
        assert!(start.elapsed() < Duration::from_secs(120), "not recording");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        p.signal_and_wait(libc::SIGKILL, Duration::from_secs(30))
            .is_some()
    );
    let start = Instant::now();
    while pids.iter().any(|&pid| alive(pid)) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "services outlive their supervisor: {pids:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = rig(&["replay", s(&run), "--verify"]);
    let text = out(&o);
    assert_eq!(o.status.code(), Some(2), "{text}");
    assert!(!text.contains("divergence"), "{text}");
    assert!(
        text.contains(" complete steps (t = ")
            && text.contains("the recording is incomplete: the run did not finish")
            && text.contains("has no marker after it"),
        "{text}"
    );
    drop(domain);
}
