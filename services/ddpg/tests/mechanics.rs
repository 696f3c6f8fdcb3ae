//! (c) The mechanics: replay start size, soft update math, the circular buffer, the
//! training loop's bookkeeping.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use candle_core::{Device, Tensor, Var};
use common::Reach;
use rig_ddpg::{
    Agent, DdpgConfig, DdpgError, Network, ReplayBuffer, Rng, TrainOptions, soft_update, train,
};

#[test]
fn no_gradient_step_before_replay_start_size() {
    let cfg = DdpgConfig::default();
    assert_eq!(cfg.replay_start_size, 300);
    let mut agent = Agent::new(&cfg, 1, 1, 1).unwrap();
    let before = agent.parameters(Network::Actor).unwrap();
    for i in 0..299 {
        agent.remember(&[0.1], &[0.2], -1.0, &[0.1], true).unwrap();
        assert!(
            agent.train_step().unwrap().is_none(),
            "step at {} transitions",
            i + 1
        );
    }
    assert_eq!(agent.gradient_steps(), 0);
    assert_eq!(agent.parameters(Network::Actor).unwrap(), before);
    agent.remember(&[0.1], &[0.2], -1.0, &[0.1], true).unwrap();
    let stats = agent
        .train_step()
        .unwrap()
        .expect("a step at 300 transitions");
    assert!(stats.critic_loss.is_finite() && stats.actor_loss.is_finite());
    assert_eq!(agent.gradient_steps(), 1);
    assert_ne!(agent.parameters(Network::Actor).unwrap(), before);
}

#[test]
fn training_loop_respects_replay_start_size() {
    let mut env = Reach::default();
    let opts = TrainOptions {
        episodes: 299,
        max_steps_per_episode: 1,
        seed: 2,
    };
    let cfg = DdpgConfig::default();
    let t = train(&mut env, &cfg, &opts, |_| {}).unwrap();
    assert_eq!(t.report.environment_steps, 299);
    assert_eq!(t.report.gradient_steps, 0);
    let mut seen = Vec::new();
    let opts = TrainOptions {
        episodes: 302,
        ..opts
    };
    let t = train(&mut env, &cfg, &opts, |p| seen.push(p.gradient_steps)).unwrap();
    assert_eq!(t.report.gradient_steps, 3);
    assert_eq!(&seen[297..], &[0, 0, 1, 2, 3]);
}

#[test]
fn soft_update_on_a_known_tensor() {
    let dev = Device::Cpu;
    let online = Tensor::new(&[1.0f32, -2.0, 0.5, 100.0], &dev).unwrap();
    let target = Var::new(&[0.0f32, 4.0, 0.5, -100.0], &dev).unwrap();
    soft_update(&target, &online, 0.01).unwrap();
    let got = target.as_tensor().to_vec1::<f32>().unwrap();
    // τ·online + (1 − τ)·target
    let want = [0.01f32, -0.02 + 3.96, 0.5, 1.0 - 99.0];
    for (g, w) in got.iter().zip(want) {
        assert!(
            (g - w).abs() <= 1e-5 * w.abs().max(1.0),
            "{got:?} vs {want:?}"
        );
    }
    // Bit-exactly the f32 formula online·(τ as f32) + target·((1 − τ) as f32).
    let exact: Vec<f32> = [1.0f32, -2.0, 0.5, 100.0]
        .iter()
        .zip([0.0f32, 4.0, 0.5, -100.0])
        .map(|(o, t)| o * 0.01f32 + t * (1.0f64 - 0.01) as f32)
        .collect();
    assert_eq!(got, exact);
}

#[test]
fn targets_start_as_copies_and_follow_by_tau() {
    let cfg = DdpgConfig::default();
    let mut agent = Agent::new(&cfg, 2, 1, 3).unwrap();
    for (online, target) in [
        (Network::Actor, Network::TargetActor),
        (Network::Critic, Network::TargetCritic),
    ] {
        assert_eq!(
            agent.parameters(online).unwrap(),
            agent.parameters(target).unwrap()
        );
    }
    let mut rng = Rng::new(4);
    for _ in 0..300 {
        let s = [rng.uniform(-1.0, 1.0) as f32, rng.uniform(-1.0, 1.0) as f32];
        let a = [rng.uniform(-1.0, 1.0) as f32];
        agent.remember(&s, &a, -s[0].abs(), &s, false).unwrap();
    }
    let old_targets = [
        agent.parameters(Network::TargetActor).unwrap(),
        agent.parameters(Network::TargetCritic).unwrap(),
    ];
    agent.train_step().unwrap().unwrap();
    let tau = cfg.target_smoothing;
    for ((online, target), old) in [
        (Network::Actor, Network::TargetActor),
        (Network::Critic, Network::TargetCritic),
    ]
    .into_iter()
    .zip(old_targets)
    {
        let on = agent.parameters(online).unwrap();
        let tg = agent.parameters(target).unwrap();
        assert_ne!(on, old, "the online network moved");
        for ((o, t), old) in on.iter().zip(&tg).zip(&old) {
            for ((o, t), old) in o.iter().zip(t).zip(old) {
                let want = o * tau as f32 + old * (1.0 - tau) as f32;
                assert_eq!(*t, want, "{t} vs {want}");
            }
        }
    }
}

#[test]
fn buffer_wraps_at_capacity() {
    let mut b = ReplayBuffer::new(3, 1, 1).unwrap();
    for i in 0..5 {
        let x = i as f32;
        b.push(&[x], &[x], x, &[x + 0.5], i % 2 == 0).unwrap();
    }
    assert_eq!(b.len(), 3);
    assert_eq!(b.capacity(), 3);
    assert_eq!(b.pushed(), 5);
    // Slots 0 and 1 were overwritten by transitions 3 and 4; slot 2 still holds 2.
    let rewards: Vec<f32> = (0..3).map(|i| b.get(i).unwrap().reward).collect();
    assert_eq!(rewards, [3.0, 4.0, 2.0]);
    assert!(b.get(3).is_none());
    let t = b.get(1).unwrap();
    assert_eq!(t.next_observation, [4.5]);
    assert!(t.terminal);
    // Sampling only ever returns stored transitions, the same for the same seed.
    let s1 = b.sample(64, &mut Rng::new(1)).unwrap();
    let s2 = b.sample(64, &mut Rng::new(1)).unwrap();
    assert_eq!(s1, s2);
    assert!(s1.rewards.iter().all(|r| [2.0, 3.0, 4.0].contains(r)));
    for r in [2.0, 3.0, 4.0] {
        assert!(
            s1.rewards.contains(&r),
            "uniform sampling reaches every slot"
        );
    }
}

#[test]
fn buffer_refuses_bad_transitions() {
    let mut b = ReplayBuffer::new(3, 2, 1).unwrap();
    assert!(matches!(
        b.push(&[0.0], &[0.0], 0.0, &[0.0, 0.0], false),
        Err(DdpgError::Dimension {
            expected: 2,
            found: 1,
            ..
        })
    ));
    assert!(matches!(
        b.push(&[0.0, 0.0], &[0.0], f32::NAN, &[0.0, 0.0], false),
        Err(DdpgError::NonFinite { what: "reward", .. })
    ));
    assert!(b.is_empty());
    assert!(ReplayBuffer::new(0, 1, 1).is_err());
}

#[test]
fn exploring_actions_stay_in_the_box() {
    let cfg = DdpgConfig {
        ou_sigma: 5.0,
        ..DdpgConfig::default()
    };
    let mut agent = Agent::new(&cfg, 1, 2, 9).unwrap();
    let mut differs = false;
    for _ in 0..200 {
        let a = agent.act_explore(&[0.3]).unwrap();
        assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)), "{a:?}");
        differs |= a != agent.act(&[0.3]).unwrap();
    }
    assert!(differs);
    assert!(agent.act(&[0.3, 0.1]).is_err());
    assert!(agent.act(&[f32::INFINITY]).is_err());
}
