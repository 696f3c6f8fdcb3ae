//! Hyperparameters of the chapter-4 DDPG agent (seed §4.3.3, Table 4.1).
//!
//! The agent itself lives in `rig-ddpg`; this is only its configuration, checked like every
//! other section: `[conventions.adaptation.ddpg]` of the rig's configuration.

use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// The DDPG agent's hyperparameters. [`Default`] is the seed's Table 4.1 (and §4.3.3 for the
/// network shape); the Ornstein-Uhlenbeck noise, which the seed names (Algorithm 3, step 1)
/// without giving its parameters, takes the defaults of MATLAB's `rlDDPGAgentOptions`
/// (see [`DdpgConfig::ou_theta`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DdpgConfig {
    /// Hidden layers of the actor and of the critic (§4.3.3: "three hidden layers").
    pub hidden_layers: usize,
    /// Units in each hidden layer, all ReLU (§4.3.3: "100 units", "rectified linear unit").
    pub hidden_units: usize,
    /// Adam step size of the actor (Table 4.1: λ_rate = 0.001).
    pub learning_rate_actor: f64,
    /// Adam step size of the critic (Table 4.1: λ_rate = 0.001).
    pub learning_rate_critic: f64,
    /// Discount factor γ of the return (Table 4.1: 0.9).
    pub discount: f64,
    /// Transitions per gradient step (Table 4.1: mini-batch size 128).
    pub minibatch_size: usize,
    /// Transitions the circular experience buffer holds (Table 4.1: replay buffer 1e5).
    pub replay_capacity: usize,
    /// No gradient step until the buffer holds this many transitions (Table 4.1: 300).
    pub replay_start_size: usize,
    /// Target-network smoothing factor τ, applied after every gradient step (Table 4.1:
    /// 0.01; Eq. 4.19-4.20).
    pub target_smoothing: f64,
    /// Mean-attraction constant θ (1/s) of the Ornstein-Uhlenbeck exploration noise,
    /// `dx = θ (μ − x) dt + σ √dt N(0, 1)`.
    ///
    /// The seed gives no OU parameters. Its wording ("target smoothing factor", "experience
    /// buffer", Algorithm 3) is that of MATLAB's Reinforcement Learning Toolbox, in which the
    /// dissertation's simulations were run, so its `rlDDPGAgentOptions` defaults are the most
    /// likely values the author trained with: `MeanAttractionConstant` 0.15,
    /// `StandardDeviation` 0.3, `Mean` 0, sample time 1. (Lillicrap et al. 2016 used θ = 0.15,
    /// σ = 0.2; the two differ only in σ.)
    pub ou_theta: f64,
    /// Standard deviation σ of the OU noise's increments, in action units (the actor's
    /// [-1, 1] output; MATLAB default 0.3).
    pub ou_sigma: f64,
    /// Mean μ the OU noise is attracted to (MATLAB default 0).
    pub ou_mean: f64,
    /// Time step dt of the OU process, in agent steps (MATLAB's agent sample time, default 1).
    pub ou_dt: f64,
    /// Environment steps for which one action (one set of cost weights) is held
    /// (Table 4.1: M_sub = 200). The environment applies it, not the agent.
    pub steps_per_action: usize,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        Self {
            hidden_layers: 3,
            hidden_units: 100,
            learning_rate_actor: 1e-3,
            learning_rate_critic: 1e-3,
            discount: 0.9,
            minibatch_size: 128,
            replay_capacity: 100_000,
            replay_start_size: 300,
            target_smoothing: 0.01,
            ou_theta: 0.15,
            ou_sigma: 0.3,
            ou_mean: 0.0,
            ou_dt: 1.0,
            steps_per_action: 200,
        }
    }
}

impl Validate for DdpgConfig {
    fn validate(&self, c: &mut Checker) {
        c.int_range(
            "hidden_layers",
            self.hidden_layers as u64,
            1,
            16,
            "§4.3.3: 3 hidden layers; a small MLP",
        );
        c.int_range(
            "hidden_units",
            self.hidden_units as u64,
            1,
            4096,
            "§4.3.3: 100 units per hidden layer",
        );
        c.range(
            "learning_rate_actor",
            self.learning_rate_actor,
            1e-7,
            1.0,
            "Table 4.1: 1e-3",
        );
        c.range(
            "learning_rate_critic",
            self.learning_rate_critic,
            1e-7,
            1.0,
            "Table 4.1: 1e-3",
        );
        c.range(
            "discount",
            self.discount,
            0.0,
            1.0,
            "Table 4.1: 0.9; §4.3.3: γ at most 1",
        );
        c.int_range(
            "minibatch_size",
            self.minibatch_size as u64,
            1,
            65_536,
            "Table 4.1: 128",
        );
        c.int_range(
            "replay_capacity",
            self.replay_capacity as u64,
            1,
            100_000_000,
            "Table 4.1: 1e5",
        );
        c.int_range(
            "replay_start_size",
            self.replay_start_size as u64,
            1,
            100_000_000,
            "Table 4.1: 300",
        );
        c.require(
            self.replay_start_size <= self.replay_capacity,
            "replay_start_size",
            self.replay_start_size,
            "at most replay_capacity (a buffer never holds more than its capacity)",
        );
        c.range(
            "target_smoothing",
            self.target_smoothing,
            1e-6,
            1.0,
            "Table 4.1: 0.01; Eq. 4.19-4.20",
        );
        c.range(
            "ou_theta",
            self.ou_theta,
            0.0,
            100.0,
            "MATLAB rlDDPGAgentOptions MeanAttractionConstant 0.15; Lillicrap 2016: 0.15",
        );
        c.range(
            "ou_sigma",
            self.ou_sigma,
            0.0,
            10.0,
            "MATLAB rlDDPGAgentOptions StandardDeviation 0.3; Lillicrap 2016: 0.2",
        );
        c.range(
            "ou_mean",
            self.ou_mean,
            -1.0,
            1.0,
            "MATLAB rlDDPGAgentOptions Mean 0; inside the actor's [-1, 1] range",
        );
        c.range(
            "ou_dt",
            self.ou_dt,
            1e-6,
            1000.0,
            "MATLAB agent sample time 1",
        );
        c.int_range(
            "steps_per_action",
            self.steps_per_action as u64,
            1,
            1_000_000,
            "Table 4.1: M_sub = 200",
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn issues(cfg: &DdpgConfig) -> Vec<String> {
        let mut c = Checker::new();
        cfg.validate(&mut c);
        c.issues().iter().map(|i| i.key.clone()).collect()
    }

    #[test]
    fn default_is_table_4_1_and_valid() {
        let d = DdpgConfig::default();
        assert_eq!(d.hidden_layers, 3);
        assert_eq!(d.hidden_units, 100);
        assert_eq!(d.learning_rate_actor, 1e-3);
        assert_eq!(d.learning_rate_critic, 1e-3);
        assert_eq!(d.discount, 0.9);
        assert_eq!(d.minibatch_size, 128);
        assert_eq!(d.replay_capacity, 100_000);
        assert_eq!(d.replay_start_size, 300);
        assert_eq!(d.target_smoothing, 0.01);
        assert_eq!(d.steps_per_action, 200);
        assert!(issues(&d).is_empty(), "{:?}", issues(&d));
    }

    #[test]
    fn bad_values_are_refused_naming_the_key() {
        let cfg = DdpgConfig {
            discount: 1.5,
            ..DdpgConfig::default()
        };
        assert_eq!(issues(&cfg), ["discount"]);
        let cfg = DdpgConfig {
            minibatch_size: 0,
            ..DdpgConfig::default()
        };
        assert_eq!(issues(&cfg), ["minibatch_size"]);
        let cfg = DdpgConfig {
            replay_capacity: 100,
            ..DdpgConfig::default()
        };
        assert_eq!(issues(&cfg), ["replay_start_size"]);
        let cfg = DdpgConfig {
            learning_rate_actor: f64::NAN,
            ..DdpgConfig::default()
        };
        assert_eq!(issues(&cfg), ["learning_rate_actor"]);
    }

    #[test]
    fn toml_round_trip_and_unknown_keys_refused() {
        let d = DdpgConfig::default();
        let text = toml::to_string(&d).unwrap();
        let back: DdpgConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, d);
        let bad = format!("{text}\nlearning_rate = 0.1\n");
        assert!(toml::from_str::<DdpgConfig>(&bad).is_err());
    }
}
