//! (a) DDPG learns a toy continuous-control task whose optimum is known.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{Reach, Walk, reach_score};
use rig_ddpg::Environment;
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
    eprintln!("reach: untrained {before}, trained {after}");
    assert_eq!(trained.report.episode_returns.len(), 1200);
    assert_eq!(trained.report.gradient_steps, 1200 - 299);
    // The untrained actor answers ≈ 0 whatever the target: mean −t² ≈ −0.37.
    assert!(before < -0.3, "untrained score {before}");
    // Optimal is 0; a random uniform action scores ≈ −0.7.
    assert!(after > -0.01, "trained score {after} (untrained {before})");
}

/// The mean return of the greedy policy on [`Walk`] over a fixed grid of starts and targets.
fn walk_score(agent: &Agent, len: usize) -> f32 {
    let mut total = 0.0;
    let mut n = 0;
    for i in 0..5 {
        for j in 0..5 {
            let mut env = Walk::new(len);
            env.x = -0.9 + 0.45 * i as f32;
            env.target = -0.8 + 0.4 * j as f32;
            let mut obs = vec![env.x, env.target];
            loop {
                let s = env.step(&agent.act(&obs).unwrap()).unwrap();
                total += s.reward;
                obs = s.observation;
                if s.truncated {
                    break;
                }
            }
            n += 1;
        }
    }
    total / n as f32
}

/// The best return on the same grid: move at full speed toward the target, then stay.
fn walk_optimum(len: usize) -> f32 {
    let mut total = 0.0;
    for i in 0..5 {
        for j in 0..5 {
            let mut x: f32 = -0.9 + 0.45 * i as f32;
            let target: f32 = -0.8 + 0.4 * j as f32;
            for _ in 0..len {
                x += (4.0 * (target - x)).clamp(-1.0, 1.0) * 0.25;
                total -= (x - target).abs();
            }
        }
    }
    total / 25.0
}

#[test]
fn learns_to_walk_to_the_target() {
    // Multi-step: bootstrapping through γ and truncated (not terminal) episode ends.
    let cfg = DdpgConfig::default();
    let seed = 3;
    let len = 10;
    let untrained = Agent::new(&cfg, 2, 1, seed).unwrap();
    let before = walk_score(&untrained, len);
    let opts = TrainOptions {
        episodes: 150,
        max_steps_per_episode: len,
        seed,
    };
    let mut env = Walk::new(len);
    let trained = train(&mut env, &cfg, &opts, |_| {}).unwrap();
    let after = walk_score(&trained.agent, len);
    let best = walk_optimum(len);
    eprintln!("walk: untrained {before}, trained {after}, optimum {best}");
    // Untrained ≈ −6.9 (it barely moves), optimum ≈ −1.12 on this grid.
    assert!(before < best - 3.0, "untrained {before}, optimum {best}");
    assert!(
        after > best - 0.25,
        "trained {after}, untrained {before}, optimum {best}"
    );
}
