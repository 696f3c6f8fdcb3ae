//! The bus a rig configuration names, whichever backend it is: what the rig's processes
//! open, so that the same process runs on the virtual bus, a kernel vcan or can0, or a remote
//! socketcand server.

use crate::socketcan::{ReceiveClock, SocketCanBus, SocketCanError, SocketCanOptions};
use crate::socketcand::{SocketcandClient, SocketcandError};
use crate::vbus::{VbusError, VbusOptions, VirtualBus};
use crate::{BusError, BusErrorKind, BusStats, CanBus, CanFrame};
use rig_config::BusSection;
use rig_core::Clock;
use std::sync::Arc;
use std::time::Duration;

/// An error of any backend.
#[derive(Debug, thiserror::Error)]
pub enum AnyBusError {
    /// The virtual bus.
    #[error(transparent)]
    Virtual(#[from] VbusError),
    /// Kernel SocketCAN.
    #[error(transparent)]
    SocketCan(#[from] SocketCanError),
    /// A socketcand server.
    #[error(transparent)]
    Socketcand(#[from] SocketcandError),
}

impl BusError for AnyBusError {
    fn kind(&self) -> BusErrorKind {
        match self {
            AnyBusError::Virtual(e) => e.kind(),
            AnyBusError::SocketCan(e) => BusError::kind(e),
            AnyBusError::Socketcand(e) => BusError::kind(e),
        }
    }
}

/// One endpoint on the configured bus.
#[derive(Debug)]
pub enum AnyBus {
    /// The iceoryx2 virtual bus.
    Virtual(VirtualBus),
    /// Kernel SocketCAN.
    SocketCan(SocketCanBus),
    /// A socketcand server.
    Socketcand(SocketcandClient),
}

impl AnyBus {
    /// Opens the bus of `section` for a process of `domain` named `node_name`. Timestamps
    /// of the virtual bus come from `clock` (simulated time in lock-step runs); the kernel
    /// and socketcand stamp frames themselves (CLOCK_MONOTONIC), except that a SocketCAN
    /// endpoint on a simulated `clock` stamps received frames with it
    /// ([`crate::socketcan::SocketCanOptions::receive_clock`]).
    pub fn open(
        domain: &str,
        section: &BusSection,
        node_name: &str,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, AnyBusError> {
        Ok(match section {
            BusSection::Virtual { .. } => AnyBus::Virtual(VirtualBus::open_section(
                domain,
                section,
                VbusOptions::default().node_name(node_name).clock(clock),
            )?),
            BusSection::Socketcan { interface } => {
                let options = SocketCanOptions {
                    receive_clock: clock.is_simulated().then(|| ReceiveClock(clock)),
                    ..SocketCanOptions::default()
                };
                AnyBus::SocketCan(SocketCanBus::open_with(interface, &options)?)
            }
            BusSection::Socketcand { host, port, bus } => {
                AnyBus::Socketcand(SocketcandClient::connect((host.as_str(), *port), bus)?)
            }
        })
    }

    /// A short description (`virtual:<domain>/<bus>`, `socketcan:<if>`, `socketcand:<addr>/<bus>`).
    pub fn describe(&self) -> String {
        match self {
            AnyBus::Virtual(b) => format!("virtual:{}/{}", b.domain(), b.bus_name()),
            AnyBus::SocketCan(b) => format!("socketcan:{}", b.interface()),
            AnyBus::Socketcand(b) => format!("socketcand:{}/{}", b.peer_addr(), b.bus_name()),
        }
    }
}

impl CanBus for AnyBus {
    type Error = AnyBusError;

    fn send(&mut self, frame: &CanFrame) -> Result<(), Self::Error> {
        match self {
            AnyBus::Virtual(b) => Ok(b.send(frame)?),
            AnyBus::SocketCan(b) => Ok(b.send(frame)?),
            AnyBus::Socketcand(b) => Ok(b.send(frame)?),
        }
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, Self::Error> {
        match self {
            AnyBus::Virtual(b) => Ok(b.recv_timeout(timeout)?),
            AnyBus::SocketCan(b) => Ok(b.recv_timeout(timeout)?),
            AnyBus::Socketcand(b) => Ok(b.recv_timeout(timeout)?),
        }
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, Self::Error> {
        match self {
            AnyBus::Virtual(b) => Ok(b.try_recv()?),
            AnyBus::SocketCan(b) => Ok(b.try_recv()?),
            AnyBus::Socketcand(b) => Ok(b.try_recv()?),
        }
    }

    fn stats(&self) -> BusStats {
        match self {
            AnyBus::Virtual(b) => b.stats(),
            AnyBus::SocketCan(b) => b.stats(),
            AnyBus::Socketcand(b) => b.stats(),
        }
    }
}
