//! The stamp every message carries: its writer's sequence number and its time.

use iceoryx2::prelude::ZeroCopySend;

/// Sequence number and timestamp of a message.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
pub struct Stamp {
    /// Per-publisher sequence number, from 0, +1 per message.
    pub seq: u64,
    /// When the message's content was valid, ns of the rig's clock.
    pub t_ns: u64,
}
