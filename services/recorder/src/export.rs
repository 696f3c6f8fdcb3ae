//! Exports of a recording: CSV per stream ([`export_csv`]) and the CAN traffic as a
//! candump `-L` log ([`export_candump`]). Both stream the file (constant memory) and use
//! only the recording's own header, so they need no Rust type of the messages.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::format::{CanRecord, Record};
use crate::reader::{ReadError, RecordingReader, Truncation};

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// The recording could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// An output file could not be written.
    #[error("export {path}: {source}")]
    Write {
        /// The output file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A message record names a stream the header does not list.
    #[error(
        "recording {path}: record {record} names stream {stream}, which its header does not list"
    )]
    UnknownStream {
        /// The recording.
        path: PathBuf,
        /// Record index.
        record: u64,
        /// The stream id.
        stream: u8,
    },
}

/// What an export wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ExportReport {
    /// Files written, with the rows (CSV, without the header) or lines (candump) in each.
    pub files: Vec<(PathBuf, u64)>,
    /// Where the recording was cut (the export holds every complete record before it).
    pub truncation: Option<Truncation>,
}

struct Out {
    path: PathBuf,
    w: BufWriter<File>,
    rows: u64,
}

impl Out {
    fn create(path: PathBuf) -> Result<Self, ExportError> {
        let f = File::create(&path).map_err(|source| ExportError::Write {
            path: path.clone(),
            source,
        })?;
        Ok(Self {
            path,
            w: BufWriter::with_capacity(1 << 16, f),
            rows: 0,
        })
    }
    fn line(&mut self, s: &str) -> Result<(), ExportError> {
        self.w
            .write_all(s.as_bytes())
            .and_then(|()| self.w.write_all(b"\n"))
            .map_err(|source| ExportError::Write {
                path: self.path.clone(),
                source,
            })
    }
    fn finish(mut self) -> Result<(PathBuf, u64), ExportError> {
        self.w.flush().map_err(|source| ExportError::Write {
            path: self.path.clone(),
            source,
        })?;
        Ok((self.path, self.rows))
    }
}

fn create_dir(dir: &Path) -> Result<(), ExportError> {
    std::fs::create_dir_all(dir).map_err(|source| ExportError::Write {
        path: dir.into(),
        source,
    })
}

/// The CSV file name of a stream: its short name, or the topic with `/` → `_`.
fn csv_name(id: u8, topic: &str) -> String {
    crate::StreamId::from_id(id).map_or_else(
        || topic.trim_start_matches("rig/").replace(['/', '-'], "_"),
        |s| s.short_name().to_string(),
    ) + ".csv"
}

/// Writes `DIR/<stream>.csv` for every stream of the recording: a header line of the
/// stream's field names, then one row per message in file order; floats in Rust's shortest
/// round-trip form (parsing a cell gives the recorded bits), booleans 0/1. `rig_state.csv`
/// has the format of `rig sim --out`.
pub fn export_csv(recording: &Path, dir: &Path) -> Result<ExportReport, ExportError> {
    let mut r = RecordingReader::open(recording)?;
    let header = r.header()?;
    create_dir(dir)?;
    let mut outs: Vec<Option<Out>> = Vec::new();
    for info in &header.streams {
        let i = usize::from(info.id);
        if outs.len() <= i {
            outs.resize_with(i + 1, || None);
        }
        let mut o = Out::create(dir.join(csv_name(info.id, &info.topic)))?;
        let names: Vec<&str> = info.fields.iter().map(|f| f.name.as_str()).collect();
        o.line(&names.join(","))?;
        outs[i] = Some(o);
    }
    let mut row = String::with_capacity(512);
    while let Some(rec) = r.next_record()? {
        if let Record::Message { stream, values, .. } = rec {
            let Some(Some(o)) = outs.get_mut(usize::from(stream)) else {
                return Err(ExportError::UnknownStream {
                    path: recording.into(),
                    record: r.records().saturating_sub(1),
                    stream,
                });
            };
            row.clear();
            for (i, v) in values.iter().enumerate() {
                if i > 0 {
                    row.push(',');
                }
                v.write_csv(&mut row);
            }
            o.line(&row)?;
            o.rows += 1;
        }
    }
    let mut report = ExportReport {
        truncation: r.truncation(),
        ..ExportReport::default()
    };
    for o in outs.into_iter().flatten() {
        report.files.push(o.finish()?);
    }
    Ok(report)
}

/// CAN_ERR_FLAG of SocketCAN: an error frame's id in candump logs.
const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// One candump `-L` line: `(seconds.micros) iface ID#DATA`.
pub fn candump_line(frame: &CanRecord, iface: &str) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "({}.{:06}) {iface} ",
        frame.t_ns / 1_000_000_000,
        (frame.t_ns % 1_000_000_000) / 1_000
    );
    let _ = if frame.error {
        write!(s, "{:08X}#", frame.id | CAN_ERR_FLAG)
    } else if frame.extended {
        write!(s, "{:08X}#", frame.id)
    } else {
        write!(s, "{:03X}#", frame.id)
    };
    for b in &frame.data {
        let _ = write!(s, "{b:02X}");
    }
    s
}

/// Writes the recording's CAN frames to `out` as a candump `-L` log (the format of
/// `candump -L`, read by `canplayer -I` and cantools), on the interface named in the header
/// (`vbus0`), with the frames' own timestamps.
pub fn export_candump(recording: &Path, out: &Path) -> Result<ExportReport, ExportError> {
    let mut r = RecordingReader::open(recording)?;
    let header = r.header()?;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        create_dir(parent)?;
    }
    let mut o = Out::create(out.into())?;
    let iface = if header.bus_name.is_empty() {
        "can0".to_string()
    } else {
        header.bus_name.clone()
    };
    while let Some(rec) = r.next_record()? {
        if let Record::Can { frame, .. } = rec {
            o.line(&candump_line(&frame, &iface))?;
            o.rows += 1;
        }
    }
    Ok(ExportReport {
        truncation: r.truncation(),
        files: vec![o.finish()?],
    })
}
