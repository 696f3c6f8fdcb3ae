//! The open-loop Nash solution of seed Eq. 4.10-4.13 by alternating best responses.
//!
//! Each round solves the driver's problem against the automation's current plan, then the
//! automation's against the driver's new plan (Gauss-Seidel order), each with rig-cgmres's
//! Newton-GMRES ([`Cgmres::init`], warm-started from the agent's previous plan: at most
//! I_max,out Newton steps of I_max,in GMRES iterations down to the KKT norm δ, Table 4.1).
//! The iteration stops when neither agent's plan moves by more than
//! `nash_tolerance_rad_per_s` in a round (max norm over the moves), or after
//! `nash_max_iterations` rounds. The residual reported is the larger of both agents' KKT
//! norms at the final pair: each plan's optimality against the other's final plan, i.e. how
//! far the pair is from satisfying Eq. 4.12-4.13.
//!
//! When the agents conflict with similar impedances the best responses nearly cancel each
//! other and the alternation contracts slowly (a round shrinks the change by a few per cent
//! in the neutral mode's reverse intent). So every round after the first is preceded by one
//! joint Newton-GMRES step on both agents' stacked KKT conditions `[F_H; F_A] = 0`, the
//! conditions a Nash pair satisfies (rig-cgmres's [`GmresWorkspace`], forward-difference
//! products, `2·N_C` iterations): the problems are linear-quadratic, so that step lands on
//! the pair, and the round after it checks that neither best response moves any more. The
//! convergence criterion stays the seed's: a round of alternating solves that changes
//! neither plan.
//!
//! Then J_H and J_A are evaluated at the pair (Eq. 4.9, with the rate penalty), and split
//! into J_coop = (J_H + J_A)/2 and J_comp = (J_H − J_A)/2 (Eq. 4.15).

use crate::agent::{Agent, AgentProblem, Features, Weights};
use crate::model::{CoupledModel, ModelError, NU, NX};
use crate::scenario::Scenario;
use rig_cgmres::{Cgmres, CgmresConfig, CgmresError, GmresWorkspace, Horizon};
use rig_config::ConventionsSection;

/// Why a Nash solve failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NashError {
    /// The model or a problem could not be built.
    #[error("model: {0}")]
    Model(#[from] ModelError),
    /// The solver refused its configuration or met a non-finite value.
    #[error("{agent:?}'s best response: {source}")]
    Solver {
        /// Whose problem.
        agent: Agent,
        /// What the solver said.
        source: CgmresError,
    },
}

/// The result of one Nash solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NashReport {
    /// Rounds of alternating best responses.
    pub iterations: u32,
    /// Whether the last round moved neither plan by more than the tolerance.
    pub converged: bool,
    /// The largest change of a plan in the last round (rad/s).
    pub last_change_rad_per_s: f64,
    /// max(‖F_H‖, ‖F_A‖) at the final pair.
    pub residual: f64,
    /// J_H at the pair.
    pub j_human: f64,
    /// J_A at the pair.
    pub j_automation: f64,
    /// The driver's features.
    pub human_features: Features,
    /// The automation's features.
    pub automation_features: Features,
}

impl NashReport {
    /// J_coop (Eq. 4.15a).
    pub fn cooperative(&self) -> f64 {
        0.5 * (self.j_human + self.j_automation)
    }

    /// J_comp (Eq. 4.15b).
    pub fn competitive(&self) -> f64 {
        0.5 * (self.j_human - self.j_automation)
    }
}

/// Both agents' solvers and the iteration's settings.
#[derive(Debug, Clone)]
pub struct NashSolver {
    human: Cgmres<AgentProblem, NX, 1>,
    automation: Cgmres<AgentProblem, NX, 1>,
    tolerance: f64,
    max_iterations: u32,
    moves: usize,
    joint: GmresWorkspace,
    joint_step: bool,
    /// Scratch of `moves` (an agent's plan before its best response).
    before: Vec<f64>,
    /// Scratch of the joint step, `2·moves` each: the stacked plans, F at them, −F, the
    /// step, a probe and F at the probe.
    joint_u: Vec<f64>,
    joint_f0: Vec<f64>,
    joint_r0: Vec<f64>,
    joint_d: Vec<f64>,
    joint_probe: Vec<f64>,
    /// Scratch of the plans at the pair (`plan_cost`).
    plan_h: Vec<f64>,
    plan_a: Vec<f64>,
}

impl NashSolver {
    /// Both problems on `model` for `scenario` with the given weights, from `[conventions]`.
    pub fn new(
        cfg: &ConventionsSection,
        model: &CoupledModel,
        scenario: &Scenario,
        human: Weights,
        automation: Weights,
    ) -> Result<Self, NashError> {
        let step = model.discretise(cfg.prediction_step_s)?;
        let moves = cfg.control_horizon_steps.max(1) as usize;
        let per_move = cfg.steps_per_move().max(1) as usize;
        let make = |agent, w| -> Result<Cgmres<AgentProblem, NX, 1>, NashError> {
            let p = AgentProblem::new(
                agent,
                w,
                cfg.rate_penalty_per_rad2_s2,
                &step,
                per_move,
                moves,
                scenario.clone(),
            )?;
            let horizon = Horizon::Fixed {
                length: p.move_s() * moves as f64,
            };
            let mut c = CgmresConfig::new(moves, horizon, cfg.sample_time_s);
            c.init_tol = cfg.kkt_tolerance;
            c.init_max_newton = cfg.max_newton_iterations as usize;
            c.init_k_max = Some(cfg.gmres_iterations as usize);
            c.k_max = cfg.gmres_iterations as usize;
            Cgmres::new(p, c).map_err(|source| NashError::Solver { agent, source })
        };
        Ok(Self {
            human: make(Agent::Human, human)?,
            automation: make(Agent::Automation, automation)?,
            tolerance: cfg.nash_tolerance_rad_per_s,
            max_iterations: cfg.nash_max_iterations.max(1),
            moves,
            joint: GmresWorkspace::new(2 * moves, 2 * moves),
            joint_step: true,
            before: vec![0.0; moves],
            joint_u: vec![0.0; 2 * moves],
            joint_f0: vec![0.0; 2 * moves],
            joint_r0: vec![0.0; 2 * moves],
            joint_d: vec![0.0; 2 * moves],
            joint_probe: vec![0.0; 2 * moves],
            plan_h: vec![0.0; moves],
            plan_a: vec![0.0; moves],
        })
    }

    /// Without the joint Newton step (module docs): the seed's plain alternation, for
    /// comparison.
    pub fn without_joint_step(mut self) -> Self {
        self.joint_step = false;
        self
    }

    fn solver(&self, agent: Agent) -> &Cgmres<AgentProblem, NX, 1> {
        match agent {
            Agent::Human => &self.human,
            Agent::Automation => &self.automation,
        }
    }

    fn solver_mut(&mut self, agent: Agent) -> &mut Cgmres<AgentProblem, NX, 1> {
        match agent {
            Agent::Human => &mut self.human,
            Agent::Automation => &mut self.automation,
        }
    }

    /// An agent's weights.
    pub fn weights(&self, agent: Agent) -> Weights {
        self.solver(agent).problem().weights()
    }

    /// New weights for an agent (the automation's intent adaptation, §4.3.3).
    pub fn set_weights(&mut self, agent: Agent, w: Weights) {
        self.solver_mut(agent).problem_mut().set_weights(w);
    }

    /// An agent's planned intent rates, one per move.
    pub fn plan(&self, agent: Agent) -> Vec<f64> {
        self.solver(agent).solution().iter().map(|u| u[0]).collect()
    }

    /// Both agents' first moves `[θ̇_H, θ̇_A]`: what is applied until the next solve.
    pub fn inputs(&self) -> [f64; NU] {
        let mut u = [0.0; NU];
        u[Agent::Human.input()] = self.human.control()[0];
        u[Agent::Automation.input()] = self.automation.control()[0];
        u
    }

    /// Moves of the horizon.
    pub fn moves(&self) -> usize {
        self.moves
    }

    /// The agent's solver and the other's (split borrows, no copies).
    fn pair_mut(
        &mut self,
        agent: Agent,
    ) -> (
        &mut Cgmres<AgentProblem, NX, 1>,
        &Cgmres<AgentProblem, NX, 1>,
    ) {
        match agent {
            Agent::Human => (&mut self.human, &self.automation),
            Agent::Automation => (&mut self.automation, &self.human),
        }
    }

    /// Hands the other agent's current plan to `agent`'s problem.
    fn share_other_plan(&mut self, agent: Agent) {
        let (s, o) = self.pair_mut(agent);
        s.problem_mut()
            .set_other_plan(o.solution().iter().map(|u| u[0]));
    }

    fn best_response(&mut self, agent: Agent, t: f64, x: &[f64; NX]) -> Result<f64, NashError> {
        self.share_other_plan(agent);
        let mut before = std::mem::take(&mut self.before);
        for (b, u) in before.iter_mut().zip(self.solver(agent).solution()) {
            *b = u[0];
        }
        let s = self.solver_mut(agent);
        let outcome = s.init(t, x);
        let change = before
            .iter()
            .zip(s.solution())
            .map(|(a, u)| (a - u[0]).abs())
            .fold(0.0, f64::max);
        self.before = before;
        match outcome {
            Ok(_) | Err(CgmresError::InitNotConverged { .. }) => Ok(change),
            Err(source) => Err(NashError::Solver { agent, source }),
        }
    }

    fn kkt_norm(&mut self, agent: Agent, t: f64, x: &[f64; NX]) -> Result<f64, NashError> {
        self.share_other_plan(agent);
        let s = self.solver_mut(agent);
        let f = s
            .evaluate_kkt(t, x)
            .map_err(|source| NashError::Solver { agent, source })?;
        Ok(f.iter().map(|v| v * v).sum::<f64>().sqrt())
    }

    /// One Newton-GMRES step on `[F_H; F_A] = 0` (module docs). Allocation-free: the
    /// stacked vectors are the solver's scratch.
    fn joint_newton_step(&mut self, t: f64, x: &[f64; NX]) -> Result<(), NashError> {
        let Self {
            human,
            automation,
            joint,
            joint_u: u,
            joint_f0: f0,
            joint_r0: r0,
            joint_d: d,
            joint_probe: probe,
            moves,
            ..
        } = self;
        let m = *moves;
        let n = 2 * m;
        for (dst, v) in u[..m].iter_mut().zip(human.solution()) {
            *dst = v[0];
        }
        for (dst, v) in u[m..].iter_mut().zip(automation.solution()) {
            *dst = v[0];
        }
        joint_kkt(human, automation, m, t, x, u, f0)?;
        for (r, f) in r0.iter_mut().zip(f0.iter()) {
            *r = -f;
        }
        d.fill(0.0);
        let h = 1e-6;
        let mut err = None;
        let report = joint.solve_from_residual(d, r0, n, 1e-10, |v, out| {
            for i in 0..n {
                probe[i] = u[i] + h * v[i];
            }
            if let Err(e) = joint_kkt(human, automation, m, t, x, probe, out) {
                err = Some(e);
                out.fill(0.0);
                return;
            }
            for i in 0..n {
                out[i] = (out[i] - f0[i]) / h;
            }
        });
        if let Some(e) = err {
            return Err(e);
        }
        if report.finite && d.iter().all(|v| v.is_finite()) {
            for (a, b) in u.iter_mut().zip(d.iter()) {
                *a += b;
            }
        }
        set_plan(human, &u[..m]);
        set_plan(automation, &u[m..]);
        Ok(())
    }

    /// The Nash solution at time `t` from state `x` (see the module docs).
    pub fn solve(&mut self, t: f64, x: &[f64; NX]) -> Result<NashReport, NashError> {
        let mut iterations = 0;
        let mut change = f64::INFINITY;
        while iterations < self.max_iterations {
            if iterations > 0 && self.joint_step {
                self.joint_newton_step(t, x)?;
            }
            iterations += 1;
            let dh = self.best_response(Agent::Human, t, x)?;
            let da = self.best_response(Agent::Automation, t, x)?;
            change = dh.max(da);
            if change <= self.tolerance {
                break;
            }
        }
        let residual =
            self.kkt_norm(Agent::Human, t, x)?
                .max(self.kkt_norm(Agent::Automation, t, x)?);
        let (mut uh, mut ua) = (
            std::mem::take(&mut self.plan_h),
            std::mem::take(&mut self.plan_a),
        );
        for (dst, v) in uh.iter_mut().zip(self.human.solution()) {
            *dst = v[0];
        }
        for (dst, v) in ua.iter_mut().zip(self.automation.solution()) {
            *dst = v[0];
        }
        let (j_human, human_features) = self.human.problem().plan_cost(t, x, &uh, &ua);
        let (j_automation, automation_features) =
            self.automation.problem().plan_cost(t, x, &ua, &uh);
        self.plan_h = uh;
        self.plan_a = ua;
        Ok(NashReport {
            iterations,
            converged: change <= self.tolerance,
            last_change_rad_per_s: change,
            residual,
            j_human,
            j_automation,
            human_features,
            automation_features,
        })
    }
}

/// Writes `plan` (one rate per move) into a solver's solution.
fn set_plan(s: &mut Cgmres<AgentProblem, NX, 1>, plan: &[f64]) {
    for (u, v) in s.solution_mut().iter_mut().zip(plan) {
        u[0] = *v;
    }
}

/// `[F_H; F_A]` at the plans `u = [U_H; U_A]` (`m` moves each), into `out`.
fn joint_kkt(
    human: &mut Cgmres<AgentProblem, NX, 1>,
    automation: &mut Cgmres<AgentProblem, NX, 1>,
    m: usize,
    t: f64,
    x: &[f64; NX],
    u: &[f64],
    out: &mut [f64],
) -> Result<(), NashError> {
    let (uh, ua) = u.split_at(m);
    set_plan(human, uh);
    set_plan(automation, ua);
    for (agent, s, other, dst) in [
        (Agent::Human, &mut *human, ua, 0),
        (Agent::Automation, &mut *automation, uh, m),
    ] {
        s.problem_mut().set_other_plan(other.iter().copied());
        let f = s
            .evaluate_kkt(t, x)
            .map_err(|source| NashError::Solver { agent, source })?;
        out[dst..dst + m].copy_from_slice(&f[..m]);
    }
    Ok(())
}
