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

    fn best_response(&mut self, agent: Agent, t: f64, x: &[f64; NX]) -> Result<f64, NashError> {
        let other = self.plan(agent.other());
        let before = self.plan(agent);
        let s = self.solver_mut(agent);
        s.problem_mut().set_other_plan(other);
        match s.init(t, x) {
            Ok(_) | Err(CgmresError::InitNotConverged { .. }) => {}
            Err(source) => return Err(NashError::Solver { agent, source }),
        }
        let after = self.plan(agent);
        Ok(before
            .iter()
            .zip(&after)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max))
    }

    fn kkt_norm(&mut self, agent: Agent, t: f64, x: &[f64; NX]) -> Result<f64, NashError> {
        let other = self.plan(agent.other());
        let s = self.solver_mut(agent);
        s.problem_mut().set_other_plan(other);
        let f = s
            .evaluate_kkt(t, x)
            .map_err(|source| NashError::Solver { agent, source })?;
        Ok(f.iter().map(|v| v * v).sum::<f64>().sqrt())
    }

    fn set_plan(&mut self, agent: Agent, plan: &[f64]) {
        for (u, v) in self.solver_mut(agent).solution_mut().iter_mut().zip(plan) {
            u[0] = *v;
        }
    }

    /// `[F_H; F_A]` at the plans `u = [U_H; U_A]`.
    fn joint_kkt(
        &mut self,
        t: f64,
        x: &[f64; NX],
        u: &[f64],
        out: &mut [f64],
    ) -> Result<(), NashError> {
        let n = self.moves;
        let (uh, ua) = u.split_at(n);
        self.set_plan(Agent::Human, uh);
        self.set_plan(Agent::Automation, ua);
        for (agent, own, other, dst) in [(Agent::Human, uh, ua, 0), (Agent::Automation, ua, uh, n)]
        {
            let _ = own;
            let s = self.solver_mut(agent);
            s.problem_mut().set_other_plan(other.iter().copied());
            let f = s
                .evaluate_kkt(t, x)
                .map_err(|source| NashError::Solver { agent, source })?;
            out[dst..dst + n].copy_from_slice(&f[..n]);
        }
        Ok(())
    }

    /// One Newton-GMRES step on `[F_H; F_A] = 0` (module docs).
    fn joint_newton_step(&mut self, t: f64, x: &[f64; NX]) -> Result<(), NashError> {
        let n = 2 * self.moves;
        let mut u = self.plan(Agent::Human);
        u.extend(self.plan(Agent::Automation));
        let mut f0 = vec![0.0; n];
        self.joint_kkt(t, x, &u, &mut f0)?;
        let r0: Vec<f64> = f0.iter().map(|v| -v).collect();
        let mut d = vec![0.0; n];
        let h = 1e-6;
        let mut probe = vec![0.0; n];
        let mut err = None;
        let mut ws = std::mem::replace(&mut self.joint, GmresWorkspace::new(1, 1));
        let report = ws.solve_from_residual(&mut d, &r0, n, 1e-10, |v, out| {
            for i in 0..n {
                probe[i] = u[i] + h * v[i];
            }
            if let Err(e) = self.joint_kkt(t, x, &probe, out) {
                err = Some(e);
                out.fill(0.0);
                return;
            }
            for i in 0..n {
                out[i] = (out[i] - f0[i]) / h;
            }
        });
        self.joint = ws;
        if let Some(e) = err {
            return Err(e);
        }
        let ok = report.finite && d.iter().all(|v| v.is_finite());
        let next: Vec<f64> = if ok {
            u.iter().zip(&d).map(|(a, b)| a + b).collect()
        } else {
            u
        };
        let (uh, ua) = next.split_at(self.moves);
        self.set_plan(Agent::Human, uh);
        self.set_plan(Agent::Automation, ua);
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
        let (uh, ua) = (self.plan(Agent::Human), self.plan(Agent::Automation));
        let (j_human, human_features) = self.human.problem().plan_cost(t, x, &uh, &ua);
        let (j_automation, automation_features) =
            self.automation.problem().plan_cost(t, x, &ua, &uh);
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
