//! The candump `-L` log format both ways, and a player.
//!
//! * [`record_of`] / [`frame_of`]: a [`CanFrame`] as the recording stores it ([`CanRecord`]),
//!   and back; error frames keep their SocketCAN error class in `id`.
//! * [`parse_candump_line`] / [`read_candump`]: the lines that
//!   [`crate::export::candump_line`] (and `candump -L`) writes, `(SECONDS.MICROS) IFACE
//!   ID#DATA`, back into frames. Every malformed line is an error naming the file, the line
//!   number and what is wrong.
//! * [`play`]: sends a log's frames on any bus ([`CanBus`]: the virtual bus, a kernel vcan),
//!   optionally paced by the log's own timestamps. Meant for a vcan or the virtual bus: a log
//!   of a rig run holds MotorCommand frames, which on a real rig's bus would drive the motor.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rig_can::{CanBus, CanFrame, FrameKind};

use crate::format::CanRecord;

/// SocketCAN's CAN_ERR_FLAG: an error frame's id in candump logs.
const CAN_ERR_FLAG: u32 = 0x2000_0000;
const STANDARD_MAX: u32 = 0x7FF;
const EXTENDED_MAX: u32 = 0x1FFF_FFFF;

/// A frame as the recording stores it.
pub fn record_of(frame: &CanFrame) -> CanRecord {
    let (id, error) = match frame.kind() {
        FrameKind::Error(class) => (class, true),
        _ => (frame.raw_id(), false),
    };
    CanRecord {
        t_ns: frame.timestamp_ns,
        id,
        extended: frame.is_extended(),
        error,
        data: frame.data().to_vec(),
    }
}

/// The frame a record holds (`None` for an impossible record: an id beyond its width or
/// more than 8 bytes).
pub fn frame_of(rec: &CanRecord) -> Option<CanFrame> {
    if rec.data.len() > 8 {
        return None;
    }
    let mut data = [0u8; 8];
    data[..rec.data.len()].copy_from_slice(&rec.data);
    if rec.error {
        return Some(CanFrame::error_frame(rec.id, data).with_timestamp(rec.t_ns));
    }
    CanFrame::from_raw_parts(
        rec.id,
        rec.extended,
        FrameKind::Data,
        rec.data.len() as u8,
        data,
        rec.t_ns,
    )
}

/// Why a candump log could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CandumpError {
    /// The file could not be read.
    #[error("candump log {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A line is not `(SECONDS.MICROS) IFACE ID#DATA`.
    #[error("candump log {path}, line {line}: {reason}: {text:?}")]
    Line {
        /// The file (empty for a single parsed line).
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: &'static str,
        /// The line (cut at 80 characters).
        text: String,
    },
}

/// One line of a candump log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CandumpEntry {
    /// The interface named on the line.
    pub iface: String,
    /// The frame, its `t_ns` the line's timestamp.
    pub record: CanRecord,
}

fn line_err(line: usize, reason: &'static str, text: &str) -> CandumpError {
    CandumpError::Line {
        path: PathBuf::new(),
        line,
        reason,
        text: text.chars().take(80).collect(),
    }
}

/// Parses one candump `-L` line (`line` is its number, for errors).
pub fn parse_candump_line(text: &str, line: usize) -> Result<CandumpEntry, CandumpError> {
    let err = |reason| line_err(line, reason, text);
    let mut parts = text.split_ascii_whitespace();
    let (Some(stamp), Some(iface), Some(frame), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(err("expected three fields: (SECONDS.MICROS) IFACE ID#DATA"));
    };
    let stamp = stamp
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(|| err("the timestamp is not in parentheses"))?;
    let (secs, micros) = stamp
        .split_once('.')
        .ok_or_else(|| err("the timestamp has no '.'"))?;
    if micros.len() != 6 {
        return Err(err("the timestamp's fraction is not 6 digits"));
    }
    let secs: u64 = secs.parse().map_err(|_| err("bad seconds"))?;
    let micros: u64 = micros.parse().map_err(|_| err("bad microseconds"))?;
    let t_ns = secs
        .checked_mul(1_000_000_000)
        .and_then(|s| s.checked_add(micros * 1_000))
        .ok_or_else(|| err("the timestamp is out of range"))?;
    let (id_text, data_text) = frame
        .split_once('#')
        .ok_or_else(|| err("the frame has no '#'"))?;
    if data_text.starts_with('#') || data_text.starts_with('R') {
        return Err(err(
            "CAN FD and remote frames are not part of the rig's logs",
        ));
    }
    let raw = u32::from_str_radix(id_text, 16).map_err(|_| err("the id is not hexadecimal"))?;
    let (id, extended, error) = match id_text.len() {
        3 if raw <= STANDARD_MAX => (raw, false, false),
        8 if raw & CAN_ERR_FLAG != 0 => (raw & !CAN_ERR_FLAG, false, true),
        8 if raw <= EXTENDED_MAX => (raw, true, false),
        _ => {
            return Err(err(
                "the id is neither 3 (standard) nor 8 (extended) hex digits",
            ));
        }
    };
    if data_text.len() % 2 != 0 || data_text.len() > 16 {
        return Err(err("the data is not 0 to 8 whole bytes of hex"));
    }
    let data = (0..data_text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&data_text[i..i + 2], 16))
        .collect::<Result<Vec<u8>, _>>()
        .map_err(|_| err("the data is not hexadecimal"))?;
    Ok(CandumpEntry {
        iface: iface.to_string(),
        record: CanRecord {
            t_ns,
            id,
            extended,
            error,
            data,
        },
    })
}

/// Reads a whole candump `-L` log (empty lines are skipped).
pub fn read_candump(path: &Path) -> Result<Vec<CandumpEntry>, CandumpError> {
    let text = std::fs::read_to_string(path).map_err(|source| CandumpError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            parse_candump_line(l, i + 1).map_err(|e| match e {
                CandumpError::Line {
                    line, reason, text, ..
                } => CandumpError::Line {
                    path: path.to_path_buf(),
                    line,
                    reason,
                    text,
                },
                other => other,
            })
        })
        .collect()
}

/// Why [`play`] stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlayError<E: std::error::Error + 'static> {
    /// An entry holds no valid frame.
    #[error("candump entry {index}: not a valid CAN frame (id {id:#x}, {len} bytes)")]
    Frame {
        /// Index of the entry.
        index: usize,
        /// Its id.
        id: u32,
        /// Its length.
        len: usize,
    },
    /// The bus refused a frame.
    #[error("candump entry {index}: send failed: {source}")]
    Send {
        /// Index of the entry.
        index: usize,
        /// The bus's error.
        #[source]
        source: E,
    },
}

/// Sends `entries`' frames on `bus` in order; with `paced`, each at its time in the log
/// relative to the first. Returns the frames sent.
pub fn play<B: CanBus>(
    entries: &[CandumpEntry],
    bus: &mut B,
    paced: bool,
) -> Result<usize, PlayError<B::Error>>
where
    B::Error: std::error::Error + 'static,
{
    let start = Instant::now();
    let t0 = entries.first().map_or(0, |e| e.record.t_ns);
    for (index, e) in entries.iter().enumerate() {
        let frame = frame_of(&e.record).ok_or(PlayError::Frame {
            index,
            id: e.record.id,
            len: e.record.data.len(),
        })?;
        if paced {
            let due = start + Duration::from_nanos(e.record.t_ns.saturating_sub(t0));
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
        bus.send(&frame)
            .map_err(|source| PlayError::Send { index, source })?;
    }
    Ok(entries.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::candump_line;

    #[test]
    fn lines_written_by_the_export_parse_back_to_the_same_frames() {
        let frames = [
            CanFrame::standard(0x183, &[1, 2, 3, 4, 5, 6, 7, 8]),
            CanFrame::standard(0x001, &[]),
            CanFrame::from_raw_parts(
                0x1ABC_DEF0,
                true,
                FrameKind::Data,
                1,
                [9, 0, 0, 0, 0, 0, 0, 0],
                0,
            ),
            Some(CanFrame::error_frame(0x0000_0040, [0, 0, 0, 0, 0, 0, 0, 1])),
        ];
        for (i, f) in frames.into_iter().enumerate() {
            let f = f.unwrap().with_timestamp(12_345_678_000 + i as u64 * 1000);
            let rec = record_of(&f);
            let line = candump_line(&rec, "vcan0");
            let back = parse_candump_line(&line, 1).unwrap();
            assert_eq!(back.iface, "vcan0");
            assert_eq!(back.record, rec, "{line}");
            assert_eq!(frame_of(&back.record), Some(f), "{line}");
        }
    }

    #[test]
    fn malformed_lines_are_errors_naming_the_line_and_the_problem() {
        for (text, needle) in [
            ("(1.000000) vcan0", "three fields"),
            ("1.000000 vcan0 183#00", "parentheses"),
            ("(1.00) vcan0 183#00", "6 digits"),
            ("(1.000000) vcan0 183-00", "no '#'"),
            ("(1.000000) vcan0 18G#00", "hexadecimal"),
            ("(1.000000) vcan0 1834#00", "3 (standard) nor 8"),
            ("(1.000000) vcan0 183#0", "whole bytes"),
            ("(1.000000) vcan0 183#001122334455667788", "whole bytes"),
            ("(1.000000) vcan0 183##100", "CAN FD"),
        ] {
            let e = parse_candump_line(text, 7).unwrap_err().to_string();
            assert!(e.contains("line 7") && e.contains(needle), "{text}: {e}");
        }
    }
}
