//! The wire format of one frame on the virtual bus.

use crate::{CanFrame, FrameKind};
use iceoryx2::prelude::ZeroCopySend;

/// Flag bit in [`WireFrame::flags`]: 29-bit identifier.
pub const FLAG_EXTENDED: u8 = 1 << 0;
/// Flag bit in [`WireFrame::flags`]: remote transmission request.
pub const FLAG_REMOTE: u8 = 1 << 1;
/// Flag bit in [`WireFrame::flags`]: error frame ([`WireFrame::err_class`] holds the class).
pub const FLAG_ERROR: u8 = 1 << 2;

/// Number of 64-bit words a [`WireFrame`] occupies in a ring slot.
pub(crate) const WIRE_WORDS: usize = 6;

/// One frame as it sits in the bus's shared memory (48 bytes, `#[repr(C)]`, no pointers).
///
/// It is [`ZeroCopySend`], so the same type can also be carried by iceoryx2 services (a bus tap,
/// a logger). In the ring it is stored as six little-endian `u64` words under a per-slot
/// sequence lock (see [`super`] for the design).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("rig_can::vbus::WireFrame")]
pub struct WireFrame {
    /// Raw identifier (11 or 29 bits; 0 for error frames).
    pub raw_id: u32,
    /// SocketCAN error class bits of an error frame, else 0.
    pub err_class: u32,
    /// [`FLAG_EXTENDED`] | [`FLAG_REMOTE`] | [`FLAG_ERROR`].
    pub flags: u8,
    /// Data length code, 0..=8.
    pub dlc: u8,
    /// Reserved, zero.
    pub reserved: [u8; 6],
    /// Payload; bytes past `dlc` are zero.
    pub data: [u8; 8],
    /// Send timestamp in ns of the sender's [`rig_core::Clock`].
    pub timestamp_ns: u64,
    /// Position of this frame in the bus's total order (0, 1, 2, ... per bus).
    pub bus_seq: u64,
    /// Endpoint id of the sender (unique per bus, from 1).
    pub sender: u64,
}

impl WireFrame {
    /// Encodes a frame; `timestamp_ns`, `bus_seq` and `sender` are taken from the arguments /
    /// filled in by the bus.
    pub fn from_frame(frame: &CanFrame, timestamp_ns: u64, sender: u64) -> Self {
        let (flags, err_class) = match frame.kind() {
            FrameKind::Data => (0, 0),
            FrameKind::Remote => (FLAG_REMOTE, 0),
            FrameKind::Error(class) => (FLAG_ERROR, class),
        };
        let flags = flags
            | if frame.is_extended() {
                FLAG_EXTENDED
            } else {
                0
            };
        Self {
            raw_id: frame.raw_id(),
            err_class,
            flags,
            dlc: frame.dlc() as u8,
            reserved: [0; 6],
            data: frame.raw_data(),
            timestamp_ns,
            bus_seq: 0,
            sender,
        }
    }

    /// Decodes into a [`CanFrame`] stamped with [`Self::timestamp_ns`]; `None` if the fields
    /// are inconsistent (id out of range, dlc > 8, unknown flags).
    pub fn to_frame(&self) -> Option<CanFrame> {
        if self.flags & !(FLAG_EXTENDED | FLAG_REMOTE | FLAG_ERROR) != 0 {
            return None;
        }
        let kind = if self.flags & FLAG_ERROR != 0 {
            FrameKind::Error(self.err_class)
        } else if self.flags & FLAG_REMOTE != 0 {
            FrameKind::Remote
        } else {
            FrameKind::Data
        };
        CanFrame::from_raw_parts(
            self.raw_id,
            self.flags & FLAG_EXTENDED != 0,
            kind,
            self.dlc,
            self.data,
            self.timestamp_ns,
        )
    }

    pub(crate) fn to_words(self) -> [u64; WIRE_WORDS] {
        let mut w1 = [0u8; 8];
        w1[0] = self.flags;
        w1[1] = self.dlc;
        w1[2..].copy_from_slice(&self.reserved);
        [
            u64::from(self.raw_id) | (u64::from(self.err_class) << 32),
            u64::from_le_bytes(w1),
            u64::from_le_bytes(self.data),
            self.timestamp_ns,
            self.bus_seq,
            self.sender,
        ]
    }

    pub(crate) fn from_words(w: [u64; WIRE_WORDS]) -> Self {
        let w1 = w[1].to_le_bytes();
        let mut reserved = [0u8; 6];
        reserved.copy_from_slice(&w1[2..]);
        Self {
            raw_id: w[0] as u32,
            err_class: (w[0] >> 32) as u32,
            flags: w1[0],
            dlc: w1[1],
            reserved,
            data: w[2].to_le_bytes(),
            timestamp_ns: w[3],
            bus_seq: w[4],
            sender: w[5],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::{ExtendedId, Frame as _};

    #[test]
    fn round_trips_through_words() {
        let frames = [
            CanFrame::standard(0x123, &[1, 2, 3]).unwrap(),
            CanFrame::new(ExtendedId::new(0x1ABC_DEF0).unwrap(), &[9; 8]).unwrap(),
            CanFrame::new_remote(ExtendedId::new(0x55).unwrap(), 4).unwrap(),
            CanFrame::error_frame(0x40, [1, 2, 3, 4, 5, 6, 7, 8]),
        ];
        for f in frames {
            let mut w = WireFrame::from_frame(&f, 77, 3);
            w.bus_seq = 9;
            let back = WireFrame::from_words(w.to_words());
            assert_eq!(back, w);
            assert_eq!(back.to_frame().unwrap(), f.with_timestamp(77));
        }
        let mut bad = WireFrame::from_frame(&frames[0], 0, 1);
        bad.dlc = 9;
        assert!(bad.to_frame().is_none());
        bad.dlc = 1;
        bad.flags = 0x80;
        assert!(bad.to_frame().is_none());
    }
}
