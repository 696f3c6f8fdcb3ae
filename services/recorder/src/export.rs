//! Exports of a recording: CSV per stream ([`export_csv`]) and the CAN traffic as a
//! candump `-L` log ([`export_candump`]). Both stream the file (constant memory) and use
//! only the recording's own header, so they need no Rust type of the messages.
//!
//! Every output goes through [`OutputFile`]: never the input recording itself (same file by
//! device and inode, whatever the path or link), an existing regular file only when asked
//! to (`force`), and written to a temporary file beside it that is renamed into place at
//! the end (a killed export leaves `.NAME.PID.tmp`, never a partial file under NAME).
//! Devices and pipes (`/dev/null`, `/dev/stdout`) are written directly.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::unix::fs::MetadataExt as _;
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
    /// An output is not usable (the recording itself, exists, not a directory...).
    #[error(transparent)]
    Output(#[from] OutputError),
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
    /// Damaged byte ranges skipped (the export holds every valid record around them).
    pub damages: Vec<crate::reader::Damage>,
}

/// Why an output cannot be written. Names the output.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// The output is the input recording (same device and inode).
    #[error("{path} is the recording {recording} itself: an export never writes over its input")]
    IsTheRecording {
        /// The output.
        path: PathBuf,
        /// The recording.
        recording: PathBuf,
    },
    /// The output file exists.
    #[error("{path} exists: not overwriting it (--force replaces it)")]
    Exists {
        /// The output.
        path: PathBuf,
    },
    /// A folder was asked for and the path is something else.
    #[error("{path} is not a directory")]
    NotADirectory {
        /// The path.
        path: PathBuf,
    },
    /// A file was asked for and the path is a folder.
    #[error("{path} is a directory, not a file")]
    IsADirectory {
        /// The path.
        path: PathBuf,
    },
    /// Creating, writing or renaming failed.
    #[error("{path}: {what}: {source}")]
    Io {
        /// The output (or its temporary file).
        path: PathBuf,
        /// What was done.
        what: &'static str,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

fn same_file(a: &std::fs::Metadata, b: &std::fs::Metadata) -> bool {
    a.dev() == b.dev() && a.ino() == b.ino()
}

/// Checks that `path` may be written as an export of `recording`: not the recording (by
/// device and inode), not a directory, and, unless `force`, not an existing regular file.
/// Returns whether it is a regular file or absent (written through a temporary file) rather
/// than a device or pipe (written directly).
pub fn check_output(recording: &Path, path: &Path, force: bool) -> Result<bool, OutputError> {
    let Ok(meta) = std::fs::metadata(path) else {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty())
            && let Ok(pm) = std::fs::metadata(parent)
            && !pm.is_dir()
        {
            return Err(OutputError::NotADirectory {
                path: parent.into(),
            });
        }
        return Ok(true);
    };
    if let Ok(rm) = std::fs::metadata(recording)
        && same_file(&meta, &rm)
    {
        return Err(OutputError::IsTheRecording {
            path: path.into(),
            recording: recording.into(),
        });
    }
    if meta.is_dir() {
        return Err(OutputError::IsADirectory { path: path.into() });
    }
    if !meta.is_file() {
        return Ok(false);
    }
    if !force {
        return Err(OutputError::Exists { path: path.into() });
    }
    Ok(true)
}

/// Checks that `dir` may take exports: a directory or absent (created), not a file.
pub fn check_output_dir(dir: &Path) -> Result<(), OutputError> {
    match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => Err(OutputError::NotADirectory { path: dir.into() }),
        _ => Ok(()),
    }
}

/// An output being written: to a temporary file beside it, renamed into place by
/// [`Self::commit`]; dropped without it, the temporary file is removed.
#[derive(Debug)]
pub struct OutputFile {
    path: PathBuf,
    tmp: Option<PathBuf>,
}

impl OutputFile {
    /// Checks `path` ([`check_output`]) and opens its temporary file (or, for a device or
    /// pipe, the path itself).
    pub fn create(recording: &Path, path: &Path, force: bool) -> Result<(Self, File), OutputError> {
        let regular = check_output(recording, path, force)?;
        if !regular {
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(path)
                .map_err(|source| OutputError::Io {
                    path: path.into(),
                    what: "opening",
                    source,
                })?;
            return Ok((
                Self {
                    path: path.into(),
                    tmp: None,
                },
                f,
            ));
        }
        let name = path
            .file_name()
            .map_or_else(|| "export".into(), |n| n.to_string_lossy().into_owned());
        let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
        let f = File::create(&tmp).map_err(|source| OutputError::Io {
            path: tmp.clone(),
            what: "creating the temporary file",
            source,
        })?;
        Ok((
            Self {
                path: path.into(),
                tmp: Some(tmp),
            },
            f,
        ))
    }

    /// The output's final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Syncs `file` (written and flushed by the caller) and renames it into place.
    pub fn commit(mut self, file: File) -> Result<(), OutputError> {
        let Some(tmp) = self.tmp.take() else {
            return Ok(());
        };
        let io = |what, source| OutputError::Io {
            path: tmp.clone(),
            what,
            source,
        };
        let synced = file.sync_all();
        drop(file);
        if let Err(e) = synced {
            let _ = std::fs::remove_file(&tmp);
            return Err(io("syncing", e));
        }
        if let Err(e) = std::fs::rename(&tmp, &self.path) {
            let _ = std::fs::remove_file(&tmp);
            return Err(OutputError::Io {
                path: self.path.clone(),
                what: "renaming the finished temporary file into place",
                source: e,
            });
        }
        Ok(())
    }
}

impl Drop for OutputFile {
    fn drop(&mut self) {
        if let Some(tmp) = self.tmp.take() {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

struct Out {
    path: PathBuf,
    guard: OutputFile,
    w: BufWriter<File>,
    rows: u64,
}

impl Out {
    fn create(recording: &Path, path: PathBuf, force: bool) -> Result<Self, ExportError> {
        let (guard, f) = OutputFile::create(recording, &path, force)?;
        Ok(Self {
            path,
            guard,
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
    fn finish(self) -> Result<(PathBuf, u64), ExportError> {
        let Self {
            path,
            guard,
            w,
            rows,
        } = self;
        let f = w.into_inner().map_err(|e| ExportError::Write {
            path: path.clone(),
            source: e.into_error(),
        })?;
        guard.commit(f)?;
        Ok((path, rows))
    }
}

fn create_dir(dir: &Path) -> Result<(), ExportError> {
    check_output_dir(dir)?;
    std::fs::create_dir_all(dir).map_err(|source| ExportError::Write {
        path: dir.into(),
        source,
    })
}

/// The CSV file name of a stream: its short name, or the topic with `/` → `_`.
pub fn csv_name(id: u8, topic: &str) -> String {
    crate::StreamId::from_id(id).map_or_else(
        || topic.trim_start_matches("rig/").replace(['/', '-'], "_"),
        |s| s.short_name().to_string(),
    ) + ".csv"
}

/// Writes `DIR/<stream>.csv` for every stream of the recording: a header line of the
/// stream's field names, then one row per message in file order; floats in Rust's shortest
/// round-trip form (parsing a cell gives the recorded bits), booleans 0/1. `rig_state.csv`
/// has the format of `rig sim --out`. Refuses existing CSV files (see
/// [`export_csv_with`]).
pub fn export_csv(recording: &Path, dir: &Path) -> Result<ExportReport, ExportError> {
    export_csv_with(recording, dir, false)
}

/// [`export_csv`]; `force`: replace existing CSV files. Every file is checked before any is
/// written, and each is renamed into place only when the whole recording was read.
pub fn export_csv_with(
    recording: &Path,
    dir: &Path,
    force: bool,
) -> Result<ExportReport, ExportError> {
    check_output_dir(dir)?;
    let mut r = RecordingReader::open(recording)?;
    let header = r.header()?;
    for info in &header.streams {
        check_output(recording, &dir.join(csv_name(info.id, &info.topic)), force)?;
    }
    create_dir(dir)?;
    let mut outs: Vec<Option<Out>> = Vec::new();
    for info in &header.streams {
        let i = usize::from(info.id);
        if outs.len() <= i {
            outs.resize_with(i + 1, || None);
        }
        let mut o = Out::create(recording, dir.join(csv_name(info.id, &info.topic)), force)?;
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
        damages: r.damages().to_vec(),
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
/// (`vbus0`), with the frames' own timestamps. Refuses an existing file (see
/// [`export_candump_with`]).
pub fn export_candump(recording: &Path, out: &Path) -> Result<ExportReport, ExportError> {
    export_candump_with(recording, out, false)
}

/// [`export_candump`]; `force`: replace an existing file.
pub fn export_candump_with(
    recording: &Path,
    out: &Path,
    force: bool,
) -> Result<ExportReport, ExportError> {
    check_output(recording, out, force)?;
    let mut r = RecordingReader::open(recording)?;
    let header = r.header()?;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        create_dir(parent)?;
    }
    let mut o = Out::create(recording, out.into(), force)?;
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
        damages: r.damages().to_vec(),
        files: vec![o.finish()?],
    })
}
