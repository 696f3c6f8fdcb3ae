//! Each agent's problem (Eq. 4.9) and the Nash iteration (Eq. 4.10-4.13).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_cgmres::{Cgmres, CgmresConfig, Horizon};
use rig_config::{InteractionMode, RigConfig};
use rig_conventions::model::NX;
use rig_conventions::{
    Agent, AgentProblem, CoupledModel, Encounter, NashSolver, Scenario, Weights,
};

fn setup(mode: InteractionMode) -> (RigConfig, CoupledModel, Scenario) {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let m = CoupledModel::for_mode(&cfg, mode).unwrap();
    let s = Scenario::new(&cfg.conventions, m.speed_m_per_s());
    (cfg, m, s)
}

/// A state on the way to the obstacle, with both agents steering.
fn some_state() -> [f64; NX] {
    [0.05, 0.2, 0.049, 0.19, 0.1, 0.02, -0.3, 0.01, 0.07, -0.04]
}

#[test]
fn the_kkt_vector_is_the_cost_gradient_over_the_move() {
    let (cfg, m, s) = setup(InteractionMode::Neutral);
    let c = &cfg.conventions;
    let step = m.discretise(c.prediction_step_s).unwrap();
    let moves = c.control_horizon_steps as usize;
    for agent in [Agent::Human, Agent::Automation] {
        let mut p = AgentProblem::new(
            agent,
            Weights::from_right(0.7, 1.0),
            c.rate_penalty_per_rad2_s2,
            &step,
            c.steps_per_move() as usize,
            moves,
            s.clone(),
        )
        .unwrap();
        let other: Vec<f64> = (0..moves).map(|k| 0.3 * (k as f64 * 0.7).sin()).collect();
        p.set_other_plan(other.clone());
        let dtau = p.move_s();
        let cc = CgmresConfig::new(
            moves,
            Horizon::Fixed {
                length: dtau * moves as f64,
            },
            0.002,
        );
        let mut solver: Cgmres<AgentProblem, NX, 1> = Cgmres::new(p.clone(), cc).unwrap();
        let own: Vec<f64> = (0..moves).map(|k| 0.5 * (k as f64 * 0.3).cos()).collect();
        for (u, v) in solver.solution_mut().iter_mut().zip(&own) {
            u[0] = *v;
        }
        let t = 1.7; // on the arcs
        let x = some_state();
        let f = solver.evaluate_kkt(t, &x).unwrap().to_vec();
        for k in [0, 3, moves / 2, moves - 1] {
            let h = 1e-6;
            let mut up = own.clone();
            up[k] += h;
            let mut dn = own.clone();
            dn[k] -= h;
            let g =
                (p.plan_cost(t, &x, &up, &other).0 - p.plan_cost(t, &x, &dn, &other).0) / (2.0 * h);
            let want = g / dtau;
            assert!(
                (f[k] - want).abs() <= 1e-5 * want.abs().max(1.0),
                "{agent:?} move {k}: F {} vs ∇J/Δτ {want}",
                f[k]
            );
        }
    }
}

#[test]
fn the_nash_pair_is_a_best_response_for_both_agents() {
    for (mode, hr, ar) in [
        (InteractionMode::Neutral, 1.0, 0.0),
        (InteractionMode::Assistive, 0.8, 0.2),
        (InteractionMode::ActiveSafety, 0.3, 1.0),
    ] {
        let (cfg, m, s) = setup(mode);
        let c = &cfg.conventions;
        let (wh, wa) = (Weights::from_right(hr, 1.0), Weights::from_right(ar, 1.0));
        let mut nash = NashSolver::new(c, &m, &s, wh, wa).unwrap();
        let (t, x) = (1.7, some_state());
        let r = nash.solve(t, &x).unwrap();
        assert!(r.iterations >= 1 && r.iterations <= c.nash_max_iterations);
        assert!(r.converged, "{mode:?}: {r:?}");
        assert!(r.residual.is_finite() && r.residual < 1.0, "{r:?}");
        assert!((r.cooperative() + r.competitive() - r.j_human).abs() < 1e-9);
        assert!((r.cooperative() - r.competitive() - r.j_automation).abs() < 1e-9);
        let (uh, ua) = (nash.plan(Agent::Human), nash.plan(Agent::Automation));
        let ph = AgentProblem::new(
            Agent::Human,
            wh,
            c.rate_penalty_per_rad2_s2,
            &m.discretise(c.prediction_step_s).unwrap(),
            c.steps_per_move() as usize,
            uh.len(),
            s.clone(),
        )
        .unwrap();
        let pa = AgentProblem::new(
            Agent::Automation,
            wa,
            c.rate_penalty_per_rad2_s2,
            &m.discretise(c.prediction_step_s).unwrap(),
            c.steps_per_move() as usize,
            ua.len(),
            s.clone(),
        )
        .unwrap();
        let jh = ph.plan_cost(t, &x, &uh, &ua).0;
        let ja = pa.plan_cost(t, &x, &ua, &uh).0;
        assert!((jh - r.j_human).abs() < 1e-9 * jh.max(1.0));
        // Eq. 4.12-4.13: no unilateral deviation helps (up to the solver's tolerance δ).
        for k in 0..uh.len() {
            for d in [-0.05, 0.05] {
                let mut dev = uh.clone();
                dev[k] += d;
                let j = ph.plan_cost(t, &x, &dev, &ua).0;
                assert!(
                    j >= jh - 1e-3 * jh.max(1.0),
                    "{mode:?} H move {k}: {j} < {jh}"
                );
                let mut dev = ua.clone();
                dev[k] += d;
                let j = pa.plan_cost(t, &x, &dev, &uh).0;
                assert!(
                    j >= ja - 1e-3 * ja.max(1.0),
                    "{mode:?} A move {k}: {j} < {ja}"
                );
            }
        }
    }
}

#[test]
fn plain_alternation_crawls_in_a_symmetric_conflict_and_the_joint_step_lands() {
    let (cfg, m, s) = setup(InteractionMode::Neutral);
    let c = &cfg.conventions;
    let (wh, wa) = (Weights::from_right(1.0, 1.0), Weights::from_right(0.0, 1.0));
    let (t, x) = (1.7, some_state());
    let mut plain = NashSolver::new(c, &m, &s, wh, wa)
        .unwrap()
        .without_joint_step();
    let p = plain.solve(t, &x).unwrap();
    let mut joint = NashSolver::new(c, &m, &s, wh, wa).unwrap();
    let j = joint.solve(t, &x).unwrap();
    println!("plain alternation: {p:?}\njoint step: {j:?}");
    assert!(
        !p.converged && p.iterations == c.nash_max_iterations,
        "{p:?}"
    );
    assert!(j.converged && j.iterations <= 3, "{j:?}");
    assert!(j.residual < p.residual, "{j:?} vs {p:?}");
}

#[test]
fn mirrored_weights_give_a_mirrored_encounter() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let run = |hr: f64, ar: f64| {
        let mut e = Encounter::new(
            &cfg,
            InteractionMode::ActiveSafety,
            Weights::from_right(hr, 1.0),
            Weights::from_right(ar, 1.0),
        )
        .unwrap();
        let mut out = Vec::new();
        for _ in 0..1500 {
            out.push(e.step().unwrap());
        }
        out
    };
    let (a, b) = (run(0.9, 0.2), run(0.1, 0.8));
    for (p, q) in a.iter().zip(&b).step_by(50) {
        assert!(
            (p.lateral_m + q.lateral_m).abs() < 1e-6,
            "{} vs {}",
            p.lateral_m,
            q.lateral_m
        );
        assert!((p.sensor_torque_nm + q.sensor_torque_nm).abs() < 1e-6);
        assert!((p.nash.j_human - q.nash.j_human).abs() < 1e-6 * p.nash.j_human.max(1.0));
    }
}
