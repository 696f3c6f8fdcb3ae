//! One wiring: a service's work in one cycle of the rig, written once.
//!
//! A service implements [`Cycle`] over its own *ports* trait (what it reads and publishes in
//! one cycle, in the order it reads them): the plant's `PlantPorts`, the motor driver's
//! `MotorDriverPorts`, and so on, each in the service's library crate, with no IPC and no
//! clock. Two kinds of ports drive the same `cycle`:
//!
//! * the service's process (`process.rs`, on the rig-service shell): ports on iceoryx2
//!   readers and writers and the CAN bus, driven in real time (every input newest-only, on
//!   the service's ticker) and in lock-step (every input drained, in its phase of
//!   [`crate::PHASES`]);
//! * `rig-runner`'s `InProcessRig`: ports on the other services' outputs of the same step,
//!   one service after the other in [`crate::PHASES`] order.
//!
//! So the order in which a service reads its inputs, steps and publishes is one piece of
//! code, and a lock-step run in processes and one in one process cannot drift apart.

/// A service's work in one cycle at `t_ns`: read its inputs from `ports` in its own order,
/// compute, hand its outputs to `ports`.
pub trait Cycle<P: ?Sized> {
    /// What the ports may fail with (an IPC or bus error in a process; nothing in one
    /// process).
    type Error;

    /// One cycle at `t_ns` (the cycle's time on the rig's clock).
    fn cycle(&mut self, t_ns: u64, ports: &mut P) -> Result<(), Self::Error>;
}
