//! The training loop (seed Algorithm 3).

use crate::agent::{Agent, stream};
use crate::env::Environment;
use crate::error::DdpgError;
use crate::policy::{Policy, PolicyError};
use crate::replay::{check_finite, check_len};
use crate::rng::Rng;
use rig_config::DdpgConfig;

/// How long to train, and the seed that decides everything random.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrainOptions {
    pub episodes: usize,
    /// Steps after which an episode is cut off (truncated, still bootstrapped) if the
    /// environment has not ended it.
    pub max_steps_per_episode: usize,
    pub seed: u64,
}

/// Reported to the progress callback after each episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeProgress {
    /// 0-based.
    pub episode: usize,
    pub episodes: usize,
    /// The episode's total (undiscounted) reward.
    pub total_reward: f32,
    pub steps: usize,
    /// Environment steps since training began.
    pub environment_steps: u64,
    /// Gradient steps since training began.
    pub gradient_steps: u64,
    /// The critic loss of the episode's last gradient step, if it took one.
    pub critic_loss: Option<f32>,
}

/// What a training run did.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingReport {
    pub seed: u64,
    /// Each episode's total reward: the training curve.
    pub episode_returns: Vec<f32>,
    pub episode_steps: Vec<usize>,
    pub environment_steps: u64,
    pub gradient_steps: u64,
}

/// A trained agent and its report.
#[derive(Debug)]
pub struct Trained {
    pub agent: Agent,
    pub report: TrainingReport,
}

impl Trained {
    /// The greedy policy, with the training curve in its sidecar.
    pub fn policy(&self) -> Result<Policy, PolicyError> {
        Policy::from_agent(&self.agent, self.report.episode_returns.clone())
    }
}

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError<E: std::error::Error + 'static> {
    #[error("environment failed in episode {episode}: {source}")]
    Environment {
        episode: usize,
        #[source]
        source: E,
    },
    #[error("episode {episode}: {source}")]
    Agent {
        episode: usize,
        #[source]
        source: DdpgError,
    },
    #[error(transparent)]
    Setup(#[from] DdpgError),
}

/// Trains a fresh agent on `env` for `options.episodes` episodes (seed Algorithm 3): each
/// step acts with OU exploration, stores the transition and takes one gradient step (once
/// the buffer holds `replay_start_size`). Bit-for-bit deterministic for a given
/// `(env, config, options)` when the environment is deterministic for its reset seeds.
pub fn train<E: Environment>(
    env: &mut E,
    config: &DdpgConfig,
    options: &TrainOptions,
    mut progress: impl FnMut(&EpisodeProgress),
) -> Result<Trained, TrainError<E::Error>> {
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let mut agent = Agent::new(config, od, ad, options.seed)?;
    let mut episode_rng = Rng::stream(options.seed, stream::EPISODES);
    let mut report = TrainingReport {
        seed: options.seed,
        episode_returns: Vec::with_capacity(options.episodes),
        episode_steps: Vec::with_capacity(options.episodes),
        environment_steps: 0,
        gradient_steps: 0,
    };
    for episode in 0..options.episodes {
        let env_err = |source| TrainError::Environment { episode, source };
        let agent_err = |source| TrainError::Agent { episode, source };
        let mut obs = env.reset(episode_rng.next_u64()).map_err(env_err)?;
        check_obs(&obs, od).map_err(agent_err)?;
        agent.reset_noise();
        let mut total = 0.0f32;
        let mut steps = 0;
        let mut critic_loss = None;
        while steps < options.max_steps_per_episode {
            let action = agent.act_explore(&obs).map_err(agent_err)?;
            let step = env.step(&action).map_err(env_err)?;
            check_obs(&step.observation, od).map_err(agent_err)?;
            agent
                .remember(&obs, &action, step.reward, &step.observation, step.terminal)
                .map_err(agent_err)?;
            if let Some(stats) = agent.train_step().map_err(agent_err)? {
                critic_loss = Some(stats.critic_loss);
            }
            total += step.reward;
            steps += 1;
            report.environment_steps += 1;
            obs = step.observation;
            if step.terminal || step.truncated {
                break;
            }
        }
        report.gradient_steps = agent.gradient_steps();
        report.episode_returns.push(total);
        report.episode_steps.push(steps);
        let p = EpisodeProgress {
            episode,
            episodes: options.episodes,
            total_reward: total,
            steps,
            environment_steps: report.environment_steps,
            gradient_steps: report.gradient_steps,
            critic_loss,
        };
        tracing::debug!(
            episode,
            total_reward = total,
            steps,
            gradient_steps = p.gradient_steps,
            "DDPG episode done"
        );
        progress(&p);
    }
    Ok(Trained { agent, report })
}

fn check_obs(obs: &[f32], dim: usize) -> Result<(), DdpgError> {
    check_len("environment observation", obs, dim)?;
    check_finite("environment observation", obs)
}
