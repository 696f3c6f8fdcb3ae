//! F computed by the solver equals the gradient of the Euler-discretised cost
//! (seed Eq. 6.1-6.8): `F = (1/Δτ) ∇_U J_aug`, checked by central finite differences.

// Test helpers outside #[test] fns may unwrap: a failure is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{Rng, double_integrator};
use rig_cgmres::problems::{Pendulum, SteeringStandIn};
use rig_cgmres::{Cgmres, CgmresConfig, Horizon, OcpCost, discretised_cost};

fn check_gradient<P, const NX: usize, const NU: usize>(
    problem: P,
    n_stages: usize,
    horizon: f64,
    t: f64,
    x0: [f64; NX],
    guess: impl Fn(usize, usize, &mut Rng) -> f64,
    tol: f64,
) where
    P: OcpCost<NX, NU> + Clone,
{
    let cfg = CgmresConfig::new(n_stages, Horizon::Fixed { length: horizon }, 0.01);
    let mut solver: Cgmres<P, NX, NU> = Cgmres::new(problem.clone(), cfg).unwrap();
    let mut rng = Rng(0x1234_5678_9abc_def1);
    for (k, stage) in solver.solution_mut().iter_mut().enumerate() {
        for (i, v) in stage.iter_mut().enumerate() {
            *v = guess(k, i, &mut rng);
        }
    }
    let u: Vec<f64> = solver.solution().as_flattened().to_vec();
    let f = solver.evaluate_kkt(t, &x0).unwrap().to_vec();
    let dtau = horizon / n_stages as f64;
    let eps = 1e-6;
    let mut worst = 0.0f64;
    for i in 0..u.len() {
        let mut up = u.clone();
        let mut um = u.clone();
        up[i] += eps;
        um[i] -= eps;
        let g = (discretised_cost(&problem, t, dtau, &x0, &up)
            - discretised_cost(&problem, t, dtau, &x0, &um))
            / (2.0 * eps);
        let err = (f[i] * dtau - g).abs() / g.abs().max(1.0);
        worst = worst.max(err);
        assert!(
            err < tol,
            "component {i}: F·Δτ = {}, finite-difference gradient = {g}",
            f[i] * dtau
        );
    }
    eprintln!("worst relative gradient error: {worst:e}");
}

#[test]
fn lq_kkt_is_cost_gradient() {
    check_gradient::<_, 2, 1>(
        double_integrator(),
        12,
        1.2,
        0.0,
        [0.7, -0.3],
        |_, _, r| r.next_f64(),
        1e-7,
    );
}

#[test]
fn pendulum_kkt_is_cost_gradient() {
    check_gradient::<_, 2, 1>(
        Pendulum::default(),
        15,
        1.0,
        0.3,
        [1.0, 0.5],
        |_, _, r| 3.0 * r.next_f64(),
        1e-7,
    );
}

#[test]
fn steering_stand_in_kkt_is_augmented_cost_gradient() {
    // Multiplier rows of F are the constraints C_k = (1/Δτ) ∂J_aug/∂μ_k.
    let p = SteeringStandIn::default();
    let g = p.stage_guess();
    check_gradient::<_, 8, 6>(
        p,
        10,
        0.1,
        0.0,
        [0.1, 0.2, 0.05, -0.1, 0.5, 1.0, 0.3, 0.8],
        move |_, i, r| g[i] + 0.3 * r.next_f64(),
        1e-6,
    );
}
