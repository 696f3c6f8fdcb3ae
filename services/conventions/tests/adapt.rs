//! The intent-adaptation environment (seed §4.3.3): actions to weights, Eq. 4.21's reward,
//! episodes, determinism, and that holding the weights is the plain encounter.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::RigConfig;
use rig_conventions::adapt::{
    ACTION_DIM, IntentEnv, OBSERVATION_DIM, action_of_weight, adapted_encounter, weight_of_action,
};
use rig_conventions::{Encounter, Weights};

#[test]
fn actions_map_to_weights_in_the_unit_interval() {
    assert_eq!(weight_of_action(-1.0), 0.0);
    assert_eq!(weight_of_action(1.0), 1.0);
    assert_eq!(weight_of_action(0.0), 0.5);
    assert_eq!(weight_of_action(7.0), 1.0);
    assert_eq!(weight_of_action(f32::NAN), 0.5);
    for w in [0.0, 0.2, 0.8, 1.0] {
        assert!((weight_of_action(action_of_weight(w)) - w).abs() < 1e-7);
    }
    assert_eq!(ACTION_DIM, 1);
}

#[test]
fn a_step_holds_the_weights_for_m_sub_steps_and_pays_eq_4_21() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let m_sub = 200;
    let mut env = IntentEnv::new(&cfg, m_sub);
    let obs = env.start(0.2, 0.8).unwrap();
    assert_eq!(obs.len(), OBSERVATION_DIM);
    let steps = env.encounter().unwrap().steps();
    let mut acts = 0;
    let mut done = false;
    while !done {
        let before = env.samples.len();
        let (o, r, d) = env.act(&[action_of_weight(0.3)]).unwrap();
        done = d;
        acts += 1;
        assert_eq!(o.len(), OBSERVATION_DIM);
        assert!(o.iter().all(|v| v.is_finite()));
        let win = &env.samples[before..];
        assert!(win.len() == m_sub || done);
        for s in win {
            assert!((s.automation_right_weight - 0.3).abs() < 1e-7);
        }
        let want = win
            .iter()
            .map(|s| {
                -100.0 * s.nash.cooperative().abs()
                    - 100.0 * s.nash.competitive().abs()
                    - s.sensor_torque_nm.abs()
            })
            .sum::<f64>()
            / win.len() as f64
            * cfg.conventions.adaptation.reward_scale;
        assert!(
            (r - want).abs() <= 1e-12 * want.abs().max(1.0),
            "{r} vs {want}"
        );
    }
    assert_eq!(acts, steps.div_ceil(m_sub));
    assert_eq!(env.samples.len(), steps);
}

#[test]
fn episodes_are_drawn_from_their_seed() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let mut a = IntentEnv::new(&cfg, 200);
    let mut b = IntentEnv::new(&cfg, 200);
    let first = |e: &IntentEnv| {
        let enc = e.encounter().unwrap();
        (
            enc.weights(rig_conventions::Agent::Human).right,
            enc.weights(rig_conventions::Agent::Automation).right,
        )
    };
    a.reset_with(7).unwrap();
    b.reset_with(7).unwrap();
    assert_eq!(first(&a), first(&b));
    let mut seen = std::collections::BTreeSet::new();
    for seed in 0..20 {
        a.reset_with(seed).unwrap();
        let (h, w) = first(&a);
        assert!(cfg.conventions.adaptation.driver_right_weights.contains(&h));
        assert!((0.0..=1.0).contains(&w));
        seen.insert((h.to_bits(), w.to_bits()));
    }
    assert!(seen.len() > 10, "{seen:?}");
}

#[test]
fn holding_the_weights_is_the_plain_encounter() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let held = adapted_encounter::<std::io::Error>(&cfg, 200, 0.2, 0.8, None).unwrap();
    let plain = Encounter::new(
        &cfg,
        cfg.conventions.adaptation.mode,
        Weights::from_right(0.2, 1.0),
        Weights::from_right(0.8, 1.0),
    )
    .unwrap()
    .run()
    .unwrap();
    assert_eq!(held.samples.len(), plain.samples.len());
    assert_eq!(held.lateral_at_obstacle_m, plain.lateral_at_obstacle_m);
    assert_eq!(held.mean_competitive, plain.mean_competitive);
    // Fig. 4.9's case without adaptation: equal impedances, reverse intents: a hit.
    assert!(held.hit, "{}", held.lateral_at_obstacle_m);
}
