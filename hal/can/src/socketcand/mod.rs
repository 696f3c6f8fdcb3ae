//! socketcand: the ASCII-over-TCP CAN protocol of linux-can/socketcand (default port 29536),
//! spoken by python-can's `socketcand` interface, cantools monitor and SavvyCAN.
//!
//! - [`protocol`]: parser and formatter of the `< ... >` elements, with the quirks of the
//!   clients in the field;
//! - [`SocketcandClient`]: a [`CanBus`](crate::CanBus) endpoint on a socketcand server;
//! - [`SocketcandServer`]: a server exposing any [`CanBus`](crate::CanBus) endpoint to
//!   several clients at once.

mod client;
pub mod protocol;
mod server;

pub use client::{ClientOptions, SocketcandClient, SocketcandError};
pub use server::{
    BEACON_INTERVAL, BEACON_PORT, DEFAULT_MAX_PROTOCOL_ERRORS, DEFAULT_PORT, ServerConfig,
    ServerError, ServerHandle, ServerStats, ShutdownHandle, SocketcandServer, beacon_xml,
};
