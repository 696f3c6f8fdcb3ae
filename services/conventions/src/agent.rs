//! One agent's higher-level problem (seed Eq. 4.9) as an [`OcpProblem`] for rig-cgmres.
//!
//! ```text
//! J = Σ_{k=1}^{N_P} w_R (y_V(k) − r_R(k))² + w_L (y_V(k) − r_L(k))² + w_θ θ(k)² + ρ θ̇(k)²
//! ```
//!
//! over the exact zero-order-hold model ([`crate::model`]) with the other agent's planned
//! intent rates fixed. Each ‖·‖_w of Eq. 4.9 is read as a weighted square (differentiable,
//! seed trap list); ρ is `rate_penalty_per_rad2_s2` (not in the seed, keeps the KKT system
//! regular). The N_P steps of T_s are grouped into N_C moves of `m = N_P / N_C` steps: the
//! solver's stages are the moves (Δτ = m·T_s), its unknowns one intent rate per move, and
//! each stage's cost sums the m steps it covers exactly (the states inside a move are
//! `Φ_j x + Γ_j u`, j = 1 … m).
//!
//! rig-cgmres takes a discrete map as `f = (Φ_m x + Γ_m u − x)/Δτ` and the stage cost as
//! `L = C_k/Δτ` (its problem docs): then its KKT vector is `F = ∇_U J / Δτ` exactly, which
//! `tests/agent.rs` checks against finite differences of [`AgentProblem::plan_cost`].

use crate::model::{AUTOMATION_INTENT, Discrete, HUMAN_INTENT, LATERAL, ModelError, NU, NX};
use crate::scenario::Scenario;
use rig_cgmres::{OcpCost, OcpProblem};

/// Which agent a problem belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Agent {
    /// The driver (θ_H, Eq. 4.9a).
    Human,
    /// The automation (θ_A, Eq. 4.9b).
    Automation,
}

impl Agent {
    /// Index of its rate in the model's input.
    pub fn input(self) -> usize {
        match self {
            Agent::Human => 0,
            Agent::Automation => 1,
        }
    }

    /// Index of its intent in the model's state.
    pub fn intent_state(self) -> usize {
        match self {
            Agent::Human => HUMAN_INTENT,
            Agent::Automation => AUTOMATION_INTENT,
        }
    }

    /// The other agent.
    pub fn other(self) -> Agent {
        match self {
            Agent::Human => Agent::Automation,
            Agent::Automation => Agent::Human,
        }
    }
}

/// An agent's feature weights `w = [w_R, w_L, w_θ]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    /// w_R: follow the path right of the obstacle.
    pub right: f64,
    /// w_L: follow the path left of it.
    pub left: f64,
    /// w_θ: effort.
    pub effort: f64,
}

impl Weights {
    /// `[w_R, 1 − w_R, w_θ]`, the parametrisation of §4.3.1 / §4.4.
    pub fn from_right(right: f64, effort: f64) -> Self {
        Self {
            right,
            left: 1.0 - right,
            effort,
        }
    }
}

/// The feature sums of one plan (Eq. 4.9's φ, squared, summed over the horizon).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Features {
    /// Σ (y_V − r_R)².
    pub right: f64,
    /// Σ (y_V − r_L)².
    pub left: f64,
    /// Σ θ².
    pub effort: f64,
    /// Σ θ̇² (over the steps).
    pub rate: f64,
}

impl Features {
    /// `w · φ` plus the rate penalty.
    pub fn cost(&self, w: &Weights, rate_penalty: f64) -> f64 {
        w.right * self.right
            + w.left * self.left
            + w.effort * self.effort
            + rate_penalty * self.rate
    }
}

/// Rows of the model inside a move: what y_V and the agent's θ are j steps into it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SubRows {
    phi_y: [f64; NX],
    phi_th: [f64; NX],
    gamma_y: [f64; NU],
    gamma_th: [f64; NU],
}

/// One agent's higher-level problem (see the module docs).
#[derive(Debug, Clone)]
pub struct AgentProblem {
    agent: Agent,
    weights: Weights,
    rate_penalty: f64,
    step_s: f64,
    n_stages: usize,
    mv: Discrete,
    sub: Vec<SubRows>,
    scenario: Scenario,
    other_plan: Vec<f64>,
    grid_t0: f64,
    dtau: f64,
    refs: Vec<[f64; 2]>,
}

impl AgentProblem {
    /// The problem of `agent` with `n_stages` moves of `steps_per_move` steps of `step`
    /// (the model's ZOH map over one step) each.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        agent: Agent,
        weights: Weights,
        rate_penalty: f64,
        step: &Discrete,
        steps_per_move: usize,
        n_stages: usize,
        scenario: Scenario,
    ) -> Result<Self, ModelError> {
        if steps_per_move == 0 || n_stages == 0 {
            return Err(ModelError::Parameter {
                name: "moves and steps per move",
                value: (steps_per_move.min(n_stages)) as f64,
                allowed: ">= 1",
            });
        }
        // Φ_j, Γ_j for j = 1 … m by repeated steps (the ZOH map composes exactly).
        let mut sub = Vec::with_capacity(steps_per_move);
        let mut phi = identity();
        let mut gamma = [[0.0; NU]; NX];
        let th = agent.intent_state();
        for _ in 0..steps_per_move {
            let (p, g) = compose(step, &phi, &gamma);
            phi = p;
            gamma = g;
            sub.push(SubRows {
                phi_y: phi[LATERAL],
                phi_th: phi[th],
                gamma_y: gamma[LATERAL],
                gamma_th: gamma[th],
            });
        }
        let mv = Discrete {
            phi,
            gamma,
            step_s: step.step_s * steps_per_move as f64,
        };
        let dtau = mv.step_s;
        Ok(Self {
            agent,
            weights,
            rate_penalty,
            step_s: step.step_s,
            n_stages,
            mv,
            sub,
            scenario,
            other_plan: vec![0.0; n_stages],
            grid_t0: f64::NAN,
            dtau,
            refs: vec![[0.0; 2]; n_stages * steps_per_move],
        })
    }

    /// Whose problem this is.
    pub fn agent(&self) -> Agent {
        self.agent
    }

    /// Its weights.
    pub fn weights(&self) -> Weights {
        self.weights
    }

    /// New weights (the automation's intent adaptation).
    pub fn set_weights(&mut self, w: Weights) {
        self.weights = w;
    }

    /// The rate penalty ρ.
    pub fn rate_penalty(&self) -> f64 {
        self.rate_penalty
    }

    /// Duration of one move, Δτ.
    pub fn move_s(&self) -> f64 {
        self.dtau
    }

    /// The other agent's planned rates, one per move (shorter plans are padded with 0).
    pub fn set_other_plan(&mut self, plan: impl IntoIterator<Item = f64>) {
        let mut it = plan.into_iter();
        for v in self.other_plan.iter_mut() {
            *v = it.next().unwrap_or(0.0);
        }
    }

    /// The other agent's planned rates.
    pub fn other_plan(&self) -> &[f64] {
        &self.other_plan
    }

    fn inputs(&self, k: usize, own: f64) -> [f64; NU] {
        let other = self.other_plan.get(k).copied().unwrap_or(0.0);
        let mut u = [0.0; NU];
        u[self.agent.input()] = own;
        u[self.agent.other().input()] = other;
        u
    }

    fn stage_of(&self, t: f64) -> usize {
        let k = ((t - self.grid_t0) / self.dtau).round();
        if k.is_finite() && k > 0.0 {
            (k as usize).min(self.n_stages - 1)
        } else {
            0
        }
    }

    fn refs_at(&self, k: usize, j: usize, t: f64) -> [f64; 2] {
        let idx = k * self.sub.len() + j;
        if t.to_bits() == (self.grid_t0 + k as f64 * self.dtau).to_bits()
            && let Some(r) = self.refs.get(idx)
        {
            *r
        } else {
            self.scenario.references(t + (j + 1) as f64 * self.step_s)
        }
    }

    /// Block cost `C_k` of move `k` at `(x, u)` and, if asked, its gradients.
    fn block(
        &self,
        k: usize,
        t: f64,
        x: &[f64; NX],
        own: f64,
        grad: Option<(&mut [f64; NX], &mut f64)>,
    ) -> (f64, Features) {
        self.block_with(k, t, x, &self.inputs(k, own), true, grad)
    }

    /// [`Self::block`] at the inputs `u` (own and other), the references from the grid's
    /// cache (`cached`) or from the scenario.
    fn block_with(
        &self,
        k: usize,
        t: f64,
        x: &[f64; NX],
        u: &[f64; NU],
        cached: bool,
        grad: Option<(&mut [f64; NX], &mut f64)>,
    ) -> (f64, Features) {
        let me = self.agent.input();
        let own = u[me];
        let w = self.weights;
        let mut f = Features::default();
        let mut gx = [0.0; NX];
        let mut gu = 0.0;
        for (j, s) in self.sub.iter().enumerate() {
            let y = dot(&s.phi_y, x) + s.gamma_y[0] * u[0] + s.gamma_y[1] * u[1];
            let th = dot(&s.phi_th, x) + s.gamma_th[0] * u[0] + s.gamma_th[1] * u[1];
            let [rr, rl] = if cached {
                self.refs_at(k, j, t)
            } else {
                self.scenario.references(t + (j + 1) as f64 * self.step_s)
            };
            let (er, el) = (y - rr, y - rl);
            f.right += er * er;
            f.left += el * el;
            f.effort += th * th;
            let dy = 2.0 * (w.right * er + w.left * el);
            let dth = 2.0 * w.effort * th;
            for ((g, py), pt) in gx.iter_mut().zip(&s.phi_y).zip(&s.phi_th) {
                *g += dy * py + dth * pt;
            }
            gu += dy * s.gamma_y[me] + dth * s.gamma_th[me];
        }
        let m = self.sub.len() as f64;
        f.rate = m * own * own;
        gu += 2.0 * self.rate_penalty * m * own;
        if let Some((gxo, guo)) = grad {
            *gxo = gx;
            *guo = gu;
        }
        (f.cost(&w, self.rate_penalty), f)
    }

    /// `J` of Eq. 4.9 (with the rate penalty) and its features for the agent's own plan
    /// `own` (one rate per move) and the other's `other`, from `x0` at `t`.
    pub fn plan_cost(&self, t: f64, x0: &[f64; NX], own: &[f64], other: &[f64]) -> (f64, Features) {
        let mut x = *x0;
        let mut total = Features::default();
        for k in 0..self.n_stages {
            let mut u = [0.0; NU];
            u[self.agent.input()] = own.get(k).copied().unwrap_or(0.0);
            u[self.agent.other().input()] = other.get(k).copied().unwrap_or(0.0);
            let tk = t + k as f64 * self.dtau;
            // References from the scenario: the plan may be on another grid than the cache's.
            let (_, f) = self.block_with(k, tk, &x, &u, false, None);
            total.right += f.right;
            total.left += f.left;
            total.effort += f.effort;
            total.rate += f.rate;
            x = self.mv.step(&x, &u);
        }
        (total.cost(&self.weights, self.rate_penalty), total)
    }

    fn next_state(&self, k: usize, x: &[f64; NX], own: f64) -> [f64; NX] {
        self.mv.step(x, &self.inputs(k, own))
    }

    fn hx_k(&self, k: usize, t: f64, x: &[f64; NX], own: f64, lambda: &[f64; NX]) -> [f64; NX] {
        let mut gx = [0.0; NX];
        let mut gu = 0.0;
        self.block(k, t, x, own, Some((&mut gx, &mut gu)));
        // ∂L/∂x + ((Φ − I)/Δτ)ᵀ λ with L = C/Δτ.
        let mut hx = [0.0; NX];
        for (i, h) in hx.iter_mut().enumerate() {
            let mut s = gx[i];
            for (r, l) in lambda.iter().enumerate() {
                s += self.mv.phi[r][i] * l;
            }
            *h = (s - lambda[i]) / self.dtau;
        }
        hx
    }

    fn hu_k(&self, k: usize, t: f64, x: &[f64; NX], own: f64, lambda: &[f64; NX]) -> f64 {
        let mut gx = [0.0; NX];
        let mut gu = 0.0;
        self.block(k, t, x, own, Some((&mut gx, &mut gu)));
        let me = self.agent.input();
        let mut s = gu;
        for (r, l) in lambda.iter().enumerate() {
            s += self.mv.gamma[r][me] * l;
        }
        s / self.dtau
    }
}

fn identity() -> [[f64; NX]; NX] {
    let mut m = [[0.0; NX]; NX];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    m
}

/// One more step after `(Φ, Γ)`: `(Φ₁ Φ, Φ₁ Γ + Γ₁)`.
fn compose(
    step: &Discrete,
    phi: &[[f64; NX]; NX],
    gamma: &[[f64; NU]; NX],
) -> ([[f64; NX]; NX], [[f64; NU]; NX]) {
    let mut p = [[0.0; NX]; NX];
    let mut g = [[0.0; NU]; NX];
    for i in 0..NX {
        for j in 0..NX {
            p[i][j] = (0..NX).map(|l| step.phi[i][l] * phi[l][j]).sum();
        }
        for j in 0..NU {
            g[i][j] = (0..NX).map(|l| step.phi[i][l] * gamma[l][j]).sum::<f64>() + step.gamma[i][j];
        }
    }
    (p, g)
}

#[inline]
fn dot(a: &[f64; NX], b: &[f64; NX]) -> f64 {
    let mut s = 0.0;
    for i in 0..NX {
        s += a[i] * b[i];
    }
    s
}

impl OcpProblem<NX, 1> for AgentProblem {
    type StageMemo = ();

    fn dynamics(&self, t: f64, x: &[f64; NX], u: &[f64; 1], dx: &mut [f64; NX]) {
        self.stage_dynamics(self.stage_of(t), t, x, u, dx);
    }

    fn hx(&self, t: f64, x: &[f64; NX], u: &[f64; 1], lambda: &[f64; NX], hx: &mut [f64; NX]) {
        *hx = self.hx_k(self.stage_of(t), t, x, u[0], lambda);
    }

    fn hu(&self, t: f64, x: &[f64; NX], u: &[f64; 1], lambda: &[f64; NX], hu: &mut [f64; 1]) {
        hu[0] = self.hu_k(self.stage_of(t), t, x, u[0], lambda);
    }

    fn terminal_gradient(&self, _t: f64, _x: &[f64; NX], phix: &mut [f64; NX]) {
        *phix = [0.0; NX];
    }

    fn prepare_grid(&mut self, t: f64, dtau: f64, n_stages: usize) {
        self.grid_t0 = t;
        let m = self.sub.len();
        // The solver's Δτ is N_P·T_s / N_C by construction; anything else falls back to
        // the scenario on every call (refs_at's bit check fails).
        if (dtau - self.dtau).abs() > 1e-12 * self.dtau || n_stages != self.n_stages {
            self.grid_t0 = f64::NAN;
            return;
        }
        for k in 0..n_stages {
            let tk = t + k as f64 * dtau;
            for j in 0..m {
                self.refs[k * m + j] = self.scenario.references(tk + (j + 1) as f64 * self.step_s);
            }
        }
    }

    fn stage_dynamics(&self, k: usize, _t: f64, x: &[f64; NX], u: &[f64; 1], dx: &mut [f64; NX]) {
        let next = self.next_state(k, x, u[0]);
        for i in 0..NX {
            dx[i] = (next[i] - x[i]) / self.dtau;
        }
    }

    fn stage_hx_hu(
        &self,
        k: usize,
        t: f64,
        x: &[f64; NX],
        u: &[f64; 1],
        lambda: &[f64; NX],
        hx: &mut [f64; NX],
        hu: &mut [f64; 1],
    ) {
        *hx = self.hx_k(k, t, x, u[0], lambda);
        hu[0] = self.hu_k(k, t, x, u[0], lambda);
    }

    fn stage_hu(
        &self,
        k: usize,
        t: f64,
        x: &[f64; NX],
        u: &[f64; 1],
        lambda: &[f64; NX],
        hu: &mut [f64; 1],
    ) {
        hu[0] = self.hu_k(k, t, x, u[0], lambda);
    }

    fn stage_forward(
        &self,
        k: usize,
        _t: f64,
        _dtau: f64,
        x: &[f64; NX],
        u: &[f64; 1],
        x_next: &mut [f64; NX],
        _memo: &mut (),
    ) {
        *x_next = self.next_state(k, x, u[0]);
    }
}

impl OcpCost<NX, 1> for AgentProblem {
    fn stage_lagrangian(&self, t: f64, x: &[f64; NX], u: &[f64; 1]) -> f64 {
        self.block(self.stage_of(t), t, x, u[0], None).0 / self.dtau
    }

    fn terminal_cost(&self, _t: f64, _x: &[f64; NX]) -> f64 {
        0.0
    }
}
