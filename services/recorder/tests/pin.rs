//! Pins every byte the recorder's schema decides: each stream's id, topic, type name and
//! fields (and the CRC-32 of their postcard encoding, as the header carries them), the CSV
//! file names, the values of a patterned message of every stream, every topic's QoS, and
//! the CRC-32 of a whole recording with one such message per stream, of its CSV export and
//! of its MCAP export. `tests/data/pin.txt` holds the expected text; it was written by the
//! code before the message registry (`PIN_BLESS=1 cargo test -p rig-recorder --test pin`
//! rewrites it) and must not change when the registry moves code around.
//!
//! It pins the streams and topics that existed then (ids below [`PINNED_STREAMS`], the
//! topics of [`PINNED_TOPICS`]): a topic added to the registry later adds a stream, it must
//! not change these bytes, and it needs no change here.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::fmt::Write as _;
use std::path::Path;

use rig_contract::{
    ALL_TOPICS, Fault, ImpedanceCommand, LoopTiming, MotorCommandRequest, MotorStatus, RigState,
    SafetyCommand, SafetyState, SensorSample, ServiceStatus, StepDone, StepRequest,
};
use rig_recorder::export::{csv_name, export_csv};
use rig_recorder::mcap::export_mcap;
use rig_recorder::{
    CanRecord, Counters, Fields, Header, Kind, RecordingWriter, StreamCount, StreamId, Value,
    all_streams,
};

mod common;
use common::temp_dir;

/// The streams pinned: ids 0..12.
const PINNED_STREAMS: u8 = 12;

/// The topics pinned.
const PINNED_TOPICS: [&str; 14] = [
    "rig/sensors/sample",
    "rig/motor/request",
    "rig/motor/status",
    "rig/motor/safety",
    "rig/plant/state",
    "rig/plant/timing",
    "rig/modulator/impedance",
    "rig/service/status",
    "rig/lockstep/request",
    "rig/lockstep/done",
    "rig/safety/fault",
    "rig/safety/command",
    "rig/supervisor/info",
    "rig/supervisor/board",
];

/// The pinned streams' schemas, as a header carries them.
fn pinned_streams() -> Vec<rig_recorder::format::StreamInfo> {
    all_streams()
        .into_iter()
        .filter(|s| s.id < PINNED_STREAMS)
        .collect()
}

fn pinned_ids() -> impl Iterator<Item = StreamId> {
    StreamId::ALL
        .into_iter()
        .filter(|s| (*s as u8) < PINNED_STREAMS)
}

/// A distinct value per stream, field and kind: signed zeros, a NaN payload, a subnormal,
/// the extremes.
fn pattern(stream: u8, schema: &[(&'static str, Kind)]) -> Vec<Value> {
    const F64: [u64; 7] = [
        0x8000_0000_0000_0000, // -0.0
        0x7ff8_0000_dead_beef, // NaN with a payload
        0x0000_0000_0000_0001, // smallest subnormal
        0x7ff0_0000_0000_0000, // +inf
        0x3ff8_0000_0000_0000, // 1.5
        0xc1d2_6580_b487_0000, // -1.234e9
        0x3fb9_9999_9999_999a, // 0.1
    ];
    schema
        .iter()
        .enumerate()
        .map(|(j, (_, k))| {
            let n = u64::from(stream) * 97 + j as u64 + 1;
            match k {
                Kind::U64 if j % 5 == 4 => Value::U64(u64::MAX - n),
                Kind::U64 => Value::U64(n.wrapping_mul(0x0101_0101_0101_0101)),
                Kind::I64 => Value::I64(-(n as i64) * 1_000_003),
                Kind::U32 => Value::U32(u32::MAX - n as u32),
                Kind::U8 => Value::U8((n * 37 % 256) as u8),
                Kind::Bool => Value::Bool(n % 2 == 1),
                Kind::F64 => Value::F64(F64[(n as usize) % F64.len()] ^ (j as u64 & 1)),
            }
        })
        .collect()
}

fn patterned<T: Fields>(stream: StreamId) -> T {
    T::from_values(&pattern(stream as u8, &T::schema())).unwrap()
}

fn crc(bytes: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(bytes);
    h.finalize()
}

fn header() -> Header {
    Header {
        format_version: rig_recorder::format::FORMAT_VERSION,
        versions: vec![("rig".into(), "pin".into())],
        created_unix_ns: 0,
        domain: "pin".into(),
        clock: "lock-step".into(),
        bus: "virtual:pin/vbus0".into(),
        bus_name: "vbus0".into(),
        step_ns: 1_000_000,
        scenario_name: "pin".into(),
        scenario_toml: "name = \"pin\"\n".into(),
        config_toml: "[rig]\nname = \"pin\"\n".into(),
        streams: pinned_streams(),
    }
}

/// Calls `$m!(Type)` for every recorded type (the pin's own list: it must not come from the
/// code it checks).
macro_rules! every_type {
    ($m:ident) => {
        $m!(SensorSample);
        $m!(MotorCommandRequest);
        $m!(MotorStatus);
        $m!(RigState);
        $m!(LoopTiming);
        $m!(ImpedanceCommand);
        $m!(ServiceStatus);
        $m!(StepRequest);
        $m!(StepDone);
        $m!(Fault);
        $m!(SafetyCommand);
        $m!(SafetyState);
    };
}

fn dump(dir: &Path) -> String {
    let mut out = String::new();
    // (a) The header's stream table.
    let streams = pinned_streams();
    assert_eq!(streams.len(), usize::from(PINNED_STREAMS));
    for s in &streams {
        let fields: Vec<String> = s
            .fields
            .iter()
            .map(|f| format!("{}:{}", f.name, f.kind.name()))
            .collect();
        let _ = writeln!(
            out,
            "stream {} {} {} {}",
            s.id,
            s.topic,
            s.type_name,
            fields.join(",")
        );
    }
    let bytes = postcard::to_allocvec(&streams).unwrap();
    let _ = writeln!(
        out,
        "streams postcard {} bytes crc {:08x}",
        bytes.len(),
        crc(&bytes)
    );
    // (b) CSV names, and the per-stream flags.
    for id in pinned_ids() {
        let _ = writeln!(
            out,
            "csv {} {} {:?} {} {}",
            id as u8,
            csv_name(id as u8, id.topic()),
            id.publisher_field(),
            id.seq_counts_messages(),
            id.short_name()
        );
    }
    let _ = writeln!(out, "csv unknown {}", csv_name(200, "rig/some/new-topic"));
    // (c) A patterned message of every type, through its fields and back.
    macro_rules! values {
        ($t:ident) => {{
            let id = <$t as rig_recorder::Recorded>::STREAM;
            let m: $t = patterned(id);
            let mut v = Vec::new();
            m.values(&mut v);
            assert_eq!(v, pattern(id as u8, &<$t>::schema()), stringify!($t));
            let _ = writeln!(out, "values {} {} {v:?}", id as u8, <$t>::TYPE_NAME);
        }};
    }
    every_type!(values);
    // (e) Every topic's QoS.
    let mut topics: Vec<String> = ALL_TOPICS
        .iter()
        .filter(|t| PINNED_TOPICS.contains(&t.name))
        .map(|t| format!("{t:?}"))
        .collect();
    assert_eq!(topics.len(), PINNED_TOPICS.len());
    topics.sort();
    for t in topics {
        let _ = writeln!(out, "topic {t}");
    }
    // (d) A recording with one patterned message per stream, and its exports.
    let rec = dir.join("run.rigrec");
    let mut w = RecordingWriter::create(&rec, &header(), 1 << 16, false).unwrap();
    w.step(0, 0, false).unwrap();
    macro_rules! write {
        ($t:ident) => {{
            let id = <$t as rig_recorder::Recorded>::STREAM;
            let m: $t = patterned(id);
            w.message(&m, 1_000 + id as u64).unwrap();
        }};
    }
    every_type!(write);
    w.can(
        &CanRecord {
            t_ns: 7,
            id: 0x123,
            extended: false,
            error: false,
            data: vec![1, 2, 3],
        },
        8,
    )
    .unwrap();
    let counters = Counters {
        at_ns: 9,
        streams: pinned_ids()
            .map(|s| StreamCount {
                stream: s as u8,
                received: 1,
                lost: s as u64,
            })
            .collect(),
        can_received: 1,
        can_lost: 0,
        records: w.records(),
    };
    w.counters(&counters).unwrap();
    w.step(1, 1_000_000, true).unwrap();
    w.finish(&counters).unwrap();
    let _ = writeln!(out, "rigrec crc {:08x}", crc(&std::fs::read(&rec).unwrap()));
    let csv = dir.join("csv");
    export_csv(&rec, &csv).unwrap();
    let mut files: Vec<_> = std::fs::read_dir(&csv)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    for f in files {
        let _ = writeln!(
            out,
            "csv file {} crc {:08x}",
            f.file_name().unwrap().to_string_lossy(),
            crc(&std::fs::read(&f).unwrap())
        );
    }
    let mcap = dir.join("run.mcap");
    export_mcap(&rec, &mcap).unwrap();
    let _ = writeln!(out, "mcap crc {:08x}", crc(&std::fs::read(&mcap).unwrap()));
    out
}

#[test]
fn the_recorded_bytes_are_the_pinned_ones() {
    let dir = temp_dir("pin");
    let got = dump(&dir);
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pin.txt");
    if std::env::var_os("PIN_BLESS").is_some() {
        std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
        std::fs::write(&golden, &got).unwrap();
    }
    let want = std::fs::read_to_string(&golden).expect("tests/data/pin.txt (PIN_BLESS=1)");
    for (i, (g, w)) in got.lines().zip(want.lines()).enumerate() {
        assert_eq!(g, w, "line {}", i + 1);
    }
    assert_eq!(got.lines().count(), want.lines().count());
    let _ = std::fs::remove_dir_all(&dir);
}
