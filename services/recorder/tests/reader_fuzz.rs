#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The recording reader on arbitrary bytes (issue 3's fuzzing, as property tests: cargo-fuzz
//! needs a nightly toolchain): arbitrary whole files, arbitrary bytes after a valid preamble
//! and header record, frames with a valid length and CRC around arbitrary bodies (so the
//! body decoder sees garbage too), and typed decoding of arbitrary field values. Properties:
//! nothing panics, reading ends (no endless loop, no allocation beyond the largest record),
//! and a file that is not complete records reports damaged ranges or a truncation. Rerun with
//! `PROPTEST_CASES=N cargo test -p rig-recorder --test reader_fuzz`.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use proptest::prelude::*;
use rig_contract::{ImpedanceCommand, MotorStatus, RigState, SensorSample};
use rig_recorder::format::{FORMAT_VERSION, MAGIC, frame_crc};
use rig_recorder::{
    Counters, Header, Record, RecordingReader, RecordingWriter, Summary, Value, all_streams, decode,
};

fn header() -> Header {
    Header {
        format_version: FORMAT_VERSION,
        versions: rig_recorder::versions(),
        created_unix_ns: 1,
        domain: "fuzz".into(),
        clock: "lock-step".into(),
        bus: "virtual:fuzz/vbus0".into(),
        bus_name: "vbus0".into(),
        step_ns: 1_000_000,
        scenario_name: "fuzz".into(),
        scenario_toml: String::new(),
        config_toml: String::new(),
        streams: all_streams(),
    }
}

fn dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("rig-recorder-fuzz-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}

/// The preamble and the header record of a valid recording.
fn valid_head() -> &'static [u8] {
    static HEAD: OnceLock<Vec<u8>> = OnceLock::new();
    HEAD.get_or_init(|| {
        let path = dir().join("head.rigrec");
        let w = RecordingWriter::create(&path, &header(), 4096, false).unwrap();
        let end = w.bytes() as usize;
        w.finish(&Counters::default()).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        bytes[..end].to_vec()
    })
}

#[derive(Debug, PartialEq)]
enum Outcome {
    /// Every byte was complete records (n of them).
    Clean(u64),
    /// Cut inside a record.
    Truncated,
    /// Damaged bytes were skipped (every record around them was read).
    Damaged,
    /// No valid preamble, or a read error.
    Error,
}

/// Reads everything; panics only if the reader does not end within one record per byte.
fn read_all(bytes: &[u8]) -> Outcome {
    let path = Path::new("fuzz.rigrec");
    let Ok(mut r) = RecordingReader::new(bytes, path) else {
        return Outcome::Error;
    };
    for _ in 0..=bytes.len() + 1 {
        match r.next_record() {
            Ok(Some(rec)) => decode_any(&rec),
            Ok(None) => {
                // The damaged ranges lie in the file, in order, without overlap.
                let mut prev = 0;
                for d in r.damages() {
                    assert!(d.len > 0 && d.offset >= prev, "{:?}", r.damages());
                    prev = d.offset + d.len;
                    assert!(prev as usize <= bytes.len());
                }
                return match (r.truncation(), r.damages().is_empty()) {
                    (Some(t), _) => {
                        assert!(t.present < t.needed, "{t:?}");
                        assert_eq!((t.offset + t.present) as usize, bytes.len());
                        Outcome::Truncated
                    }
                    (None, false) => Outcome::Damaged,
                    (None, true) => Outcome::Clean(r.records()),
                };
            }
            Err(e) => {
                assert!(!e.to_string().is_empty());
                return Outcome::Error;
            }
        }
    }
    panic!("the reader did not end");
}

/// A message record's values through every typed decoder: an error or a message.
fn decode_any(rec: &Record) {
    if let Record::Message { values, .. } = rec {
        decode_values(values);
    }
}

fn decode_values(values: &[Value]) {
    let _ = decode::<SensorSample>(values);
    let _ = decode::<RigState>(values);
    let _ = decode::<ImpedanceCommand>(values);
    let _ = decode::<MotorStatus>(values);
}

fn value() -> impl Strategy<Value = Value> {
    prop_oneof![
        any::<u64>().prop_map(Value::U64),
        any::<i64>().prop_map(Value::I64),
        any::<u32>().prop_map(Value::U32),
        any::<u8>().prop_map(Value::U8),
        any::<bool>().prop_map(Value::Bool),
        any::<u64>().prop_map(Value::F64),
    ]
}

/// A frame with a correct length and CRC around `body`.
fn framed(body: &[u8]) -> Vec<u8> {
    let len = body.len() as u32;
    let mut v = len.to_le_bytes().to_vec();
    v.extend_from_slice(&frame_crc(len, body).to_le_bytes());
    v.extend_from_slice(body);
    v
}

/// Cases per property: `PROPTEST_CASES` if set, else the default given.
fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(2048)))]

    #[test]
    fn arbitrary_whole_files_never_panic(
        bytes in proptest::collection::vec(any::<u8>(), 0..2048),
        with_preamble in any::<bool>(),
    ) {
        let mut data = Vec::new();
        if with_preamble {
            data.extend_from_slice(&MAGIC);
            data.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        }
        data.extend_from_slice(&bytes);
        let out = read_all(&data);
        if let Outcome::Clean(n) = out {
            // Only an (almost) empty file is clean: garbage is never complete records.
            prop_assert_eq!(n, 0);
            prop_assert!(data.len() == 10 || data.is_empty(), "{} bytes clean", data.len());
        }
        // A fresh reader's header(): a header or an error, never a panic.
        if let Ok(mut r) = RecordingReader::new(&data[..], Path::new("fuzz.rigrec")) {
            prop_assert!(r.header().is_err());
        }
    }

    #[test]
    fn arbitrary_bytes_after_a_valid_header_are_damage_or_a_truncation(
        tail in proptest::collection::vec(any::<u8>(), 1..2048),
    ) {
        let mut data = valid_head().to_vec();
        data.extend_from_slice(&tail);
        let out = read_all(&data);
        prop_assert!(matches!(out, Outcome::Damaged | Outcome::Truncated), "{:?}", out);
        let mut r = RecordingReader::new(&data[..], Path::new("fuzz.rigrec")).unwrap();
        prop_assert!(r.header().is_ok());
    }

    #[test]
    fn frames_with_a_valid_crc_around_arbitrary_bodies_decode_or_are_skipped(
        bodies in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..256), 1..8),
    ) {
        let mut data = valid_head().to_vec();
        for b in &bodies {
            data.extend_from_slice(&framed(b));
        }
        let out = read_all(&data);
        prop_assert!(out != Outcome::Truncated, "every frame is complete");
        if let Outcome::Clean(n) = out {
            prop_assert_eq!(n, 1 + bodies.len() as u64);
        }
    }

    #[test]
    fn typed_decoding_of_arbitrary_values_never_panics(
        values in proptest::collection::vec(value(), 0..64),
    ) {
        decode_values(&values);
    }

    #[test]
    fn the_summary_of_an_arbitrary_file_is_an_error_or_a_summary(
        tail in proptest::collection::vec(any::<u8>(), 0..512),
        head in any::<bool>(),
        k in any::<u32>(),
    ) {
        let mut data = if head { valid_head().to_vec() } else { Vec::new() };
        data.extend_from_slice(&tail);
        let path = dir().join(format!("summary-{k}.rigrec"));
        std::fs::write(&path, &data).unwrap();
        let _ = Summary::of_file(&path);
        let _ = std::fs::remove_file(&path);
    }
}
