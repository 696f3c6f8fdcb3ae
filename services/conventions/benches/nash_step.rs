//! The closed loop's cost per step: one Nash solve (both agents' best responses and the
//! joint step) at every T_s of an encounter, against a reference measured in the same run:
//! one evaluation of an agent's KKT vector (a forward and a backward rollout over the
//! horizon). Prints medians, p99 and max per mode, and the ratio
//! of the medians to the reference. `cargo bench -p rig-conventions --bench nash_step`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_cgmres::{Cgmres, CgmresConfig, Horizon};
use rig_config::{InteractionMode, RigConfig};
use rig_conventions::{Agent, AgentProblem, Encounter, Weights};
use std::time::Instant;

fn quantile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    println!("CPU: {cpu}");
    // Reference: one evaluation of an agent's KKT vector (a forward and a backward rollout
    // over the 20 moves), the solver's unit of work.
    let mut reference = Vec::new();
    {
        let c = &cfg.conventions;
        let e = Encounter::new(
            &cfg,
            InteractionMode::Neutral,
            Weights::from_right(1.0, 1.0),
            Weights::from_right(0.0, 1.0),
        )
        .unwrap();
        let step = e.model().discretise(c.prediction_step_s).unwrap();
        let moves = c.control_horizon_steps as usize;
        let p = AgentProblem::new(
            Agent::Human,
            Weights::from_right(1.0, 1.0),
            c.rate_penalty_per_rad2_s2,
            &step,
            c.steps_per_move() as usize,
            moves,
            e.scenario().clone(),
        )
        .unwrap();
        let length = p.move_s() * moves as f64;
        let cc = CgmresConfig::new(moves, Horizon::Fixed { length }, c.sample_time_s);
        let mut solver: Cgmres<AgentProblem, 10, 1> = Cgmres::new(p, cc).unwrap();
        let x = [0.0; 10];
        for k in 0..2000 {
            let t = 2.5 + k as f64 * 1e-3;
            let t0 = Instant::now();
            for _ in 0..10 {
                std::hint::black_box(solver.evaluate_kkt(t, &x).unwrap());
            }
            reference.push(t0.elapsed().as_secs_f64() / 10.0);
        }
    }
    let ref_med = quantile(&mut reference, 0.5);
    println!(
        "reference: one KKT evaluation of an agent (20 moves), median {:.2} µs",
        ref_med * 1e6
    );
    println!("| case | steps | median µs | p99 µs | max µs | median / reference | rounds (max) |");
    println!("|---|---|---|---|---|---|---|");
    for (mode, hr, ar) in [
        (InteractionMode::Neutral, 1.0, 1.0),
        (InteractionMode::Neutral, 1.0, 0.0),
        (InteractionMode::Assistive, 1.0, 0.0),
        (InteractionMode::ActiveSafety, 1.0, 0.0),
    ] {
        let mut e = Encounter::new(
            &cfg,
            mode,
            Weights::from_right(hr, 1.0),
            Weights::from_right(ar, 1.0),
        )
        .unwrap();
        let mut times = Vec::new();
        let mut rounds = 0;
        while !e.finished() {
            let t0 = Instant::now();
            let s = e.step().unwrap();
            times.push(t0.elapsed().as_secs_f64());
            rounds = rounds.max(s.nash.iterations);
        }
        let n = times.len();
        let med = quantile(&mut times, 0.5);
        let p99 = quantile(&mut times, 0.99);
        let max = quantile(&mut times, 1.0);
        println!(
            "| {} w_HR {hr} w_AR {ar} | {n} | {:.0} | {:.0} | {:.0} | {:.0} | {rounds} |",
            mode.name(),
            med * 1e6,
            p99 * 1e6,
            max * 1e6,
            med / ref_med
        );
    }
}
