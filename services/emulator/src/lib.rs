//! The `rig-emu` process: the emulated hardware of `rig-emu` (the hardware layer's
//! [`rig_emu::Hardware`]) driven in real time or in lock-step on a CAN bus. The hardware
//! layer holds the device emulation; this crate is its process shell.

pub mod process;
