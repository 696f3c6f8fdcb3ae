//! The DDPG agent (seed §4.3.3, Algorithm 3; Lillicrap et al. 2016, Algorithm 1).

use crate::error::DdpgError;
use crate::net::{Mlp, Output};
use crate::noise::OuNoise;
use crate::replay::{ReplayBuffer, check_finite, check_len};
use crate::rng::Rng;
use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rig_config::{Checker, DdpgConfig, Validate};

/// Random streams of one seed (see [`Rng::stream`]).
pub(crate) mod stream {
    pub const ACTOR_INIT: u64 = 1;
    pub const CRITIC_INIT: u64 = 2;
    pub const MINIBATCH: u64 = 3;
    pub const NOISE: u64 = 4;
    pub const EPISODES: u64 = 5;
    /// The exploration noise of parallel slot k ≥ 1 is stream `PARALLEL_NOISE + k`.
    pub const PARALLEL_NOISE: u64 = 0x100;
}

/// One of the agent's four networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Network {
    Actor,
    Critic,
    TargetActor,
    TargetCritic,
}

/// What one gradient step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainStats {
    /// Critic loss (Eq. 4.16): mean of `(Q(s, a) − y)²` over the minibatch, before the step.
    pub critic_loss: f32,
    /// Actor loss: `−mean Q(s, π(s))` over the minibatch, before the step.
    pub actor_loss: f32,
}

/// Actor π, critic Q and their targets π', Q'; two Adam optimisers, the experience buffer
/// and the exploration noise. All randomness comes from the seed given to [`Agent::new`].
///
/// The actor maps an observation through `hidden_layers` ReLU layers of `hidden_units` to
/// `action_dim` outputs through `tanh` (so actions are in [-1, 1]). The critic takes the
/// observation and the action concatenated at its input (the seed, Fig. 4.3, does not say
/// where the action enters; Lillicrap et al. feed it at the second layer) through the same
/// hidden layers to one linear output.
#[derive(Debug)]
pub struct Agent {
    config: DdpgConfig,
    obs_dim: usize,
    act_dim: usize,
    actor: Mlp,
    critic: Mlp,
    target_actor: Mlp,
    target_critic: Mlp,
    actor_opt: AdamW,
    critic_opt: AdamW,
    buffer: ReplayBuffer,
    noise: OuNoise,
    minibatch_rng: Rng,
    gradient_steps: u64,
    seed: u64,
}

impl Agent {
    /// A fresh agent for `obs_dim` observations and `act_dim` actions; `config` is validated
    /// first. The same `(config, dims, seed)` gives bit-identical networks.
    pub fn new(
        config: &DdpgConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
    ) -> Result<Self, DdpgError> {
        let mut c = Checker::new();
        config.validate(&mut c);
        c.finish("DdpgConfig")?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(DdpgError::Invalid(format!(
                "observation and action dimensions must be at least 1, got {obs_dim} and {act_dim}"
            )));
        }
        let hidden = vec![config.hidden_units; config.hidden_layers];
        let actor_dims: Vec<usize> = [obs_dim]
            .into_iter()
            .chain(hidden.iter().copied())
            .chain([act_dim])
            .collect();
        let critic_dims: Vec<usize> = [obs_dim + act_dim]
            .into_iter()
            .chain(hidden.iter().copied())
            .chain([1])
            .collect();
        let actor = Mlp::new(
            &actor_dims,
            Output::Tanh,
            &mut Rng::stream(seed, stream::ACTOR_INIT),
        )?;
        let critic = Mlp::new(
            &critic_dims,
            Output::Linear,
            &mut Rng::stream(seed, stream::CRITIC_INIT),
        )?;
        let target_actor = actor.deep_copy()?;
        let target_critic = critic.deep_copy()?;
        let adam = |lr: f64| ParamsAdamW {
            lr,
            weight_decay: 0.0,
            ..ParamsAdamW::default()
        };
        let actor_opt = AdamW::new(actor.vars(), adam(config.learning_rate_actor))?;
        let critic_opt = AdamW::new(critic.vars(), adam(config.learning_rate_critic))?;
        Ok(Self {
            buffer: ReplayBuffer::new(config.replay_capacity, obs_dim, act_dim)?,
            noise: OuNoise::new(
                act_dim,
                config.ou_theta,
                config.ou_sigma,
                config.ou_mean,
                config.ou_dt,
                Rng::stream(seed, stream::NOISE),
            ),
            minibatch_rng: Rng::stream(seed, stream::MINIBATCH),
            config: config.clone(),
            obs_dim,
            act_dim,
            actor,
            critic,
            target_actor,
            target_critic,
            actor_opt,
            critic_opt,
            gradient_steps: 0,
            seed,
        })
    }

    pub fn config(&self) -> &DdpgConfig {
        &self.config
    }

    pub fn observation_dim(&self) -> usize {
        self.obs_dim
    }

    pub fn action_dim(&self) -> usize {
        self.act_dim
    }

    /// The seed the agent was made with.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// Gradient steps taken so far (none before the buffer holds `replay_start_size`).
    pub fn gradient_steps(&self) -> u64 {
        self.gradient_steps
    }

    /// The greedy action π(s), in [-1, 1], without noise.
    pub fn act(&self, observation: &[f32]) -> Result<Vec<f32>, DdpgError> {
        check_len("observation", observation, self.obs_dim)?;
        check_finite("observation", observation)?;
        let s = Tensor::from_slice(observation, (1, self.obs_dim), &Device::Cpu)?;
        Ok(self.actor.forward(&s)?.flatten_all()?.to_vec1::<f32>()?)
    }

    /// The exploring action: π(s) plus one step of the OU noise, clipped to [-1, 1].
    pub fn act_explore(&mut self, observation: &[f32]) -> Result<Vec<f32>, DdpgError> {
        let mut a = self.act(observation)?;
        for (x, n) in a.iter_mut().zip(self.noise.sample()) {
            *x = (f64::from(*x) + n).clamp(-1.0, 1.0) as f32;
        }
        Ok(a)
    }

    /// Restarts the exploration noise at its mean (each episode, Algorithm 3 step 1).
    pub fn reset_noise(&mut self) {
        self.noise.reset();
    }

    /// Stores a transition in the experience buffer (Algorithm 3, step 4).
    pub fn remember(
        &mut self,
        observation: &[f32],
        action: &[f32],
        reward: f32,
        next_observation: &[f32],
        terminal: bool,
    ) -> Result<(), DdpgError> {
        self.buffer
            .push(observation, action, reward, next_observation, terminal)
    }

    /// One DDPG update (Algorithm 3, steps 5-9), or `None` while the buffer holds fewer than
    /// `replay_start_size` transitions:
    ///
    /// 1. sample `minibatch_size` transitions uniformly (with replacement);
    /// 2. `y = r + γ (1 − terminal) Q'(s', π'(s'))`;
    /// 3. one Adam step of the critic on `mean (Q(s, a) − y)²` (Eq. 4.16);
    /// 4. one Adam step of the actor on `−mean Q(s, π(s))` (the policy gradient, Eq. 4.18),
    ///    through the just-updated critic;
    /// 5. soft updates `θ' ← τ θ + (1 − τ) θ'` of both targets (Eq. 4.19-4.20).
    pub fn train_step(&mut self) -> Result<Option<TrainStats>, DdpgError> {
        if self.buffer.len() < self.config.replay_start_size {
            return Ok(None);
        }
        let Some(batch) = self
            .buffer
            .sample(self.config.minibatch_size, &mut self.minibatch_rng)
        else {
            return Ok(None);
        };
        let dev = Device::Cpu;
        let n = batch.len;
        let s = Tensor::from_vec(batch.observations, (n, self.obs_dim), &dev)?;
        let a = Tensor::from_vec(batch.actions, (n, self.act_dim), &dev)?;
        let r = Tensor::from_vec(batch.rewards, (n, 1), &dev)?;
        let s2 = Tensor::from_vec(batch.next_observations, (n, self.obs_dim), &dev)?;
        let terminal = Tensor::from_vec(batch.terminals, (n, 1), &dev)?;

        let a2 = self.target_actor.forward(&s2)?;
        let q2 = self.target_critic.forward(&Tensor::cat(&[&s2, &a2], 1)?)?;
        let not_terminal = terminal.affine(-1.0, 1.0)?;
        let y = (r + (q2 * not_terminal)?.affine(self.config.discount, 0.0)?)?.detach();

        let q = self.critic.forward(&Tensor::cat(&[&s, &a], 1)?)?;
        let critic_loss = (q - y)?.sqr()?.mean_all()?;
        self.critic_opt.backward_step(&critic_loss)?;

        let pa = self.actor.forward(&s)?;
        let qa = self.critic.forward(&Tensor::cat(&[&s, &pa], 1)?)?;
        let actor_loss = qa.mean_all()?.neg()?;
        self.actor_opt.backward_step(&actor_loss)?;

        let tau = self.config.target_smoothing;
        self.target_critic.soft_update_from(&self.critic, tau)?;
        self.target_actor.soft_update_from(&self.actor, tau)?;
        self.gradient_steps += 1;
        Ok(Some(TrainStats {
            critic_loss: critic_loss.to_scalar::<f32>()?,
            actor_loss: actor_loss.to_scalar::<f32>()?,
        }))
    }

    /// The parameters of one network, each tensor flattened, in layer order
    /// (weight, bias, weight, …): for tests and inspection.
    pub fn parameters(&self, network: Network) -> Result<Vec<Vec<f32>>, DdpgError> {
        match network {
            Network::Actor => self.actor.parameters(),
            Network::Critic => self.critic.parameters(),
            Network::TargetActor => self.target_actor.parameters(),
            Network::TargetCritic => self.target_critic.parameters(),
        }
    }

    /// The actor as named tensors (`layer{i}.weight`, `layer{i}.bias`).
    pub(crate) fn actor_tensors(&self) -> Vec<(String, Tensor)> {
        self.actor.named_tensors()
    }
}
