#![allow(clippy::unwrap_used, clippy::expect_used)]
use rig_config::RigConfig;
use rig_conventions::adapt::{IntentEnv, adapted_encounter};
use rig_ddpg::{TrainOptions, train};
fn main() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let episodes: usize = std::env::args().nth(1).unwrap().parse().unwrap();
    let seed: u64 = std::env::args()
        .nth(2)
        .unwrap_or("1".into())
        .parse()
        .unwrap();
    let d = &cfg.conventions.adaptation.ddpg;
    let mut env = IntentEnv::new(&cfg, d.steps_per_action);
    let t0 = std::time::Instant::now();
    let trained = train(
        &mut env,
        d,
        &TrainOptions {
            episodes,
            max_steps_per_episode: 1000,
            seed,
        },
        |p| {
            eprintln!(
                "ep {} return {:.3} steps {} grad {} loss {:?} t {:?}",
                p.episode,
                p.total_reward,
                p.steps,
                p.gradient_steps,
                p.critic_loss,
                t0.elapsed()
            );
        },
    )
    .unwrap();
    let policy = trained.policy().unwrap();
    for (h, a) in [(0.2, 0.8), (0.8, 0.2), (0.2, 0.2), (0.8, 0.8)] {
        let mut f = |o: &[f32]| policy.act(o);
        let out = adapted_encounter(&cfg, d.steps_per_action, h, a, Some(&mut f)).unwrap();
        let ws: Vec<String> = out
            .samples
            .iter()
            .step_by(200)
            .map(|s| format!("{:.2}", s.automation_right_weight))
            .collect();
        let fixed =
            adapted_encounter::<std::io::Error>(&cfg, d.steps_per_action, h, a, None).unwrap();
        println!(
            "h {h} a0 {a}: hit {} y {:.2} peak {:.2} rms {:.2} Vcoop {:.1} Vcomp {:.1} | fixed: hit {} rms {:.2} Vcomp {:.1} | w: {}",
            out.hit,
            out.lateral_at_obstacle_m,
            out.peak_sensor_torque_nm,
            out.rms_sensor_torque_nm,
            out.mean_cooperative,
            out.mean_competitive,
            fixed.hit,
            fixed.rms_sensor_torque_nm,
            fixed.mean_competitive,
            ws.join(" ")
        );
    }
}
