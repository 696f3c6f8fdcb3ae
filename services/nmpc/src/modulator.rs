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
    /// The divergence monitor: more than `monitor_max_troubled` of the last
    /// `monitor_window_updates` updates had `‖F‖ > kkt_tolerance`.
    Struggling,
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
    /// Troubled updates within the monitor's window after this update (an update that ended
    /// before the solver ran adds none).
    pub troubled_in_window: usize,
    /// The applied input saturated: the commanded `ζ = e^{αΔτ} Z_A + g v` of a gain lay beyond
    /// its bound (reported, not a fallback: an optimum may sit at a bound).
    pub saturated: bool,
}

/// Counts since construction (the modulator's health over a run).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct ModulatorCounters {
    /// Updates run.
    pub updates: u64,
    /// Updates whose output was the fallback.
    pub fallback_updates: u64,
    /// Re-initialisations after the first solve (Newton restarts from the held `Z_A`).
    pub restarts: u64,
    /// Troubled updates (‖F‖ above tolerance).
    pub troubled_updates: u64,
    /// Updates whose applied input saturated at a bound.
    pub saturated_updates: u64,
}

/// What one update hands to the impedance loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ModulatorOutput {
    /// `Γ_A = [Γ_bA, Γ_kA]` to hold over the next `T_s` (seed Eq. 2.18, `u = P_0 U`).
    pub gamma_a: [f64; 2],
    /// `Z_A = [B_A, K_A]` after `T_s` under Eq. 2.3b with that `Γ_A` (or the fallback):
    /// always within the bounds.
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

/// The divergence monitor's window: which of the last `len` updates were troubled.
#[derive(Debug, Clone)]
struct Window {
    flags: Vec<bool>,
    next: usize,
    count: usize,
}

impl Window {
    fn new(len: usize) -> Self {
        Self {
            flags: vec![false; len.max(1)],
            next: 0,
            count: 0,
        }
    }

    fn len(&self) -> usize {
        self.flags.len()
    }

    /// Records one update; returns the troubled updates in the window now.
    fn push(&mut self, troubled: bool) -> usize {
        let old = std::mem::replace(&mut self.flags[self.next], troubled);
        self.count = self.count + usize::from(troubled) - usize::from(old);
        self.next = (self.next + 1) % self.flags.len();
        self.count
    }
}

/// The monitor's settings (`[nmpc]`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct MonitorSettings {
    tolerance: f64,
    divergence: f64,
    max_troubled: usize,
    /// `1 − e^{−T_s/τ}`: the share of the way to the fallback per update.
    fallback_step: f64,
    fallback_z: [f64; 2],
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
    monitor: MonitorSettings,
    window: Window,
    initialised: bool,
    ever_initialised: bool,
    /// Updates into a fallback episode of the divergence monitor (`None`: not in one).
    episode: Option<usize>,
    counters: ModulatorCounters,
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

/// The modulator's state that one update changes besides the solver.
struct Run<'a> {
    initialised: &'a mut bool,
    ever_initialised: &'a mut bool,
    episode: &'a mut Option<usize>,
    window: &'a mut Window,
    counters: &'a mut ModulatorCounters,
}

/// One step of the modulator for one variant.
fn step_generic<const Q: usize, const NX: usize>(
    s: &mut Cgmres<ImpedanceProblem<Q, NX>, NX, NU>,
    run: Run<'_>,
    t: f64,
    m: &Measurement,
    dt: f64,
    mon: &MonitorSettings,
) -> ModulatorOutput {
    let Run {
        initialised,
        ever_initialised,
        episode,
        window,
        counters,
    } = run;
    counters.updates += 1;
    let mut status = ModulatorStatus {
        kkt_norm: f64::NAN,
        gmres_iterations: 0,
        gmres_residual: f64::NAN,
        reinitialised: false,
        fallback: None,
        troubled_in_window: window.count,
        saturated: false,
    };
    // The smooth fallback: Z_A moves a share of the way to the fallback impedance, a
    // convex combination of two impedances inside the bounds (clamped against a Z_A handed
    // in from outside them), with the Γ_A that does it under Eq. 2.3b.
    let fallback = |s: &Cgmres<ImpedanceProblem<Q, NX>, NX, NU>,
                    counters: &mut ModulatorCounters,
                    mut status: ModulatorStatus,
                    why: FallbackReason| {
        counters.fallback_updates += 1;
        status.fallback = Some(why);
        let p = s.problem();
        let b = p.bounds();
        let mut z = [0.0; 2];
        for i in 0..2 {
            let from = if m.z_a[i].is_finite() {
                m.z_a[i]
            } else {
                mon.fallback_z[i]
            };
            let to = mon.fallback_z[i];
            z[i] = (from + (to - from) * mon.fallback_step).clamp(b.lo[i], b.hi[i]);
        }
        let (decay, gain) = p.model().impedance_map();
        let from = [
            if m.z_a[0].is_finite() { m.z_a[0] } else { z[0] },
            if m.z_a[1].is_finite() { m.z_a[1] } else { z[1] },
        ];
        ModulatorOutput {
            gamma_a: [
                (z[0] - decay[0] * from[0]) / gain[0],
                (z[1] - decay[1] * from[1]) / gain[1],
            ],
            z_a_next: z,
            status,
        }
    };
    let Some(x) = s.problem().state_from(m) else {
        *initialised = false;
        return fallback(
            &*s,
            &mut *counters,
            status,
            FallbackReason::InvalidMeasurement,
        );
    };
    if !*initialised {
        let guess = s.problem().stage_guess(m.z_a);
        s.set_stage_guess(&guess);
        status.reinitialised = true;
        if *ever_initialised {
            counters.restarts += 1;
        }
        *ever_initialised = true;
        match s.init(t, &x) {
            Ok(r) => status.kkt_norm = r.kkt_norm,
            Err(CgmresError::InitNotConverged { kkt_norm, .. }) if kkt_norm <= mon.divergence => {
                status.kkt_norm = kkt_norm;
            }
            Err(_) => return fallback(&*s, &mut *counters, status, FallbackReason::InitFailed),
        }
        *initialised = true;
    }
    // Apply the input continued to this time by the previous update (rig-cgmres timing).
    let u0 = *s.control();
    let xdot = s.problem().state_derivative(t, &x, &u0);
    let r: Result<UpdateStatus, CgmresError> = s.update_with_state_derivative(t, &x, &xdot, dt);
    let u = match r {
        Ok(u) => u,
        Err(_) => {
            *initialised = false;
            return fallback(&*s, &mut *counters, status, FallbackReason::NonFinite);
        }
    };
    status.kkt_norm = u.kkt_norm;
    status.gmres_iterations = u.gmres_iterations;
    status.gmres_residual = u.gmres_residual;
    let sat = s.problem().saturated(m.z_a, &u0);
    status.saturated = sat[0] || sat[1];
    counters.saturated_updates += u64::from(status.saturated);
    let troubled = u.kkt_norm.is_nan() || u.kkt_norm > mon.tolerance;
    counters.troubled_updates += u64::from(troubled);
    status.troubled_in_window = window.push(troubled);
    // Diverging: fall back and restart from the Z_A in force. Struggling: fall back while the
    // window holds more than `max_troubled` troubled updates; the first such update restarts
    // the solver, which then keeps running on the measured Z_A until the window has drained
    // (so no window ever applies more than `max_troubled` troubled outputs).
    let struggling = status.troubled_in_window > mon.max_troubled;
    let why = if u.kkt_norm.is_nan() || u.kkt_norm > mon.divergence {
        *initialised = false;
        // A restart now; the episode (if the window is full of trouble) goes on from it.
        *episode = struggling.then_some(0);
        Some(FallbackReason::Diverging)
    } else if struggling {
        // The first update of an episode restarts the solver, and so does every
        // `window`-th one after it while the trouble lasts.
        let n = episode.map_or(0, |n| n + 1);
        if n % window.len() == 0 {
            *initialised = false;
        }
        *episode = Some(n);
        Some(FallbackReason::Struggling)
    } else {
        *episode = None;
        None
    };
    if let Some(why) = why {
        return fallback(&*s, &mut *counters, status, why);
    }
    let p = s.problem();
    ModulatorOutput {
        gamma_a: p.input_of(m.z_a, &u0),
        z_a_next: p.impedance_after(m.z_a, &u0),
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
        let n = &cfg.nmpc;
        let tau = n.fallback_time_constant_s;
        let monitor = MonitorSettings {
            tolerance: n.kkt_tolerance,
            divergence: n.divergence_kkt_norm,
            max_troubled: usize::try_from(n.monitor_max_troubled).unwrap_or(usize::MAX),
            fallback_step: if tau > 0.0 {
                1.0 - (-n.sample_time_s / tau).exp()
            } else {
                1.0
            },
            fallback_z: [
                n.fallback_damping_nms_per_rad,
                n.fallback_stiffness_nm_per_rad,
            ],
        };
        if !(monitor.fallback_step.is_finite()
            && cfg.automation.impedance_in_bounds(monitor.fallback_z))
        {
            return Err(NmpcError::InvalidConfig(
                "the fallback impedance must lie within automation.min_*/max_* and its time constant be finite",
            ));
        }
        let window = usize::try_from(n.monitor_window_updates)
            .ok()
            .filter(|w| (1..=100_000).contains(w))
            .ok_or(NmpcError::InvalidConfig(
                "monitor_window_updates must be in [1, 100000]",
            ))?;
        Ok(Self {
            engine,
            dt: n.sample_time_s,
            monitor,
            window: Window::new(window),
            initialised: false,
            ever_initialised: false,
            episode: None,
            counters: ModulatorCounters::default(),
        })
    }

    /// Counts since construction: updates, fallbacks, restarts, troubled and saturated updates.
    pub fn counters(&self) -> ModulatorCounters {
        self.counters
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

    /// One sample at time `t`: returns `Γ_A` and the resulting `Z_A` (within the bounds
    /// whatever happens), never fails. On a non-finite measurement, a failed
    /// (re)initialisation, a non-finite solver value, `‖F‖ > divergence_kkt_norm` or the
    /// divergence monitor's verdict (more than `monitor_max_troubled` troubled updates in its
    /// window) the output moves `Z_A` towards the configured fallback impedance with the
    /// time constant `fallback_time_constant_s`, and the next update re-initialises from the
    /// `Z_A` in force (in a monitor episode: at its start and every `monitor_window_updates`
    /// updates while it lasts; the solver runs on in between, and the output returns to the
    /// solver's once the window holds no more than `monitor_max_troubled` troubled updates).
    pub fn update(&mut self, t: f64, m: &Measurement) -> ModulatorOutput {
        let dt = self.dt;
        let mon = self.monitor;
        with_solver!(&mut self.engine, s => step_generic(
            s,
            Run {
                initialised: &mut self.initialised,
                ever_initialised: &mut self.ever_initialised,
                episode: &mut self.episode,
                window: &mut self.window,
                counters: &mut self.counters,
            },
            t,
            m,
            dt,
            &mon,
        ))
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
