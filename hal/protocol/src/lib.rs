//! The rig's CAN protocol: frame codecs matching `rig-config/dbc/rig.dbc`, E2E protection
//! (alive counter and CRC-8, receiver verdicts) and the message table. See
//! `docs/can-protocol.md`.
//!
//! No I/O, no allocation, `no_std` outside tests: node firmware can reuse it.
//!
//! ```
//! use rig_protocol::{decode_any, e2e::{Checker, CounterGen, Verdict}, Message, MotorCommand, MotorMode};
//!
//! let mut tx = CounterGen::new();
//! let frame = MotorCommand { mode: MotorMode::Duty, duty: 0.25 }.encode(tx.tick());
//! let mut rx = Checker::new(MotorCommand::SPEC.id, 5);
//! assert_eq!(rx.check(frame.payload()), Verdict::Initial);
//! let (msg, _counter) = decode_any(frame.id, frame.payload()).unwrap();
//! assert_eq!(msg, Message::MotorCommand(MotorCommand { mode: MotorMode::Duty, duty: 0.25 }));
//! ```
#![cfg_attr(not(test), no_std)]

mod codec;
pub mod e2e;
pub mod spec;

pub use codec::{
    DecodeError, EStop, EStopReason, GripForce, GripStatus, Heartbeat, Message, MotorCommand,
    MotorFaults, MotorMode, MotorState, NmtState, RawFrame, SteeringState, SteeringStatus,
    decode_any, decode_frame,
};
pub use e2e::{AliveCounter, Checker, CounterGen, Verdict, VerdictCounts};
pub use spec::{MESSAGES, MessageKind, MessageSpec, Node, SendType};
