//! The socketcand ASCII protocol: elements from `<` to `>` (no newlines), parsed from and
//! formatted to text.
//!
//! What is accepted goes beyond what is sent, to talk to the clients in the field:
//!
//! - python-can sends the DLC of `< send .. >` in hex and the bytes as unpadded lower-case
//!   hex (`< send 123 3 1 a ff >`); DLC is therefore read as hex (identical to decimal for the
//!   classic 0..=8) and bytes as 1-2 hex digits of either case.
//! - SavvyCAN marks extended ids with bit 31 and treats only ids above 0x7FF as extended; an
//!   id is therefore extended if it is written with 8 digits (socketcand), has bit 31 set,
//!   or is above 0x7FF.
//!
//! What is sent is what socketcand sends: ids as 3 or 8 upper-case hex digits, the DLC in
//! decimal, payload bytes as 2 upper-case digits.
//!
//! Parsing never panics on any input (property-tested); unparseable text is a
//! [`ParseError`] carrying the offending text.

use crate::{CanFrame, FrameKind};
use std::fmt;

/// Longest element the [`Decoder`] buffers before it discards it as garbage. A `< frame >`
/// is at most ~45 bytes; the limit leaves room for long error texts.
pub const MAX_ELEMENT_LEN: usize = 4096;

/// [`ParseError::reason`] of bytes between elements (skipped; a server ignores them).
pub const OUTSIDE_ELEMENT: &str = "bytes outside an element";

/// One protocol element, `< ... >`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Element {
    /// `< hi >`: the server's greeting.
    Hi,
    /// `< ok >`: a command succeeded.
    Ok,
    /// `< echo >`: echoed by the server.
    Echo,
    /// `< open BUS >`: open a bus by name.
    Open(String),
    /// `< rawmode >`: switch to raw mode (every bus frame is forwarded).
    RawMode,
    /// `< send ID DLC B0 B1 .. >` (client to server): put a data frame on the bus.
    Send(CanFrame),
    /// `< frame ID SECS.USECS DATA >` (server to client): a data frame from the bus; the
    /// frame's timestamp holds `SECS.USECS` in ns.
    Frame(CanFrame),
    /// `< error CLASS SECS.USECS >` (server to client): an error frame from the bus; the class
    /// bits are in [`FrameKind::Error`], the details are not carried by the protocol (zero).
    ErrorFrame(CanFrame),
    /// `< error TEXT >`: the server reports a failure (e.g. `unknown command`).
    Error(String),
    /// Any other well-formed command: its first word and the rest of the text.
    Command {
        /// The command word, e.g. `add` or `statistics`.
        name: String,
        /// The arguments as written (whitespace-normalised).
        args: String,
    },
}

/// Why a piece of text is not a valid element.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{reason}: '{text}'")]
pub struct ParseError {
    /// What is wrong.
    pub reason: &'static str,
    /// The offending text (lossily decoded, truncated to 200 characters).
    pub text: String,
}

impl ParseError {
    fn new(reason: &'static str, text: &str) -> Self {
        let text: String = text.chars().take(200).collect();
        Self { reason, text }
    }
}

fn hex_u32(s: &str) -> Option<u32> {
    if s.is_empty() || s.len() > 8 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u32::from_str_radix(s, 16).ok()
}

/// Parses a CAN id as written by socketcand, SavvyCAN or python-can: extended if written
/// with 8 digits, if bit 31 is set or if above 0x7FF. Returns `(raw id, extended)`.
pub fn parse_id(s: &str) -> Option<(u32, bool)> {
    let v = hex_u32(s)?;
    let extended = s.len() == 8 || v & 0x8000_0000 != 0 || (v & 0x7FFF_FFFF) > 0x7FF;
    let raw = v & 0x7FFF_FFFF;
    if extended {
        (raw <= 0x1FFF_FFFF).then_some((raw, true))
    } else {
        Some((raw, false))
    }
}

/// Parses `SECS.USECS` (any number of fraction digits, at most 9 used) into ns.
pub fn parse_timestamp(s: &str) -> Option<u64> {
    let (secs, frac) = match s.split_once('.') {
        Some((a, b)) => (a, b),
        None => (s, ""),
    };
    if secs.is_empty() || secs.len() > 12 || !secs.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    if frac.len() > 12 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let secs: u64 = secs.parse().ok()?;
    let mut ns: u64 = 0;
    for i in 0..9 {
        let d = frac.as_bytes().get(i).map_or(0, |b| u64::from(b - b'0'));
        ns = ns * 10 + d;
    }
    secs.checked_mul(1_000_000_000)?.checked_add(ns)
}

/// Formats ns as `SECS.USECS` (6 fraction digits).
pub fn format_timestamp(ns: u64) -> String {
    format!("{}.{:06}", ns / 1_000_000_000, (ns % 1_000_000_000) / 1_000)
}

fn make_frame(raw: u32, ext: bool, data: &[u8], ts: u64) -> Option<CanFrame> {
    if data.len() > 8 {
        return None;
    }
    let mut buf = [0u8; 8];
    buf[..data.len()].copy_from_slice(data);
    CanFrame::from_raw_parts(raw, ext, FrameKind::Data, data.len() as u8, buf, ts)
}

/// Parses one element. `text` may include the enclosing `<` and `>` or be just the inside.
pub fn parse_element(text: &str) -> Result<Element, ParseError> {
    let mut inner = text.trim();
    if let Some(rest) = inner.strip_prefix('<') {
        inner = rest
            .strip_suffix('>')
            .ok_or_else(|| ParseError::new("missing '>'", text))?;
    } else if inner.ends_with('>') {
        return Err(ParseError::new("missing '<'", text));
    }
    if inner.contains(['<', '>']) {
        return Err(ParseError::new("nested '<' or '>'", text));
    }
    let words: Vec<&str> = inner.split_ascii_whitespace().collect();
    let Some((&cmd, args)) = words.split_first() else {
        return Err(ParseError::new("empty element", text));
    };
    match (cmd, args) {
        ("hi", []) => Ok(Element::Hi),
        ("ok", []) => Ok(Element::Ok),
        ("echo", []) => Ok(Element::Echo),
        ("rawmode", []) => Ok(Element::RawMode),
        ("open", [bus]) => Ok(Element::Open((*bus).to_string())),
        ("open", _) => Err(ParseError::new("open takes one bus name", text)),
        ("send", [id, dlc, bytes @ ..]) => parse_send(id, dlc, bytes, text),
        ("send", _) => Err(ParseError::new("send needs an id and a DLC", text)),
        ("frame", [id, ts, data @ ..]) => parse_frame(id, ts, data, text),
        ("frame", _) => Err(ParseError::new("frame needs an id and a timestamp", text)),
        ("error", [class, ts]) => match (hex_u32(class), parse_timestamp(ts)) {
            (Some(class), Some(ts)) => Ok(Element::ErrorFrame(
                CanFrame::error_frame(class & 0x1FFF_FFFF, [0; 8]).with_timestamp(ts),
            )),
            _ => Ok(Element::Error(args.join(" "))),
        },
        ("error", _) => Ok(Element::Error(args.join(" "))),
        _ => {
            if !cmd
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
            {
                return Err(ParseError::new("not a command", text));
            }
            Ok(Element::Command {
                name: cmd.to_string(),
                args: args.join(" "),
            })
        }
    }
}

fn parse_send(id: &str, dlc: &str, bytes: &[&str], text: &str) -> Result<Element, ParseError> {
    let (raw, ext) = parse_id(id).ok_or_else(|| ParseError::new("bad CAN id", text))?;
    let dlc = match hex_u32(dlc) {
        Some(d) if dlc.len() <= 2 && d <= 8 => d as usize,
        _ => return Err(ParseError::new("bad DLC (0..8)", text)),
    };
    if bytes.len() != dlc {
        return Err(ParseError::new(
            "DLC does not match the number of data bytes",
            text,
        ));
    }
    let mut data = [0u8; 8];
    for (slot, b) in data.iter_mut().zip(bytes) {
        *slot = match hex_u32(b) {
            Some(v) if b.len() <= 2 => v as u8,
            _ => return Err(ParseError::new("bad data byte", text)),
        };
    }
    make_frame(raw, ext, &data[..dlc], 0)
        .map(Element::Send)
        .ok_or_else(|| ParseError::new("bad frame", text))
}

fn parse_frame(id: &str, ts: &str, data: &[&str], text: &str) -> Result<Element, ParseError> {
    let (raw, ext) = parse_id(id).ok_or_else(|| ParseError::new("bad CAN id", text))?;
    let ts = parse_timestamp(ts).ok_or_else(|| ParseError::new("bad timestamp", text))?;
    // Contiguous hex per socketcand; tolerate it split into bytes.
    let hex: String = data.concat();
    if !hex.len().is_multiple_of(2) || hex.len() > 16 || !hex.bytes().all(|b| b.is_ascii_hexdigit())
    {
        return Err(ParseError::new("bad frame data", text));
    }
    let mut bytes = [0u8; 8];
    let n = hex.len() / 2;
    for (i, slot) in bytes.iter_mut().enumerate().take(n) {
        *slot = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)
            .map_err(|_| ParseError::new("bad frame data", text))?;
    }
    make_frame(raw, ext, &bytes[..n], ts)
        .map(Element::Frame)
        .ok_or_else(|| ParseError::new("bad frame", text))
}

fn write_id(f: &mut fmt::Formatter<'_>, frame: &CanFrame) -> fmt::Result {
    if frame.is_extended() {
        write!(f, "{:08X}", frame.raw_id())
    } else {
        write!(f, "{:03X}", frame.raw_id())
    }
}

impl fmt::Display for Element {
    /// The element as socketcand writes it, e.g. `< frame 123 1.000000 DEAD >`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Element::Hi => f.write_str("< hi >"),
            Element::Ok => f.write_str("< ok >"),
            Element::Echo => f.write_str("< echo >"),
            Element::RawMode => f.write_str("< rawmode >"),
            Element::Open(bus) => write!(f, "< open {bus} >"),
            Element::Send(frame) => {
                f.write_str("< send ")?;
                write_id(f, frame)?;
                write!(f, " {}", frame.dlc())?;
                for b in frame.data() {
                    write!(f, " {b:02X}")?;
                }
                f.write_str(" >")
            }
            Element::Frame(frame) => {
                f.write_str("< frame ")?;
                write_id(f, frame)?;
                write!(f, " {} ", format_timestamp(frame.timestamp_ns))?;
                for b in frame.data() {
                    write!(f, "{b:02X}")?;
                }
                f.write_str(" >")
            }
            Element::ErrorFrame(frame) => {
                let class = match frame.kind() {
                    FrameKind::Error(c) => c,
                    _ => 0,
                };
                write!(
                    f,
                    "< error {:08X} {} >",
                    class & 0x1FFF_FFFF,
                    format_timestamp(frame.timestamp_ns)
                )
            }
            Element::Error(text) => write!(f, "< error {text} >"),
            Element::Command { name, args } if args.is_empty() => write!(f, "< {name} >"),
            Element::Command { name, args } => write!(f, "< {name} {args} >"),
        }
    }
}

/// Splits a byte stream into elements: bytes outside `< >` are skipped, an element longer
/// than [`MAX_ELEMENT_LEN`] or not valid UTF-8 is reported as an error and skipped.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    pos: usize,
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.pos > 0 && self.pos == self.buf.len() {
            self.buf.clear();
            self.pos = 0;
        } else if self.pos > 64 * 1024 {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes buffered but not yet decoded.
    pub fn pending(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// The next complete element, if any, or an `Err` for a piece of garbage (which is then
    /// skipped; call again for what follows).
    pub fn next_element(&mut self) -> Option<Result<Element, ParseError>> {
        let rest = &self.buf[self.pos..];
        let Some(start) = rest.iter().position(|&b| b == b'<') else {
            // Garbage without a start: drop it, keep nothing.
            let stray = rest.iter().any(|b| !b.is_ascii_whitespace());
            let text = String::from_utf8_lossy(rest).into_owned();
            self.pos = self.buf.len();
            if stray {
                return Some(Err(ParseError::new(OUTSIDE_ELEMENT, &text)));
            }
            return None;
        };
        if rest[..start].iter().any(|b| !b.is_ascii_whitespace()) {
            let text = String::from_utf8_lossy(&rest[..start]).into_owned();
            self.pos += start;
            return Some(Err(ParseError::new(OUTSIDE_ELEMENT, &text)));
        }
        let body = &rest[start..];
        // A second '<' before the '>' means the first element was cut off.
        match body[1..].iter().position(|&b| b == b'>' || b == b'<') {
            Some(i) if body[i + 1] == b'<' => {
                let text = String::from_utf8_lossy(&body[..=i]).into_owned();
                self.pos += start + i + 1;
                Some(Err(ParseError::new("unterminated element", &text)))
            }
            Some(i) if i + 2 > MAX_ELEMENT_LEN => {
                let text = String::from_utf8_lossy(&body[..200]).into_owned();
                self.pos += start + i + 2;
                Some(Err(ParseError::new("element too long", &text)))
            }
            Some(i) => {
                let elem = &body[..i + 2];
                self.pos += start + i + 2;
                Some(match std::str::from_utf8(elem) {
                    Ok(s) => parse_element(s),
                    Err(_) => Err(ParseError::new(
                        "element is not text",
                        &String::from_utf8_lossy(elem),
                    )),
                })
            }
            None if body.len() > MAX_ELEMENT_LEN => {
                let text = String::from_utf8_lossy(&body[..200]).into_owned();
                self.pos = self.buf.len();
                Some(Err(ParseError::new("element too long", &text)))
            }
            None => {
                self.pos += start;
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decoder_splits_and_skips_garbage() {
        let mut d = Decoder::new();
        d.push(b"< hi >< ok >xx< ec");
        assert_eq!(d.next_element(), Some(Ok(Element::Hi)));
        assert_eq!(d.next_element(), Some(Ok(Element::Ok)));
        assert!(matches!(d.next_element(), Some(Err(_))));
        assert_eq!(d.next_element(), None);
        d.push(b"ho >");
        assert_eq!(d.next_element(), Some(Ok(Element::Echo)));
        assert_eq!(d.next_element(), None);
        assert_eq!(d.pending(), 0);
    }
}
