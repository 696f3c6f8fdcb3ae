//! How many times faster than real time the in-process lock-step rig runs.
//!
//! `cargo bench -p rig-runner --bench speed` (release build). Prints, per scenario, the median
//! over 5 runs of simulated seconds per wall second, and next to it the same ratio for the
//! emulated hardware alone (the physics of one step) measured in the same run, so the figure
//! can be compared across machines as a ratio.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::Scenario;
use rig_emu::{DriverScenario, Hardware};
use rig_runner::InProcessRig;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    println!("in-process lock-step speed (simulated s per wall s), median of 5 runs");
    println!(
        "{:<30} {:>14} {:>18} {:>8}",
        "scenario", "whole rig", "hardware alone", "ratio"
    );
    for name in ["uncooperative-assistive", "four-modes"] {
        let s = Scenario::shipped(name).expect("shipped scenario");
        let mut rig_speed = Vec::new();
        let mut hw_speed = Vec::new();
        for _ in 0..5 {
            let mut rig = InProcessRig::new(&s).expect("rig");
            let t0 = Instant::now();
            let steps = rig.run(|_| {});
            rig_speed.push(steps as f64 * 1e-3 / t0.elapsed().as_secs_f64());

            let cfg = s.rig_config(name).expect("config");
            let mut hw = Hardware::new(&cfg, &DriverScenario::from_scenario(&s)).expect("hw");
            let t0 = Instant::now();
            let mut n = 0usize;
            for _ in 0..steps {
                hw.tick(&mut |_| n += 1);
            }
            hw_speed.push(steps as f64 * 1e-3 / t0.elapsed().as_secs_f64());
            std::hint::black_box(n);
        }
        let (r, h) = (median(rig_speed), median(hw_speed));
        println!("{name:<30} {r:>13.0}x {h:>17.0}x {:>8.2}", r / h);
    }
}
