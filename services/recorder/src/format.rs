//! The file format: a magic, then framed records.
//!
//! ```text
//! file   = magic(8) "RIGREC\r\n" · version(u16 LE) · record*
//! record = len(u32 LE) · crc(u32 LE) · body(len bytes)
//! crc    = CRC-32 (ISO-HDLC, as zlib/PNG) over len's 4 bytes followed by the body
//! body   = postcard of [`Record`]
//! ```
//!
//! The first record is the [`Header`]. A reader stops at the first record it cannot read
//! whole: a file cut at any byte reads back every complete record before the cut, and the
//! reader says where the incomplete one starts and how many of its bytes are missing.

use serde::{Deserialize, Serialize};

use crate::schema::{Kind, Value};

/// The file's first 8 bytes.
pub const MAGIC: [u8; 8] = *b"RIGREC\r\n";
/// The format version after the magic.
pub const FORMAT_VERSION: u16 = 1;
/// Length of magic and version.
pub const PREAMBLE_LEN: usize = 10;
/// Length of a record's frame header (len, crc).
pub const FRAME_HEADER_LEN: usize = 8;
/// Largest record body a reader accepts (a longer length field is corruption).
pub const MAX_RECORD_LEN: u32 = 16 << 20;
/// File name of the recording in a run directory.
pub const RECORDING_FILE: &str = "run.rigrec";

/// One field of a stream's schema.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FieldInfo {
    /// Name (dotted for nested fields).
    pub name: String,
    /// Type.
    pub kind: Kind,
}

/// One recorded stream: a contract topic.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamInfo {
    /// The id records carry.
    pub id: u8,
    /// The topic (`rig/plant/state`).
    pub topic: String,
    /// The message type (`RigState`).
    pub type_name: String,
    /// Its fields, in record order.
    pub fields: Vec<FieldInfo>,
}

/// The run a recording is of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`FORMAT_VERSION`].
    pub format_version: u16,
    /// Versions: `rig` (the workspace), `rig-recorder`, `iceoryx2`, `git` (if known at build).
    pub versions: Vec<(String, String)>,
    /// Wall-clock time the recording started, ns since the Unix epoch (information only).
    pub created_unix_ns: u64,
    /// The iceoryx2 domain.
    pub domain: String,
    /// `lock-step` or `real-time`.
    pub clock: String,
    /// The bus recorded (`virtual:<domain>/<bus>`, `socketcan:can0`, ...).
    pub bus: String,
    /// The bus's interface name in the candump export (`vbus0`, `can0`).
    pub bus_name: String,
    /// Simulated (lock-step) or nominal (real time) step length, ns: the plant's period.
    pub step_ns: u64,
    /// The scenario's name.
    pub scenario_name: String,
    /// The scenario as TOML (as resolved: `--policy`/`--scheme` applied).
    pub scenario_toml: String,
    /// The configuration in force as TOML (the calibration is its `[sensors]` section).
    pub config_toml: String,
    /// The recorded streams.
    pub streams: Vec<StreamInfo>,
}

/// A raw CAN frame as received by the recorder's bus endpoint.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CanRecord {
    /// The frame's timestamp (the sender's clock on the virtual bus: simulated time in
    /// lock-step runs), ns.
    pub t_ns: u64,
    /// Raw identifier (11 or 29 bits; for error frames the error class).
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// An error frame.
    pub error: bool,
    /// Payload (DLC bytes).
    pub data: Vec<u8>,
}

/// Counters of one stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StreamCount {
    /// Stream id.
    pub stream: u8,
    /// Messages the recorder received (and recorded).
    pub received: u64,
    /// Messages lost before the recorder read them: gaps in the writers' sequence numbers
    /// (`rig_contract::ipc::Reader::lost`).
    pub lost: u64,
}

/// The recorder's counters at a point of the run.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Counters {
    /// The recorder's time of the snapshot (simulated in lock-step), ns.
    pub at_ns: u64,
    /// Per stream.
    pub streams: Vec<StreamCount>,
    /// CAN frames received (and recorded).
    pub can_received: u64,
    /// CAN frames lost before the recorder read them (the bus endpoint's `rx_lost`).
    pub can_lost: u64,
    /// Records written before this one (the header included).
    pub records: u64,
}

/// One record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Record {
    /// The run (first record).
    Header(Header),
    /// A lock-step step begins: the messages up to the next `Step` are those of this step.
    Step {
        /// Step index.
        step: u64,
        /// Simulated time, ns.
        t_ns: u64,
        /// The finish step (services drive their safe state).
        last: bool,
    },
    /// A message of a stream.
    Message {
        /// Stream id ([`StreamInfo::id`]).
        stream: u8,
        /// When the recorder took it (simulated time in lock-step; CLOCK_MONOTONIC), ns.
        rx_ns: u64,
        /// Its fields, in the stream's schema order.
        values: Vec<Value>,
    },
    /// A CAN frame.
    Can {
        /// When the recorder took it, ns (as [`Record::Message`]).
        rx_ns: u64,
        /// The frame.
        frame: CanRecord,
    },
    /// Periodic counters.
    Counters(Counters),
    /// The recording's clean end, with the final counters.
    End(Counters),
    /// How the run ended, appended by `rig up` after every service stopped (after
    /// [`Record::End`]); a recording without it was not ended by its supervisor.
    RunEnd(RunEnd),
}

/// How a run ended, as its supervisor saw it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunEnd {
    /// The kind of end.
    pub how: EndHow,
    /// In words: `duration elapsed`, `service rig-plant died (exit code 1)`.
    pub detail: String,
}

/// The kinds of end of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EndHow {
    /// The planned duration was reached (real time) or the lock-step run completed.
    Planned,
    /// An operator stopped it: SIGINT/SIGTERM to the supervisor (Ctrl-C, `rig down`).
    Stopped,
    /// A service died or hung, and the supervisor stopped the rig.
    ServiceEnded,
    /// The supervisor itself failed while the rig ran.
    SupervisorFailed,
    /// The run went its length but could not do its job: a service published nothing, or
    /// the plant used none of the modulator's commands.
    JobFailed,
}

impl EndHow {
    /// A planned end or an operator's stop: the run did what it was started for.
    pub fn is_normal(self) -> bool {
        matches!(self, EndHow::Planned | EndHow::Stopped)
    }
}

/// The borrowed twin of [`Record`] for writing without copying (same variants, same order,
/// so it encodes identically).
#[derive(Debug, Clone, Copy, Serialize)]
pub enum RecordRef<'a> {
    /// [`Record::Header`].
    Header(&'a Header),
    /// [`Record::Step`].
    Step {
        /// Step index.
        step: u64,
        /// Simulated time, ns.
        t_ns: u64,
        /// The finish step.
        last: bool,
    },
    /// [`Record::Message`].
    Message {
        /// Stream id.
        stream: u8,
        /// Receive time, ns.
        rx_ns: u64,
        /// Fields.
        values: &'a [Value],
    },
    /// [`Record::Can`].
    Can {
        /// Receive time, ns.
        rx_ns: u64,
        /// The frame.
        frame: &'a CanRecord,
    },
    /// [`Record::Counters`].
    Counters(&'a Counters),
    /// [`Record::End`].
    End(&'a Counters),
    /// [`Record::RunEnd`].
    RunEnd(&'a RunEnd),
}

impl Record {
    /// As a [`RecordRef`].
    pub fn as_ref(&self) -> RecordRef<'_> {
        match self {
            Record::Header(h) => RecordRef::Header(h),
            Record::Step { step, t_ns, last } => RecordRef::Step {
                step: *step,
                t_ns: *t_ns,
                last: *last,
            },
            Record::Message {
                stream,
                rx_ns,
                values,
            } => RecordRef::Message {
                stream: *stream,
                rx_ns: *rx_ns,
                values,
            },
            Record::Can { rx_ns, frame } => RecordRef::Can {
                rx_ns: *rx_ns,
                frame,
            },
            Record::Counters(c) => RecordRef::Counters(c),
            Record::End(c) => RecordRef::End(c),
            Record::RunEnd(e) => RecordRef::RunEnd(e),
        }
    }
}

/// `record` as one frame of the file (length, CRC-32, postcard body), as the writer writes
/// it: for tools and tests that put a record into a file by hand.
pub fn encode_frame(record: &Record) -> Result<Vec<u8>, postcard::Error> {
    let body = postcard::to_allocvec(&record.as_ref())?;
    let len = u32::try_from(body.len()).unwrap_or(u32::MAX);
    let mut frame = Vec::with_capacity(body.len() + 8);
    frame.extend_from_slice(&len.to_le_bytes());
    frame.extend_from_slice(&frame_crc(len, &body).to_le_bytes());
    frame.extend_from_slice(&body);
    Ok(frame)
}

/// The CRC of a frame: over the length's bytes, then the body.
pub fn frame_crc(len: u32, body: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(&len.to_le_bytes());
    h.update(body);
    h.finalize()
}
