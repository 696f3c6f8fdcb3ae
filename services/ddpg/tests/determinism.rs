//! (b) One seed, one result: two trainings with the same seed give bit-identical weights
//! in all four networks and the same training curve; another seed does not.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::Walk;
use rig_ddpg::{DdpgConfig, Network, TrainOptions, Trained, train};

fn run(seed: u64) -> Trained {
    let mut env = Walk::new(20);
    let opts = TrainOptions {
        episodes: 20,
        max_steps_per_episode: 20,
        seed,
    };
    train(&mut env, &DdpgConfig::default(), &opts, |_| {}).unwrap()
}

fn bits(t: &Trained) -> Vec<Vec<u32>> {
    [
        Network::Actor,
        Network::Critic,
        Network::TargetActor,
        Network::TargetCritic,
    ]
    .into_iter()
    .flat_map(|n| t.agent.parameters(n).unwrap())
    .map(|v| v.iter().map(|x| x.to_bits()).collect())
    .collect()
}

#[test]
fn same_seed_same_bits() {
    let a = run(5);
    let b = run(5);
    // 400 environment steps, the last 101 of them with a gradient step.
    assert_eq!(a.report.environment_steps, 400);
    assert_eq!(a.report.gradient_steps, 101);
    assert_eq!(bits(&a), bits(&b));
    let curve = |t: &Trained| -> Vec<u32> {
        t.report
            .episode_returns
            .iter()
            .map(|x| x.to_bits())
            .collect()
    };
    assert_eq!(curve(&a), curve(&b));
    let c = run(6);
    assert_ne!(bits(&a), bits(&c));
}

fn run_parallel(seed: u64, k: usize) -> Trained {
    let mut envs: Vec<Walk> = (0..k).map(|_| Walk::new(20)).collect();
    let opts = TrainOptions {
        episodes: 21,
        max_steps_per_episode: 20,
        seed,
    };
    rig_ddpg::train_parallel(&mut envs, &DdpgConfig::default(), &opts, |_| {}).unwrap()
}

#[test]
fn parallel_training_is_one_result_per_seed_and_slot_count_and_one_slot_is_train() {
    // K = 1 is the sequential training, bit for bit.
    let mut env = Walk::new(20);
    let opts = TrainOptions {
        episodes: 21,
        max_steps_per_episode: 20,
        seed: 5,
    };
    let seq = train(&mut env, &DdpgConfig::default(), &opts, |_| {}).unwrap();
    assert_eq!(bits(&run_parallel(5, 1)), bits(&seq));
    // K = 3 (more slots than this machine's cores, and 21 episodes: the last round has one
    // active slot): the same bits twice, whatever the threads' timing.
    let a = run_parallel(5, 3);
    let b = run_parallel(5, 3);
    assert_eq!(a.report.environment_steps, 21 * 20);
    assert_eq!(a.report.episode_returns.len(), 21);
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.report.episode_returns, b.report.episode_returns);
    // Another schedule of the same episodes: another result.
    assert_ne!(bits(&a), bits(&seq));
}
