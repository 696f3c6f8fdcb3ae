//! MCAP export of a recording ([`export_mcap`]), for Foxglove and the MCAP tools.
//!
//! * One channel per recorded stream, topic `/` + the rig topic (`/rig/plant/state`), and
//!   one channel of the CAN frames, `/can/<bus>` (`/can/vbus0`).
//! * Every channel has a JSON schema (`jsonschema` encoding) built from the recording's own
//!   header: the stream's field names and kinds; messages are JSON objects (`json`
//!   encoding), which Foxglove plots without any plug-in. Dotted field names become nested
//!   objects (`steering.lost` → `{"steering":{"lost":..}}`) and `name[i]` elements arrays
//!   (`gamma[0]`, `gamma[1]` → `"gamma":[..]`), so Foxglove's message paths read
//!   `/rig/sensors/sample.steering.lost` and `/rig/modulator/impedance.gamma[0]`.
//! * Log time is when the recorder took the message or frame (`rx_ns`), on the run's clock:
//!   in lock-step the step's simulated time from 0, in real time CLOCK_MONOTONIC. Publish
//!   time is the message's own stamp (its `t_ns` field; the frame's timestamp for CAN),
//!   which is on its writer's clock (heartbeats are CLOCK_MONOTONIC even in lock-step). The
//!   sequence is the message's `seq` (its low 32 bits).
//! * The file is written to a temporary file beside FILE and renamed into place at the
//!   end; never over the recording itself, over an existing file only when asked
//!   ([`export_mcap_with`]; see [`crate::export::OutputFile`]).
//! * The header goes into a metadata record `rig.recording` (versions, scenario, clock,
//!   bus, domain, step) and the scenario and configuration as attachments
//!   (`scenario.toml`, `config.toml`).
//!
//! JSON has no NaN or infinity: such a value is written as `null` (the `.rigrec` file and
//! the CSV export keep its bits). Chunks are uncompressed (the `mcap` crate is built
//! without its zstd/lz4 C libraries); `mcap compress` compresses a file afterwards.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::export::{OutputError, OutputFile, check_output};
use crate::format::{CanRecord, FieldInfo, Header, Record, StreamInfo};
use crate::reader::{ReadError, RecordingReader, Truncation};
use crate::schema::{Kind, Value};

/// Why an MCAP export failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum McapError {
    /// The recording could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The output is not usable (the recording itself, exists, a directory...).
    #[error("MCAP export: {0}")]
    Output(#[from] OutputError),
    /// The output file could not be created or written.
    #[error("MCAP export {path}: {source}")]
    Io {
        /// The output file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP writer failed (with its cause: "No space left on device").
    #[error("MCAP export {path}: {}", error_chain(source))]
    Mcap {
        /// The output file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: ::mcap::McapError,
    },
    /// A message record names a stream the header does not list.
    #[error(
        "recording {path}: record {record} at byte {offset} names stream {stream}, which its header does not list"
    )]
    UnknownStream {
        /// The recording.
        path: PathBuf,
        /// Record index.
        record: u64,
        /// Its byte offset.
        offset: u64,
        /// The stream id.
        stream: u8,
    },
    /// The recording has more streams than MCAP channel ids allow (65535).
    #[error("recording {path}: {streams} streams, more than an MCAP file's channel ids")]
    TooManyStreams {
        /// The recording.
        path: PathBuf,
        /// How many.
        streams: usize,
    },
}

/// An error and its causes, `: `-separated.
fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let t = c.to_string();
        if !s.contains(&t) {
            s.push_str(": ");
            s.push_str(&t);
        }
        cur = c.source();
    }
    s
}

/// One channel of an MCAP export.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct McapChannel {
    /// Its topic (`/rig/plant/state`, `/can/vbus0`).
    pub topic: String,
    /// Its schema's name (`RigState`, `CanFrame`).
    pub schema: String,
    /// Messages written.
    pub messages: u64,
}

/// What [`export_mcap`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct McapReport {
    /// The file.
    pub path: PathBuf,
    /// Every channel, streams in the header's order, then the CAN channel.
    pub channels: Vec<McapChannel>,
    /// Where the recording was cut (the export holds every complete record before it).
    pub truncation: Option<Truncation>,
    /// Damaged byte ranges skipped (the export holds every valid record around them).
    pub damages: Vec<crate::reader::Damage>,
}

/// The MCAP topic of a recorded stream.
pub fn stream_topic(info: &StreamInfo) -> String {
    format!("/{}", info.topic.trim_start_matches('/'))
}

/// The MCAP topic of the CAN frames.
pub fn can_topic(header: &Header) -> String {
    let bus = if header.bus_name.is_empty() {
        "can0"
    } else {
        header.bus_name.as_str()
    };
    format!("/can/{bus}")
}

/// The schema name of the CAN channel.
pub const CAN_SCHEMA: &str = "CanFrame";

/// The nested shape of a stream's fields: objects for dotted names, arrays for `[i]`.
#[derive(Debug, Clone, PartialEq)]
enum Node {
    /// A field: its index in the record's values and its kind.
    Leaf(usize, Kind),
    /// Named members, in first-seen order.
    Object(Vec<(String, Node)>),
    /// Elements 0..n.
    Array(Vec<Node>),
}

/// One step of a field's path.
enum Step<'a> {
    Key(&'a str),
    Index(usize),
}

/// `a.b[2].c` → Key(a), Key(b), Index(2), Key(c); `None` if it is not of that shape.
fn parse_path(name: &str) -> Option<Vec<Step<'_>>> {
    let mut steps = Vec::new();
    for part in name.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if key.is_empty() {
            return None;
        }
        steps.push(Step::Key(key));
        while !rest.is_empty() {
            let close = rest.find(']')?;
            let idx: usize = rest.get(1..close)?.parse().ok()?;
            steps.push(Step::Index(idx));
            rest = &rest[close + 1..];
            if !rest.is_empty() && !rest.starts_with('[') {
                return None;
            }
        }
    }
    Some(steps)
}

/// Inserts a leaf at `steps` under `node`; false if the path conflicts with what is there
/// (a key where an array is, an index out of order).
fn insert(node: &mut Node, steps: &[Step<'_>], leaf: Node) -> bool {
    let Some((first, rest)) = steps.split_first() else {
        return false;
    };
    let fresh = |rest: &[Step<'_>]| match rest.first() {
        None => None,
        Some(Step::Key(_)) => Some(Node::Object(Vec::new())),
        Some(Step::Index(_)) => Some(Node::Array(Vec::new())),
    };
    let child: &mut Node = match (node, first) {
        (Node::Object(members), Step::Key(k)) => {
            if let Some(i) = members.iter().position(|(n, _)| n == k) {
                if rest.is_empty() {
                    return false;
                }
                &mut members[i].1
            } else {
                match fresh(rest) {
                    None => {
                        members.push(((*k).to_string(), leaf));
                        return true;
                    }
                    Some(n) => {
                        members.push(((*k).to_string(), n));
                        let Some(last) = members.last_mut() else {
                            return false;
                        };
                        &mut last.1
                    }
                }
            }
        }
        (Node::Array(elems), Step::Index(i)) => {
            if *i < elems.len() {
                if rest.is_empty() {
                    return false;
                }
                &mut elems[*i]
            } else if *i == elems.len() {
                match fresh(rest) {
                    None => {
                        elems.push(leaf);
                        return true;
                    }
                    Some(n) => {
                        elems.push(n);
                        let Some(last) = elems.last_mut() else {
                            return false;
                        };
                        last
                    }
                }
            } else {
                return false;
            }
        }
        _ => return false,
    };
    insert(child, rest, leaf)
}

/// The nested shape of `fields`. A name that does not fit the shape of the others stays a
/// flat member under its full name.
fn shape(fields: &[FieldInfo]) -> Node {
    let mut root = Node::Object(Vec::new());
    for (i, f) in fields.iter().enumerate() {
        let leaf = Node::Leaf(i, f.kind);
        let placed = parse_path(&f.name).is_some_and(|steps| {
            let mut trial = root.clone();
            let ok = insert(&mut trial, &steps, leaf.clone());
            if ok {
                root = trial;
            }
            ok
        });
        if !placed && let Node::Object(m) = &mut root {
            m.push((f.name.clone(), leaf));
        }
    }
    root
}

fn json_string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if u32::from(c) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", u32::from(c));
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

fn kind_schema(out: &mut String, kind: Kind) {
    let (ty, extra) = match kind {
        Kind::U64 => ("integer", ",\"minimum\":0"),
        Kind::I64 => ("integer", ""),
        Kind::U32 => ("integer", ",\"minimum\":0,\"maximum\":4294967295"),
        Kind::U8 => ("integer", ",\"minimum\":0,\"maximum\":255"),
        Kind::Bool => ("boolean", ""),
        Kind::F64 => ("number", ""),
    };
    let _ = write!(
        out,
        "{{\"type\":\"{ty}\"{extra},\"description\":\"{}\"}}",
        kind.name()
    );
}

fn node_schema(out: &mut String, node: &Node) {
    match node {
        Node::Leaf(_, k) => kind_schema(out, *k),
        Node::Array(elems) => {
            out.push_str("{\"type\":\"array\",\"prefixItems\":[");
            for (i, e) in elems.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                node_schema(out, e);
            }
            let _ = write!(out, "],\"minItems\":{0},\"maxItems\":{0}}}", elems.len());
        }
        Node::Object(members) => {
            out.push_str("{\"type\":\"object\",\"properties\":{");
            for (i, (name, m)) in members.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                json_string(out, name);
                out.push(':');
                node_schema(out, m);
            }
            out.push_str("}}");
        }
    }
}

/// The JSON schema of a stream (draft 2020-12), from its fields.
pub fn stream_schema(info: &StreamInfo) -> String {
    let mut out = String::with_capacity(256 + 64 * info.fields.len());
    out.push_str("{\"$schema\":\"https://json-schema.org/draft/2020-12/schema\",\"title\":");
    json_string(&mut out, &info.type_name);
    out.push_str(",\"description\":");
    json_string(
        &mut out,
        &format!("{} as recorded by rig-recorder", info.topic),
    );
    out.push(',');
    let mut body = String::new();
    node_schema(&mut body, &shape(&info.fields));
    // body = {"type":"object",...}: splice its members into the outer object.
    out.push_str(body.get(1..).unwrap_or("}"));
    out
}

/// The JSON schema of the CAN channel.
pub fn can_schema() -> String {
    concat!(
        "{\"$schema\":\"https://json-schema.org/draft/2020-12/schema\",\"title\":\"CanFrame\",",
        "\"description\":\"a raw CAN frame as recorded by rig-recorder\",\"type\":\"object\",\"properties\":{",
        "\"t_ns\":{\"type\":\"integer\",\"minimum\":0,\"description\":\"the frame's timestamp, ns\"},",
        "\"id\":{\"type\":\"integer\",\"minimum\":0,\"description\":\"11- or 29-bit identifier (error class for error frames)\"},",
        "\"extended\":{\"type\":\"boolean\"},\"error\":{\"type\":\"boolean\"},",
        "\"dlc\":{\"type\":\"integer\",\"minimum\":0,\"maximum\":8},",
        "\"data\":{\"type\":\"array\",\"items\":{\"type\":\"integer\",\"minimum\":0,\"maximum\":255}}}}"
    )
    .to_string()
}

fn value_json(out: &mut String, v: Value) {
    match v {
        Value::F64(bits) => {
            let f = f64::from_bits(bits);
            if f.is_finite() {
                // Rust's shortest round-trip form, never an exponent: valid JSON.
                let _ = write!(out, "{f}");
            } else {
                out.push_str("null");
            }
        }
        Value::Bool(b) => out.push_str(if b { "true" } else { "false" }),
        other => other.write_csv(out),
    }
}

fn node_json(out: &mut String, node: &Node, values: &[Value]) {
    match node {
        Node::Leaf(i, _) => match values.get(*i) {
            Some(v) => value_json(out, *v),
            None => out.push_str("null"),
        },
        Node::Array(elems) => {
            out.push('[');
            for (i, e) in elems.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                node_json(out, e, values);
            }
            out.push(']');
        }
        Node::Object(members) => {
            out.push('{');
            for (i, (name, m)) in members.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                json_string(out, name);
                out.push(':');
                node_json(out, m, values);
            }
            out.push('}');
        }
    }
}

fn can_json(out: &mut String, f: &CanRecord) {
    let _ = write!(
        out,
        "{{\"t_ns\":{},\"id\":{},\"extended\":{},\"error\":{},\"dlc\":{},\"data\":[",
        f.t_ns,
        f.id,
        f.extended,
        f.error,
        f.data.len()
    );
    for (i, b) in f.data.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "{b}");
    }
    out.push_str("]}");
}

struct Chan {
    id: u16,
    shape: Node,
    t_index: Option<usize>,
    seq_index: Option<usize>,
    messages: u64,
    topic: String,
    schema: String,
}

/// Writes the recording as an MCAP file (see the module's description); streams the
/// recording record by record (memory: one record and the MCAP writer's chunk). Refuses an
/// existing file (see [`export_mcap_with`]).
pub fn export_mcap(recording: &Path, out: &Path) -> Result<McapReport, McapError> {
    export_mcap_with(recording, out, false)
}

/// [`export_mcap`]; `force`: replace an existing file.
pub fn export_mcap_with(
    recording: &Path,
    out: &Path,
    force: bool,
) -> Result<McapReport, McapError> {
    check_output(recording, out, force)?;
    let mut r = RecordingReader::open(recording)?;
    let header = r.header()?;
    let io_err = |source| McapError::Io {
        path: out.into(),
        source,
    };
    let mcap_err = |source| McapError::Mcap {
        path: out.into(),
        source,
    };
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io_err)?;
    }
    if header.streams.len() >= usize::from(u16::MAX) {
        return Err(McapError::TooManyStreams {
            path: recording.into(),
            streams: header.streams.len(),
        });
    }
    let (guard, file) = OutputFile::create(recording, out, force)?;
    let mut w = ::mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library(format!("rig-recorder {}", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::with_capacity(1 << 16, file))
        .map_err(mcap_err)?;

    let mut meta = BTreeMap::new();
    for (k, v) in &header.versions {
        meta.insert(format!("version.{k}"), v.clone());
    }
    meta.insert("scenario".into(), header.scenario_name.clone());
    meta.insert("clock".into(), header.clock.clone());
    meta.insert("domain".into(), header.domain.clone());
    meta.insert("bus".into(), header.bus.clone());
    meta.insert("bus_name".into(), header.bus_name.clone());
    meta.insert("step_ns".into(), header.step_ns.to_string());
    meta.insert("created_unix_ns".into(), header.created_unix_ns.to_string());
    meta.insert("format_version".into(), header.format_version.to_string());
    w.write_metadata(&::mcap::records::Metadata {
        name: "rig.recording".into(),
        metadata: meta,
    })
    .map_err(mcap_err)?;
    for (name, text) in [
        ("scenario.toml", &header.scenario_toml),
        ("config.toml", &header.config_toml),
    ] {
        w.attach(&::mcap::Attachment {
            log_time: 0,
            create_time: header.created_unix_ns,
            name: name.into(),
            media_type: "application/toml".into(),
            data: Cow::Borrowed(text.as_bytes()),
        })
        .map_err(mcap_err)?;
    }

    let mut chans: Vec<Option<Chan>> = Vec::new();
    let mut order: Vec<usize> = Vec::new();
    for info in &header.streams {
        let schema_id = w
            .add_schema(
                &info.type_name,
                "jsonschema",
                stream_schema(info).as_bytes(),
            )
            .map_err(mcap_err)?;
        let topic = stream_topic(info);
        let mut cm = BTreeMap::new();
        cm.insert("rig.topic".to_string(), info.topic.clone());
        cm.insert("rig.stream_id".to_string(), info.id.to_string());
        let id = w
            .add_channel(schema_id, &topic, "json", &cm)
            .map_err(mcap_err)?;
        let i = usize::from(info.id);
        if chans.len() <= i {
            chans.resize_with(i + 1, || None);
        }
        let find = |n: &str| info.fields.iter().position(|f| f.name == n);
        chans[i] = Some(Chan {
            id,
            shape: shape(&info.fields),
            t_index: find("t_ns"),
            seq_index: find("seq"),
            messages: 0,
            topic,
            schema: info.type_name.clone(),
        });
        order.push(i);
    }
    let can_schema_id = w
        .add_schema(CAN_SCHEMA, "jsonschema", can_schema().as_bytes())
        .map_err(mcap_err)?;
    let mut cm = BTreeMap::new();
    cm.insert("rig.bus".to_string(), header.bus.clone());
    let can_topic = can_topic(&header);
    let can_id = w
        .add_channel(can_schema_id, &can_topic, "json", &cm)
        .map_err(mcap_err)?;
    let mut can_messages = 0u64;

    let mut buf = String::with_capacity(2048);
    while let Some(rec) = r.next_record()? {
        match rec {
            Record::Message {
                stream,
                rx_ns,
                values,
            } => {
                let Some(Some(c)) = chans.get_mut(usize::from(stream)) else {
                    return Err(McapError::UnknownStream {
                        path: recording.into(),
                        record: r.records().saturating_sub(1),
                        offset: r.record_offset(),
                        stream,
                    });
                };
                let num = |i: Option<usize>| match i.and_then(|i| values.get(i)) {
                    Some(Value::U64(v)) => Some(*v),
                    _ => None,
                };
                buf.clear();
                node_json(&mut buf, &c.shape, &values);
                w.write_to_known_channel(
                    &::mcap::records::MessageHeader {
                        channel_id: c.id,
                        sequence: num(c.seq_index).map_or(c.messages as u32, |s| s as u32),
                        log_time: rx_ns,
                        publish_time: num(c.t_index).unwrap_or(rx_ns),
                    },
                    buf.as_bytes(),
                )
                .map_err(mcap_err)?;
                c.messages += 1;
            }
            Record::Can { rx_ns, frame } => {
                buf.clear();
                can_json(&mut buf, &frame);
                w.write_to_known_channel(
                    &::mcap::records::MessageHeader {
                        channel_id: can_id,
                        sequence: can_messages as u32,
                        log_time: rx_ns,
                        publish_time: frame.t_ns,
                    },
                    buf.as_bytes(),
                )
                .map_err(mcap_err)?;
                can_messages += 1;
            }
            _ => {}
        }
    }
    w.finish().map_err(mcap_err)?;
    let file = w
        .into_inner()
        .into_inner()
        .map_err(|e| io_err(e.into_error()))?;
    guard.commit(file)?;

    let mut channels: Vec<McapChannel> = order
        .into_iter()
        .filter_map(|i| chans.get_mut(i).and_then(Option::take))
        .map(|c| McapChannel {
            topic: c.topic,
            schema: c.schema,
            messages: c.messages,
        })
        .collect();
    channels.push(McapChannel {
        topic: can_topic,
        schema: CAN_SCHEMA.into(),
        messages: can_messages,
    });
    tracing::info!(
        "MCAP export {}: {} channels from {}",
        out.display(),
        channels.len(),
        recording.display()
    );
    Ok(McapReport {
        path: out.into(),
        channels,
        truncation: r.truncation(),
        damages: r.damages().to_vec(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields(names: &[&str]) -> Vec<FieldInfo> {
        names
            .iter()
            .map(|n| FieldInfo {
                name: (*n).into(),
                kind: Kind::U64,
            })
            .collect()
    }

    fn json(names: &[&str]) -> String {
        let values: Vec<Value> = (0..names.len() as u64).map(Value::U64).collect();
        let mut s = String::new();
        node_json(&mut s, &shape(&fields(names)), &values);
        s
    }

    #[test]
    fn dotted_names_nest_and_indices_make_arrays() {
        assert_eq!(
            json(&["seq", "a.x", "a.y", "g[0]", "g[1]", "b"]),
            r#"{"seq":0,"a":{"x":1,"y":2},"g":[3,4],"b":5}"#
        );
    }

    #[test]
    fn names_that_do_not_fit_stay_flat() {
        // g[1] before g[0], a repeated name, an empty key: kept under their full names.
        assert_eq!(
            json(&["g[1]", "x", "x", ".y", "q\"r"]),
            r#"{"g[1]":0,"x":1,"x":2,".y":3,"q\"r":4}"#
        );
    }

    #[test]
    fn floats_are_shortest_round_trip_and_non_finite_is_null() {
        let mut s = String::new();
        for v in [1.0, -0.0, 1e-7, 0.1, f64::NAN, f64::INFINITY] {
            value_json(&mut s, Value::F64(f64::to_bits(v)));
            s.push(' ');
        }
        assert_eq!(s, "1 -0 0.0000001 0.1 null null ");
    }
}
