//! DDPG intent adaptation on the encounter environment (seed §4.3.3, Alg. 3): training is
//! deterministic for a seed, its policy file round-trips, and the policy runs an encounter.
//! A small network and budget (the shape and the budget of Table 4.1 are `rig conventions
//! train`'s; `docs/conventions.md` §9 has their results).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::RigConfig;
use rig_conventions::adapt::{IntentEnv, adapted_encounter};
use rig_ddpg::{Policy, TrainOptions, train};

fn small() -> RigConfig {
    let mut cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let d = &mut cfg.conventions.adaptation.ddpg;
    d.hidden_units = 16;
    d.replay_start_size = 6;
    d.minibatch_size = 4;
    d.steps_per_action = 600; // 5 actions per encounter
    cfg
}

#[test]
fn training_is_deterministic_and_its_policy_drives_an_encounter() {
    let cfg = small();
    let d = &cfg.conventions.adaptation.ddpg;
    let run = |seed| {
        let mut env = IntentEnv::new(&cfg, d.steps_per_action);
        let options = TrainOptions {
            episodes: 3,
            max_steps_per_episode: 100,
            seed,
        };
        train(&mut env, d, &options, |_| {}).unwrap()
    };
    let (a, b, c) = (run(5), run(5), run(6));
    assert_eq!(a.report.episode_returns, b.report.episode_returns);
    assert_eq!(a.report.episode_steps, vec![5, 5, 5]);
    assert!(a.report.gradient_steps > 0, "{:?}", a.report);
    assert_ne!(a.report.episode_returns, c.report.episode_returns);
    let (pa, pb) = (a.policy().unwrap(), b.policy().unwrap());
    assert_eq!(pa.parameters().unwrap(), pb.parameters().unwrap());

    // The file round-trips and drives an encounter through the environment.
    let dir = std::env::temp_dir().join(format!("conv-train-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("p.safetensors");
    pa.save(&file).unwrap();
    let loaded = Policy::load(&file).unwrap();
    assert_eq!(loaded.parameters().unwrap(), pa.parameters().unwrap());
    assert_eq!(loaded.meta().training_curve, a.report.episode_returns);
    let mut act = |o: &[f32]| loaded.act(o);
    let o = adapted_encounter(&cfg, d.steps_per_action, 0.2, 0.8, Some(&mut act)).unwrap();
    let first = o.samples.first().unwrap().automation_right_weight;
    assert!((0.0..=1.0).contains(&first));
    // The weights in force change only every M_sub steps.
    for w in o.samples.chunks(d.steps_per_action) {
        assert!(
            w.iter()
                .all(|s| s.automation_right_weight == w[0].automation_right_weight)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
