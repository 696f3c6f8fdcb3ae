//! End-to-end protection in the style of AUTOSAR E2E profile 1.
//!
//! Layout of every protected frame: byte 0 is the CRC, the low nibble of byte 1 is a 4-bit alive
//! counter 0..=14 (15 is never sent; 14 wraps to 0). The CRC is CRC-8 SAE J1850
//! (polynomial 0x1D, initial value 0xFF, final xor 0xFF, no reflection; check value of
//! `"123456789"` = 0x4B), computed in one pass over the data id as two bytes (low, then high;
//! the data id is the frame's 11-bit CAN id) followed by payload bytes 1..DLC-1. "Style": the
//! byte layout and algorithm follow profile 1 (CRC at offset 0, counter at bit offset 8, data-id
//! mode "both bytes"), but the CRC is one plain J1850 pass rather than the AUTOSAR library's
//! chained calls, so it is not bit-compatible with an AUTOSAR E2E library.
//!
//! The sender keeps one [`CounterGen`] per stream; the receiver keeps one [`Checker`] per
//! stream and gets a [`Verdict`] per frame. Timeouts (no frame at all) are the caller's to
//! decide; after one, call [`Checker::reset`] so the next frame counts as [`Verdict::Initial`].

/// CRC-8 SAE J1850 polynomial.
pub const CRC8_POLY: u8 = 0x1D;
/// CRC-8 SAE J1850 initial value.
pub const CRC8_INIT: u8 = 0xFF;
/// CRC-8 SAE J1850 final xor.
pub const CRC8_XOR_OUT: u8 = 0xFF;
/// Byte offset of the CRC in a protected frame.
pub const CRC_BYTE: usize = 0;
/// Byte holding the alive counter (in its low nibble).
pub const COUNTER_BYTE: usize = 1;
/// Default largest accepted counter jump (jump − 1 frames lost). Tie it to the stream's
/// timeout; for the motor command, rig-config's `nodes.motor_watchdog_cycles` is the natural
/// choice.
pub const DEFAULT_MAX_DELTA: u8 = 5;

const CRC8_TABLE: [u8; 256] = {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ CRC8_POLY
            } else {
                c << 1
            };
            bit += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
};

fn crc8_update(mut crc: u8, bytes: &[u8]) -> u8 {
    for &b in bytes {
        crc = CRC8_TABLE[usize::from(crc ^ b)];
    }
    crc
}

/// Plain CRC-8 SAE J1850 of `bytes` (init 0xFF, xor-out 0xFF).
pub fn crc8_j1850(bytes: &[u8]) -> u8 {
    crc8_update(CRC8_INIT, bytes) ^ CRC8_XOR_OUT
}

/// The E2E CRC of a protected frame: over `[id low byte, id high byte]` and `payload[1..]`
/// (byte 0, the CRC itself, is skipped). An empty payload gives the CRC of the data id alone.
pub fn e2e_crc(data_id: u16, payload: &[u8]) -> u8 {
    let [lo, hi] = data_id.to_le_bytes();
    let crc = crc8_update(CRC8_INIT, &[lo, hi]);
    let rest = payload.get(1..).unwrap_or(&[]);
    crc8_update(crc, rest) ^ CRC8_XOR_OUT
}

/// Writes the alive counter into the low nibble of byte 1 (keeping the high nibble), then the
/// CRC into byte 0. Payloads shorter than 2 bytes are left alone.
pub fn protect(data_id: u16, payload: &mut [u8], counter: AliveCounter) {
    if payload.len() < 2 {
        return;
    }
    payload[COUNTER_BYTE] = (payload[COUNTER_BYTE] & 0xF0) | counter.value();
    payload[CRC_BYTE] = e2e_crc(data_id, payload);
}

/// `true` if byte 0 of `payload` is the E2E CRC of it under `data_id`.
pub fn crc_ok(data_id: u16, payload: &[u8]) -> bool {
    match payload.first() {
        Some(&crc) if payload.len() >= 2 => crc == e2e_crc(data_id, payload),
        _ => false,
    }
}

/// The raw 4-bit counter nibble of a protected payload (0..=15; 15 is invalid).
pub fn raw_counter(payload: &[u8]) -> Option<u8> {
    payload.get(COUNTER_BYTE).map(|b| b & 0x0F)
}

/// A 4-bit alive counter value, 0..=14.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct AliveCounter(u8);

impl AliveCounter {
    /// The number of distinct values (the counter counts modulo 15).
    pub const MODULUS: u8 = 15;
    /// The largest value.
    pub const MAX: AliveCounter = AliveCounter(14);
    /// Zero.
    pub const ZERO: AliveCounter = AliveCounter(0);

    /// A counter of value `v`, or `None` if `v > 14`.
    pub const fn new(v: u8) -> Option<AliveCounter> {
        if v < Self::MODULUS {
            Some(AliveCounter(v))
        } else {
            None
        }
    }

    /// `v` modulo 15 (never fails).
    pub const fn wrapping(v: u8) -> AliveCounter {
        AliveCounter(v % Self::MODULUS)
    }

    /// The value, 0..=14.
    pub const fn value(self) -> u8 {
        self.0
    }

    /// The following value: 14 wraps to 0.
    #[must_use]
    pub const fn succ(self) -> AliveCounter {
        AliveCounter((self.0 + 1) % Self::MODULUS)
    }

    /// How far `self` is ahead of `earlier`, modulo 15 (0..=14).
    pub const fn delta_from(self, earlier: AliveCounter) -> u8 {
        (self.0 + Self::MODULUS - earlier.0) % Self::MODULUS
    }
}

/// The sender side: one per stream, yields 0, 1, ..., 14, 0, ...
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CounterGen {
    next: AliveCounter,
}

impl CounterGen {
    /// Starts at 0.
    pub const fn new() -> CounterGen {
        CounterGen {
            next: AliveCounter::ZERO,
        }
    }

    /// Returns the counter for the frame about to be sent and advances.
    pub fn tick(&mut self) -> AliveCounter {
        let c = self.next;
        self.next = c.succ();
        c
    }

    /// The value the next [`tick`](Self::tick) returns.
    pub const fn peek(&self) -> AliveCounter {
        self.next
    }
}

/// The receiver's verdict on one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Verdict {
    /// CRC good, first frame since [`Checker::new`] / [`Checker::reset`]: accepted, it
    /// becomes the sequence reference.
    Initial,
    /// CRC good, counter advanced by exactly 1.
    Ok,
    /// CRC good, counter advanced by 2..=max_delta: accepted, this many frames were lost.
    OkLost(u8),
    /// CRC good, counter unchanged: a repeated (stale) frame; reject its data.
    Repeated,
    /// CRC good, counter jumped by more than max_delta (or is the invalid value 15): reject
    /// its data. The frame becomes the new reference, so the stream resynchronises on the
    /// next frame.
    WrongSequence,
    /// CRC bad under this stream's data id and under every other known data id.
    CrcError,
    /// CRC bad under this stream's data id but good under another message's: a misrouted
    /// frame (for example one delivered to the wrong subscriber).
    WrongId {
        /// The data id the frame's CRC was computed with.
        data_id: u16,
    },
}

impl Verdict {
    /// `true` if the frame's data may be used (Initial, Ok, OkLost).
    pub const fn is_usable(self) -> bool {
        matches!(self, Verdict::Initial | Verdict::Ok | Verdict::OkLost(_))
    }
}

/// How often each verdict was given (saturating counts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VerdictCounts {
    /// [`Verdict::Initial`].
    pub initial: u32,
    /// [`Verdict::Ok`].
    pub ok: u32,
    /// [`Verdict::OkLost`] frames.
    pub ok_lost: u32,
    /// Sum of the lost-frame counts of all [`Verdict::OkLost`].
    pub frames_lost: u32,
    /// [`Verdict::Repeated`].
    pub repeated: u32,
    /// [`Verdict::WrongSequence`].
    pub wrong_sequence: u32,
    /// [`Verdict::CrcError`].
    pub crc_error: u32,
    /// [`Verdict::WrongId`].
    pub wrong_id: u32,
}

impl VerdictCounts {
    /// Frames checked in total.
    pub const fn total(&self) -> u32 {
        self.initial
            .saturating_add(self.ok)
            .saturating_add(self.ok_lost)
            .saturating_add(self.repeated)
            .saturating_add(self.wrong_sequence)
            .saturating_add(self.crc_error)
            .saturating_add(self.wrong_id)
    }

    /// Frames whose data was rejected (everything but Initial, Ok and OkLost).
    pub const fn rejected(&self) -> u32 {
        self.repeated
            .saturating_add(self.wrong_sequence)
            .saturating_add(self.crc_error)
            .saturating_add(self.wrong_id)
    }

    fn record(&mut self, v: Verdict) {
        let slot = match v {
            Verdict::Initial => &mut self.initial,
            Verdict::Ok => &mut self.ok,
            Verdict::OkLost(n) => {
                self.frames_lost = self.frames_lost.saturating_add(u32::from(n));
                &mut self.ok_lost
            }
            Verdict::Repeated => &mut self.repeated,
            Verdict::WrongSequence => &mut self.wrong_sequence,
            Verdict::CrcError => &mut self.crc_error,
            Verdict::WrongId { .. } => &mut self.wrong_id,
        };
        *slot = slot.saturating_add(1);
    }
}

/// The receiver side of one stream: checks CRC, data id and alive counter of each frame.
/// Pure state machine, no allocation, no clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Checker {
    data_id: u16,
    max_delta: u8,
    last: Option<AliveCounter>,
    other_ids: &'static [u16],
    counts: VerdictCounts,
}

impl Checker {
    /// A checker for the stream with this data id (its CAN id). `max_delta` is the largest
    /// accepted counter jump, clamped to 1..=14 (1 = no frame may be lost). Misrouting is
    /// detected against every protected id of this protocol ([`crate::spec::E2E_DATA_IDS`]).
    pub const fn new(data_id: u16, max_delta: u8) -> Checker {
        Checker::with_other_ids(data_id, max_delta, &crate::spec::E2E_DATA_IDS)
    }

    /// Like [`new`](Self::new), with another list of data ids to recognise misrouted frames by.
    pub const fn with_other_ids(data_id: u16, max_delta: u8, other_ids: &'static [u16]) -> Checker {
        let max_delta = if max_delta < 1 {
            1
        } else if max_delta > 14 {
            14
        } else {
            max_delta
        };
        Checker {
            data_id,
            max_delta,
            last: None,
            other_ids,
            counts: VerdictCounts {
                initial: 0,
                ok: 0,
                ok_lost: 0,
                frames_lost: 0,
                repeated: 0,
                wrong_sequence: 0,
                crc_error: 0,
                wrong_id: 0,
            },
        }
    }

    /// The stream's data id.
    pub const fn data_id(&self) -> u16 {
        self.data_id
    }

    /// The largest accepted counter jump.
    pub const fn max_delta(&self) -> u8 {
        self.max_delta
    }

    /// The counter of the last CRC-good frame, if any since the last reset.
    pub const fn last_counter(&self) -> Option<AliveCounter> {
        self.last
    }

    /// Counts of every verdict given so far.
    pub const fn counts(&self) -> &VerdictCounts {
        &self.counts
    }

    /// Forgets the sequence reference (call after the caller's timeout): the next good frame
    /// is [`Verdict::Initial`]. The counts are kept.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Checks one frame's payload (all DLC bytes), records and returns the verdict.
    pub fn check(&mut self, payload: &[u8]) -> Verdict {
        let v = self.judge(payload);
        self.counts.record(v);
        v
    }

    fn judge(&mut self, payload: &[u8]) -> Verdict {
        if !crc_ok(self.data_id, payload) {
            return match self
                .other_ids
                .iter()
                .copied()
                .find(|&id| id != self.data_id && crc_ok(id, payload))
            {
                Some(data_id) => Verdict::WrongId { data_id },
                None => Verdict::CrcError,
            };
        }
        let Some(counter) = raw_counter(payload).and_then(AliveCounter::new) else {
            return Verdict::WrongSequence;
        };
        let Some(last) = self.last else {
            self.last = Some(counter);
            return Verdict::Initial;
        };
        let delta = counter.delta_from(last);
        if delta == 0 {
            return Verdict::Repeated;
        }
        self.last = Some(counter);
        if delta == 1 {
            Verdict::Ok
        } else if delta <= self.max_delta {
            Verdict::OkLost(delta - 1)
        } else {
            Verdict::WrongSequence
        }
    }
}
