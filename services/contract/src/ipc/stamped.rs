//! [`Stamped`]: the messages published on a topic, with access to their [`Stamp`].

use std::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;

#[cfg(doc)]
use super::{Reader, Writer};
use crate::messages::*;

/// A message that crosses a process boundary: every type of [`crate::messages`] that is
/// published on a topic. Gives [`Writer`] and [`Reader`] access to the [`Stamp`].
pub trait Stamped: ZeroCopySend + Copy + Debug + Send + 'static {
    /// The stamp, to set.
    fn stamp_mut(&mut self) -> &mut Stamp;
    /// The stamp.
    fn stamp(&self) -> Stamp;
}

macro_rules! stamped {
    ($($t:ty),* $(,)?) => {$(
        impl Stamped for $t {
            fn stamp_mut(&mut self) -> &mut Stamp {
                &mut self.stamp
            }
            fn stamp(&self) -> Stamp {
                self.stamp
            }
        }
    )*};
}

stamped!(
    SensorSample,
    MotorCommandRequest,
    MotorStatus,
    SafetyState,
    ImpedanceCommand,
    RigState,
    LoopTiming,
    StepRequest,
    StepDone,
    ServiceStatus,
    crate::safety::Fault,
    crate::safety::SafetyCommand,
    RigInfo,
    SupervisorBoard,
);
