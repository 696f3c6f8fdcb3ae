//! The automation's intent adaptation (seed §4.3.3, Fig. 4.8): an agent that, every
//! M_sub steps of an encounter, sets the automation's path weights w_AR (and w_AL = 1 − w_AR)
//! from what it observes, rewarded by Eq. 4.21:
//!
//! ```text
//! r = s · (1/M_sub) Σ_{k=1}^{M_sub} (−100 |J_coop(k)| − 100 |J_comp(k)| − |τ_T(k)|)
//! ```
//!
//! J_coop, J_comp at each step's Nash solution (the seed's V_coop, V_comp "in the equilibrium
//! point"), s = `reward_scale` (not in the seed: Eq. 4.21's values reach 10⁵ in a conflict,
//! which no network trains on unscaled).
//!
//! **Observation** (the seed's S_k = [xᵀ pᵀ]ᵀ plus what the higher level knows): the ten
//! model states (θ_SW, θ̇_SW, θ_S, θ̇_S, v_y, ω, y_V, ψ, θ_H, θ_A; y_V in units of the paths'
//! offset, the others as `sign(v)·ln(1 + |v|)`: the intents' rates reach tens of rad/s in a
//! conflict), z_H and z_A (b, k), the automation's w_AR in force, the station relative to the
//! obstacle in units of `path_before_m`, and the last M_sub steps' mean τ_T, J_coop and J_comp
//! as `sign(v)·ln(1 + |v|)` (scale-free; the costs span five decades).
//!
//! **Action**: one value a ∈ [−1, 1] (the DDPG actor's tanh), w_AR = (a + 1)/2.
//!
//! **Episode**: one encounter ([`crate::Encounter`]) from its start to its end station, with
//! the driver's w_HR drawn from `adaptation.driver_right_weights` and the automation's first
//! w_AR uniform in [0, 1], both from the episode's seed; it ends (terminal) at the end station.

use crate::agent::{Agent, Weights};
use crate::encounter::{Encounter, Sample};
use crate::model::{LATERAL, NX};
use crate::nash::NashError;
use rig_config::{InteractionMode, RigConfig};
use rig_world::rng::SplitMix64;

/// Values in an observation.
pub const OBSERVATION_DIM: usize = NX + 4 + 1 + 1 + 3;
/// Values in an action.
pub const ACTION_DIM: usize = 1;

/// Mixed into an episode's seed before its draws (rig-world's splitmix64 generator).
const EPISODE_STREAM: u64 = 0x5EED_C0DE_0000_0004;

/// `sign(v)·ln(1 + |v|)`.
fn squash(v: f64) -> f64 {
    v.signum() * v.abs().ln_1p()
}

/// w_AR from an action in [−1, 1] (clamped; NaN counts as 0, the middle).
pub fn weight_of_action(a: f32) -> f64 {
    let a = if a.is_finite() {
        f64::from(a).clamp(-1.0, 1.0)
    } else {
        0.0
    };
    0.5 * (a + 1.0)
}

/// The action that gives w_AR.
pub fn action_of_weight(w: f64) -> f32 {
    (2.0 * w.clamp(0.0, 1.0) - 1.0) as f32
}

/// What the last M_sub steps came to (the observation's last three values).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Window {
    /// Mean τ_T (N·m).
    pub mean_tau: f64,
    /// Mean J_coop.
    pub mean_coop: f64,
    /// Mean J_comp.
    pub mean_comp: f64,
    /// Eq. 4.21's reward over the window, scaled.
    pub reward: f64,
}

/// The observation of §4.3.3 (module docs) from a state `x`, the automation's w_AR in
/// force, the station and the last window: one definition for the training environment
/// and the rig's online adaptation ([`crate::online`]).
pub fn observation_of(
    c: &rig_config::ConventionsSection,
    mode: InteractionMode,
    x: &[f64; NX],
    automation_right: f64,
    station_m: f64,
    last: &Window,
) -> [f32; OBSERVATION_DIM] {
    let mut o = [0.0f32; OBSERVATION_DIM];
    for (i, v) in x.iter().enumerate() {
        o[i] = (if i == LATERAL {
            v / c.path_offset_m
        } else {
            squash(*v)
        }) as f32;
    }
    let ratio = c.impedance_ratio(mode);
    let rest = [
        c.driver_damping_nms_per_rad,
        c.driver_stiffness_nm_per_rad,
        ratio * c.driver_damping_nms_per_rad,
        ratio * c.driver_stiffness_nm_per_rad,
        automation_right,
        (station_m - c.obstacle_station_m) / c.path_before_m,
        squash(last.mean_tau),
        squash(last.mean_coop),
        squash(last.mean_comp),
    ];
    for (dst, v) in o[NX..].iter_mut().zip(rest) {
        *dst = v as f32;
    }
    o
}

/// The environment (see the module docs).
#[derive(Debug, Clone)]
pub struct IntentEnv {
    cfg: RigConfig,
    mode: InteractionMode,
    encounter: Option<Encounter>,
    last: Window,
    steps_per_action: usize,
    /// Every step of the episode so far (for figures and tests).
    pub samples: Vec<Sample>,
}

impl IntentEnv {
    /// On a validated configuration, in `[conventions.adaptation]`'s mode, holding each action
    /// `steps_per_action` steps (M_sub).
    pub fn new(cfg: &RigConfig, steps_per_action: usize) -> Self {
        Self {
            mode: cfg.conventions.adaptation.mode,
            cfg: cfg.clone(),
            encounter: None,
            last: Window::default(),
            steps_per_action: steps_per_action.max(1),
            samples: Vec::new(),
        }
    }

    /// The running encounter.
    pub fn encounter(&self) -> Option<&Encounter> {
        self.encounter.as_ref()
    }

    /// Starts an encounter with the given weights (Fig. 4.9: w_HR = 0.2, w_AR = 0.8).
    pub fn start(
        &mut self,
        human_right: f64,
        automation_right: f64,
    ) -> Result<Vec<f32>, NashError> {
        let effort = self.cfg.conventions.effort_weight_per_rad2;
        let e = Encounter::new(
            &self.cfg,
            self.mode,
            Weights::from_right(human_right, effort),
            Weights::from_right(automation_right, effort),
        )?;
        self.encounter = Some(e);
        self.last = Window::default();
        self.samples.clear();
        Ok(self.observation())
    }

    /// Starts an episode drawn from `seed` (module docs).
    pub fn reset_with(&mut self, seed: u64) -> Result<Vec<f32>, NashError> {
        let mut rng = SplitMix64::new(seed ^ EPISODE_STREAM);
        let drivers = &self.cfg.conventions.adaptation.driver_right_weights;
        let h = if drivers.is_empty() {
            1.0
        } else {
            drivers[(rng.next_u64() % drivers.len() as u64) as usize]
        };
        let a = rng.next_f64();
        self.start(h, a)
    }

    /// Sets w_AR from `action` and runs M_sub steps (fewer at the end of the run); returns
    /// the observation, the reward and whether the run has ended.
    pub fn act(&mut self, action: &[f32]) -> Result<(Vec<f32>, f64, bool), NashError> {
        let Some(e) = self.encounter.as_mut() else {
            return Ok((vec![0.0; OBSERVATION_DIM], 0.0, true));
        };
        let w = weight_of_action(action.first().copied().unwrap_or(0.0));
        let effort = self.cfg.conventions.effort_weight_per_rad2;
        e.set_automation_weights(Weights::from_right(w, effort));
        self.hold()
    }

    /// Runs M_sub steps with the weights in force (no action).
    pub fn hold(&mut self) -> Result<(Vec<f32>, f64, bool), NashError> {
        let Some(e) = self.encounter.as_mut() else {
            return Ok((vec![0.0; OBSERVATION_DIM], 0.0, true));
        };
        let mut win = Window::default();
        let mut n = 0usize;
        while n < self.steps_per_action && !e.finished() {
            let s = e.step()?;
            let (c, p) = (s.nash.cooperative(), s.nash.competitive());
            win.mean_tau += s.sensor_torque_nm;
            win.mean_coop += c;
            win.mean_comp += p;
            win.reward += -100.0 * c.abs() - 100.0 * p.abs() - s.sensor_torque_nm.abs();
            self.samples.push(s);
            n += 1;
        }
        let d = n.max(1) as f64;
        win.mean_tau /= d;
        win.mean_coop /= d;
        win.mean_comp /= d;
        win.reward *= self.cfg.conventions.adaptation.reward_scale / d;
        self.last = win;
        let done = e.finished();
        Ok((self.observation(), win.reward, done))
    }

    /// The observation now (module docs, [`observation_of`]).
    pub fn observation(&self) -> Vec<f32> {
        let Some(e) = self.encounter.as_ref() else {
            return vec![0.0; OBSERVATION_DIM];
        };
        let c = &self.cfg.conventions;
        let t = e.steps_done() as f64 * c.sample_time_s;
        observation_of(
            c,
            self.mode,
            e.state(),
            e.weights(Agent::Automation).right,
            e.scenario().station_m(t),
            &self.last,
        )
        .to_vec()
    }
}

/// A policy: an observation to an action, or an error.
pub type PolicyFn<'a, E> = dyn FnMut(&[f32]) -> Result<Vec<f32>, E> + 'a;

/// One encounter of Fig. 4.9's kind: the driver's w_HR and the automation's first w_AR, the
/// automation's weights set every M_sub steps by `policy` (observation → action), or held if
/// `policy` is `None`. Returns the steps (each with the w_AR in force) and the outcome.
pub fn adapted_encounter<E>(
    cfg: &RigConfig,
    steps_per_action: usize,
    human_right: f64,
    automation_right: f64,
    mut policy: Option<&mut PolicyFn<'_, E>>,
) -> Result<crate::Outcome, AdaptError<E>>
where
    E: std::error::Error,
{
    let mut env = IntentEnv::new(cfg, steps_per_action);
    let mut obs = env
        .start(human_right, automation_right)
        .map_err(AdaptError::Nash)?;
    loop {
        let (o, _, done) = match policy.as_mut() {
            Some(p) => {
                let action = p(&obs).map_err(AdaptError::Policy)?;
                env.act(&action).map_err(AdaptError::Nash)?
            }
            None => env.hold().map_err(AdaptError::Nash)?,
        };
        obs = o;
        if done {
            break;
        }
    }
    let samples = std::mem::take(&mut env.samples);
    let scenario = env
        .encounter()
        .map(|e| e.scenario().clone())
        .ok_or(AdaptError::NotStarted)?;
    Ok(crate::encounter::summarise(samples, &scenario))
}

/// Why an adapted encounter failed.
#[derive(Debug, thiserror::Error)]
pub enum AdaptError<E: std::error::Error> {
    /// A Nash solve failed.
    #[error("{0}")]
    Nash(NashError),
    /// The policy refused the observation.
    #[error("policy: {0}")]
    Policy(E),
    /// The encounter was never started (cannot happen after `start`).
    #[error("the encounter did not start")]
    NotStarted,
}

impl rig_ddpg::Environment for IntentEnv {
    type Error = NashError;

    fn observation_dim(&self) -> usize {
        OBSERVATION_DIM
    }

    fn action_dim(&self) -> usize {
        ACTION_DIM
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, NashError> {
        self.reset_with(seed)
    }

    fn step(&mut self, action: &[f32]) -> Result<rig_ddpg::Step, NashError> {
        let (observation, reward, done) = self.act(action)?;
        Ok(rig_ddpg::Step {
            observation,
            reward: reward as f32,
            terminal: done,
            truncated: false,
        })
    }
}
