//! [`Stamped`]: the messages published on a topic, with access to their [`Stamp`].

use std::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;

#[cfg(doc)]
use super::{Reader, Writer};
use crate::stamp::Stamp;

/// A message that crosses a process boundary: every type of [`crate::messages`] that is
/// published on a topic. Gives [`Writer`] and [`Reader`] access to the [`Stamp`]. The message
/// registry ([`crate::topics`]) implements it for every topic's type.
pub trait Stamped: ZeroCopySend + Copy + Debug + Send + 'static {
    /// The stamp, to set.
    fn stamp_mut(&mut self) -> &mut Stamp;
    /// The stamp.
    fn stamp(&self) -> Stamp;
}
