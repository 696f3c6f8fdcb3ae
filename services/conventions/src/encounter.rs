//! A closed-loop encounter (seed Fig. 4.5-4.7): both agents re-solve the Nash problem every
//! T_s (receding horizon), apply their first move for one step of the exact model, and the
//! vehicle passes the obstacle. [`Encounter::step`] is one such step; the automation's
//! weights may change between steps ([`Encounter::set_automation_weights`], §4.3.3).

use crate::agent::{Agent, Weights};
use crate::classify::{Interaction, classify};
use crate::model::{AUTOMATION_INTENT, COLUMN, CoupledModel, Discrete, HUMAN_INTENT, LATERAL, NX};
use crate::nash::{NashError, NashReport, NashSolver};
use crate::scenario::Scenario;
use rig_config::{InteractionMode, RigConfig};

/// One step of an encounter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time since the start (s).
    pub t_s: f64,
    /// Station along the road (m).
    pub station_m: f64,
    /// y_V (m).
    pub lateral_m: f64,
    /// r_R (m).
    pub right_path_m: f64,
    /// r_L (m).
    pub left_path_m: f64,
    /// τ_T (N·m).
    pub sensor_torque_nm: f64,
    /// θ_H (rad).
    pub human_intent_rad: f64,
    /// θ_A (rad).
    pub automation_intent_rad: f64,
    /// θ_S (rad).
    pub column_rad: f64,
    /// The automation's w_AR in force.
    pub automation_right_weight: f64,
    /// The Nash solve at this step.
    pub nash: NashReport,
}

/// What an encounter came to.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Every step.
    pub samples: Vec<Sample>,
    /// The vehicle came closer to the obstacle than the clearance.
    pub hit: bool,
    /// y_V at the obstacle's station (m, interpolated).
    pub lateral_at_obstacle_m: f64,
    /// Mean over the steps of J_coop at each step's Nash solution (V_coop).
    pub mean_cooperative: f64,
    /// Mean over the steps of J_comp (V_comp).
    pub mean_competitive: f64,
    /// max |τ_T| (N·m).
    pub peak_sensor_torque_nm: f64,
    /// RMS τ_T (N·m).
    pub rms_sensor_torque_nm: f64,
    /// Largest number of Nash rounds in a step.
    pub max_nash_iterations: u32,
    /// Steps whose Nash iteration hit its round limit.
    pub unconverged_steps: usize,
    /// Largest Nash residual over the steps.
    pub max_residual: f64,
}

/// A running encounter.
#[derive(Debug, Clone)]
pub struct Encounter {
    model: CoupledModel,
    step_map: Discrete,
    scenario: Scenario,
    nash: NashSolver,
    x: [f64; NX],
    k: usize,
    steps: usize,
    step_s: f64,
    classification: Interaction,
    eps: [f64; 3],
}

impl Encounter {
    /// An encounter in `mode` with both agents' weights, from a validated configuration.
    pub fn new(
        cfg: &RigConfig,
        mode: InteractionMode,
        human: Weights,
        automation: Weights,
    ) -> Result<Self, NashError> {
        let c = &cfg.conventions;
        let model = CoupledModel::for_mode(cfg, mode)?;
        let scenario = Scenario::new(c, model.speed_m_per_s());
        let step_map = model.discretise(c.sample_time_s)?;
        let nash = NashSolver::new(c, &model, &scenario, human, automation)?;
        let steps = (scenario.duration_s() / c.sample_time_s).ceil() as usize;
        let eps = [
            c.epsilon_undecided,
            c.epsilon_competitive,
            c.epsilon_cooperative,
        ];
        Ok(Self {
            classification: classify(&human, &automation, eps),
            model,
            step_map,
            scenario,
            nash,
            x: [0.0; NX],
            k: 0,
            steps,
            step_s: c.sample_time_s,
            eps,
        })
    }

    /// The model.
    pub fn model(&self) -> &CoupledModel {
        &self.model
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The state.
    pub fn state(&self) -> &[f64; NX] {
        &self.x
    }

    /// Steps of a whole run.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Steps taken.
    pub fn steps_done(&self) -> usize {
        self.k
    }

    /// Whether the run has reached its end station.
    pub fn finished(&self) -> bool {
        self.k >= self.steps
    }

    /// §4.3.1's classification of the weights in force.
    pub fn classification(&self) -> Interaction {
        self.classification
    }

    /// The agents' current weights.
    pub fn weights(&self, agent: Agent) -> Weights {
        self.nash.weights(agent)
    }

    /// Changes the automation's weights from the next step on.
    pub fn set_automation_weights(&mut self, w: Weights) {
        self.nash.set_weights(Agent::Automation, w);
        self.classification = classify(&self.nash.weights(Agent::Human), &w, self.eps);
    }

    /// One step: the Nash solve at the current state, then one T_s of the model.
    pub fn step(&mut self) -> Result<Sample, NashError> {
        let t = self.k as f64 * self.step_s;
        let report = self.nash.solve(t, &self.x)?;
        let [rr, rl] = self.scenario.references(t);
        let sample = Sample {
            t_s: t,
            station_m: self.scenario.station_m(t),
            lateral_m: self.x[LATERAL],
            right_path_m: rr,
            left_path_m: rl,
            sensor_torque_nm: self.model.sensor_torque_nm(&self.x),
            human_intent_rad: self.x[HUMAN_INTENT],
            automation_intent_rad: self.x[AUTOMATION_INTENT],
            column_rad: self.x[COLUMN],
            automation_right_weight: self.nash.weights(Agent::Automation).right,
            nash: report,
        };
        self.x = self.step_map.step(&self.x, &self.nash.inputs());
        self.k += 1;
        Ok(sample)
    }

    /// Runs to the end station and sums up.
    pub fn run(mut self) -> Result<Outcome, NashError> {
        let mut samples = Vec::with_capacity(self.steps);
        while !self.finished() {
            samples.push(self.step()?);
        }
        Ok(summarise(samples, &self.scenario))
    }
}

/// The outcome of the steps of one run.
pub fn summarise(samples: Vec<Sample>, scenario: &Scenario) -> Outcome {
    let n = samples.len().max(1) as f64;
    let s_o = scenario.obstacle_station_m();
    let lateral_at_obstacle_m = samples
        .windows(2)
        .find(|w| w[0].station_m <= s_o && w[1].station_m >= s_o)
        .map(|w| {
            let span = w[1].station_m - w[0].station_m;
            let f = if span > 0.0 {
                (s_o - w[0].station_m) / span
            } else {
                0.0
            };
            w[0].lateral_m + f * (w[1].lateral_m - w[0].lateral_m)
        })
        .unwrap_or(f64::NAN);
    // A run that never reached the obstacle (NaN) counts as a hit: nothing shows it cleared.
    let hit =
        lateral_at_obstacle_m.is_nan() || lateral_at_obstacle_m.abs() < scenario.clearance_m();
    Outcome {
        hit,
        lateral_at_obstacle_m,
        mean_cooperative: samples.iter().map(|s| s.nash.cooperative()).sum::<f64>() / n,
        mean_competitive: samples.iter().map(|s| s.nash.competitive()).sum::<f64>() / n,
        peak_sensor_torque_nm: samples
            .iter()
            .map(|s| s.sensor_torque_nm.abs())
            .fold(0.0, f64::max),
        rms_sensor_torque_nm: (samples
            .iter()
            .map(|s| s.sensor_torque_nm * s.sensor_torque_nm)
            .sum::<f64>()
            / n)
            .sqrt(),
        max_nash_iterations: samples.iter().map(|s| s.nash.iterations).max().unwrap_or(0),
        unconverged_steps: samples.iter().filter(|s| !s.nash.converged).count(),
        max_residual: samples.iter().map(|s| s.nash.residual).fold(0.0, f64::max),
        samples,
    }
}
