//! Recording of a rig run (issue #4): a framed, checksummed file of every contract topic at
//! full rate and the raw CAN traffic, with the run's configuration, scenario and versions in
//! its header; its reader, exports, and the `recorder` process. The format, its guarantees
//! and how to open a run in each tool: `docs/data.md`.
//!
//! * [`format`]: the bytes on disk ([`format::Record`], CRC-32-framed postcard).
//! * [`schema`]: every message as named, typed fields ([`Fields`]), bit-exact.
//! * [`streams`]: the recorded topics and their ids ([`StreamId`]).
//! * [`RecordingWriter`], [`RecordingReader`], [`Summary`] (the proof that nothing was lost).
//! * [`export`]: CSV per topic, candump `-L` of the CAN traffic.
//! * [`mcap`](mod@mcap): MCAP with JSON schemas and JSON messages (Foxglove).
//! * [`process`]: the `recorder` process that `rig up --record DIR` starts.

pub mod candump;
pub mod export;
pub mod format;
pub mod mcap;
pub mod process;
pub mod reader;
pub mod schema;
pub mod streams;
pub mod writer;

pub use format::{
    CanRecord, Counters, EndHow, Header, RECORDING_FILE, Record, RunEnd, StreamCount,
};
pub use reader::{
    Damage, DamageCost, ReadError, RecordingReader, SeqRun, Summary, Truncation, decode,
};
pub use schema::{Fields, Kind, Value};
pub use streams::{Recorded, StreamId, all_streams, stream_info};
pub use writer::{RecordingWriter, WriteError};

/// The versions a recording's header carries.
pub fn versions() -> Vec<(String, String)> {
    let mut v = vec![
        ("rig".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ("format".to_string(), format::FORMAT_VERSION.to_string()),
        ("iceoryx2".to_string(), "0.10.0".to_string()),
    ];
    if let Some(git) = option_env!("RIG_GIT_REVISION") {
        v.push(("git".to_string(), git.to_string()));
    }
    v
}
