//! The bus abstraction, modelled on embedded-can: one small trait, an error type per backend
//! with a [`BusError::kind`], and a receive with a timeout (which embedded-can's blocking
//! trait lacks, and which a host process needs to detect stale signals).

use crate::CanFrame;
use std::time::Duration;

/// What went wrong, independent of the backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum BusErrorKind {
    /// The host cannot do this at all (e.g. the kernel has no SocketCAN: EAFNOSUPPORT).
    Unsupported,
    /// The named interface, bus or server does not exist.
    NotFound,
    /// The peer went away (server closed the connection, interface went down).
    Disconnected,
    /// The controller is bus-off; nothing can be sent until it recovers.
    BusOff,
    /// The transmit queue is full; the frame was not sent.
    WouldBlock,
    /// The frame cannot be carried by this backend (e.g. CAN FD, an error frame to send).
    InvalidFrame,
    /// The peer spoke the protocol wrongly (socketcand).
    Protocol,
    /// Any other operating-system or IPC failure.
    Io,
}

/// Error of one backend; every backend error can say what kind of failure it is.
pub trait BusError: std::error::Error + Send + Sync + 'static {
    /// The backend-independent kind of this error.
    fn kind(&self) -> BusErrorKind;
}

/// Counters every endpoint keeps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames this endpoint sent.
    pub tx_frames: u64,
    /// Frames this endpoint received.
    pub rx_frames: u64,
    /// Frames lost before this endpoint read them (slow reader, kernel queue overflow).
    pub rx_lost: u64,
    /// Frames this endpoint could not send.
    pub tx_errors: u64,
}

/// One endpoint on a CAN bus.
///
/// Semantics every backend keeps (those of a kernel vcan): every other endpoint on the bus
/// receives every frame, in send order; an endpoint does not receive its own frames unless it
/// asked to; a reader that falls behind loses frames (counted in [`BusStats::rx_lost`]) and
/// never blocks the bus.
pub trait CanBus {
    /// The backend's error.
    type Error: BusError;

    /// Puts a frame on the bus.
    fn send(&mut self, frame: &CanFrame) -> Result<(), Self::Error>;

    /// Waits at most `timeout` for the next frame; `Ok(None)` if none came in time.
    /// A zero timeout polls.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, Self::Error>;

    /// The next frame if one is waiting, without blocking.
    fn try_recv(&mut self) -> Result<Option<CanFrame>, Self::Error> {
        self.recv_timeout(Duration::ZERO)
    }

    /// This endpoint's counters.
    fn stats(&self) -> BusStats;
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    type Error = B::Error;
    fn send(&mut self, frame: &CanFrame) -> Result<(), Self::Error> {
        (**self).send(frame)
    }
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, Self::Error> {
        (**self).recv_timeout(timeout)
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, Self::Error> {
        (**self).try_recv()
    }
    fn stats(&self) -> BusStats {
        (**self).stats()
    }
}
