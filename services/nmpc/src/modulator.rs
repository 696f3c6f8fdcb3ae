//! The modulator a service runs: the configured variant's problem inside a C/GMRES solver,
//! with parameter setters, a never-failing [`Modulator::update`] and a fallback impedance.

use rig_cgmres::{Cgmres, CgmresConfig, CgmresError, Horizon, UpdateStatus};
use rig_config::{NmpcVariant, RigConfig, SchemeWeights};
use serde::Serialize;

use crate::NmpcError;
use crate::problem::{ImpedanceProblem, Measurement, NU, NominalProblem, PcProblem2, PcProblem3};

/// Why the fallback impedance was applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum FallbackReason {
    /// The measurement was not finite.
    InvalidMeasurement,
    /// The (re)initial Newton-GMRES solve did not reach `‖F‖ ≤ divergence_kkt_norm`.
    InitFailed,
    /// The solver reported a non-finite value.
    NonFinite,
    /// `‖F‖` exceeded `divergence_kkt_norm`.
    Diverging,
}

/// Health of one update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ModulatorStatus {
    /// `‖F‖` of the solution at this update's state (NaN if not evaluated).
    pub kkt_norm: f64,
    /// GMRES iterations used.
    pub gmres_iterations: usize,
    /// Final GMRES residual.
    pub gmres_residual: f64,
    /// `true` if this update (re)ran the initial Newton-GMRES solve.
    pub reinitialised: bool,
    /// `Some` when the output is the fallback impedance.
    pub fallback: Option<FallbackReason>,
}

/// What one update hands to the impedance loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ModulatorOutput {
    /// `Γ_A = [Γ_bA, Γ_kA]` to hold over the next `T_s` (seed Eq. 2.18, `u = P_0 U`).
    pub gamma_a: [f64; 2],
    /// `Z_A = [B_A, K_A]` after `T_s` under Eq. 2.3b with that `Γ_A` (or the fallback).
    pub z_a_next: [f64; 2],
    /// Solver health.
    pub status: ModulatorStatus,
}

/// The solver of the configured variant.
#[derive(Debug, Clone)]
pub enum Engine {
    /// Deterministic problem.
    Nominal(Box<Cgmres<NominalProblem, 4, NU>>),
    /// PC order 2 (9 nodes).
    Pc2(Box<Cgmres<PcProblem2, 20, NU>>),
    /// PC order 3 (16 nodes).
    Pc3(Box<Cgmres<PcProblem3, 34, NU>>),
}

macro_rules! with_solver {
    ($engine:expr, $s:ident => $body:expr) => {
        match $engine {
            Engine::Nominal($s) => $body,
            Engine::Pc2($s) => $body,
            Engine::Pc3($s) => $body,
        }
    };
}

/// The NMPC impedance modulator (seed §2.3, Fig. 2.4's lower-level block).
///
/// Per sample: set the parameters (`set_intents*`, `set_driver_impedance`, `set_weights`),
/// then [`Modulator::update`] with the measurement; apply the returned `Γ_A` / `Z_A`.
/// Nothing allocates after construction except the (re)initial solve, which allocates
/// nothing either but is not bounded in time like an update.
#[derive(Debug, Clone)]
pub struct Modulator {
    engine: Engine,
    dt: f64,
    fallback_z: [f64; 2],
    initialised: bool,
}

fn solver_config(cfg: &RigConfig) -> Result<CgmresConfig, NmpcError> {
    let n = &cfg.nmpc;
    let stages = usize::try_from(n.horizon_steps)
        .map_err(|_| NmpcError::InvalidConfig("horizon_steps too large"))?;
    let mut c = CgmresConfig::new(
        stages,
        Horizon::Fixed {
            length: stages as f64 * n.sample_time_s,
        },
        n.sample_time_s,
    );
    c.k_max = usize::try_from(n.max_iterations)
        .map_err(|_| NmpcError::InvalidConfig("max_iterations too large"))?;
    c.zeta = n.zeta_per_s;
    c.fd_step = n.fd_step;
    c.init_tol = n.kkt_tolerance;
    c.init_max_newton = usize::try_from(n.init_max_newton)
        .map_err(|_| NmpcError::InvalidConfig("init_max_newton too large"))?;
    c.divergence_norm = n.divergence_kkt_norm;
    Ok(c)
}

fn build<const Q: usize, const NX: usize>(
    cfg: &RigConfig,
) -> Result<Box<Cgmres<ImpedanceProblem<Q, NX>, NX, NU>>, NmpcError> {
    let p = ImpedanceProblem::<Q, NX>::from_config(cfg)?;
    Ok(Box::new(Cgmres::new(p, solver_config(cfg)?)?))
}

/// One step of the modulator for one variant.
fn step_generic<const Q: usize, const NX: usize>(
    s: &mut Cgmres<ImpedanceProblem<Q, NX>, NX, NU>,
    initialised: &mut bool,
    t: f64,
    m: &Measurement,
    dt: f64,
    fallback_z: [f64; 2],
) -> ModulatorOutput {
    let mut status = ModulatorStatus {
        kkt_norm: f64::NAN,
        gmres_iterations: 0,
        gmres_residual: f64::NAN,
        reinitialised: false,
        fallback: None,
    };
    let fallback = |s: &Cgmres<ImpedanceProblem<Q, NX>, NX, NU>,
                    mut status: ModulatorStatus,
                    why: FallbackReason| {
        status.fallback = Some(why);
        ModulatorOutput {
            gamma_a: s.problem().model().holding_input(fallback_z),
            z_a_next: fallback_z,
            status,
        }
    };
    let Some(x) = s.problem().state_from(m) else {
        return fallback(s, status, FallbackReason::InvalidMeasurement);
    };
    if !*initialised {
        let guess = s.problem().stage_guess(m.z_a);
        s.set_stage_guess(&guess);
        status.reinitialised = true;
        match s.init(t, &x) {
            Ok(r) => status.kkt_norm = r.kkt_norm,
            Err(CgmresError::InitNotConverged { kkt_norm, .. })
                if kkt_norm <= s.config().divergence_norm =>
            {
                status.kkt_norm = kkt_norm;
            }
            Err(_) => return fallback(s, status, FallbackReason::InitFailed),
        }
        *initialised = true;
    }
    // Apply the input continued to this time by the previous update (rig-cgmres timing).
    let u0 = *s.control();
    let xdot = s.problem().state_derivative(t, &x, &u0);
    let r: Result<UpdateStatus, CgmresError> = s.update_with_state_derivative(t, &x, &xdot, dt);
    match r {
        Ok(u) => {
            status.kkt_norm = u.kkt_norm;
            status.gmres_iterations = u.gmres_iterations;
            status.gmres_residual = u.gmres_residual;
            if u.diverging {
                *initialised = false;
                return fallback(s, status, FallbackReason::Diverging);
            }
        }
        Err(_) => {
            *initialised = false;
            return fallback(s, status, FallbackReason::NonFinite);
        }
    }
    let gamma = [u0[0], u0[1]];
    ModulatorOutput {
        gamma_a: gamma,
        z_a_next: s.problem().model().step_impedance(m.z_a, gamma),
        status,
    }
}

impl Modulator {
    /// The modulator of `cfg.nmpc.variant` (and `pc_order`), with the horizon `N·T_s`
    /// fixed, the weights of `cfg.nmpc.scheme`, and the driver's configured mean/σ as the
    /// initial estimate. Allocates every workspace.
    pub fn from_config(cfg: &RigConfig) -> Result<Self, NmpcError> {
        let engine = match (cfg.nmpc.variant, cfg.nmpc.pc_order) {
            (NmpcVariant::Nominal, _) => Engine::Nominal(build::<1, 4>(cfg)?),
            (NmpcVariant::Pc, 2) => Engine::Pc2(build::<9, 20>(cfg)?),
            (NmpcVariant::Pc, 3) => Engine::Pc3(build::<16, 34>(cfg)?),
            (NmpcVariant::Pc, _) => {
                return Err(NmpcError::InvalidConfig("pc_order must be 2 or 3"));
            }
        };
        Ok(Self {
            engine,
            dt: cfg.nmpc.sample_time_s,
            fallback_z: [
                cfg.nmpc.fallback_damping_nms_per_rad,
                cfg.nmpc.fallback_stiffness_nm_per_rad,
            ],
            initialised: false,
        })
    }

    /// The solver of the variant in force (for inspection and tests).
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// The modulator's sample time `T_s`.
    pub fn sample_time(&self) -> f64 {
        self.dt
    }

    /// Forces the next update to re-run the initial solve (e.g. after a scheme change).
    pub fn reset(&mut self) {
        self.initialised = false;
    }

    /// Predicted `θ_H`, `θ_A` as samples at `t0 + j·T_s`, and the road torque (see
    /// [`ImpedanceProblem::set_intents`]).
    pub fn set_intents(
        &mut self,
        t0: f64,
        theta_h: &[f64],
        theta_a: &[f64],
        tau_v: f64,
    ) -> Result<(), NmpcError> {
        with_solver!(&mut self.engine, s => s.problem_mut().set_intents(t0, theta_h, theta_a, tau_v))
    }

    /// Predicted `[θ_H, θ_A, τ_V]` from a function of time.
    pub fn set_intents_with(
        &mut self,
        t0: f64,
        f: impl FnMut(f64) -> [f64; 3],
    ) -> Result<(), NmpcError> {
        with_solver!(&mut self.engine, s => s.problem_mut().set_intents_with(t0, f))
    }

    /// The driver's impedance estimate (see [`ImpedanceProblem::set_driver_impedance`]).
    pub fn set_driver_impedance(
        &mut self,
        t0: f64,
        mean: [f64; 2],
        sigma: [f64; 2],
        gamma_h: Option<[f64; 2]>,
    ) -> Result<(), NmpcError> {
        with_solver!(&mut self.engine, s => s.problem_mut().set_driver_impedance(t0, mean, sigma, gamma_h))
    }

    /// The weights in force (a change of scheme).
    pub fn set_weights(&mut self, w: &SchemeWeights) -> Result<(), NmpcError> {
        with_solver!(&mut self.engine, s => s.problem_mut().set_weights(w))
    }

    /// One sample at time `t`: returns `Γ_A` and the resulting `Z_A`, never fails. On a
    /// non-finite measurement, a failed (re)initialisation, a non-finite solver value or
    /// `‖F‖ > divergence_kkt_norm` the output is the configured fallback impedance (with the
    /// `Γ_A` that holds it) and the next update re-initialises.
    pub fn update(&mut self, t: f64, m: &Measurement) -> ModulatorOutput {
        let (dt, fz) = (self.dt, self.fallback_z);
        let init = &mut self.initialised;
        with_solver!(&mut self.engine, s => step_generic(s, init, t, m, dt, fz))
    }

    /// PC mean and variance of the predicted angle at the end of the horizon for the
    /// current solution (one extra evaluation of `F`). `None` on a non-finite input.
    pub fn predicted_angle(&mut self, t: f64, m: &Measurement) -> Option<(f64, f64)> {
        with_solver!(&mut self.engine, s => {
            let x = s.problem().state_from(m)?;
            s.evaluate_kkt(t, &x).ok()?;
            let last = *s.predicted_states().last()?;
            Some(s.problem().angle_moments(&last))
        })
    }
}
