//! Reading a recording: [`RecordingReader`] (record by record, constant memory), typed
//! decoding ([`decode`]) and the check that no sample was lost ([`Summary`]).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use crate::format::{
    Counters, FORMAT_VERSION, FRAME_HEADER_LEN, Header, MAGIC, MAX_RECORD_LEN, PREAMBLE_LEN,
    Record, frame_crc,
};
use crate::schema::{Fields, Value};
use crate::streams::{Recorded, StreamId};

/// Why a recording could not be read. Every variant names the file, and the byte offset
/// where one applies.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    /// Opening or reading the file failed.
    #[error("recording {path}: reading at byte {offset} failed: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Where.
        offset: u64,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The file does not start with the recording's magic.
    #[error(
        "recording {path}: not a rig recording (starts with {found:02x?}, expected {MAGIC:02x?})"
    )]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// Its first 8 bytes.
        found: [u8; 8],
    },
    /// The file's format version is not this reader's.
    #[error("recording {path}: format version {version}, this reader reads {FORMAT_VERSION}")]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        version: u16,
    },
    /// A complete record is damaged: bad length, checksum or encoding.
    #[error("recording {path}: record {record} at byte {offset} is corrupt: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Record index (0 = header).
        record: u64,
        /// Byte offset of its frame.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
    /// The first record is not a header (or the file ends before it is complete).
    #[error("recording {path}: no complete header record{}", truncation.map_or(String::new(), |t| format!(" ({t})")))]
    NoHeader {
        /// The file.
        path: PathBuf,
        /// Where the file was cut, if it was.
        truncation: Option<Truncation>,
    },
    /// A message does not match the schema of its type in this build.
    #[error("recording {path}: record {record} at byte {offset}: stream {stream}: {reason}")]
    Schema {
        /// The file.
        path: PathBuf,
        /// Record index.
        record: u64,
        /// Byte offset.
        offset: u64,
        /// The stream's topic (or id).
        stream: String,
        /// What does not match.
        reason: String,
    },
}

/// Where a file was cut: the incomplete record (or preamble) and how much of it is there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Truncation {
    /// Byte offset where the incomplete part starts (every byte before it was read).
    pub offset: u64,
    /// Bytes of it in the file.
    pub present: u64,
    /// Bytes it needs (for a frame whose length field is cut: the frame header's 8).
    pub needed: u64,
}

impl std::fmt::Display for Truncation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "truncated at byte {}: the record starting at byte {} has {} of its {} bytes",
            self.offset + self.present,
            self.offset,
            self.present,
            self.needed
        )
    }
}

/// Reads records one at a time.
pub struct RecordingReader<R: Read = BufReader<File>> {
    src: R,
    path: PathBuf,
    offset: u64,
    record: u64,
    record_offset: u64,
    truncation: Option<Truncation>,
    done: bool,
    buf: Vec<u8>,
}

impl<R: Read> std::fmt::Debug for RecordingReader<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingReader")
            .field("path", &self.path)
            .field("offset", &self.offset)
            .field("record", &self.record)
            .finish_non_exhaustive()
    }
}

impl RecordingReader<BufReader<File>> {
    /// Opens a file and checks its magic and version.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let f = File::open(path).map_err(|source| ReadError::Io {
            path: path.into(),
            offset: 0,
            source,
        })?;
        Self::new(BufReader::with_capacity(1 << 16, f), path)
    }
}

impl<R: Read> RecordingReader<R> {
    /// Reads from `src` (named `path` in errors) and checks the magic and version.
    pub fn new(src: R, path: &Path) -> Result<Self, ReadError> {
        let mut r = Self {
            src,
            path: path.into(),
            offset: 0,
            record: 0,
            record_offset: 0,
            truncation: None,
            done: false,
            buf: Vec::new(),
        };
        let mut pre = [0u8; PREAMBLE_LEN];
        let n = r.fill(&mut pre)?;
        if n >= 8 && pre[..8] != MAGIC {
            let mut found = [0u8; 8];
            found.copy_from_slice(&pre[..8]);
            return Err(ReadError::BadMagic {
                path: r.path,
                found,
            });
        }
        if n < PREAMBLE_LEN {
            // Cut inside the preamble: what is there must be the start of the magic (a cut
            // inside the version field has the whole magic and part of the version).
            let m = n.min(MAGIC.len());
            if pre[..m] != MAGIC[..m] {
                let mut found = [0u8; 8];
                found[..n.min(8)].copy_from_slice(&pre[..n.min(8)]);
                return Err(ReadError::BadMagic {
                    path: r.path,
                    found,
                });
            }
            r.truncation = Some(Truncation {
                offset: 0,
                present: n as u64,
                needed: PREAMBLE_LEN as u64,
            });
            r.done = true;
            return Ok(r);
        }
        let version = u16::from_le_bytes([pre[8], pre[9]]);
        if version != FORMAT_VERSION {
            return Err(ReadError::Version {
                path: r.path,
                version,
            });
        }
        Ok(r)
    }

    /// Reads until `buf` is full or the end; returns the bytes read.
    fn fill(&mut self, buf: &mut [u8]) -> Result<usize, ReadError> {
        let mut n = 0;
        while n < buf.len() {
            match self.src.read(&mut buf[n..]) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(ReadError::Io {
                        path: self.path.clone(),
                        offset: self.offset + n as u64,
                        source,
                    });
                }
            }
        }
        self.offset += n as u64;
        Ok(n)
    }

    fn corrupt(&self, reason: String) -> ReadError {
        ReadError::Corrupt {
            path: self.path.clone(),
            record: self.record,
            offset: self.record_offset,
            reason,
        }
    }

    /// The next complete record; `Ok(None)` at the end of the file or at an incomplete
    /// last record ([`Self::truncation`] says which).
    pub fn next_record(&mut self) -> Result<Option<Record>, ReadError> {
        if self.done {
            return Ok(None);
        }
        self.record_offset = self.offset;
        let mut head = [0u8; FRAME_HEADER_LEN];
        let n = self.fill(&mut head)?;
        if n == 0 {
            self.done = true;
            return Ok(None);
        }
        if n < FRAME_HEADER_LEN {
            self.truncated(n as u64, FRAME_HEADER_LEN as u64);
            return Ok(None);
        }
        let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
        let crc = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
        if len > MAX_RECORD_LEN {
            self.done = true;
            return Err(self.corrupt(format!(
                "length field {len} is larger than the largest record ({MAX_RECORD_LEN})"
            )));
        }
        let mut buf = std::mem::take(&mut self.buf);
        buf.resize(len as usize, 0);
        let got = self.fill(&mut buf)?;
        if got < buf.len() {
            self.buf = buf;
            self.truncated((FRAME_HEADER_LEN + got) as u64, u64::from(len) + 8);
            return Ok(None);
        }
        let computed = frame_crc(len, &buf);
        if computed != crc {
            self.buf = buf;
            self.done = true;
            return Err(self.corrupt(format!(
                "CRC-32 is {computed:08x}, the frame says {crc:08x}"
            )));
        }
        let rec = postcard::from_bytes::<Record>(&buf);
        self.buf = buf;
        match rec {
            Ok(r) => {
                self.record += 1;
                Ok(Some(r))
            }
            Err(e) => {
                self.done = true;
                Err(self.corrupt(format!("undecodable body: {e}")))
            }
        }
    }

    fn truncated(&mut self, present: u64, needed: u64) {
        self.done = true;
        self.truncation = Some(Truncation {
            offset: self.record_offset,
            present,
            needed,
        });
        tracing::warn!(
            "recording {}: {}",
            self.path.display(),
            Truncation {
                offset: self.record_offset,
                present,
                needed
            }
        );
    }

    /// Where the file was cut, once the reader got there (`None`: not cut, or not there yet).
    pub fn truncation(&self) -> Option<Truncation> {
        self.truncation
    }

    /// Complete records read so far.
    pub fn records(&self) -> u64 {
        self.record
    }

    /// Byte offset of the last record returned (or being read).
    pub fn record_offset(&self) -> u64 {
        self.record_offset
    }

    /// The file's name.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads the header record (must be the first).
    pub fn header(&mut self) -> Result<Header, ReadError> {
        match self.next_record()? {
            Some(Record::Header(h)) => Ok(h),
            _ => Err(ReadError::NoHeader {
                path: self.path.clone(),
                truncation: self.truncation,
            }),
        }
    }

    /// A [`ReadError::Schema`] at the last record.
    pub fn schema_error(&self, stream: u8, reason: String) -> ReadError {
        ReadError::Schema {
            path: self.path.clone(),
            record: self.record.saturating_sub(1),
            offset: self.record_offset,
            stream: StreamId::from_id(stream).map_or(format!("#{stream}"), |s| s.topic().into()),
            reason,
        }
    }

    /// Decodes the values of a message record as `T` (checks the stream).
    pub fn decode<T: Recorded>(&self, stream: u8, values: &[Value]) -> Result<T, ReadError> {
        if stream != T::STREAM as u8 {
            return Err(self.schema_error(
                stream,
                format!("expected stream {} ({})", T::STREAM as u8, T::TYPE_NAME),
            ));
        }
        decode::<T>(values).map_err(|reason| self.schema_error(stream, reason))
    }
}

impl<R: Read> Iterator for RecordingReader<R> {
    type Item = Result<Record, ReadError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_record().transpose()
    }
}

/// A message's values as `T`; the error says which field does not fit.
pub fn decode<T: Fields>(values: &[Value]) -> Result<T, String> {
    let schema = T::schema();
    if values.len() != schema.len() {
        return Err(format!(
            "{} has {} fields, the record {}",
            T::TYPE_NAME,
            schema.len(),
            values.len()
        ));
    }
    T::from_values(values).map_err(|i| {
        let (name, kind) = schema.get(i).copied().unwrap_or(("?", crate::Kind::U64));
        format!(
            "{}.{name}: expected {}, the record has {:?}",
            T::TYPE_NAME,
            kind.name(),
            values.get(i)
        )
    })
}

/// The sequence numbers of one writer of a stream, as found in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SeqRun {
    /// Messages.
    pub messages: u64,
    /// First sequence number.
    pub first: u64,
    /// Last sequence number.
    pub last: u64,
    /// Messages missing between the first and the last (sum of the gaps).
    pub missing: u64,
    /// Times the numbers went backwards (a restarted writer).
    pub restarts: u64,
}

/// What a pass over a recording found: per stream and writer, the sequence numbers; the
/// CAN frames; the recorder's own counters; the end and the truncation.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// Complete records (the header included).
    pub records: u64,
    /// Step markers (lock-step runs).
    pub steps: u64,
    /// Per (stream, writer): the writer is the value of the stream's publisher field
    /// ([`StreamId::publisher_field`]), 0 for single-writer streams.
    pub seqs: BTreeMap<(u8, u64), SeqRun>,
    /// CAN frames.
    pub can_frames: u64,
    /// The recorder's last counters ([`Record::End`] if present, else the last
    /// [`Record::Counters`]).
    pub counters: Option<Counters>,
    /// The recording ended cleanly (has its end record).
    pub ended: bool,
    /// Where the file was cut.
    pub truncation: Option<Truncation>,
}

impl Summary {
    /// Reads the whole file (constant memory).
    pub fn of_file(path: &Path) -> Result<(Header, Summary), ReadError> {
        let mut r = RecordingReader::open(path)?;
        let header = r.header()?;
        let mut s = Summary {
            records: 1,
            ..Summary::default()
        };
        let publisher_index: BTreeMap<u8, usize> = header
            .streams
            .iter()
            .filter_map(|info| {
                let sid = StreamId::from_id(info.id)?;
                let f = sid.publisher_field()?;
                let i = info.fields.iter().position(|x| x.name == f)?;
                Some((info.id, i))
            })
            .collect();
        while let Some(rec) = r.next_record()? {
            s.records += 1;
            match rec {
                Record::Message { stream, values, .. } => {
                    let writer = publisher_index
                        .get(&stream)
                        .and_then(|&i| values.get(i))
                        .map_or(0, |v| v.as_f64() as u64);
                    let seq = match values.first() {
                        Some(Value::U64(v)) => *v,
                        _ => continue,
                    };
                    let counts = StreamId::from_id(stream).is_none_or(|s| s.seq_counts_messages());
                    let run = s.seqs.entry((stream, writer)).or_default();
                    if run.messages == 0 {
                        run.first = seq;
                    } else if seq < run.last || (seq == run.last && counts) {
                        run.restarts += 1;
                    } else if counts && seq > run.last + 1 {
                        run.missing += seq - run.last - 1;
                    }
                    run.last = seq;
                    run.messages += 1;
                }
                Record::Can { .. } => s.can_frames += 1,
                Record::Step { .. } => s.steps += 1,
                Record::Counters(c) => s.counters = Some(c),
                Record::End(c) => {
                    s.counters = Some(c);
                    s.ended = true;
                }
                Record::Header(_) => {}
            }
        }
        s.truncation = r.truncation();
        Ok((header, s))
    }

    /// Messages missing in the file by the sequence numbers, summed over every writer.
    pub fn missing(&self) -> u64 {
        self.seqs.values().map(|r| r.missing).sum()
    }

    /// Samples and frames the recorder says it lost (its last counters).
    pub fn lost(&self) -> u64 {
        self.counters.as_ref().map_or(0, |c| {
            c.can_lost + c.streams.iter().map(|s| s.lost).sum::<u64>()
        })
    }

    /// The file proves nothing was lost: it ended cleanly, was not cut, the recorder lost
    /// nothing, the sequence numbers have no gap, and the file holds as many messages and
    /// frames as the recorder's final counters say it received.
    pub fn lossless(&self) -> bool {
        let Some(c) = &self.counters else {
            return false;
        };
        let in_file = |stream: u8| -> u64 {
            self.seqs
                .iter()
                .filter(|((s, _), _)| *s == stream)
                .map(|(_, r)| r.messages)
                .sum()
        };
        self.ended
            && self.truncation.is_none()
            && self.lost() == 0
            && self.missing() == 0
            && c.can_received == self.can_frames
            && c.streams.iter().all(|s| s.received == in_file(s.stream))
    }
}
