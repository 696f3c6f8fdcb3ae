//! Chapter 4's higher level inside the rig (docs/conventions.md §11): one agent's half of
//! the open-loop Nash game, re-solved every T_s on the state the rig gives it, and — for the
//! automation — the intent-adaptation policy of §4.3.3 re-weighting w_A every M_sub updates.
//!
//! The same [`OnlineAgent`] plays both sides:
//!
//! * the **automation** in the `modulator` process (`host.modulator.policy = "conventions"`):
//!   its state is the rig's measurement ([`Measured`], [`automation_view`]): θ_S, θ̇_S and
//!   τ_T from the rig state, θ_SW = θ_S + τ_T / K_T, θ̇_SW ≈ θ̇_S, the plant's bicycle
//!   (v_y, ω, y_V, ψ and the distance travelled), θ_A its own, and the driver's intent
//!   estimated from the arm's impedance ([`human_intent_estimate`]);
//! * the **emulated driver** in the `rig-emu` process (a scenario's
//!   `driver.higher_level = "nash"`): the seed's model of a driver (§4.4), who knows the
//!   wheel and column exactly (the emulator's physics), the vehicle from the rig state, the
//!   automation's intent in force and its own θ_H.
//!
//! Each agent integrates its own intent: the decision is the first move's rate u, held for
//! T_s, so θ(t_k + τ) = θ_k + u τ (the model's zero-order hold, [`crate::model`]), which is
//! what a published intent and rate mean to the plant (it extrapolates θ_A with θ̇_A).
//!
//! The model's θ_A acts on the motor side, `n k_A (θ_A − n θ_S)` (Eq. 4.8b); the rig's
//! intent and impedance are column-side, `K_A (θ_A,col − θ_S)`: θ_A,col = θ_A / n and
//! K_A = n² k_A ([`OnlineAgent::column_intent`], [`OnlineAgent::column_impedance`]; n = 1 in
//! the seed's presets).
//!
//! The run's time for the paths is the station over v_x (the scenario's paths are a function
//! of the station; the rig's vehicle covers v_x per second).
//!
//! No allocation per update but the policy's forward pass (candle tensors, once per M_sub
//! updates; `cargo bench -p rig-conventions --bench nash_step` measures both).

use crate::adapt::{OBSERVATION_DIM, Window, observation_of, weight_of_action};
use crate::agent::{Agent, Weights};
use crate::model::{COLUMN, CoupledModel, HUMAN_INTENT, LATERAL, NX, WHEEL, YAW};
use crate::nash::{NashError, NashReport, NashSolver};
use crate::scenario::Scenario;
use rig_config::{ConventionsSection, InteractionMode, RigConfig};
use std::path::{Path, PathBuf};

/// The shipped policy's name (`conventions.online.policy = "fig4-9"`).
pub const SHIPPED_POLICY: &str = "fig4-9";

/// The shipped policy's file in this checkout (trained by `rig conventions train`,
/// docs/reproduction.md §7.4).
pub fn shipped_policy_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/fig4-9.safetensors")
}

/// Why an online agent could not be built or could not update.
#[derive(Debug, thiserror::Error)]
pub enum OnlineError {
    /// The model or a Nash solve failed.
    #[error(transparent)]
    Nash(#[from] NashError),
    /// The adaptation policy file could not be loaded.
    #[error("conventions.online.policy = {spec:?} ({file}): {source}")]
    Policy {
        /// The configured value.
        spec: String,
        /// The file it names.
        file: PathBuf,
        /// What is wrong with it.
        source: Box<rig_ddpg::PolicyError>,
    },
    /// The policy's forward pass failed.
    #[error("the adaptation policy: {0}")]
    Act(Box<rig_ddpg::PolicyError>),
    /// Only the automation adapts its intent (§4.3.3).
    #[error("an intent-adaptation policy is the automation's, not the driver's")]
    PolicyForDriver,
    /// An input of the update is not finite.
    #[error("the online {agent:?} was given a non-finite {what}")]
    NonFinite {
        /// Whose update.
        agent: Agent,
        /// Which input.
        what: &'static str,
    },
}

/// What the rig measures at an update (the rig state's fields, SI units).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measured {
    /// θ_S.
    pub column_angle_rad: f64,
    /// θ̇_S.
    pub column_rate_rad_per_s: f64,
    /// θ̈_S.
    pub column_accel_rad_per_s2: f64,
    /// τ_T.
    pub sensor_torque_nm: f64,
    /// v_y.
    pub lateral_velocity_m_per_s: f64,
    /// ω (yaw rate).
    pub yaw_rate_rad_per_s: f64,
    /// y_V.
    pub lateral_position_m: f64,
    /// ψ.
    pub yaw_rad: f64,
    /// Distance travelled (the station).
    pub station_m: f64,
}

impl Measured {
    /// Every value is finite.
    pub fn all_finite(&self) -> bool {
        [
            self.column_angle_rad,
            self.column_rate_rad_per_s,
            self.column_accel_rad_per_s2,
            self.sensor_torque_nm,
            self.lateral_velocity_m_per_s,
            self.yaw_rate_rad_per_s,
            self.lateral_position_m,
            self.yaw_rad,
            self.station_m,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// The driver's intent from the measured wheel, by the arm's impedance of the model (the
/// wheel's equation of Eq. 4.8a solved for θ_H): the arm's torque is
/// `τ_H = τ_T + (J_SW + J_H) θ̈_SW`, and `τ_H = k_H (θ_H − θ_SW) + b_H (θ̇_H − θ̇_SW)`, so
///
/// ```text
/// θ̂_H = θ_SW + (τ_T + (J_SW + J_H) θ̈_S − b_H (u_H − θ̇_S)) / max(k_H, k_min)
/// ```
///
/// with θ_SW = θ_S + τ_T / K_T, θ̈_SW ≈ θ̈_S, θ̇_SW ≈ θ̇_S and u_H the driver's rate the
/// last Nash solution predicted. `k_min` keeps a model without arm stiffness finite.
pub fn human_intent_estimate(
    model: &CoupledModel,
    m: &Measured,
    predicted_rate_rad_per_s: f64,
    min_stiffness_nm_per_rad: f64,
) -> f64 {
    let z = model.human_impedance();
    let wheel =
        m.column_angle_rad + m.sensor_torque_nm / model.torque_sensor_stiffness_nm_per_rad();
    let arm = m.sensor_torque_nm + model.wheel_inertia_kg_m2() * m.column_accel_rad_per_s2
        - z.damping_nms_per_rad * (predicted_rate_rad_per_s - m.column_rate_rad_per_s);
    wheel + arm / z.stiffness_nm_per_rad.max(min_stiffness_nm_per_rad)
}

/// The automation's observer of θ_H: predicted with the game's u_H, corrected towards the
/// measurement of [`human_intent_estimate`] with gain T_s / τ_obs per update
/// (`conventions.online.intent_observer_time_constant_s`):
///
/// ```text
/// θ̂⁻ = θ̂_H,k−1 + u_H T_s,    θ̂_H,k = θ̂⁻ + (T_s / τ_obs) (θ̂_H,meas − θ̂⁻)
/// ```
///
/// Fed to the game directly, the measurement closes a loop through the automation's own
/// reaction (its θ_A moves the column, whose acceleration and torque move θ̂_H) that
/// diverges even against the exact model (`tests/online.rs`); the observer cuts it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntentObserver {
    estimate: Option<f64>,
    gain: f64,
    step_s: f64,
    min_stiffness_nm_per_rad: f64,
}

impl IntentObserver {
    /// From a validated configuration (`[conventions]`, `[conventions.online]`, and the
    /// modulator's floor on k_H, `host.modulator.intent_estimate_min_stiffness_nm_per_rad`).
    pub fn new(cfg: &RigConfig) -> Self {
        let c = &cfg.conventions;
        Self {
            estimate: None,
            gain: (c.sample_time_s / c.online.intent_observer_time_constant_s).clamp(0.0, 1.0),
            step_s: c.sample_time_s,
            min_stiffness_nm_per_rad: cfg.host.modulator.intent_estimate_min_stiffness_nm_per_rad,
        }
    }

    /// θ̂_H at this update, from the measurement and the rate u_H the last Nash solution
    /// predicted (the first update takes the measurement as it is).
    pub fn update(&mut self, model: &CoupledModel, m: &Measured, predicted_rate: f64) -> f64 {
        let measured =
            human_intent_estimate(model, m, predicted_rate, self.min_stiffness_nm_per_rad);
        let next = match self.estimate {
            Some(prev) => {
                let predicted = prev + predicted_rate * self.step_s;
                predicted + self.gain * (measured - predicted)
            }
            None => measured,
        };
        if next.is_finite() {
            self.estimate = Some(next);
        }
        next
    }

    /// The estimate now.
    pub fn estimate(&self) -> Option<f64> {
        self.estimate
    }
}

/// The automation's view of the coupled state from the rig's measurement (module docs);
/// θ_A is filled in by [`OnlineAgent::update`].
pub fn automation_view(model: &CoupledModel, m: &Measured, human_intent_rad: f64) -> [f64; NX] {
    let mut x = [0.0; NX];
    x[WHEEL] = m.column_angle_rad + m.sensor_torque_nm / model.torque_sensor_stiffness_nm_per_rad();
    x[WHEEL + 1] = m.column_rate_rad_per_s;
    x[COLUMN] = m.column_angle_rad;
    x[COLUMN + 1] = m.column_rate_rad_per_s;
    x[4] = m.lateral_velocity_m_per_s;
    x[5] = m.yaw_rate_rad_per_s;
    x[LATERAL] = m.lateral_position_m;
    x[YAW] = m.yaw_rad;
    x[HUMAN_INTENT] = human_intent_rad;
    x
}

/// The automation's intent adaptation inside the rig.
#[derive(Debug)]
struct Adaptation {
    policy: rig_ddpg::Policy,
    steps_per_action: usize,
    /// Sums of the window in progress.
    sum: Window,
    n: usize,
    /// The last complete window.
    last: Window,
}

/// One update's decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The agent's intent at the update (model coordinates).
    pub intent_rad: f64,
    /// Its rate for the next T_s (the first move).
    pub rate_rad_per_s: f64,
    /// The Nash solve.
    pub report: NashReport,
    /// The agent's weights in force.
    pub weights: Weights,
    /// The adaptation policy acted at this update.
    pub adapted: bool,
}

/// One agent's higher level, updated every T_s (module docs).
#[derive(Debug)]
pub struct OnlineAgent {
    agent: Agent,
    cfg: ConventionsSection,
    mode: InteractionMode,
    model: CoupledModel,
    scenario: Scenario,
    nash: NashSolver,
    intent_rad: f64,
    updates: u64,
    adaptation: Option<Adaptation>,
}

impl OnlineAgent {
    /// `agent`'s higher level from a validated configuration's `[conventions]` and
    /// `[conventions.online]` (mode, both agents' weights); no adaptation policy.
    pub fn new(cfg: &RigConfig, agent: Agent) -> Result<Self, OnlineError> {
        let c = &cfg.conventions;
        let o = &c.online;
        let model = CoupledModel::for_mode(cfg, o.mode).map_err(NashError::from)?;
        let scenario = Scenario::new(c, model.speed_m_per_s());
        let effort = c.effort_weight_per_rad2;
        let nash = NashSolver::new(
            c,
            &model,
            &scenario,
            Weights::from_right(o.driver_right_weight, effort),
            Weights::from_right(o.automation_right_weight, effort),
        )?;
        Ok(Self {
            agent,
            cfg: c.clone(),
            mode: o.mode,
            model,
            scenario,
            nash,
            intent_rad: 0.0,
            updates: 0,
            adaptation: None,
        })
    }

    /// [`OnlineAgent::new`] with `conventions.online.policy` loaded (the automation only;
    /// "" leaves w_A held).
    pub fn configured(cfg: &RigConfig, agent: Agent) -> Result<Self, OnlineError> {
        let mut a = Self::new(cfg, agent)?;
        let spec = cfg.conventions.online.policy.trim();
        if agent == Agent::Automation && !spec.is_empty() {
            a.load_policy(spec)?;
        }
        Ok(a)
    }

    /// Loads the adaptation policy `spec`: [`SHIPPED_POLICY`] or a policy file's path.
    pub fn load_policy(&mut self, spec: &str) -> Result<(), OnlineError> {
        if self.agent != Agent::Automation {
            return Err(OnlineError::PolicyForDriver);
        }
        let file = if spec == SHIPPED_POLICY {
            shipped_policy_path()
        } else {
            PathBuf::from(spec)
        };
        let policy = rig_ddpg::Policy::load_for(&file, OBSERVATION_DIM, crate::adapt::ACTION_DIM)
            .map_err(|source| OnlineError::Policy {
            spec: spec.to_string(),
            file: file.clone(),
            source: Box::new(source),
        })?;
        let steps_per_action = policy.meta().config.steps_per_action.max(1);
        self.adaptation = Some(Adaptation {
            policy,
            steps_per_action,
            sum: Window::default(),
            n: 0,
            last: Window::default(),
        });
        Ok(())
    }

    /// Whether an adaptation policy re-weights w_A.
    pub fn adapts(&self) -> bool {
        self.adaptation.is_some()
    }

    /// Which side this agent plays.
    pub fn agent(&self) -> Agent {
        self.agent
    }

    /// The model (the mode's impedances).
    pub fn model(&self) -> &CoupledModel {
        &self.model
    }

    /// The interaction mode.
    pub fn mode(&self) -> InteractionMode {
        self.mode
    }

    /// The agent's own intent now (model coordinates).
    pub fn intent_rad(&self) -> f64 {
        self.intent_rad
    }

    /// The other agent's rate for the next T_s, as the last Nash solution predicts it.
    pub fn predicted_other_rate(&self) -> f64 {
        self.nash.inputs()[self.agent.other().input()]
    }

    /// The agent's weights in force.
    pub fn weights(&self) -> Weights {
        self.nash.weights(self.agent)
    }

    /// The other agent's weights as this agent's game assumes them (the full-information
    /// game of §4.4: the emulated driver learns the automation's adapted weights from its
    /// commands).
    pub fn set_other_weights(&mut self, w: Weights) {
        self.nash.set_weights(self.agent.other(), w);
    }

    /// The other agent's weights as this agent's game assumes them.
    pub fn other_weights(&self) -> Weights {
        self.nash.weights(self.agent.other())
    }

    /// Updates so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// θ_A in column coordinates (the rig's intent): θ_A / n.
    pub fn column_intent(&self, model_rad: f64) -> f64 {
        model_rad / self.model.belt_ratio()
    }

    /// θ_A in model coordinates from the rig's column-side intent: n θ_A,col.
    pub fn model_intent(&self, column_rad: f64) -> f64 {
        column_rad * self.model.belt_ratio()
    }

    /// The automation's impedance at the column, `[B_A, K_A] = n² [b_A, k_A]`.
    pub fn column_impedance(&self) -> [f64; 2] {
        let z = self.model.automation_impedance();
        let n2 = self.model.belt_ratio() * self.model.belt_ratio();
        [n2 * z.damping_nms_per_rad, n2 * z.stiffness_nm_per_rad]
    }

    /// One update at `station_m`: `x` is the coupled state as this agent sees it (its own
    /// intent is overwritten with its integrator's); the adaptation policy acts first when
    /// a window of M_sub updates has passed (and at the first update), then the Nash game is
    /// solved and the agent's intent advances by its first move over T_s.
    pub fn update(&mut self, mut x: [f64; NX], station_m: f64) -> Result<Decision, OnlineError> {
        let agent = self.agent;
        if !x.iter().all(|v| v.is_finite()) {
            return Err(OnlineError::NonFinite {
                agent,
                what: "state",
            });
        }
        if !station_m.is_finite() {
            return Err(OnlineError::NonFinite {
                agent,
                what: "station",
            });
        }
        x[agent.intent_state()] = self.intent_rad;
        let mut adapted = false;
        if let Some(a) = &mut self.adaptation
            && (a.n >= a.steps_per_action || self.updates == 0)
        {
            if a.n > 0 {
                let d = a.n as f64;
                a.last = Window {
                    mean_tau: a.sum.mean_tau / d,
                    mean_coop: a.sum.mean_coop / d,
                    mean_comp: a.sum.mean_comp / d,
                    reward: a.sum.reward / d,
                };
            }
            a.sum = Window::default();
            a.n = 0;
            let w_ar = self.nash.weights(Agent::Automation).right;
            let obs = observation_of(&self.cfg, self.mode, &x, w_ar, station_m, &a.last);
            let action = a
                .policy
                .act(&obs)
                .map_err(|e| OnlineError::Act(Box::new(e)))?;
            let w = weight_of_action(action.first().copied().unwrap_or(0.0));
            self.nash.set_weights(
                Agent::Automation,
                Weights::from_right(w, self.cfg.effort_weight_per_rad2),
            );
            adapted = true;
        }
        let t = station_m / self.model.speed_m_per_s();
        let report = self.nash.solve(t, &x)?;
        let rate = self.nash.inputs()[agent.input()];
        if let Some(a) = &mut self.adaptation {
            let tau = self.model.sensor_torque_nm(&x);
            a.sum.mean_tau += tau;
            a.sum.mean_coop += report.cooperative();
            a.sum.mean_comp += report.competitive();
            a.sum.reward += -100.0 * report.cooperative().abs()
                - 100.0 * report.competitive().abs()
                - tau.abs();
            a.n += 1;
        }
        let decision = Decision {
            intent_rad: self.intent_rad,
            rate_rad_per_s: rate,
            report,
            weights: self.nash.weights(agent),
            adapted,
        };
        self.intent_rad += rate * self.cfg.sample_time_s;
        self.updates += 1;
        Ok(decision)
    }

    /// The scenario (paths, obstacle).
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }
}
