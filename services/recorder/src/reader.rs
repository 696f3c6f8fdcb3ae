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
    /// The file could not be opened.
    #[error("cannot open recording {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Reading the file failed.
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
        "recording {path}: not a rig recording: {} (a recording starts with {})",
        shown_bytes(found, true),
        shown_bytes(&MAGIC, false)
    )]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// Its first bytes (up to 8; fewer if the file is shorter).
        found: Vec<u8>,
    },
    /// The file's format version is not this reader's.
    #[error("recording {path}: format version {version}, this reader reads {FORMAT_VERSION}")]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        version: u16,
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

/// Bytes as the start of a file: hex and, where printable, the text (only the bytes there).
fn shown_bytes(b: &[u8], with_count: bool) -> String {
    let hex: Vec<String> = b.iter().map(|x| format!("{x:02x}")).collect();
    let text: String = b
        .iter()
        .flat_map(|&c| std::ascii::escape_default(c))
        .map(char::from)
        .collect();
    let count = match (with_count, b.len()) {
        (false, _) => String::new(),
        (true, 0) => return "the file is empty".into(),
        (true, n) if n < MAGIC.len() => format!("the file's only {n} bytes are "),
        (true, n) => format!("its first {n} bytes are "),
    };
    format!("{count}{} (\"{text}\")", hex.join(" "))
}

/// Where a file was cut: the incomplete record (or preamble) and how much of it is there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Truncation {
    /// Byte offset where the incomplete part starts (every byte before it was read).
    pub offset: u64,
    /// Bytes of it in the file (from `offset` to the end: none of them was read).
    pub present: u64,
    /// Bytes it needs (for a frame whose length field is cut: the frame header's 8).
    pub needed: u64,
    /// The largest complete record before it (frame included), bytes; 0 if none.
    pub largest_before: u64,
}

/// Bytes after a record's start beyond which an incomplete record is no longer taken for a
/// plain cut: the file goes on far longer than any record before it.
const SUSPECT_MIN_BYTES: u64 = 4096;

impl Truncation {
    /// The record's length field runs past the end of the file, but the file goes on well
    /// beyond the size of the records before it (more than 4× the largest, and more than
    /// 4 KiB): the length field may be damaged rather than the file cut. Either way the
    /// bytes from [`Self::offset`] on were not read.
    pub fn maybe_damaged_length(&self) -> bool {
        self.largest_before > 0
            && self.present > SUSPECT_MIN_BYTES
            && self.present > 4 * self.largest_before
    }

    /// Bytes at the end of the file that were not read (the incomplete part).
    pub fn unread(&self) -> u64 {
        self.present
    }
}

impl std::fmt::Display for Truncation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.maybe_damaged_length() {
            write!(
                f,
                "a damaged length field or a cut at byte {}: the record starting there claims {} \
                 bytes, but the file ends {} bytes later (byte {}), far more than the largest \
                 record before it ({} bytes); those {} bytes were not read",
                self.offset,
                self.needed,
                self.present,
                self.offset + self.present,
                self.largest_before,
                self.present
            )
        } else {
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
}

/// A damaged byte range the reader skipped: it found no valid record from `offset` on until
/// `offset + len`, where the next record whose length, CRC-32 and encoding are all valid
/// starts (or the file ends).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// First damaged byte (where a record should have started).
    pub offset: u64,
    /// Bytes skipped.
    pub len: u64,
    /// Complete records read before it (the header included).
    pub records_before: u64,
    /// What was wrong with the record at `offset`.
    pub reason: String,
    /// The damage runs to the end of the file (no valid record after it).
    pub to_end: bool,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "bytes {}..{} ({} bytes) are damaged after record {}: {}",
            self.offset,
            self.offset + self.len,
            self.len,
            self.records_before.saturating_sub(1),
            self.reason
        )?;
        if self.to_end {
            write!(f, "; no valid record follows")
        } else {
            write!(f, "; reading resumed at the next valid record")
        }
    }
}

/// Bytes read from the source at a time.
const CHUNK: usize = 1 << 16;

/// While looking for the next valid record after damage, a candidate longer than this (or
/// than 4× the largest record so far) is not taken: a random length field is almost never
/// that short, so the scan does not read megabytes per candidate.
const RESYNC_MIN_LIMIT: u64 = 4096;

/// Reads records one at a time, in constant memory (a window of at most the largest record
/// plus 64 KiB). A damaged record does not end the reading: the reader looks for the next
/// byte at which a record with a valid length, CRC-32 and encoding starts, goes on from
/// there, and lists the skipped range ([`Self::damages`]). A file that ends inside a record
/// with nothing valid after it is a cut ([`Self::truncation`]).
pub struct RecordingReader<R: Read = BufReader<File>> {
    src: R,
    path: PathBuf,
    /// File offset of `win[start]`.
    offset: u64,
    win: Vec<u8>,
    start: usize,
    end: usize,
    eof: bool,
    record: u64,
    record_offset: u64,
    truncation: Option<Truncation>,
    done: bool,
    largest: u64,
    damages: Vec<Damage>,
    /// Damage being skipped: where it started and why.
    open_damage: Option<(u64, String)>,
    /// The first failure of the open damage was a record running past the end: if nothing
    /// valid follows, the file was cut there.
    cut_at_start: Option<Truncation>,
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
        let f = File::open(path).map_err(|source| ReadError::Open {
            path: path.into(),
            source,
        })?;
        if f.metadata().is_ok_and(|m| m.is_dir()) {
            return Err(ReadError::Open {
                path: path.into(),
                source: std::io::Error::new(
                    std::io::ErrorKind::IsADirectory,
                    "is a directory, not a recording file",
                ),
            });
        }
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
            win: Vec::new(),
            start: 0,
            end: 0,
            eof: false,
            record: 0,
            record_offset: 0,
            truncation: None,
            done: false,
            largest: 0,
            damages: Vec::new(),
            open_damage: None,
            cut_at_start: None,
        };
        let n = r.want(PREAMBLE_LEN)?;
        let mut pre = [0u8; PREAMBLE_LEN];
        pre[..n].copy_from_slice(&r.win[r.start..r.start + n]);
        r.consume(n);
        if n >= 8 && pre[..8] != MAGIC {
            return Err(ReadError::BadMagic {
                path: r.path,
                found: pre[..8].to_vec(),
            });
        }
        if n < PREAMBLE_LEN {
            // Cut inside the preamble: what is there must be the start of the magic (a cut
            // inside the version field has the whole magic and part of the version).
            let m = n.min(MAGIC.len());
            if pre[..m] != MAGIC[..m] {
                return Err(ReadError::BadMagic {
                    path: r.path,
                    found: pre[..n.min(8)].to_vec(),
                });
            }
            r.truncation = Some(Truncation {
                offset: 0,
                present: n as u64,
                needed: PREAMBLE_LEN as u64,
                largest_before: 0,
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

    /// Makes up to `n` bytes available from the current offset (fewer at the end of the
    /// file); returns how many are.
    fn want(&mut self, n: usize) -> Result<usize, ReadError> {
        while self.end - self.start < n && !self.eof {
            if self.start > 0 {
                self.win.copy_within(self.start..self.end, 0);
                self.end -= self.start;
                self.start = 0;
            }
            let size = n.max(CHUNK);
            if self.win.len() < size {
                self.win.resize(size, 0);
            }
            match self.src.read(&mut self.win[self.end..]) {
                Ok(0) => self.eof = true,
                Ok(k) => self.end += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(ReadError::Io {
                        path: self.path.clone(),
                        offset: self.offset + (self.end - self.start) as u64,
                        source,
                    });
                }
            }
        }
        Ok((self.end - self.start).min(n))
    }

    fn consume(&mut self, n: usize) {
        self.start += n;
        self.offset += n as u64;
    }

    /// The record at the current offset is not valid: note the damage (if this is its
    /// first byte) and move on by one byte.
    fn skip(&mut self, reason: impl FnOnce() -> String) {
        if self.open_damage.is_none() {
            self.open_damage = Some((self.offset, reason()));
        }
        self.consume(1);
    }

    fn close_damage(&mut self, to_end: bool) {
        if let Some((offset, reason)) = self.open_damage.take() {
            let d = Damage {
                offset,
                len: self.offset - offset,
                records_before: self.record,
                reason,
                to_end,
            };
            tracing::warn!("recording {}: {d}", self.path.display());
            self.damages.push(d);
        }
        self.cut_at_start = None;
    }

    /// The next complete record; `Ok(None)` at the end of the file or at an incomplete
    /// last record ([`Self::truncation`] says which). Damaged bytes before it are skipped
    /// and listed in [`Self::damages`].
    pub fn next_record(&mut self) -> Result<Option<Record>, ReadError> {
        if self.done {
            return Ok(None);
        }
        loop {
            let at = self.offset;
            let scanning = self.open_damage.is_some();
            let n = self.want(FRAME_HEADER_LEN)?;
            if n == 0 {
                self.finish();
                return Ok(None);
            }
            if n < FRAME_HEADER_LEN {
                if scanning {
                    self.skip(String::new);
                    continue;
                }
                self.truncated(n as u64, FRAME_HEADER_LEN as u64);
                return Ok(None);
            }
            let w = &self.win[self.start..self.start + FRAME_HEADER_LEN];
            let len = u32::from_le_bytes([w[0], w[1], w[2], w[3]]);
            let crc = u32::from_le_bytes([w[4], w[5], w[6], w[7]]);
            let limit = if scanning {
                (4 * self.largest).max(RESYNC_MIN_LIMIT)
            } else {
                u64::from(MAX_RECORD_LEN)
            };
            if u64::from(len) > limit {
                self.skip(|| {
                    format!(
                        "length field {len} is larger than the largest record ({MAX_RECORD_LEN})"
                    )
                });
                continue;
            }
            let total = FRAME_HEADER_LEN + len as usize;
            let got = self.want(total)?;
            if got < total {
                if !scanning {
                    // A cut, or a damaged length field: look for a valid record after it.
                    self.cut_at_start = Some(Truncation {
                        offset: at,
                        present: got as u64,
                        needed: total as u64,
                        largest_before: self.largest,
                    });
                }
                self.skip(|| {
                    format!("the record claims {total} bytes, the file ends {got} bytes later")
                });
                continue;
            }
            let body = &self.win[self.start + FRAME_HEADER_LEN..self.start + total];
            let computed = frame_crc(len, body);
            if computed != crc {
                self.skip(|| format!("CRC-32 is {computed:08x}, the frame says {crc:08x}"));
                continue;
            }
            match postcard::from_bytes::<Record>(body) {
                Ok(r) => {
                    self.close_damage(false);
                    self.record_offset = at;
                    self.consume(total);
                    self.record += 1;
                    self.largest = self.largest.max(total as u64);
                    return Ok(Some(r));
                }
                Err(e) => {
                    self.skip(|| format!("undecodable body: {e}"));
                    continue;
                }
            }
        }
    }

    /// The end of the file: an open damage runs to it, or was a plain cut.
    fn finish(&mut self) {
        self.done = true;
        if self.open_damage.is_none() {
            return;
        }
        match self.cut_at_start.take() {
            Some(t)
                if self
                    .open_damage
                    .as_ref()
                    .is_some_and(|(o, _)| *o == t.offset) =>
            {
                self.open_damage = None;
                self.record_offset = t.offset;
                self.truncation = Some(t);
                tracing::warn!("recording {}: {t}", self.path.display());
            }
            _ => self.close_damage(true),
        }
    }

    fn truncated(&mut self, present: u64, needed: u64) {
        self.done = true;
        let t = Truncation {
            offset: self.offset,
            present,
            needed,
            largest_before: self.largest,
        };
        self.record_offset = self.offset;
        self.truncation = Some(t);
        tracing::warn!("recording {}: {t}", self.path.display());
    }

    /// The damaged byte ranges skipped so far, in file order.
    pub fn damages(&self) -> &[Damage] {
        &self.damages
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

    /// Decodes the values of a message record as `T` if the record is of `T`'s stream
    /// (`None`: of another stream), so a reader dispatches on types, not on stream ids.
    pub fn decode_as<T: Recorded>(
        &self,
        stream: u8,
        values: &[Value],
    ) -> Result<Option<T>, ReadError> {
        if stream != T::STREAM as u8 {
            return Ok(None);
        }
        self.decode(stream, values).map(Some)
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

/// A damaged byte range of a recording and what it cost.
#[derive(Debug, Clone)]
pub struct DamageCost {
    /// The range.
    pub damage: Damage,
    /// The last step marker before it: (step, simulated time ns).
    pub step_before: Option<(u64, u64)>,
    /// The first step marker after it.
    pub step_after: Option<(u64, u64)>,
    /// Messages missing across it, per (stream, writer), by the sequence numbers.
    pub missing: BTreeMap<(u8, u64), u64>,
    /// Streams not seen since the damage (their first message after it settles the gap).
    pending: std::collections::BTreeSet<(u8, u64)>,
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
    /// The last step marker: (step, simulated time ns).
    pub last_step: Option<(u64, u64)>,
    /// The last step whose messages are all in the file: the step before the last marker,
    /// or the last one if the end record follows it.
    pub complete_step: Option<(u64, u64)>,
    /// Receive time (`rx_ns`) of the first message or frame.
    pub first_rx_ns: Option<u64>,
    /// Receive time (`rx_ns`) of the last message or frame.
    pub last_rx_ns: Option<u64>,
    /// The end record's counters are [`Self::counters`]; otherwise they are the last
    /// periodic counters record (older than the file's end), if any.
    pub counters_are_final: bool,
    /// Damaged byte ranges the reader skipped, with what each cost.
    pub damages: Vec<DamageCost>,
    /// How the run ended ([`Record::RunEnd`], appended by `rig up`); `None`: not recorded.
    pub run_end: Option<crate::format::RunEnd>,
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
            s.note_damages(&r);
            if let Record::Message { rx_ns, .. } | Record::Can { rx_ns, .. } = &rec {
                s.first_rx_ns.get_or_insert(*rx_ns);
                s.last_rx_ns = Some(*rx_ns);
            }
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
                    let mut gap = 0;
                    if run.messages == 0 {
                        run.first = seq;
                    } else if seq < run.last || (seq == run.last && counts) {
                        run.restarts += 1;
                    } else if counts && seq > run.last + 1 {
                        gap = seq - run.last - 1;
                        run.missing += gap;
                    }
                    run.last = seq;
                    run.messages += 1;
                    let key = (stream, writer);
                    if gap > 0
                        && let Some(d) = s
                            .damages
                            .iter_mut()
                            .rev()
                            .find(|d| d.pending.contains(&key))
                    {
                        *d.missing.entry(key).or_default() += gap;
                    }
                    for d in &mut s.damages {
                        d.pending.remove(&key);
                    }
                }
                Record::Can { .. } => s.can_frames += 1,
                Record::Step { step, t_ns, .. } => {
                    for d in s.damages.iter_mut().filter(|d| d.step_after.is_none()) {
                        d.step_after = Some((step, t_ns));
                    }
                    s.steps += 1;
                    s.complete_step = s.last_step;
                    s.last_step = Some((step, t_ns));
                }
                Record::Counters(c) => {
                    s.counters = Some(c);
                    s.counters_are_final = false;
                }
                Record::End(c) => {
                    s.counters = Some(c);
                    s.counters_are_final = true;
                    s.ended = true;
                    s.complete_step = s.last_step;
                }
                Record::RunEnd(e) => s.run_end = Some(e),
                Record::Header(_) => {}
            }
        }
        s.truncation = r.truncation();
        s.note_damages(&r);
        Ok((header, s))
    }

    /// Takes in the damages `r` found since the last call.
    fn note_damages<R: Read>(&mut self, r: &RecordingReader<R>) {
        for d in &r.damages()[self.damages.len()..] {
            self.damages.push(DamageCost {
                damage: d.clone(),
                step_before: self.last_step,
                step_after: None,
                missing: BTreeMap::new(),
                pending: self.seqs.keys().copied().collect(),
            });
        }
    }

    /// Messages of `stream` in the file.
    pub fn messages(&self, stream: u8) -> u64 {
        self.seqs
            .iter()
            .filter(|((s, _), _)| *s == stream)
            .map(|(_, r)| r.messages)
            .sum()
    }

    /// A time of the run in words: simulated seconds in lock-step, seconds after the first
    /// record (and the CLOCK_MONOTONIC value) in real time.
    pub fn time_in_words(&self, header: &Header, t_ns: u64) -> String {
        if header.clock == "lock-step" {
            format!("t = {:.3} s (simulated)", t_ns as f64 * 1e-9)
        } else {
            let t0 = self.first_rx_ns.unwrap_or(0);
            format!(
                "{:.3} s after the first record (CLOCK_MONOTONIC {:.3} s)",
                t_ns.saturating_sub(t0) as f64 * 1e-9,
                t_ns as f64 * 1e-9
            )
        }
    }

    /// Where the recorder's counters come from, in words.
    pub fn counters_source(&self, header: &Header) -> String {
        match &self.counters {
            None => "no counters record in the file".into(),
            Some(_) if self.counters_are_final => "the end record's final counters".into(),
            Some(c) => format!(
                "the last periodic counters record, taken at {}, older than the file's end",
                self.time_in_words(header, c.at_ns)
            ),
        }
    }

    /// What keeps the recording from being proven complete, one sentence each: the cut or
    /// the missing end record and the last complete step (or record) with its time, the
    /// streams with sequence gaps and how many messages, the recorder's losses, and files
    /// holding other numbers than the recorder's counters, and a run that did not end
    /// normally. Empty when [`Self::complete`].
    pub fn problems(&self, header: &Header) -> Vec<String> {
        let mut v = Vec::new();
        let topic =
            |id: u8| StreamId::from_id(id).map_or(format!("stream #{id}"), |s| s.topic().into());
        if let Some(p) = self.end_problem() {
            v.push(p);
        }
        if let Some(t) = self.truncation {
            v.push(format!("the file is cut: {t}"));
        }
        for d in &self.damages {
            let when = |k: Option<(u64, u64)>, none: &str| match k {
                Some((step, t)) => format!("step {step} ({})", self.time_in_words(header, t)),
                None => none.to_string(),
            };
            let lost: Vec<String> = d
                .missing
                .iter()
                .map(|((stream, _), n)| format!("{} {n}", topic(*stream)))
                .collect();
            v.push(format!(
                "{}; lost between {} and {}: {}",
                d.damage,
                when(d.step_before, "the start"),
                when(d.step_after, "the end"),
                if lost.is_empty() {
                    "no message by the sequence numbers (CAN frames and markers have none)".into()
                } else {
                    format!("messages {}", lost.join(", "))
                }
            ));
        }
        if !self.ended {
            v.push(
                "no end record: the recorder did not finish the file (killed, crashed, or still \
                 recording)"
                    .into(),
            );
        }
        if !self.ended || self.truncation.is_some() {
            match (self.complete_step, self.last_step) {
                (Some((k, t)), _) => v.push(format!(
                    "the last complete step is step {k} at {}; everything after it may be missing",
                    self.time_in_words(header, t)
                )),
                (None, Some((k, _))) => v.push(format!(
                    "no step is complete (the only step marker is step {k})"
                )),
                (None, None) => match self.last_rx_ns {
                    Some(t) => v.push(format!(
                        "the last complete record was received at {}; everything after it may \
                         be missing",
                        self.time_in_words(header, t)
                    )),
                    None => v.push("the file holds no message or frame".into()),
                },
            }
        }
        let writer_name = |stream: u8, w: u64| -> String {
            match StreamId::from_id(stream).and_then(|s| s.publisher_field()) {
                Some(f) => format!(" ({f} {w})"),
                None => String::new(),
            }
        };
        for ((stream, w), run) in &self.seqs {
            if run.missing > 0 {
                v.push(format!(
                    "{}{}: {} messages missing (sequence gaps between seq {} and {}; {} in the file)",
                    topic(*stream),
                    writer_name(*stream, *w),
                    run.missing,
                    run.first,
                    run.last,
                    run.messages
                ));
            }
        }
        match &self.counters {
            None => v.push("no counters record: the recorder's losses are unknown".into()),
            Some(c) => {
                let from = self.counters_source(header);
                let topics_behind: Vec<String> = c
                    .streams
                    .iter()
                    .filter(|sc| sc.received > self.messages(sc.stream))
                    .map(|sc| {
                        format!(
                            "{}: {} messages in the file, {} received by {from}",
                            topic(sc.stream),
                            self.messages(sc.stream),
                            sc.received
                        )
                    })
                    .collect();
                for sc in &c.streams {
                    if sc.lost > 0 {
                        v.push(format!(
                            "{}: the recorder lost {} messages ({from})",
                            topic(sc.stream),
                            sc.lost
                        ));
                    }
                }
                if c.can_lost > 0 {
                    v.push(format!(
                        "CAN: the recorder lost {} frames ({from})",
                        c.can_lost
                    ));
                }
                // Fewer in the file than the recorder received: lost between it and the file.
                v.extend(topics_behind);
                if c.can_received > self.can_frames {
                    v.push(format!(
                        "CAN: {} frames in the file, {} received by {from}",
                        self.can_frames, c.can_received
                    ));
                }
                let ahead = c
                    .streams
                    .iter()
                    .any(|sc| sc.received < self.messages(sc.stream))
                    || c.can_received < self.can_frames;
                if ahead && self.counters_are_final {
                    for sc in &c.streams {
                        if sc.received < self.messages(sc.stream) {
                            v.push(format!(
                                "{}: {} messages in the file, only {} received by {from}",
                                topic(sc.stream),
                                self.messages(sc.stream),
                                sc.received
                            ));
                        }
                    }
                    if c.can_received < self.can_frames {
                        v.push(format!(
                            "CAN: {} frames in the file, only {} received by {from}",
                            self.can_frames, c.can_received
                        ));
                    }
                } else if ahead {
                    v.push(format!(
                        "the recorder's counters are {from}: they cannot vouch for the \
                         messages and frames recorded after them"
                    ));
                }
            }
        }
        v
    }

    /// Why the run's end was not normal, in words; `None` for a planned end or an
    /// operator's stop.
    pub fn end_problem(&self) -> Option<String> {
        match &self.run_end {
            None => Some(
                "no run-end record: `rig up` did not end the run (its supervisor was killed or \
                 crashed, or it is still running), so how the run ended is unknown"
                    .into(),
            ),
            Some(e) if e.how.is_normal() => None,
            Some(e) => Some(format!("the run did not end normally: {}", e.detail)),
        }
    }

    /// How the run ended, in words (`unknown` without a run-end record).
    pub fn end_in_words(&self) -> String {
        self.run_end
            .as_ref()
            .map_or("unknown (no run-end record)".into(), |e| e.detail.clone())
    }

    /// The recording is complete ([`Self::lossless`]) and its run ended normally: a
    /// planned end or an operator's stop.
    pub fn complete(&self) -> bool {
        self.lossless() && self.end_problem().is_none()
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
            && self.damages.is_empty()
            && self.lost() == 0
            && self.missing() == 0
            && c.can_received == self.can_frames
            && c.streams.iter().all(|s| s.received == in_file(s.stream))
    }
}
