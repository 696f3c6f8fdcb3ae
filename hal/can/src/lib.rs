//! CAN for the steering rig: one frame type ([`CanFrame`]), one small bus trait ([`CanBus`],
//! modelled on embedded-can, with a receive timeout), and its backends:
//!
//! - [`socketcan`]: the kernel's SocketCAN (can0 on the rig, vcan0 in tests);
//! - [`vbus`]: a cross-process virtual bus in iceoryx2 shared memory with vcan semantics and
//!   fault injection;
//! - [`socketcand`]: a client of a socketcand server (TCP), and a server that exposes any bus.

mod any;
mod bus;
mod frame;
pub mod socketcan;
pub mod socketcand;
pub mod vbus;

pub use any::{AnyBus, AnyBusError};
pub use bus::{BusError, BusErrorKind, BusStats, CanBus};
pub use frame::{CanFrame, ControllerState, FrameKind, error_class};
