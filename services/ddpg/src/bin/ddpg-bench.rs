//! Medians of the DDPG agent's two hot paths with the seed's network (Table 4.1: 3×100 ReLU,
//! minibatch 128): one `Agent::train_step` and one online `Policy::act` (after
//! `Policy::load`). Run with `cargo run --release -p rig-ddpg --bin ddpg-bench`.
//! Arguments: `[observation_dim] [action_dim] [iterations]` (defaults 12, 2, 500).

use rig_ddpg::{Agent, DdpgConfig, Policy, Rng};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let od = args.first().copied().unwrap_or(12);
    let ad = args.get(1).copied().unwrap_or(2);
    let iters = args.get(2).copied().unwrap_or(500).max(1);
    let cfg = DdpgConfig::default();
    let mut agent = Agent::new(&cfg, od, ad, 1)?;
    let mut rng = Rng::new(2);
    let mut draw =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.uniform(-1.0, 1.0) as f32).collect() };
    for _ in 0..cfg.replay_start_size.max(1000) {
        let (s, a, s2) = (draw(od), draw(ad), draw(od));
        agent.remember(&s, &a, -s[0].abs(), &s2, false)?;
    }
    let mut train = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = Instant::now();
        agent.train_step()?;
        train.push(t.elapsed().as_secs_f64());
    }
    // A fingerprint of the trained weights: equal across runs (and thread counts) when the
    // arithmetic is deterministic.
    let mut fingerprint = 0u64;
    for v in agent.parameters(rig_ddpg::Network::Critic)? {
        for x in v {
            fingerprint = fingerprint.rotate_left(5) ^ u64::from(x.to_bits());
        }
    }
    let dir = std::env::temp_dir().join(format!("ddpg-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("policy.safetensors");
    Policy::from_agent(&agent, Vec::new())?.save(&path)?;
    let t = Instant::now();
    let policy = Policy::load(&path)?;
    let load = t.elapsed().as_secs_f64();
    let obs = draw(od);
    let mut act = Vec::with_capacity(iters * 10);
    for _ in 0..iters * 10 {
        let t = Instant::now();
        std::hint::black_box(policy.act(std::hint::black_box(&obs))?);
        act.push(t.elapsed().as_secs_f64());
    }
    std::fs::remove_dir_all(&dir)?;
    println!(
        "ddpg-bench: obs {od}, act {ad}, {}x{} ReLU, minibatch {}",
        cfg.hidden_layers, cfg.hidden_units, cfg.minibatch_size
    );
    println!(
        "train_step median {:.1} us over {iters}",
        median(train) * 1e6
    );
    println!("critic weights fingerprint {fingerprint:016x}");
    println!("Policy::load {:.1} us (once)", load * 1e6);
    println!(
        "Policy::act median {:.1} us over {}",
        median(act) * 1e6,
        iters * 10
    );
    Ok(())
}
