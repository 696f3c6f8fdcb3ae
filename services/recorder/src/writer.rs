//! Writing a recording: [`RecordingWriter`].

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::format::{
    CanRecord, Counters, FORMAT_VERSION, Header, MAGIC, MAX_RECORD_LEN, RecordRef, RunEnd,
    frame_crc,
};
use crate::schema::{Fields, Value};
use crate::streams::Recorded;

/// Why a recording could not be written. Names the file and, where one applies, the record.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WriteError {
    /// Creating, writing, flushing or syncing the file failed.
    #[error("recording {path}: {what} failed at byte {offset}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What was done.
        what: &'static str,
        /// Bytes written before (the position in the file).
        offset: u64,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A record could not be encoded.
    #[error("recording {path}: record {record} could not be encoded: {source}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// Index of the record.
        record: u64,
        /// postcard's error.
        #[source]
        source: postcard::Error,
    },
    /// An encoded record is longer than the format allows.
    #[error("recording {path}: record {record} is {bytes} bytes, more than {MAX_RECORD_LEN}")]
    TooLong {
        /// The file.
        path: PathBuf,
        /// Index of the record.
        record: u64,
        /// Its encoded length.
        bytes: usize,
    },
}

/// Writes records to a file through a bounded buffer: memory for unwritten data never
/// exceeds the buffer's size (plus one record being encoded).
pub struct RecordingWriter {
    out: BufWriter<File>,
    path: PathBuf,
    scratch: Vec<u8>,
    values: Vec<Value>,
    offset: u64,
    records: u64,
    fsync: bool,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("records", &self.records)
            .field("offset", &self.offset)
            .finish_non_exhaustive()
    }
}

impl RecordingWriter {
    /// Creates (truncates) `path`, writes the magic and the header record. `buffer_bytes`:
    /// the write buffer; `fsync`: sync the file on every [`Self::flush`].
    pub fn create(
        path: &Path,
        header: &Header,
        buffer_bytes: usize,
        fsync: bool,
    ) -> Result<Self, WriteError> {
        let file = File::create(path).map_err(|source| WriteError::Io {
            path: path.into(),
            what: "creating the file",
            offset: 0,
            source,
        })?;
        let mut w = Self {
            out: BufWriter::with_capacity(buffer_bytes.max(4096), file),
            path: path.into(),
            scratch: Vec::with_capacity(512),
            values: Vec::with_capacity(64),
            offset: 0,
            records: 0,
            fsync,
        };
        let mut preamble = [0u8; 10];
        preamble[..8].copy_from_slice(&MAGIC);
        preamble[8..].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
        w.write_bytes(&preamble, "writing the magic")?;
        w.write(RecordRef::Header(header))?;
        w.flush()?;
        Ok(w)
    }

    fn write_bytes(&mut self, b: &[u8], what: &'static str) -> Result<(), WriteError> {
        self.out.write_all(b).map_err(|source| WriteError::Io {
            path: self.path.clone(),
            what,
            offset: self.offset,
            source,
        })?;
        self.offset += b.len() as u64;
        Ok(())
    }

    /// Appends one record.
    pub fn write(&mut self, record: RecordRef<'_>) -> Result<(), WriteError> {
        let mut buf = std::mem::take(&mut self.scratch);
        buf.clear();
        buf.extend_from_slice(&[0; 8]);
        let encoded = postcard::to_extend(&record, buf);
        let mut buf = match encoded {
            Ok(b) => b,
            Err(e) => {
                return Err(WriteError::Encode {
                    path: self.path.clone(),
                    record: self.records,
                    source: e,
                });
            }
        };
        let body_len = buf.len() - 8;
        let len = match u32::try_from(body_len) {
            Ok(l) if l <= MAX_RECORD_LEN => l,
            _ => {
                return Err(WriteError::TooLong {
                    path: self.path.clone(),
                    record: self.records,
                    bytes: body_len,
                });
            }
        };
        let crc = frame_crc(len, &buf[8..]);
        buf[..4].copy_from_slice(&len.to_le_bytes());
        buf[4..8].copy_from_slice(&crc.to_le_bytes());
        let r = self.write_bytes(&buf, "writing a record");
        self.scratch = buf;
        r?;
        self.records += 1;
        Ok(())
    }

    /// Appends a message of its stream, received at `rx_ns`.
    pub fn message<T: Recorded>(&mut self, msg: &T, rx_ns: u64) -> Result<(), WriteError> {
        let mut values = std::mem::take(&mut self.values);
        values.clear();
        Fields::values(msg, &mut values);
        let r = self.write(RecordRef::Message {
            stream: T::STREAM as u8,
            rx_ns,
            values: &values,
        });
        self.values = values;
        r
    }

    /// Appends a CAN frame, received at `rx_ns`.
    pub fn can(&mut self, frame: &CanRecord, rx_ns: u64) -> Result<(), WriteError> {
        self.write(RecordRef::Can { rx_ns, frame })
    }

    /// Appends a step marker.
    pub fn step(&mut self, step: u64, t_ns: u64, last: bool) -> Result<(), WriteError> {
        self.write(RecordRef::Step { step, t_ns, last })
    }

    /// Appends counters.
    pub fn counters(&mut self, c: &Counters) -> Result<(), WriteError> {
        self.write(RecordRef::Counters(c))
    }

    /// Appends the end record and flushes (and syncs, whatever `fsync` says).
    pub fn finish(mut self, c: &Counters) -> Result<u64, WriteError> {
        self.write(RecordRef::End(c))?;
        self.fsync = true;
        self.flush()?;
        Ok(self.records)
    }

    /// Appends how the run ended to the finished recording at `path` (`rig up`, once every
    /// service stopped), and syncs it.
    pub fn append_run_end(path: &Path, end: &RunEnd) -> Result<(), WriteError> {
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|source| WriteError::Io {
                path: path.into(),
                what: "opening the recording to append the run's end",
                offset: 0,
                source,
            })?;
        let offset = file.metadata().map_or(0, |m| m.len());
        let mut w = Self {
            out: BufWriter::with_capacity(4096, file),
            path: path.into(),
            scratch: Vec::with_capacity(256),
            values: Vec::new(),
            offset,
            records: 0,
            fsync: true,
        };
        w.write(RecordRef::RunEnd(end))?;
        w.flush()
    }

    /// Hands the buffer to the file system (and syncs if asked to at creation).
    pub fn flush(&mut self) -> Result<(), WriteError> {
        let err = |what, offset, source| WriteError::Io {
            path: self.path.clone(),
            what,
            offset,
            source,
        };
        self.out
            .flush()
            .map_err(|e| err("flushing", self.offset, e))?;
        if self.fsync {
            self.out
                .get_ref()
                .sync_data()
                .map_err(|e| err("syncing", self.offset, e))?;
        }
        Ok(())
    }

    /// Records written (the header included).
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Bytes written (buffered or not).
    pub fn bytes(&self) -> u64 {
        self.offset
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}
