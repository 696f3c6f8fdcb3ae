//! `rig-cgmres`: an allocation-free C/GMRES solver (Ohtsuka's continuation / forward-difference
//! GMRES method) for the rig's nonlinear MPC impedance modulator.
//!
//! * [`OcpProblem`]: what a problem supplies per stage: `f`, `∂H/∂x`, `∂H/∂u` (with slack and
//!   equality-constraint rows), `∂φ/∂x`; the solver builds the single-shooting KKT vector
//!   `F(U, x_0, t)` of seed Eq. 6.8 / 2.17a from a forward state and a backward costate rollout.
//!   Optional hooks, each defaulting to the plain methods: `prepare_grid` (per-grid caches),
//!   `forward_rollout` / `stage_forward` / `stage_backward` / `stage_first_hu` with a per-stage
//!   [`OcpProblem::StageMemo`] the forward rollout hands to the backward one (a discrete-map
//!   problem computes `Φ` and its coefficients once per stage and evaluation).
//! * [`Cgmres`]: [`Cgmres::init`] (Newton-GMRES to `‖F‖ ≤ δ`, seed Alg. 2 line 3) and
//!   [`Cgmres::update`] (seed Alg. 1-2: `b = A_s F − D_h F(ẋ, 1)`, `A_s = −ζI`, `k_max`
//!   forward-difference GMRES iterations warm-started from the previous `U̇`, `U ← U + Δt U̇`).
//! * [`GmresWorkspace`]: the matrix-free GMRES core (modified Gram-Schmidt Arnoldi, Givens
//!   rotations) on plain slices, usable on its own.
//! * [`problems`]: reference problems (linear-quadratic, pendulum, a rig-sized stand-in).
//!
//! Nothing allocates after construction; errors are typed ([`CgmresError`]), never panics.
//!
//! ```
//! use rig_cgmres::{Cgmres, CgmresConfig, Horizon, problems::Pendulum};
//!
//! let cfg = CgmresConfig::new(20, Horizon::Growing { final_length: 1.0, rate: 2.0 }, 0.01);
//! let mut solver: Cgmres<Pendulum, 2, 1> = Cgmres::new(Pendulum::default(), cfg)?;
//! let mut x = [2.5, 0.0];
//! solver.init(0.0, &x)?;
//! let status = solver.update(0.0, &x, 0.01)?;
//! assert!(status.kkt_norm < 1e-3 && !status.diverging);
//! let u = solver.control()[0];
//! # let _ = (u, &mut x);
//! # Ok::<(), rig_cgmres::CgmresError>(())
//! ```

pub mod gmres;
pub mod problem;
pub mod problems;
pub mod solver;

pub use gmres::{GmresReport, GmresWorkspace, axpy, dot, norm};
pub use problem::{OcpCost, OcpProblem, discretised_cost, stage_by_stage_rollout};
pub use solver::{Cgmres, CgmresConfig, CgmresError, Horizon, InitReport, UpdateStatus};
