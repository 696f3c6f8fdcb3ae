//! The training loop (seed Algorithm 3).

use crate::agent::{Agent, stream};
use crate::env::{Environment, Step};
use crate::error::DdpgError;
use crate::noise::OuNoise;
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

/// [`train`] on `envs.len()` = K environments stepped in parallel (one thread each), for a
/// training that uses every core. Each slot runs whole episodes; the episodes are handed out
/// in order (episode e gets the e-th seed of the same episode stream as [`train`]) to the
/// slots as they free up. A round takes each active slot's exploring action (slot 0 the
/// agent's own Ornstein-Uhlenbeck process, slot k its own, from stream `PARALLEL_NOISE + k`),
/// steps all active environments at once, then — in slot order — stores each transition and
/// takes one gradient step per transition (Algorithm 3's one update per environment step).
/// The result depends on K but not on the threads' timing: bit-identical for a seed and K.
/// K = 1 is [`train`] exactly (the same function runs). The actor a slot acts with may be up
/// to K − 1 updates older than in a sequential training. `progress` is called as episodes
/// finish (not in index order when K > 1; `episode` is the index).
pub fn train_parallel<E: Environment + Send>(
    envs: &mut [E],
    config: &DdpgConfig,
    options: &TrainOptions,
    mut progress: impl FnMut(&EpisodeProgress),
) -> Result<Trained, TrainError<E::Error>>
where
    E::Error: Send,
{
    match envs {
        [] => {
            return Err(TrainError::Setup(DdpgError::Invalid(
                "no environment to train on".into(),
            )));
        }
        [one] => return train(one, config, options, progress),
        _ => {}
    }
    let k = envs.len();
    let (od, ad) = (envs[0].observation_dim(), envs[0].action_dim());
    for e in envs.iter() {
        if (e.observation_dim(), e.action_dim()) != (od, ad) {
            return Err(TrainError::Setup(DdpgError::Invalid(
                "parallel environments of different dimensions".into(),
            )));
        }
    }
    let mut agent = Agent::new(config, od, ad, options.seed)?;
    let mut episode_rng = Rng::stream(options.seed, stream::EPISODES);
    let seeds: Vec<u64> = (0..options.episodes)
        .map(|_| episode_rng.next_u64())
        .collect();
    let mut noises: Vec<OuNoise> = (1..k)
        .map(|i| {
            OuNoise::new(
                ad,
                config.ou_theta,
                config.ou_sigma,
                config.ou_mean,
                config.ou_dt,
                Rng::stream(options.seed, stream::PARALLEL_NOISE + i as u64),
            )
        })
        .collect();
    let mut report = TrainingReport {
        seed: options.seed,
        episode_returns: vec![0.0; options.episodes],
        episode_steps: vec![0; options.episodes],
        environment_steps: 0,
        gradient_steps: 0,
    };
    /// One slot's episode in progress.
    struct Slot {
        episode: usize,
        obs: Vec<f32>,
        total: f32,
        steps: usize,
        critic_loss: Option<f32>,
    }
    // Starts episode `episode` in slot `i`: its environment reset with the episode's seed,
    // the slot's exploration noise restarted (Algorithm 3, step 1).
    let start = |i: usize,
                 episode: usize,
                 env: &mut E,
                 agent: &mut Agent,
                 noises: &mut [OuNoise]|
     -> Result<Slot, TrainError<E::Error>> {
        let obs = env
            .reset(seeds[episode])
            .map_err(|source| TrainError::Environment { episode, source })?;
        check_obs(&obs, od).map_err(|source| TrainError::Agent { episode, source })?;
        if i == 0 {
            agent.reset_noise();
        } else {
            noises[i - 1].reset();
        }
        Ok(Slot {
            episode,
            obs,
            total: 0.0,
            steps: 0,
            critic_loss: None,
        })
    };
    let mut next_episode = 0;
    let mut slots: Vec<Option<Slot>> = Vec::with_capacity(k);
    for (i, env) in envs.iter_mut().enumerate() {
        slots.push(None);
        if next_episode < options.episodes {
            slots[i] = Some(start(i, next_episode, env, &mut agent, &mut noises)?);
            next_episode += 1;
        }
    }
    while slots.iter().any(Option::is_some) {
        // The actions, in slot order.
        let mut actions: Vec<Option<Vec<f32>>> = Vec::with_capacity(k);
        for (i, slot) in slots.iter().enumerate() {
            let Some(s) = slot else {
                actions.push(None);
                continue;
            };
            let agent_err = |source| TrainError::Agent {
                episode: s.episode,
                source,
            };
            let a = if i == 0 {
                agent.act_explore(&s.obs).map_err(agent_err)?
            } else {
                let mut a = agent.act(&s.obs).map_err(agent_err)?;
                for (x, n) in a.iter_mut().zip(noises[i - 1].sample()) {
                    *x = (f64::from(*x) + n).clamp(-1.0, 1.0) as f32;
                }
                a
            };
            actions.push(Some(a));
        }
        // Every active environment steps at once.
        let results: Vec<Option<Result<Step, E::Error>>> = std::thread::scope(|scope| {
            let handles: Vec<_> = envs
                .iter_mut()
                .zip(&actions)
                .map(|(env, a)| a.as_ref().map(|a| scope.spawn(move || env.step(a))))
                .collect();
            handles
                .into_iter()
                .map(|h| h.map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))))
                .collect()
        });
        // The transitions and updates, in slot order.
        for (i, result) in results.into_iter().enumerate() {
            let (Some(result), Some(action)) = (result, actions[i].take()) else {
                continue;
            };
            let Some(s) = slots[i].as_mut() else { continue };
            let episode = s.episode;
            let agent_err = |source| TrainError::Agent { episode, source };
            let step = result.map_err(|source| TrainError::Environment { episode, source })?;
            check_obs(&step.observation, od).map_err(agent_err)?;
            agent
                .remember(
                    &s.obs,
                    &action,
                    step.reward,
                    &step.observation,
                    step.terminal,
                )
                .map_err(agent_err)?;
            if let Some(stats) = agent.train_step().map_err(agent_err)? {
                s.critic_loss = Some(stats.critic_loss);
            }
            s.total += step.reward;
            s.steps += 1;
            report.environment_steps += 1;
            s.obs = step.observation;
            let done = step.terminal || step.truncated || s.steps >= options.max_steps_per_episode;
            if !done {
                continue;
            }
            report.episode_returns[episode] = s.total;
            report.episode_steps[episode] = s.steps;
            report.gradient_steps = agent.gradient_steps();
            progress(&EpisodeProgress {
                episode,
                episodes: options.episodes,
                total_reward: s.total,
                steps: s.steps,
                environment_steps: report.environment_steps,
                gradient_steps: report.gradient_steps,
                critic_loss: s.critic_loss,
            });
            slots[i] = None;
            if next_episode < options.episodes {
                slots[i] = Some(start(
                    i,
                    next_episode,
                    &mut envs[i],
                    &mut agent,
                    &mut noises,
                )?);
                next_episode += 1;
            }
        }
    }
    report.gradient_steps = agent.gradient_steps();
    Ok(Trained { agent, report })
}
