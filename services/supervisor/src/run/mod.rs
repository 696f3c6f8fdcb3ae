//! Running and supervising a rig: `rig up` (start, supervise, stop), `rig status`,
//! `rig down`, `rig estop` and `rig reset`.
//!
//! Inside, the modules stand in this order, each using only those below it: [`up`] (the run)
//! → [`status`] (the monitor and `rig status`) → [`safety`] (the fault board, the latch as
//! the supervisor knows it, topic deadlines, `rig estop` / `rig reset`) → [`safe_state`],
//! [`domain`], [`children`], [`end`]; [`down`] uses [`domain`] only.

pub mod children;
pub mod domain;
pub mod down;
pub mod end;
pub mod safe_state;
pub mod safety;
pub mod status;
pub mod up;
