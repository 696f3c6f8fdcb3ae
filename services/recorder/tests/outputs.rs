//! Exports never lose data and say what is missing: an export never writes over its input
//! recording (by path, hard link or symbolic link), refuses an existing file unless forced,
//! writes through a temporary file (a failed export leaves nothing under the final name),
//! keeps the cause of a write error; the reader says "cannot open", shows only the bytes a
//! short non-recording has, tells a damaged length field from a cut and counts the bytes not
//! read; the Summary says in words what is missing (no end record, the last complete step,
//! sequence gaps).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use rig_contract::{RigState, Stamp};
use rig_recorder::export::{
    ExportError, OutputError, export_candump, export_candump_with, export_csv, export_csv_with,
};
use rig_recorder::mcap::{McapError, export_mcap, export_mcap_with};
use rig_recorder::{
    CanRecord, Counters, ReadError, Record, RecordingReader, RecordingWriter, StreamCount,
    StreamId, Summary,
};

mod common;
use common::{header, temp_dir};

/// `steps` steps of a rig state and a frame each; `skip`: rig-state seqs left out (a gap);
/// `end`: write the end record.
fn write(path: &Path, steps: u64, skip: &[u64], end: bool) {
    let mut w = RecordingWriter::create(path, &header(), 1 << 16, false).unwrap();
    let mut n = 0;
    for k in 0..steps {
        let t = k * 1_000_000;
        w.step(k, t, false).unwrap();
        if !skip.contains(&k) {
            let s = RigState {
                stamp: Stamp { seq: k, t_ns: t },
                column_angle_rad: k as f64,
                ..RigState::default()
            };
            w.message(&s, t).unwrap();
            n += 1;
        }
        w.can(
            &CanRecord {
                t_ns: t,
                id: 0x10,
                extended: false,
                error: false,
                data: vec![1, 2],
            },
            t,
        )
        .unwrap();
    }
    let c = Counters {
        at_ns: steps * 1_000_000,
        streams: vec![StreamCount {
            stream: StreamId::RigState as u8,
            received: n,
            lost: 0,
        }],
        can_received: steps,
        can_lost: 0,
        records: 0,
    };
    if end {
        w.finish(&c).unwrap();
        // As `rig up` does once every service stopped: the run ended as planned.
        RecordingWriter::append_run_end(
            path,
            &rig_recorder::RunEnd {
                how: rig_recorder::EndHow::Planned,
                detail: "duration elapsed".into(),
            },
        )
        .unwrap();
    } else {
        w.flush().unwrap();
    }
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn exports_never_write_over_the_recording_by_path_hard_link_or_symlink() {
    let dir = temp_dir("same");
    let rec = dir.join("run.rigrec");
    write(&rec, 20, &[], true);
    let before = std::fs::read(&rec).unwrap();
    std::fs::hard_link(&rec, dir.join("hard.log")).unwrap();
    std::os::unix::fs::symlink(&rec, dir.join("sym.mcap")).unwrap();
    let same = [
        rec.clone(),
        dir.join(".").join("run.rigrec"),
        dir.join("hard.log"),
        dir.join("sym.mcap"),
    ];
    for out in &same {
        for force in [false, true] {
            let e = export_candump_with(&rec, out, force).unwrap_err();
            assert!(
                matches!(e, ExportError::Output(OutputError::IsTheRecording { .. })),
                "candump {}: {e}",
                out.display()
            );
            assert!(e.to_string().contains("is the recording"), "{e}");
            let e = export_mcap_with(&rec, out, force).unwrap_err();
            assert!(
                matches!(e, McapError::Output(OutputError::IsTheRecording { .. })),
                "mcap {}: {e}",
                out.display()
            );
        }
    }
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        before,
        "the recording is intact"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn exports_refuse_an_existing_file_unless_forced_and_leave_no_temporary_file() {
    let dir = temp_dir("exists");
    let rec = dir.join("run.rigrec");
    write(&rec, 20, &[], true);
    let (can, mcap, csv) = (dir.join("can.log"), dir.join("run.mcap"), dir.join("csv"));
    std::fs::write(&can, "old").unwrap();
    std::fs::write(&mcap, "old").unwrap();
    std::fs::create_dir_all(&csv).unwrap();
    std::fs::write(csv.join("rig_state.csv"), "old").unwrap();
    let e = export_candump(&rec, &can).unwrap_err();
    assert!(e.to_string().contains("exists"), "{e}");
    let e = export_mcap(&rec, &mcap).unwrap_err();
    assert!(e.to_string().contains("exists"), "{e}");
    let e = export_csv(&rec, &csv).unwrap_err();
    assert!(e.to_string().contains("rig_state.csv exists"), "{e}");
    assert_eq!(
        files_in(&csv),
        ["rig_state.csv"],
        "no CSV written when one is refused"
    );
    assert_eq!(std::fs::read_to_string(&can).unwrap(), "old");
    assert_eq!(std::fs::read_to_string(&mcap).unwrap(), "old");

    export_candump_with(&rec, &can, true).unwrap();
    export_mcap_with(&rec, &mcap, true).unwrap();
    export_csv_with(&rec, &csv, true).unwrap();
    assert_eq!(std::fs::read_to_string(&can).unwrap().lines().count(), 20);
    assert!(std::fs::read(&mcap).unwrap().starts_with(b"\x89MCAP"));
    let rows = std::fs::read_to_string(csv.join("rig_state.csv")).unwrap();
    assert_eq!(rows.lines().count(), 21);
    assert_eq!(
        files_in(&dir),
        ["can.log", "csv", "run.mcap", "run.rigrec"],
        "no temp file"
    );
    assert!(
        files_in(&csv)
            .iter()
            .all(|f| f.ends_with(".csv") && !f.starts_with('.'))
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_failed_export_leaves_nothing_under_the_final_name() {
    let dir = temp_dir("failed");
    let rec = dir.join("run.rigrec");
    write(&rec, 200, &[], true);
    // A valid record of a stream the header does not have, in the middle (a damaged byte
    // is skipped, so it would not make the export fail): the export fails after writing
    // part of its output.
    let offsets = record_offsets(&rec);
    let mid = offsets[offsets.len() / 2] as usize;
    let frame = rig_recorder::format::encode_frame(&rig_recorder::Record::Message {
        stream: 99,
        rx_ns: 0,
        values: Vec::new(),
    })
    .unwrap();
    let mut bytes = std::fs::read(&rec).unwrap();
    bytes.splice(mid..mid, frame);
    std::fs::write(&rec, &bytes).unwrap();
    assert!(export_mcap(&rec, &dir.join("run.mcap")).is_err());
    assert!(export_csv(&rec, &dir.join("csv")).is_err());
    assert_eq!(files_in(&dir), ["csv", "run.rigrec"], "no partial output");
    assert!(files_in(&dir.join("csv")).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn csv_into_a_file_says_not_a_directory_and_mcap_keeps_the_write_error_s_cause() {
    let dir = temp_dir("wording");
    let rec = dir.join("run.rigrec");
    write(&rec, 20, &[], true);
    let f = dir.join("file");
    std::fs::write(&f, "x").unwrap();
    let e = export_csv(&rec, &f).unwrap_err();
    assert!(e.to_string().ends_with("is not a directory"), "{e}");
    let e = export_mcap(&rec, &dir).unwrap_err();
    assert!(e.to_string().contains("is a directory"), "{e}");
    if Path::new("/dev/full").exists() {
        let e = export_mcap(&rec, Path::new("/dev/full")).unwrap_err();
        assert!(e.to_string().contains("No space left on device"), "{e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reader_says_cannot_open_and_shows_only_the_bytes_a_short_file_has() {
    let dir = temp_dir("open");
    let e = RecordingReader::open(&dir.join("nope.rigrec")).unwrap_err();
    assert!(matches!(e, ReadError::Open { .. }), "{e}");
    assert!(e.to_string().starts_with("cannot open recording "), "{e}");
    let text = dir.join("hello.txt");
    std::fs::write(&text, "hello\n").unwrap();
    let e = RecordingReader::open(&text).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("68 65 6c 6c 6f 0a (\"hello\\n\")"), "{msg}");
    assert!(msg.contains("only 6 bytes"), "{msg}");
    // The message names the file (a temp path with the pid, which may hold "00"): look at
    // the rest.
    let shown = msg.replace(&text.display().to_string(), "FILE");
    assert!(
        !shown.contains("00"),
        "no bytes that are not in the file: {msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Offsets of every record's frame.
fn record_offsets(path: &Path) -> Vec<u64> {
    let mut r = RecordingReader::open(path).unwrap();
    let mut v = Vec::new();
    while r.next_record().unwrap().is_some() {
        v.push(r.record_offset());
    }
    v
}

#[test]
fn a_damaged_length_field_mid_file_is_not_called_a_plain_cut() {
    let dir = temp_dir("length");
    let rec = dir.join("run.rigrec");
    write(&rec, 2000, &[], true);
    let offsets = record_offsets(&rec);
    let mid = offsets[offsets.len() / 2] as usize;
    let mut bytes = std::fs::read(&rec).unwrap();
    let total = bytes.len() as u64;
    bytes[mid..mid + 4].copy_from_slice(&(2u32 << 20).to_le_bytes());
    std::fs::write(&rec, &bytes).unwrap();

    let mut r = RecordingReader::open(&rec).unwrap();
    let mut n = 0;
    while r.next_record().unwrap().is_some() {
        n += 1;
    }
    // The damaged length is skipped: every record but that one is read, and the range is
    // named; nothing is a cut.
    assert_eq!(n, offsets.len() - 1, "every record but the damaged one");
    assert_eq!(r.truncation(), None);
    let d = r.damages();
    assert_eq!(d.len(), 1, "{d:?}");
    assert_eq!(d[0].offset, mid as u64);
    assert_eq!(d[0].offset + d[0].len, offsets[offsets.len() / 2 + 1]);
    assert!(d[0].reason.contains("claims"), "{}", d[0]);
    let _ = total;

    // A damaged length field with nothing valid after it (the last record's): a cut whose
    // length runs far past the end is still called "a damaged length field or a cut".
    write(&rec, 2000, &[], true);
    let offsets = record_offsets(&rec);
    let last = *offsets.last().unwrap() as usize;
    let mut bytes = std::fs::read(&rec).unwrap();
    bytes.truncate(last + 8);
    bytes.extend(std::iter::repeat_n(0xa5u8, 64 * 1024));
    bytes[last..last + 4].copy_from_slice(&(2u32 << 20).to_le_bytes());
    let total = bytes.len() as u64;
    std::fs::write(&rec, &bytes).unwrap();
    let mut r = RecordingReader::open(&rec).unwrap();
    while r.next_record().unwrap().is_some() {}
    let t = r.truncation().unwrap();
    assert_eq!(t.offset, last as u64);
    assert!(t.maybe_damaged_length(), "{t}");
    assert_eq!(t.unread(), total - last as u64);
    let msg = t.to_string();
    assert!(msg.contains("a damaged length field or a cut"), "{msg}");

    // A real cut in the last record stays a cut.
    write(&rec, 2000, &[], true);
    let bytes = std::fs::read(&rec).unwrap();
    std::fs::write(&rec, &bytes[..bytes.len() - 3]).unwrap();
    let (_, s) = Summary::of_file(&rec).unwrap();
    let t = s.truncation.unwrap();
    assert!(!t.maybe_damaged_length(), "{t}");
    assert!(t.to_string().starts_with("truncated at byte"), "{t}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn summary_says_what_is_missing_no_end_record_last_complete_step_and_gaps() {
    let dir = temp_dir("missing");
    let rec = dir.join("run.rigrec");
    // No end record (a killed recorder): not cut, yet not complete.
    write(&rec, 50, &[], false);
    let (h, s) = Summary::of_file(&rec).unwrap();
    assert!(s.truncation.is_none() && !s.ended && !s.lossless());
    let p = s.problems(&h).join("\n");
    assert!(p.contains("no end record"), "{p}");
    assert!(
        p.contains("the last complete step is step 48 at t = 0.048 s"),
        "{p}"
    );

    // Sequence gaps: which stream, how many.
    write(&rec, 50, &[10, 11, 12, 30], true);
    let (h, s) = Summary::of_file(&rec).unwrap();
    assert!(s.ended && !s.lossless());
    let p = s.problems(&h).join("\n");
    assert!(p.contains("rig/plant/state: 4 messages missing"), "{p}");
    assert!(!p.contains("no end record"), "{p}");

    // A complete one has nothing to say.
    write(&rec, 50, &[], true);
    let (h, s) = Summary::of_file(&rec).unwrap();
    assert!(s.lossless());
    assert!(s.problems(&h).is_empty(), "{:?}", s.problems(&h));
    assert_eq!(s.complete_step, Some((49, 49_000_000)));

    // Cut inside the last step: the step before it is the last complete one.
    let offsets = record_offsets(&rec);
    let bytes = std::fs::read(&rec).unwrap();
    let mut r = RecordingReader::open(&rec).unwrap();
    let mut cut = 0;
    while let Some(x) = r.next_record().unwrap() {
        if matches!(x, Record::Step { step: 40, .. }) {
            cut = r.record_offset() as usize + 20;
        }
    }
    assert!(offsets.len() > 40);
    std::fs::write(&rec, &bytes[..cut]).unwrap();
    let (h, s) = Summary::of_file(&rec).unwrap();
    let p = s.problems(&h).join("\n");
    assert!(p.contains("the file is cut: truncated at byte"), "{p}");
    assert!(
        p.contains("the last complete step is step 39 at t = 0.039 s"),
        "{p}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
