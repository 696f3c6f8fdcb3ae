//! The kernel's SocketCAN (a raw `CAN_RAW` socket over socketcan 4.0's [`CanSocket`]):
//! can0 on the rig, vcan0 in tests.
//!
//! [`SocketCanBus::open`] first probes `socket(AF_CAN, SOCK_RAW, CAN_RAW)` so that a kernel
//! without SocketCAN ([`BusErrorKind::Unsupported`]) is told apart from a missing interface
//! ([`BusErrorKind::NotFound`]); socketcan's own open looks the interface up first and would
//! report ENODEV for both.
//!
//! Received frames carry the kernel's receive timestamp (`SO_TIMESTAMPNS`, taken on
//! CLOCK_REALTIME) converted to CLOCK_MONOTONIC, or the time of the read if the kernel gives
//! none; with [`SocketCanOptions::receive_clock`] (simulated time in lock-step runs on a vcan)
//! the time of the read on that clock. Kernel queue overflows (`SO_RXQ_OVFL`) are counted in [`BusStats::rx_lost`]. Error
//! frames are enabled (all classes by default) and arrive as [`CanFrame::error_frame`].

use crate::{BusError, BusErrorKind, BusStats, CanBus, CanFrame, FrameKind};
use rig_core::{Clock, monotonic_ns};
use socketcan::{CanSocket, EmbeddedFrame, Socket, SocketOptions};
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use socketcan::CanFilter;

/// `CAN_ERR_BUSOFF` (linux/can/error.h): the controller went bus-off.
pub const CAN_ERR_BUSOFF: u32 = crate::error_class::BUSOFF;
/// `CAN_ERR_RESTARTED` (linux/can/error.h): the controller restarted after bus-off.
pub const CAN_ERR_RESTARTED: u32 = crate::error_class::RESTARTED;
/// Every error class (`CAN_ERR_MASK`).
pub const CAN_ERR_MASK: u32 = 0x1FFF_FFFF;

/// Error of the SocketCAN backend.
#[derive(Debug, thiserror::Error)]
pub enum SocketCanError {
    /// `socket(AF_CAN)` failed with EAFNOSUPPORT: the kernel has no SocketCAN.
    #[error(
        "this kernel has no SocketCAN (socket(AF_CAN) failed: EAFNOSUPPORT); load the can/can-raw modules or use a kernel with CONFIG_CAN, or use the virtual bus (bus.backend = \"virtual\")"
    )]
    NoSocketCan,
    /// `socket(AF_CAN, SOCK_RAW, CAN_RAW)` failed with EPROTONOSUPPORT: `can` is there but
    /// `can-raw` is not.
    #[error(
        "this kernel has SocketCAN but no raw CAN protocol (socket(AF_CAN, SOCK_RAW, CAN_RAW) failed: EPROTONOSUPPORT); load the can-raw module, or use the virtual bus (bus.backend = \"virtual\")"
    )]
    NoCanRaw,
    /// The interface does not exist (ENODEV).
    #[error(
        "no CAN interface '{iface}' (ENODEV): create it with `ip link add dev {iface} type vcan && ip link set up {iface}`, or check the name"
    )]
    NoInterface {
        /// The interface name asked for.
        iface: String,
    },
    /// The interface is down (ENETDOWN).
    #[error("CAN interface '{iface}' is down (ENETDOWN): `ip link set up {iface}`")]
    InterfaceDown {
        /// The interface name.
        iface: String,
    },
    /// The controller is bus-off (an error frame said so, and a send failed).
    #[error("CAN interface '{iface}' is bus-off: {source}")]
    BusOff {
        /// The interface name.
        iface: String,
        /// The failure of the send.
        source: io::Error,
    },
    /// The transmit queue is full (ENOBUFS / EAGAIN); the frame was not sent.
    #[error("transmit queue of CAN interface '{iface}' is full; frame not sent")]
    TxQueueFull {
        /// The interface name.
        iface: String,
    },
    /// The frame cannot be sent on a raw classic CAN socket.
    #[error("cannot send {frame} on SocketCAN: {reason}")]
    InvalidFrame {
        /// The frame, candump style.
        frame: String,
        /// Why.
        reason: &'static str,
    },
    /// Any other operating-system failure.
    #[error("{op} on CAN interface '{iface}' failed: {source}")]
    Io {
        /// The interface name.
        iface: String,
        /// What was being done.
        op: &'static str,
        /// The OS error.
        source: io::Error,
    },
}

impl SocketCanError {
    /// The backend-independent kind of this error (also [`BusError::kind`]).
    pub fn kind(&self) -> BusErrorKind {
        match self {
            Self::NoSocketCan | Self::NoCanRaw => BusErrorKind::Unsupported,
            Self::NoInterface { .. } => BusErrorKind::NotFound,
            Self::InterfaceDown { .. } => BusErrorKind::Disconnected,
            Self::BusOff { .. } => BusErrorKind::BusOff,
            Self::TxQueueFull { .. } => BusErrorKind::WouldBlock,
            Self::InvalidFrame { .. } => BusErrorKind::InvalidFrame,
            Self::Io { source, .. } => match source.raw_os_error() {
                Some(libc::ENODEV | libc::ENXIO | libc::ENETDOWN) => BusErrorKind::Disconnected,
                Some(libc::EAFNOSUPPORT) => BusErrorKind::Unsupported,
                _ => BusErrorKind::Io,
            },
        }
    }
}

impl BusError for SocketCanError {
    fn kind(&self) -> BusErrorKind {
        SocketCanError::kind(self)
    }
}

/// How to open a SocketCAN endpoint.
#[derive(Debug, Clone)]
pub struct SocketCanOptions {
    /// Receive the frames this socket sends (`CAN_RAW_RECV_OWN_MSGS`). Default off: like every
    /// [`CanBus`] endpoint, one does not see its own frames unless it asks to.
    pub receive_own: bool,
    /// Other sockets on this host see our frames (`CAN_RAW_LOOPBACK`). Default on, as in the
    /// kernel; turning it off hides our frames from other local processes.
    pub loopback: bool,
    /// Receive filters; `None` accepts every frame (the kernel default).
    pub filters: Option<Vec<CanFilter>>,
    /// Error classes to receive as error frames (`CAN_RAW_ERR_FILTER`); default all.
    pub error_mask: u32,
    /// Ask the kernel for receive timestamps (`SO_TIMESTAMPNS`). Default on.
    pub kernel_timestamps: bool,
    /// Stamp every received frame with this clock's time of the read instead of the kernel's
    /// receive time. For lock-step runs on a vcan: a kernel frame carries no sender time,
    /// the kernel stamps it on the wall clock, and the run's time is simulated. The
    /// virtual bus stamps a frame with its sender's simulated time; in lock-step a service
    /// reads the frames it uses in the step they were sent in, so both give the same
    /// times. Default `None`.
    pub receive_clock: Option<ReceiveClock>,
}

/// A clock for [`SocketCanOptions::receive_clock`].
#[derive(Clone)]
pub struct ReceiveClock(pub Arc<dyn Clock>);

impl std::fmt::Debug for ReceiveClock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ReceiveClock(simulated: {})", self.0.is_simulated())
    }
}

impl Default for SocketCanOptions {
    fn default() -> Self {
        Self {
            receive_own: false,
            loopback: true,
            filters: None,
            error_mask: CAN_ERR_MASK,
            kernel_timestamps: true,
            receive_clock: None,
        }
    }
}

/// One endpoint on a kernel CAN interface.
#[derive(Debug)]
pub struct SocketCanBus {
    socket: CanSocket,
    iface: String,
    stats: BusStats,
    kernel_timestamps: bool,
    /// Last SO_RXQ_OVFL counter seen.
    drops_seen: Option<u32>,
    bus_off: bool,
    receive_clock: Option<ReceiveClock>,
}

/// Probes whether this kernel can open a raw CAN socket.
pub fn probe_socketcan() -> Result<(), SocketCanError> {
    // SAFETY: plain socket(2) call with constant arguments.
    let fd = unsafe {
        libc::socket(
            libc::AF_CAN,
            libc::SOCK_RAW | libc::SOCK_CLOEXEC,
            libc::CAN_RAW,
        )
    };
    if fd < 0 {
        let err = io::Error::last_os_error();
        return Err(match err.raw_os_error() {
            Some(libc::EAFNOSUPPORT) => SocketCanError::NoSocketCan,
            Some(libc::EPROTONOSUPPORT) => SocketCanError::NoCanRaw,
            _ => SocketCanError::Io {
                iface: String::new(),
                op: "socket(AF_CAN, SOCK_RAW, CAN_RAW)",
                source: err,
            },
        });
    }
    // SAFETY: `fd` is a fresh descriptor we own; OwnedFd closes it on drop.
    drop(unsafe { OwnedFd::from_raw_fd(fd) });
    Ok(())
}

impl SocketCanBus {
    /// Opens `iface` (e.g. `"can0"`, `"vcan0"`) with the default [`SocketCanOptions`].
    pub fn open(iface: &str) -> Result<Self, SocketCanError> {
        Self::open_with(iface, &SocketCanOptions::default())
    }

    /// Opens `iface` with the given options.
    ///
    /// Fails with [`BusErrorKind::Unsupported`] on a kernel without SocketCAN and with
    /// [`BusErrorKind::NotFound`] for a missing interface; the messages say what to do.
    pub fn open_with(iface: &str, options: &SocketCanOptions) -> Result<Self, SocketCanError> {
        probe_socketcan()?;
        let io_err = |op: &'static str| {
            let iface = iface.to_string();
            move |source: io::Error| SocketCanError::Io { iface, op, source }
        };
        let socket = CanSocket::open(iface).map_err(|e| match e.raw_os_error() {
            Some(libc::ENODEV) => SocketCanError::NoInterface {
                iface: iface.to_string(),
            },
            Some(libc::ENETDOWN) => SocketCanError::InterfaceDown {
                iface: iface.to_string(),
            },
            Some(libc::EAFNOSUPPORT) => SocketCanError::NoSocketCan,
            _ => SocketCanError::Io {
                iface: iface.to_string(),
                op: "open",
                source: e,
            },
        })?;
        socket
            .set_recv_own_msgs(options.receive_own)
            .map_err(io_err("setting CAN_RAW_RECV_OWN_MSGS"))?;
        socket
            .set_loopback(options.loopback)
            .map_err(io_err("setting CAN_RAW_LOOPBACK"))?;
        if let Some(filters) = &options.filters {
            socket
                .set_filters(filters)
                .map_err(io_err("setting CAN_RAW_FILTER"))?;
        }
        socket
            .set_error_mask(options.error_mask & CAN_ERR_MASK)
            .map_err(io_err("setting CAN_RAW_ERR_FILTER"))?;
        let kernel_timestamps =
            options.kernel_timestamps && socket.set_recv_timestamp(true).is_ok();
        // The overflow counter is best effort: without it rx_lost stays 0.
        let _ = socket.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RXQ_OVFL, 1);
        socket
            .set_nonblocking(true)
            .map_err(io_err("setting O_NONBLOCK"))?;
        Ok(Self {
            socket,
            iface: iface.to_string(),
            stats: BusStats::default(),
            kernel_timestamps,
            drops_seen: None,
            bus_off: false,
            receive_clock: options.receive_clock.clone(),
        })
    }

    /// The interface name.
    pub fn interface(&self) -> &str {
        &self.iface
    }

    /// Replaces the receive filters (an empty slice drops every data frame).
    pub fn set_filters(&mut self, filters: &[CanFilter]) -> Result<(), SocketCanError> {
        self.socket
            .set_filters(filters)
            .map_err(|source| self.io("setting CAN_RAW_FILTER", source))
    }

    /// Accepts every frame again.
    pub fn clear_filters(&mut self) -> Result<(), SocketCanError> {
        self.socket
            .set_filter_accept_all()
            .map_err(|source| self.io("setting CAN_RAW_FILTER", source))
    }

    /// Sets which error classes arrive as error frames (0 = none).
    pub fn set_error_mask(&mut self, mask: u32) -> Result<(), SocketCanError> {
        self.socket
            .set_error_mask(mask & CAN_ERR_MASK)
            .map_err(|source| self.io("setting CAN_RAW_ERR_FILTER", source))
    }

    /// Whether frames carry kernel receive timestamps.
    pub fn has_kernel_timestamps(&self) -> bool {
        self.kernel_timestamps
    }

    /// `true` after an error frame reported bus-off, until one reports the restart.
    pub fn is_bus_off(&self) -> bool {
        self.bus_off
    }

    fn io(&self, op: &'static str, source: io::Error) -> SocketCanError {
        match source.raw_os_error() {
            Some(libc::ENETDOWN) => SocketCanError::InterfaceDown {
                iface: self.iface.clone(),
            },
            _ => SocketCanError::Io {
                iface: self.iface.clone(),
                op,
                source,
            },
        }
    }

    /// One non-blocking read: `Ok(None)` if nothing is queued.
    fn read_one(&mut self) -> Result<Option<CanFrame>, SocketCanError> {
        let mut raw: libc::can_frame = can_frame_zeroed();
        let (n, ts, drops) = match recvmsg_frame(self.socket.as_raw_fd(), &mut raw) {
            Ok(r) => r,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => return Ok(None),
            Err(e) => return Err(self.io("read", e)),
        };
        if let Some(d) = drops {
            let prev = self.drops_seen.unwrap_or(0);
            self.stats.rx_lost += u64::from(d.wrapping_sub(prev));
            self.drops_seen = Some(d);
        }
        if n != std::mem::size_of::<libc::can_frame>() {
            // A CAN FD frame (not enabled on this socket) or a short read: not ours to carry.
            self.stats.rx_lost += 1;
            return Ok(None);
        }
        let timestamp_ns = match (&self.receive_clock, ts) {
            (Some(clock), _) => clock.0.now_ns(),
            (None, Some(rt_ns)) => realtime_to_monotonic(rt_ns, monotonic_ns()),
            (None, None) => monotonic_ns(),
        };
        let Some(frame) = from_raw(&raw) else {
            self.stats.rx_lost += 1;
            return Ok(None);
        };
        if let FrameKind::Error(class) = frame.kind() {
            if class & CAN_ERR_BUSOFF != 0 {
                self.bus_off = true;
            }
            if class & CAN_ERR_RESTARTED != 0 {
                self.bus_off = false;
            }
        }
        self.stats.rx_frames += 1;
        Ok(Some(frame.with_timestamp(timestamp_ns)))
    }
}

fn can_frame_zeroed() -> libc::can_frame {
    // SAFETY: can_frame is plain old data; all-zero is a valid value.
    unsafe { std::mem::zeroed() }
}

/// Converts a raw kernel frame; `None` if inconsistent.
fn from_raw(raw: &libc::can_frame) -> Option<CanFrame> {
    let id = raw.can_id;
    if id & libc::CAN_ERR_FLAG != 0 {
        return Some(CanFrame::error_frame(id & CAN_ERR_MASK, raw.data));
    }
    let extended = id & libc::CAN_EFF_FLAG != 0;
    let raw_id = if extended {
        id & libc::CAN_EFF_MASK
    } else {
        id & libc::CAN_SFF_MASK
    };
    let dlc = raw.can_dlc.min(8);
    if id & libc::CAN_RTR_FLAG != 0 {
        return CanFrame::from_raw_parts(raw_id, extended, FrameKind::Remote, dlc, [0; 8], 0);
    }
    let mut data = [0u8; 8];
    data[..usize::from(dlc)].copy_from_slice(&raw.data[..usize::from(dlc)]);
    CanFrame::from_raw_parts(raw_id, extended, FrameKind::Data, dlc, data, 0)
}

/// Maps a CLOCK_REALTIME instant (ns) to CLOCK_MONOTONIC, given monotonic now.
fn realtime_to_monotonic(rt_ns: u64, now_mono: u64) -> u64 {
    let now_rt = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
    let age = now_rt.saturating_sub(rt_ns);
    now_mono.saturating_sub(age)
}

/// `recvmsg` of one classic frame with the `SO_TIMESTAMPNS` (ns since the epoch) and
/// `SO_RXQ_OVFL` (cumulative drop count) control messages.
fn recvmsg_frame(
    fd: i32,
    frame: &mut libc::can_frame,
) -> io::Result<(usize, Option<u64>, Option<u32>)> {
    #[repr(C, align(8))]
    struct Ctrl([u8; 256]);
    let mut ctrl = Ctrl([0; 256]);
    let mut iov = libc::iovec {
        iov_base: (frame as *mut libc::can_frame).cast(),
        iov_len: std::mem::size_of::<libc::can_frame>(),
    };
    // SAFETY: msghdr is plain old data; all-zero is a valid (empty) value.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = ctrl.0.as_mut_ptr().cast();
    msg.msg_controllen = ctrl.0.len() as _;
    // SAFETY: `msg` points at a live iovec over `frame` and at `ctrl`, both outliving the call.
    let n = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_DONTWAIT) };
    if n < 0 {
        return Err(io::Error::last_os_error());
    }
    let mut ts = None;
    let mut drops = None;
    // SAFETY: the CMSG_* macros walk the control buffer the kernel filled, bounded by
    // msg_controllen; payloads are read unaligned and only when long enough.
    unsafe {
        let mut cmsg = libc::CMSG_FIRSTHDR(&msg);
        while !cmsg.is_null() {
            let hdr = &*cmsg;
            let len = hdr.cmsg_len as usize;
            let data = libc::CMSG_DATA(cmsg);
            if hdr.cmsg_level == libc::SOL_SOCKET {
                if hdr.cmsg_type == libc::SO_TIMESTAMPNS
                    && len >= libc::CMSG_LEN(std::mem::size_of::<libc::timespec>() as u32) as usize
                {
                    let t = std::ptr::read_unaligned(data.cast::<libc::timespec>());
                    if t.tv_sec >= 0 && t.tv_nsec >= 0 {
                        ts = Some((t.tv_sec as u64) * 1_000_000_000 + t.tv_nsec as u64);
                    }
                } else if hdr.cmsg_type == libc::SO_RXQ_OVFL
                    && len >= libc::CMSG_LEN(std::mem::size_of::<u32>() as u32) as usize
                {
                    drops = Some(std::ptr::read_unaligned(data.cast::<u32>()));
                }
            }
            cmsg = libc::CMSG_NXTHDR(&msg, cmsg);
        }
    }
    Ok((n as usize, ts, drops))
}

/// Waits until `fd` is readable or `timeout` passed; `Ok(false)` on timeout.
pub(crate) fn wait_readable(fd: i32, timeout: Duration) -> io::Result<bool> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let ts = libc::timespec {
            tv_sec: left.as_secs().min(i32::MAX as u64) as libc::time_t,
            tv_nsec: libc::c_long::from(left.subsec_nanos() as i32),
        };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd and a valid timespec, both live for the call.
        let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        if r < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e);
        }
        // POLLERR/POLLHUP also count as readable: the read reports what happened.
        return Ok(r > 0);
    }
}

impl CanBus for SocketCanBus {
    type Error = SocketCanError;

    fn send(&mut self, frame: &CanFrame) -> Result<(), SocketCanError> {
        let out = match frame.kind() {
            FrameKind::Data => socketcan::CanFrame::new(frame.id(), frame.data()),
            FrameKind::Remote => socketcan::CanFrame::new_remote(frame.id(), frame.dlc()),
            FrameKind::Error(_) => {
                self.stats.tx_errors += 1;
                return Err(SocketCanError::InvalidFrame {
                    frame: frame.to_string(),
                    reason: "error frames come from the controller and cannot be sent",
                });
            }
        };
        let Some(out) = out else {
            self.stats.tx_errors += 1;
            return Err(SocketCanError::InvalidFrame {
                frame: frame.to_string(),
                reason: "not a valid classic CAN frame",
            });
        };
        match self.socket.write_frame(&out) {
            Ok(()) => {
                self.stats.tx_frames += 1;
                Ok(())
            }
            Err(e) => {
                self.stats.tx_errors += 1;
                Err(match e.raw_os_error() {
                    _ if self.bus_off => SocketCanError::BusOff {
                        iface: self.iface.clone(),
                        source: e,
                    },
                    Some(libc::ENOBUFS | libc::EAGAIN) => SocketCanError::TxQueueFull {
                        iface: self.iface.clone(),
                    },
                    _ => self.io("write", e),
                })
            }
        }
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, SocketCanError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.read_one()? {
                return Ok(Some(f));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            let readable =
                wait_readable(self.socket.as_raw_fd(), left).map_err(|e| self.io("poll", e))?;
            if !readable {
                return Ok(None);
            }
        }
    }

    fn stats(&self) -> BusStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_frames_convert() {
        let mut raw = can_frame_zeroed();
        raw.can_id = 0x123;
        raw.can_dlc = 2;
        raw.data = [1, 2, 3, 0, 0, 0, 0, 0];
        let f = from_raw(&raw).unwrap();
        assert_eq!(f.to_string(), "123#0102");
        raw.can_id = 0x1234_5678 | libc::CAN_EFF_FLAG;
        assert_eq!(from_raw(&raw).unwrap().to_string(), "12345678#0102");
        raw.can_id = libc::CAN_ERR_FLAG | CAN_ERR_BUSOFF;
        let e = from_raw(&raw).unwrap();
        assert_eq!(e.kind(), FrameKind::Error(CAN_ERR_BUSOFF));
        assert_eq!(e.data(), &[1, 2, 3, 0, 0, 0, 0, 0]);
        raw.can_id = 0x7FF | libc::CAN_RTR_FLAG;
        assert_eq!(from_raw(&raw).unwrap().to_string(), "7FF#R");
    }

    #[test]
    fn realtime_maps_into_the_past_of_monotonic() {
        let now_rt = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        let mono = monotonic_ns();
        let t = realtime_to_monotonic(now_rt - 5_000_000, mono);
        assert!(t <= mono - 4_000_000 && t >= mono - 50_000_000);
    }
}
