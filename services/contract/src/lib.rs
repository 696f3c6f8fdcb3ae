//! The rig's contract: every message that crosses a process boundary ([`messages`]), the
//! topics with their QoS ([`topics`]), and the one helper that creates each iceoryx2 service
//! under the rig's domain ([`ipc`]), so that two rigs or two tests on one host never collide
//! and no process can create a service differently. Every recorded message is also a flat
//! list of named, typed fields ([`fields`]).

#[macro_use]
pub mod fields;
pub mod ipc;
pub mod messages;
#[macro_use]
pub mod registry;
pub mod safety;
pub mod stamp;
pub mod topics;

pub use messages::*;
pub use registry::{StreamRole, TopicRole};
pub use safety::{
    AnswerKind, Fault, FaultCode, SafetyAnswer, SafetyCommand, SafetyCommandCode, Severity,
};
pub use topics::*;
