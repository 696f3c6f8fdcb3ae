//! The chapter-4 DDPG agent (seed §4.3.3, Algorithm 3, Table 4.1; Lillicrap et al. 2016).
//!
//! An automation that re-weights its MPC cost weights learns its policy with Deep
//! Deterministic Policy Gradients: an actor π(s) and a critic Q(s, a), each with
//! `hidden_layers` ReLU layers of `hidden_units` (three of 100 in the seed), their target
//! copies π', Q' updated by soft updates with τ, a circular experience buffer, and
//! Ornstein-Uhlenbeck exploration. Networks, autodiff and Adam come from candle
//! (`candle-core`, `candle-nn`; see the README for why).
//!
//! * [`Environment`] is what it trains on; actions are in [-1, 1] (a `tanh` output), and the
//!   environment maps them to its range.
//! * [`Agent`] holds the four networks, the buffer and the noise; [`Agent::train_step`] is
//!   one DDPG update.
//! * [`train`] runs episodes and returns the agent and a [`TrainingReport`]; it is
//!   bit-for-bit deterministic for a seed.
//! * [`Policy`] is a trained actor on disk (safetensors + TOML sidecar):
//!   [`Policy::load`] and [`Policy::act`] are what the rig calls online.
//!
//! All randomness (initial weights, minibatches, noise, episode seeds) comes from the one
//! `u64` seed, through [`Rng`] (SplitMix64).

mod agent;
mod env;
mod error;
mod net;
mod noise;
mod policy;
mod replay;
mod rng;
mod train;

pub use agent::{Agent, Network, TrainStats};
pub use env::{Environment, Step};
pub use error::DdpgError;
pub use net::soft_update;
pub use noise::OuNoise;
pub use policy::{
    CANDLE_VERSION, POLICY_FORMAT_VERSION, Policy, PolicyError, PolicyMeta, sidecar_path,
};
pub use replay::{Batch, ReplayBuffer, Transition};
pub use rig_config::DdpgConfig;
pub use rng::Rng;
pub use train::{
    EpisodeProgress, TrainError, TrainOptions, Trained, TrainingReport, train, train_parallel,
};
