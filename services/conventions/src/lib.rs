//! `rig-conventions`: seed chapter 4's convention formation (§4.2-4.4).
//!
//! * [`model`]: the coupled steering + bicycle model of Eq. 4.7-4.8 (corrected signs) and its
//!   exact zero-order-hold map;
//! * [`scenario`]: Fig. 4.2's obstacle and the two paths r_R, r_L around it;
//! * [`agent`]: one agent's feature-weighted higher-level problem (Eq. 4.9) for rig-cgmres;
//! * [`nash`]: the open-loop Nash solution by alternating best responses (Eq. 4.10-4.13) and
//!   the cooperative / competitive split (Eq. 4.15);
//! * [`classify`]: §4.3.1's cooperative / undecided / uncooperative automation;
//! * [`encounter`]: a closed-loop pass of the obstacle with both agents re-solving every T_s;
//! * [`map`]: convention maps (Fig. 4.4) over a grid of (w_HR, w_AR), in parallel;
//! * [`adapt`]: the automation's intent adaptation as an environment (§4.3.3, Eq. 4.21);
//! * [`online`]: one agent's higher level inside the rig's processes, updated every T_s.
//!
//! Pure library: no IPC, no clock. Derivations and results: docs/conventions.md.

pub mod adapt;
pub mod agent;
pub mod classify;
pub mod encounter;
pub mod map;
pub mod model;
pub mod nash;
pub mod online;
pub mod scenario;

pub use agent::{Agent, AgentProblem, Features, Weights};
pub use classify::{Interaction, classify};
pub use encounter::{Encounter, Outcome, Sample};
pub use map::{MapPoint, MapRequest, convention_map, map_point, write_csv};
pub use model::{CoupledModel, Discrete, Impedance, ModelError};
pub use nash::{NashError, NashReport, NashSolver};
pub use online::{Decision, Measured, OnlineAgent, OnlineError};
pub use scenario::Scenario;
