//! `rig-nmpc`: the NMPC impedance modulator of seed §2.3 (Eq. 2.5-2.19), solved by
//! rig-cgmres' C/GMRES. Derivations: `docs/nmpc.md`.
//!
//! * [`model`]: the reduced prediction model (quasi-static torque sensor: wheel and column
//!   as one inertia, `τ_T` as the internal torque) and its A-stable trapezoidal / exact
//!   discretisation, stable at the seed's `T_s = 10 ms` where forward Euler on the full
//!   model is not.
//! * [`pc`]: Hermite polynomial chaos over the driver's `(B_H, K_H)` (Eq. 2.13-2.14), tensor
//!   Gauss-Hermite projection, order 2 or 3.
//! * [`problem`]: the OCP (`w_1`, `w_2`, `w_3` as weighted squares, input penalty `R`,
//!   `Z_A` within `automation.min_*/max_*` by construction through a smooth saturation of
//!   Eq. 2.3b's update, the lower bound Cantelli-tightened in the PC variant) for
//!   [`rig_cgmres::Cgmres`]: [`NominalProblem`], [`PcProblem2`], [`PcProblem3`].
//! * [`Modulator`]: what a service runs; built from `[nmpc]` of a [`rig_config::RigConfig`].
//!
//! ```
//! use rig_config::RigConfig;
//! use rig_nmpc::{Measurement, Modulator};
//!
//! let cfg = RigConfig::preset("seed-ch2-assistive")?;
//! let mut m = Modulator::from_config(&cfg)?;
//! let t = 0.0;
//! m.set_intents_with(t, |t| [0.1 * t, -0.09 * t, 0.0])?;
//! m.set_driver_impedance(t, [0.5, 1.0], [0.05, 0.1], None)?;
//! let out = m.update(t, &Measurement::rigid(0.0, 0.0, [0.5, 1.0]));
//! assert!(out.status.fallback.is_none());
//! let (gamma_a, z_a) = (out.gamma_a, out.z_a_next);
//! # let _ = (gamma_a, z_a);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

// Index loops over fixed-size node arrays read closer to the equations than iterator chains.
#![allow(clippy::needless_range_loop)]

pub mod model;
pub mod modulator;
pub mod pc;
pub mod preview;
pub mod problem;

pub use model::{Exo, ModelError, ReducedModel};
pub use modulator::{
    Engine, FallbackReason, Modulator, ModulatorCounters, ModulatorOutput, ModulatorStatus,
};
pub use pc::PcRule;
pub use problem::{
    BoundMap, ImpedanceProblem, Measurement, NU, NominalProblem, PcProblem2, PcProblem3,
    ProblemSettings, StageMemo,
};

/// Errors of building or parameterising the modulator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NmpcError {
    /// A setting is out of range.
    #[error("invalid NMPC configuration: {0}")]
    InvalidConfig(&'static str),
    /// A parameter handed in at run time is not finite (nothing was changed).
    #[error("non-finite NMPC parameter: {0}")]
    NonFiniteInput(&'static str),
    /// The reduced model rejected its parameters.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The solver rejected its configuration.
    #[error(transparent)]
    Solver(#[from] rig_cgmres::CgmresError),
}
