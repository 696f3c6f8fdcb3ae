//! (a) DDPG learns a toy continuous-control task whose optimum is known.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{Reach, reach_score};
use rig_ddpg::{Agent, DdpgConfig, TrainOptions, train};

#[test]
fn learns_to_reach_the_target() {
    let cfg = DdpgConfig::default();
    let seed = 11;
    let untrained = Agent::new(&cfg, 1, 1, seed).unwrap();
    let before = reach_score(|s| untrained.act(s).unwrap());

    let opts = TrainOptions {
        episodes: 1200,
        max_steps_per_episode: 1,
        seed,
    };
    let mut env = Reach::default();
    let trained = train(&mut env, &cfg, &opts, |_| {}).unwrap();
    let after = reach_score(|s| trained.agent.act(s).unwrap());
    assert_eq!(trained.report.episode_returns.len(), 1200);
    assert_eq!(trained.report.gradient_steps, 1200 - 299);
    // The untrained actor answers ≈ 0 whatever the target: mean −t² ≈ −0.37.
    assert!(before < -0.3, "untrained score {before}");
    // Optimal is 0; a random uniform action scores ≈ −0.7.
    assert!(after > -0.02, "trained score {after} (untrained {before})");
}
