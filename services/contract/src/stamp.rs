//! The stamp every message carries (its writer's sequence number and its time), and
//! [`Stamped`], the access to it that the IPC and the message registry share.

use std::fmt::Debug;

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

/// A message that crosses a process boundary: every type of [`crate::messages`] that is
/// published on a topic. Gives the IPC's writers and readers (`crate::ipc::Writer`, `crate::ipc::Reader`) access to the [`Stamp`]. The message
/// registry ([`crate::topics`]) implements it for every topic's type.
pub trait Stamped: ZeroCopySend + Copy + Debug + Send + 'static {
    /// The stamp, to set.
    fn stamp_mut(&mut self) -> &mut Stamp;
    /// The stamp.
    fn stamp(&self) -> Stamp;
}
