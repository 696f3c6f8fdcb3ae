//! The one frame type every backend carries: a classic CAN frame (embedded-can 0.4's
//! [`Id`]), its payload, a receive timestamp, and whether it is an error frame.

use embedded_can::{ExtendedId, Id, StandardId};

/// SocketCAN error classes and controller details (linux/can/error.h), as carried in
/// [`FrameKind::Error`] and the error frame's payload.
pub mod error_class {
    /// `CAN_ERR_CRTL`: controller problems, details in data\[1\].
    pub const CRTL: u32 = 0x0000_0004;
    /// `CAN_ERR_BUSOFF`: the controller went bus-off.
    pub const BUSOFF: u32 = 0x0000_0040;
    /// `CAN_ERR_RESTARTED`: the controller restarted after bus-off.
    pub const RESTARTED: u32 = 0x0000_0100;
    /// `CAN_ERR_CRTL_RX_PASSIVE` (data\[1\]): the receive error counter reached error-passive.
    pub const CRTL_RX_PASSIVE: u8 = 0x10;
    /// `CAN_ERR_CRTL_TX_PASSIVE` (data\[1\]): the transmit error counter reached error-passive.
    pub const CRTL_TX_PASSIVE: u8 = 0x20;
    /// `CAN_ERR_CRTL_ACTIVE` (data\[1\]): the controller is back to error-active.
    pub const CRTL_ACTIVE: u8 = 0x40;
}

/// What an error frame says about the controller's state (ISO 11898-1 fault confinement).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControllerState {
    /// `CAN_ERR_BUSOFF`: the controller is bus-off (it neither sends nor acknowledges).
    pub bus_off: bool,
    /// `CAN_ERR_CRTL` with RX or TX passive: the controller is error-passive.
    pub error_passive: bool,
    /// `CAN_ERR_CRTL` with `CAN_ERR_CRTL_ACTIVE`: back to error-active.
    pub error_active: bool,
    /// `CAN_ERR_RESTARTED`: restarted after bus-off (error-active again).
    pub restarted: bool,
}

/// What kind of frame this is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameKind {
    /// A data frame.
    Data,
    /// A remote transmission request (no payload; `dlc` is the requested length).
    Remote,
    /// An error frame reported by the controller or the kernel; the value holds the
    /// SocketCAN error class bits (`CAN_ERR_*` in linux/can/error.h), the payload the details.
    Error(u32),
}

/// A classic CAN frame with a timestamp.
///
/// The timestamp is in nanoseconds of the clock the receiving endpoint uses: CLOCK_MONOTONIC
/// in real-time runs, simulated time in lock-step runs. A frame that has not been received yet
/// carries 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: Id,
    kind: FrameKind,
    dlc: u8,
    data: [u8; 8],
    /// Receive timestamp, ns.
    pub timestamp_ns: u64,
}

impl CanFrame {
    /// A data frame; `None` if `data` is longer than 8 bytes.
    pub fn data_frame(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Some(Self {
            id: id.into(),
            kind: FrameKind::Data,
            dlc: data.len() as u8,
            data: buf,
            timestamp_ns: 0,
        })
    }

    /// A data frame with a standard (11-bit) id; `None` if the id or length is out of range.
    pub fn standard(id: u16, data: &[u8]) -> Option<Self> {
        Self::data_frame(StandardId::new(id)?, data)
    }

    /// An error frame with SocketCAN error class bits and detail bytes.
    pub fn error_frame(class: u32, details: [u8; 8]) -> Self {
        Self {
            id: Id::Standard(StandardId::ZERO),
            kind: FrameKind::Error(class),
            dlc: 8,
            data: details,
            timestamp_ns: 0,
        }
    }

    /// The same frame with another timestamp.
    pub fn with_timestamp(mut self, timestamp_ns: u64) -> Self {
        self.timestamp_ns = timestamp_ns;
        self
    }

    /// Frame identifier.
    pub fn id(&self) -> Id {
        self.id
    }

    /// The raw identifier value (11 or 29 bits).
    pub fn raw_id(&self) -> u32 {
        match self.id {
            Id::Standard(s) => u32::from(s.as_raw()),
            Id::Extended(e) => e.as_raw(),
        }
    }

    /// `true` for a 29-bit identifier.
    pub fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    /// Data, remote or error frame.
    pub fn kind(&self) -> FrameKind {
        self.kind
    }

    /// `true` for an error frame.
    pub fn is_error(&self) -> bool {
        matches!(self.kind, FrameKind::Error(_))
    }

    /// The controller state an error frame reports; `None` for data and remote frames.
    pub fn controller_state(&self) -> Option<ControllerState> {
        let FrameKind::Error(class) = self.kind else {
            return None;
        };
        let crtl = if class & error_class::CRTL != 0 {
            self.data[1]
        } else {
            0
        };
        Some(ControllerState {
            bus_off: class & error_class::BUSOFF != 0,
            error_passive: crtl & (error_class::CRTL_RX_PASSIVE | error_class::CRTL_TX_PASSIVE)
                != 0,
            error_active: crtl & error_class::CRTL_ACTIVE != 0,
            restarted: class & error_class::RESTARTED != 0,
        })
    }

    /// Data length code, 0..=8.
    pub fn dlc(&self) -> usize {
        usize::from(self.dlc)
    }

    /// The payload (empty for remote frames).
    pub fn data(&self) -> &[u8] {
        match self.kind {
            FrameKind::Remote => &[],
            _ => &self.data[..usize::from(self.dlc)],
        }
    }

    /// Mutable access to the payload bytes (fault injection flips bits here).
    pub fn data_mut(&mut self) -> &mut [u8] {
        let n = usize::from(self.dlc);
        &mut self.data[..n]
    }

    /// Builds a frame from raw parts as carried by a transport; `None` if inconsistent
    /// (id out of range for its format, dlc > 8).
    pub fn from_raw_parts(
        raw_id: u32,
        extended: bool,
        kind: FrameKind,
        dlc: u8,
        data: [u8; 8],
        timestamp_ns: u64,
    ) -> Option<Self> {
        if dlc > 8 {
            return None;
        }
        let id = if extended {
            Id::Extended(ExtendedId::new(raw_id)?)
        } else {
            Id::Standard(StandardId::new(u16::try_from(raw_id).ok()?)?)
        };
        Some(Self {
            id,
            kind,
            dlc,
            data,
            timestamp_ns,
        })
    }

    /// The full 8-byte payload buffer (bytes past `dlc` are zero).
    pub fn raw_data(&self) -> [u8; 8] {
        self.data
    }
}

impl embedded_can::Frame for CanFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        Self::data_frame(id, data)
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        if dlc > 8 {
            return None;
        }
        Some(Self {
            id: id.into(),
            kind: FrameKind::Remote,
            dlc: dlc as u8,
            data: [0; 8],
            timestamp_ns: 0,
        })
    }

    fn is_extended(&self) -> bool {
        CanFrame::is_extended(self)
    }

    fn is_remote_frame(&self) -> bool {
        self.kind == FrameKind::Remote
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        usize::from(self.dlc)
    }

    fn data(&self) -> &[u8] {
        CanFrame::data(self)
    }
}

impl std::fmt::Display for CanFrame {
    /// candump style: `123#DEADBEEF`, `12345678#..`, `123#R`, error frames as `ERR#class`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.kind {
            FrameKind::Error(class) => write!(f, "ERR#{class:08X}")?,
            _ if self.is_extended() => write!(f, "{:08X}#", self.raw_id())?,
            _ => write!(f, "{:03X}#", self.raw_id())?,
        }
        match self.kind {
            FrameKind::Remote => write!(f, "R"),
            _ => {
                for b in self.data() {
                    write!(f, "{b:02X}")?;
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::Frame as _;

    #[test]
    fn data_frame_rejects_more_than_eight_bytes() {
        assert!(CanFrame::standard(0x100, &[0; 9]).is_none());
        assert!(
            CanFrame::standard(0x800, &[0; 1]).is_none(),
            "11-bit id out of range"
        );
        let f = CanFrame::standard(0x123, &[1, 2, 3]).unwrap();
        assert_eq!(f.dlc(), 3);
        assert_eq!(f.data(), &[1, 2, 3]);
        assert_eq!(f.to_string(), "123#010203");
    }

    #[test]
    fn error_frames_decode_the_controller_state() {
        use error_class::*;
        assert_eq!(
            CanFrame::standard(0x40, &[0, 0x30])
                .unwrap()
                .controller_state(),
            None
        );
        let s = CanFrame::error_frame(BUSOFF, [0; 8])
            .controller_state()
            .unwrap();
        assert!(s.bus_off && !s.error_passive && !s.restarted);
        let s = CanFrame::error_frame(CRTL, [0, CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0])
            .controller_state()
            .unwrap();
        assert!(s.error_passive && !s.bus_off);
        let s = CanFrame::error_frame(CRTL, [0, CRTL_RX_PASSIVE, 0, 0, 0, 0, 0, 0])
            .controller_state()
            .unwrap();
        assert!(s.error_passive);
        // data[1] means nothing without the CRTL class.
        let s = CanFrame::error_frame(RESTARTED, [0, 0x30, 0, 0, 0, 0, 0, 0])
            .controller_state()
            .unwrap();
        assert!(s.restarted && !s.error_passive);
        let s = CanFrame::error_frame(CRTL, [0, CRTL_ACTIVE, 0, 0, 0, 0, 0, 0])
            .controller_state()
            .unwrap();
        assert!(s.error_active && !s.error_passive);
    }

    #[test]
    fn remote_and_extended_frames() {
        let r = CanFrame::new_remote(ExtendedId::new(0x1234_5678).unwrap(), 4).unwrap();
        assert!(r.is_remote_frame() && r.is_extended());
        assert_eq!(r.data(), &[] as &[u8]);
        assert_eq!(r.to_string(), "12345678#R");
        assert!(
            CanFrame::from_raw_parts(0x2000_0000, true, FrameKind::Data, 0, [0; 8], 0).is_none()
        );
        assert!(CanFrame::from_raw_parts(0x7FF, false, FrameKind::Data, 9, [0; 8], 0).is_none());
    }
}
