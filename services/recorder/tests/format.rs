//! The recording format: what is written reads back bit-identically (records, typed
//! messages, CSV cells); a file cut at any byte reads back every complete record and reports
//! the cut; a damaged record is named with its offset.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use rig_contract::{ImpedanceCommand, MotorStatus, RigState, SensorSample, Stamp};
use rig_recorder::export::{candump_line, export_candump, export_csv};
use rig_recorder::format::RecordRef;
use rig_recorder::{
    CanRecord, Counters, Fields, Kind, ReadError, Record, RecordingReader, RecordingWriter,
    StreamCount, StreamId, Summary, Value,
};

mod common;
use common::{header, temp_dir};

fn state(i: u64) -> RigState {
    RigState {
        stamp: Stamp {
            seq: i,
            t_ns: i * 1_000_000,
        },
        column_angle_rad: (i as f64).sin() * 0.37,
        column_rate_rad_per_s: if i == 3 { -0.0 } else { 1.0 / (i as f64 + 1.0) },
        duty: if i == 5 { f64::NAN } else { 0.1 * i as f64 },
        automation_torque_nm: f64::MIN_POSITIVE * i as f64,
        grip_level: (i % 5) as u8,
        motor_stale: i.is_multiple_of(2),
        sensor_seq: i,
        impedance_seq: u64::MAX - i,
        ..RigState::default()
    }
}

fn sample(i: u64) -> SensorSample {
    SensorSample {
        stamp: Stamp {
            seq: i,
            t_ns: i * 1_000_000,
        },
        encoder_count: -(i as i64) * 3,
        column_angle_rad: 1e-300 * i as f64,
        grip_force_n: 12.5 + i as f64,
        ..SensorSample::default()
    }
}

fn frame(i: u64) -> CanRecord {
    CanRecord {
        t_ns: i * 1_000_000 + 123_456,
        id: 0x183,
        extended: false,
        error: false,
        data: vec![i as u8, 1, 2, 3, 4, 5, 6, 7],
    }
}

/// Writes a small run; returns the file and each record's end offset.
fn write_run(path: &Path, steps: u64) -> Vec<u64> {
    let mut w = RecordingWriter::create(path, &header(), 4096, false).unwrap();
    let mut ends = vec![w.bytes()];
    for i in 0..steps {
        w.step(i, i * 1_000_000, false).unwrap();
        ends.push(w.bytes());
        w.message(&sample(i), i * 1_000_000).unwrap();
        ends.push(w.bytes());
        w.message(&state(i), i * 1_000_000).unwrap();
        ends.push(w.bytes());
        if i.is_multiple_of(3) {
            let c = ImpedanceCommand {
                stamp: Stamp {
                    seq: i / 3,
                    t_ns: i,
                },
                gamma: [0.5, -1.5 * i as f64],
                iterations: i as u32,
                ..ImpedanceCommand::default()
            };
            w.message(&c, i * 1_000_000).unwrap();
            ends.push(w.bytes());
        }
        w.can(&frame(i), i * 1_000_000).unwrap();
        ends.push(w.bytes());
    }
    let streams = [
        (StreamId::SensorSample, steps),
        (StreamId::RigState, steps),
        (StreamId::Impedance, steps.div_ceil(3)),
    ]
    .map(|(s, n)| StreamCount {
        stream: s as u8,
        received: n,
        lost: 0,
    })
    .to_vec();
    let records = w.records();
    w.finish(&Counters {
        at_ns: steps * 1_000_000,
        streams,
        can_received: steps,
        can_lost: 0,
        records,
    })
    .unwrap();
    let len = std::fs::metadata(path).unwrap().len();
    ends.push(len);
    ends
}

#[test]
fn a_recording_reads_back_bit_identically() {
    let dir = temp_dir("roundtrip");
    let path = dir.join("run.rigrec");
    write_run(&path, 20);
    let mut r = RecordingReader::open(&path).unwrap();
    assert_eq!(r.header().unwrap(), header());
    let mut states = Vec::new();
    let mut samples = Vec::new();
    let mut frames = Vec::new();
    let mut ended = false;
    while let Some(rec) = r.next_record().unwrap() {
        match rec {
            Record::Message { stream, values, .. } if stream == StreamId::RigState as u8 => {
                states.push(r.decode::<RigState>(stream, &values).unwrap());
            }
            Record::Message { stream, values, .. } if stream == StreamId::SensorSample as u8 => {
                samples.push(r.decode::<SensorSample>(stream, &values).unwrap());
            }
            Record::Can { frame, .. } => frames.push(frame),
            Record::End(_) => ended = true,
            _ => {}
        }
    }
    assert!(ended);
    assert_eq!(r.truncation(), None);
    assert_eq!(states.len(), 20);
    for (i, s) in states.iter().enumerate() {
        let want = state(i as u64);
        // Bit-identical, NaN and -0.0 included.
        let (mut a, mut b) = (Vec::new(), Vec::new());
        s.values(&mut a);
        want.values(&mut b);
        assert_eq!(a, b, "state {i}");
        assert_eq!(s.duty.to_bits(), want.duty.to_bits());
    }
    assert_eq!(samples, (0..20).map(sample).collect::<Vec<_>>());
    assert_eq!(frames, (0..20).map(frame).collect::<Vec<_>>());
    let (_, summary) = Summary::of_file(&path).unwrap();
    assert!(summary.lossless(), "{summary:?}");
    assert_eq!(summary.steps, 20);
}

#[test]
fn a_message_decoded_as_the_wrong_type_is_a_schema_error() {
    let dir = temp_dir("schema");
    let path = dir.join("run.rigrec");
    write_run(&path, 1);
    let mut r = RecordingReader::open(&path).unwrap();
    r.header().unwrap();
    let _step = r.next_record().unwrap();
    let Some(Record::Message { stream, values, .. }) = r.next_record().unwrap() else {
        panic!("expected the sample")
    };
    let e = r.decode::<MotorStatus>(stream, &values).unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, ReadError::Schema { .. }), "{text}");
    assert!(
        text.contains("run.rigrec") && text.contains("rig/sensors/sample"),
        "{text}"
    );
}

/// Parses a CSV cell back into a value of `kind`.
fn parse(kind: Kind, cell: &str) -> Value {
    match kind {
        Kind::U64 => Value::U64(cell.parse().unwrap()),
        Kind::I64 => Value::I64(cell.parse().unwrap()),
        Kind::U32 => Value::U32(cell.parse().unwrap()),
        Kind::U8 => Value::U8(cell.parse().unwrap()),
        Kind::Bool => Value::Bool(cell == "1"),
        Kind::F64 => Value::F64(cell.parse::<f64>().unwrap().to_bits()),
    }
}

#[test]
fn csv_export_re_reads_to_the_recorded_values() {
    let dir = temp_dir("csv");
    let path = dir.join("run.rigrec");
    write_run(&path, 30);
    let report = export_csv(&path, &dir.join("csv")).unwrap();
    assert_eq!(report.truncation, None);
    let text = std::fs::read_to_string(dir.join("csv/rig_state.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let schema = RigState::schema();
    assert_eq!(head, schema.iter().map(|(n, _)| *n).collect::<Vec<_>>());
    let mut n = 0;
    for (i, line) in lines.enumerate() {
        let got: Vec<Value> = line
            .split(',')
            .zip(&schema)
            .map(|(c, (_, k))| parse(*k, c))
            .collect();
        let mut want = Vec::new();
        state(i as u64).values(&mut want);
        // NaN's payload: Rust prints every NaN as "NaN"; the recorded one is the canonical.
        assert_eq!(got, want, "row {i}");
        n += 1;
    }
    assert_eq!(n, 30);
    let rows: u64 = report
        .files
        .iter()
        .filter(|(p, _)| p.ends_with("impedance.csv"))
        .map(|(_, r)| *r)
        .sum();
    assert_eq!(rows, 10);
}

#[test]
fn candump_export_has_one_line_per_frame_in_candump_l_format() {
    let dir = temp_dir("candump");
    let path = dir.join("run.rigrec");
    write_run(&path, 3);
    export_candump(&path, &dir.join("can.log")).unwrap();
    let text = std::fs::read_to_string(dir.join("can.log")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[1], "(0.001123) vbus0 183#0101020304050607");
    let ext = CanRecord {
        t_ns: 2_000_000_000,
        id: 0x1234_5678,
        extended: true,
        error: false,
        data: vec![],
    };
    assert_eq!(candump_line(&ext, "can0"), "(2.000000) can0 12345678#");
}

#[test]
fn a_damaged_record_is_skipped_and_named_with_its_offset() {
    let dir = temp_dir("corrupt");
    let path = dir.join("run.rigrec");
    let ends = write_run(&path, 5);
    let clean = std::fs::read(&path).unwrap();
    let mut bytes = clean.clone();
    // A byte inside the fourth record after the header.
    let at = ends[3] as usize + 10;
    bytes[at] ^= 0x40;
    let read = |b: &[u8]| {
        let mut r = RecordingReader::new(b, &path).unwrap();
        r.header().unwrap();
        let mut recs = Vec::new();
        while let Some(rec) = r.next_record().unwrap() {
            recs.push(rec);
        }
        (recs, r.damages().to_vec(), r.truncation())
    };
    let (all, none, _) = read(&clean);
    assert!(none.is_empty());
    let (recs, damages, cut) = read(&bytes);
    assert_eq!(cut, None);
    assert_eq!(damages.len(), 1, "{damages:?}");
    let d = &damages[0];
    assert_eq!(d.offset, ends[3]);
    assert_eq!(
        d.offset + d.len,
        ends[4],
        "the next record is found at once"
    );
    assert!(d.to_string().contains("CRC-32"), "{d}");
    // Every record but the damaged one, bit for bit.
    let mut want = all.clone();
    want.remove(3);
    assert_eq!(recs, want);
}

#[test]
fn a_file_that_is_not_a_recording_is_refused() {
    let e = RecordingReader::new(&b"timestamp,angle\n0,1\n"[..], Path::new("x.csv")).unwrap_err();
    assert!(matches!(e, ReadError::BadMagic { .. }), "{e}");
}

#[test]
fn the_borrowed_record_encodes_as_the_owned_one() {
    let c = Counters {
        at_ns: 5,
        streams: vec![StreamCount {
            stream: 3,
            received: 9,
            lost: 1,
        }],
        can_received: 7,
        can_lost: 0,
        records: 11,
    };
    let recs = [
        Record::Header(header()),
        Record::Step {
            step: 4,
            t_ns: 9,
            last: true,
        },
        Record::Message {
            stream: 2,
            rx_ns: 3,
            values: vec![Value::F64(1.5f64.to_bits()), Value::Bool(true)],
        },
        Record::Can {
            rx_ns: 1,
            frame: frame(2),
        },
        Record::Counters(c.clone()),
        Record::End(c),
    ];
    for r in &recs {
        let owned = postcard::to_allocvec(r).unwrap();
        let borrowed = postcard::to_allocvec(&r.as_ref()).unwrap();
        assert_eq!(owned, borrowed, "{r:?}");
        let _: RecordRef<'_> = r.as_ref();
    }
}

/// Cut at every byte: every record that ends at or before the cut reads back, nothing after
/// it, and the cut is reported exactly when it is inside a record (or inside the preamble:
/// an empty file is a cut preamble too). Every cut position of the file is checked.
#[test]
fn a_file_cut_at_any_byte_reads_every_complete_record() {
    let dir = temp_dir("cut");
    let path = dir.join("run.rigrec");
    let ends = write_run(&path, 12);
    let bytes = std::fs::read(&path).unwrap();
    let mut failures = Vec::new();
    for cut in 0..=bytes.len() {
        let data = &bytes[..cut];
        // ends[0] is the end of the preamble + header, ends[k] of record k.
        let complete = ends.iter().filter(|&&e| e as usize <= cut).count();
        let at_boundary = cut == 10 || ends.iter().any(|&e| e as usize == cut);
        let mut r = RecordingReader::new(data, &path).unwrap();
        let mut n = 0usize;
        while let Some(_rec) = r.next_record().unwrap() {
            n += 1;
        }
        let ok = n == complete
            && match r.truncation() {
                None => at_boundary,
                Some(t) => {
                    let start = if complete == 0 {
                        if cut < 10 { 0 } else { 10 }
                    } else {
                        ends[complete - 1] as usize
                    };
                    !at_boundary
                        && (t.offset + t.present) as usize == cut
                        && t.offset as usize == start
                        && t.present < t.needed
                }
            };
        if !ok {
            failures.push((cut, n, complete, at_boundary, r.truncation()));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cuts wrong, first: {:?}",
        failures.len(),
        bytes.len() + 1,
        &failures[..failures.len().min(5)]
    );
}

/// A recording made before the safety-state stream existed (its header lists streams 0-10
/// only, as every recording of format 1 before it did) reads, checks and exports as before:
/// no `safety_state.csv`, complete. A recording with the stream exports it as
/// `safety_state.csv`, its columns the schema's.
#[test]
fn a_recording_without_the_safety_state_stream_still_reads_and_one_with_it_exports_its_csv() {
    use rig_contract::SafetyState;
    let dir = temp_dir("older");
    let old = dir.join("old.rigrec");
    let mut h = header();
    h.streams.retain(|s| s.id < StreamId::SafetyState as u8);
    assert_eq!(h.streams.len(), 11);
    let mut w = RecordingWriter::create(&old, &h, 4096, false).unwrap();
    w.step(0, 0, false).unwrap();
    w.message(&state(0), 0).unwrap();
    let records = w.records();
    w.finish(&Counters {
        at_ns: 0,
        streams: vec![StreamCount {
            stream: StreamId::RigState as u8,
            received: 1,
            lost: 0,
        }],
        can_received: 0,
        can_lost: 0,
        records,
    })
    .unwrap();
    let (h_back, summary) = Summary::of_file(&old).unwrap();
    assert!(summary.lossless(), "{:?}", summary.problems(&h_back));
    export_csv(&old, &dir.join("old-csv")).unwrap();
    assert!(dir.join("old-csv/rig_state.csv").is_file());
    assert!(!dir.join("old-csv/safety_state.csv").exists());

    let new = dir.join("new.rigrec");
    let mut w = RecordingWriter::create(&new, &header(), 4096, false).unwrap();
    w.step(0, 0, false).unwrap();
    let s = SafetyState {
        stamp: Stamp { seq: 0, t_ns: 7 },
        latched: true,
        node_estop_latched: true,
        node_fault_bits: 0x08,
        cause_code: 15,
        cause_source: 2,
        latch_count: 1,
        ..SafetyState::default()
    };
    w.message(&s, 7).unwrap();
    let records = w.records();
    w.finish(&Counters {
        at_ns: 7,
        streams: vec![StreamCount {
            stream: StreamId::SafetyState as u8,
            received: 1,
            lost: 0,
        }],
        can_received: 0,
        can_lost: 0,
        records,
    })
    .unwrap();
    export_csv(&new, &dir.join("new-csv")).unwrap();
    let text = std::fs::read_to_string(dir.join("new-csv/safety_state.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        head,
        SafetyState::schema()
            .iter()
            .map(|(n, _)| *n)
            .collect::<Vec<_>>()
    );
    assert!(head.contains(&"node_fault_bits") && head.contains(&"latched"));
    assert_eq!(lines.next().unwrap(), "0,7,1,1,0,15,2,0,8,0,1,0,0,0,0,0,0");
    let _ = std::fs::remove_dir_all(&dir);
}
