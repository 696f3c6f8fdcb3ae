//! The closed loop's cost per step: one Nash solve (both agents' best responses and the
//! joint step) at every T_s of an encounter, against a reference measured in the same run:
//! one evaluation of an agent's KKT vector (a forward and a backward rollout over the
//! horizon). Prints medians, p99 and max per mode, and the ratio
//! of the medians to the reference. Then the rig's online agents (docs/conventions.md §11)
//! against the exact model in Fig. 4.9's case: the automation's update (its θ_H observer,
//! the Nash solve, and every M_sub updates the shipped policy's forward pass) and the
//! emulated driver's. `cargo bench -p rig-conventions --bench nash_step`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_cgmres::{Cgmres, CgmresConfig, Horizon};
use rig_config::{InteractionMode, RigConfig};
use rig_conventions::model::{COLUMN, LATERAL, NX, YAW};
use rig_conventions::online::{IntentObserver, Measured, automation_view};
use rig_conventions::{Agent, AgentProblem, Encounter, OnlineAgent, Weights};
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
    online(&cfg, ref_med);
}

/// The online agents in Fig. 4.9's case (neutral, w_HR 0.2, w_AR 0.8, the shipped policy).
fn online(cfg: &RigConfig, ref_med: f64) {
    let mut cfg = cfg.clone();
    cfg.conventions.online.policy = rig_conventions::online::SHIPPED_POLICY.into();
    let c = &cfg.conventions;
    let mut a = OnlineAgent::configured(&cfg, Agent::Automation).unwrap();
    let mut h = OnlineAgent::new(&cfg, Agent::Human).unwrap();
    let model = a.model().clone();
    let map = model.discretise(c.sample_time_s).unwrap();
    let mut observer = IntentObserver::new(&cfg);
    let steps = (rig_conventions::Scenario::new(c, model.speed_m_per_s()).duration_s()
        / c.sample_time_s) as usize;
    let (mut plain, mut acting, mut human) = (Vec::new(), Vec::new(), Vec::new());
    let mut x = [0.0; NX];
    let mut u = [0.0; 2];
    for k in 0..steps {
        let station = model.speed_m_per_s() * k as f64 * c.sample_time_s;
        let dx = model.derivative(&x, &u);
        let m = Measured {
            column_angle_rad: x[COLUMN],
            column_rate_rad_per_s: x[COLUMN + 1],
            column_accel_rad_per_s2: dx[COLUMN + 1],
            sensor_torque_nm: model.sensor_torque_nm(&x),
            lateral_velocity_m_per_s: x[4],
            yaw_rate_rad_per_s: x[5],
            lateral_position_m: x[LATERAL],
            yaw_rad: x[YAW],
            station_m: station,
        };
        let t0 = Instant::now();
        let th = observer.update(&model, &m, a.predicted_other_rate());
        let da = a.update(automation_view(&model, &m, th), station).unwrap();
        let dt = t0.elapsed().as_secs_f64();
        if da.adapted {
            acting.push(dt)
        } else {
            plain.push(dt)
        }
        let t0 = Instant::now();
        let dh = h.update(x, station).unwrap();
        human.push(t0.elapsed().as_secs_f64());
        u = [dh.rate_rad_per_s, da.rate_rad_per_s];
        x = map.step(&x, &u);
    }
    println!();
    println!(
        "online agents, Fig. 4.9's case (neutral, w_HR 0.2, w_AR 0.8 adapted by the shipped policy), {steps} updates:"
    );
    println!("| update | n | median µs | p99 µs | max µs | median / reference |");
    println!("|---|---|---|---|---|---|");
    for (name, v) in [
        ("automation (observer + Nash)", &mut plain),
        ("automation with the policy's action", &mut acting),
        ("emulated driver (Nash)", &mut human),
    ] {
        let n = v.len();
        let med = quantile(v, 0.5);
        println!(
            "| {name} | {n} | {:.0} | {:.0} | {:.0} | {:.0} |",
            med * 1e6,
            quantile(v, 0.99) * 1e6,
            quantile(v, 1.0) * 1e6,
            med / ref_med
        );
    }
}
