//! Closed-loop runs of known problems: ‖F‖ stays small, and the linear-quadratic input equals
//! the finite-horizon discrete LQR (Riccati) input.

// Test helpers outside #[test] fns may unwrap: a failure is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{double_integrator, rk4};
use nalgebra::{Matrix2, SMatrix, Vector2};
use rig_cgmres::problems::{LinearQuadratic, Pendulum, SteeringStandIn};
use rig_cgmres::{Cgmres, CgmresConfig, Horizon, OcpProblem};

/// First-stage gain `K_0` of the finite-horizon Riccati recursion for the Euler-discretised LQ
/// problem `x⁺ = (I + Δτ A) x + Δτ B u`, stage cost `Δτ ½(xᵀQx + uᵀRu)`, terminal `½ xᵀP_f x`.
fn riccati_k0(p: &LinearQuadratic<2, 1>, n: usize, dtau: f64) -> SMatrix<f64, 1, 2> {
    let ad = Matrix2::identity() + p.a * dtau;
    let bd = p.b * dtau;
    let (qd, rd) = (p.q * dtau, p.r * dtau);
    let mut pk = p.p_f;
    let mut k = SMatrix::<f64, 1, 2>::zeros();
    for _ in 0..n {
        let s = rd + bd.transpose() * pk * bd;
        k = s.try_inverse().unwrap() * bd.transpose() * pk * ad;
        pk = qd + ad.transpose() * pk * (ad - bd * k);
    }
    k
}

fn run_lq(k_max: usize, tol: f64) {
    let p = double_integrator();
    let (n, horizon, dt) = (10, 1.0, 0.01);
    let mut cfg = CgmresConfig::new(n, Horizon::Fixed { length: horizon }, dt);
    cfg.k_max = k_max;
    let k0 = riccati_k0(&p, n, horizon / n as f64);
    let mut solver: Cgmres<_, 2, 1> = Cgmres::new(p.clone(), cfg).unwrap();
    let mut x = [1.0, -0.5];
    let init = solver.init(0.0, &x).unwrap();
    assert!(init.kkt_norm <= 1e-6);
    // F is affine in U: the Newton-GMRES start must reproduce the Riccati input exactly.
    let u_init = solver.control()[0];
    let u_ric = -(k0 * Vector2::new(x[0], x[1]))[0];
    assert!(
        (u_init - u_ric).abs() < 1e-6,
        "init u = {u_init}, Riccati u = {u_ric}"
    );
    let mut worst = 0.0f64;
    for step in 0..400 {
        let t = step as f64 * dt;
        // The solution held now was continued to this time by the previous update.
        let u = solver.control()[0];
        let st = solver.update(t, &x, dt).unwrap();
        assert!(!st.diverging);
        assert!(st.kkt_norm < 1e-3, "step {step}: ‖F‖ = {:e}", st.kkt_norm);
        let u_lqr = -(k0 * Vector2::new(x[0], x[1]))[0];
        let err = (u - u_lqr).abs() / u_lqr.abs().max(0.1);
        worst = worst.max(err);
        assert!(err < tol, "step {step}: u = {u}, LQR u = {u_lqr}");
        rk4(&mut x, dt, |x| {
            let mut dx = [0.0; 2];
            p.dynamics(t, x, &[u], &mut dx);
            dx
        });
    }
    eprintln!("k_max {k_max}: worst relative deviation from LQR {worst:e}");
    assert!(
        x[0].abs() < 0.05 && x[1].abs() < 0.05,
        "not regulated: {x:?}"
    );
}

#[test]
fn double_integrator_matches_discrete_lqr_full_krylov() {
    run_lq(10, 1e-3);
}

#[test]
fn double_integrator_matches_discrete_lqr_truncated_krylov() {
    run_lq(4, 1e-3);
}

#[test]
fn pendulum_regulation_keeps_kkt_small() {
    let p = Pendulum::default();
    let dt = 0.005;
    let mut cfg = CgmresConfig::new(
        20,
        Horizon::Growing {
            final_length: 1.0,
            rate: 2.0,
        },
        dt,
    );
    cfg.k_max = 10;
    let mut solver: Cgmres<_, 2, 1> = Cgmres::new(p, cfg).unwrap();
    let mut x = [std::f64::consts::PI - 1.2, 0.0];
    solver.init(0.0, &x).unwrap();
    let (mut worst, mut late, mut last) = (0.0f64, 0.0f64, f64::NAN);
    for step in 0..1000 {
        let t = step as f64 * dt;
        let u = solver.control()[0];
        let st = solver.update(t, &x, dt).unwrap();
        assert!(!st.diverging);
        worst = worst.max(st.kkt_norm);
        if t >= 0.25 {
            late = late.max(st.kkt_norm);
        }
        last = st.kkt_norm;
        for _ in 0..5 {
            rk4(&mut x, dt / 5.0, |x| {
                let mut dx = [0.0; 2];
                p.dynamics(t, x, &[u], &mut dx);
                dx
            });
        }
    }
    eprintln!("pendulum: max ‖F‖ {worst:e}, after 0.25 s {late:e}, last {last:e}, final {x:?}");
    // The transient right after the zero-horizon start is the continuation's first-order lag
    // while T(t) grows fastest; it must decay and then stay small.
    assert!(worst < 0.15, "max ‖F‖ = {worst:e}");
    assert!(late < 5e-3, "max ‖F‖ after 0.25 s = {late:e}");
    assert!(last < 1e-5, "final ‖F‖ = {last:e}");
    assert!(
        (x[0] - std::f64::consts::PI).abs() < 0.02 && x[1].abs() < 0.05,
        "{x:?}"
    );
}

#[test]
fn steering_stand_in_closed_loop_respects_bounds() {
    let p = SteeringStandIn::default();
    let dt = 0.002;
    let mut cfg = CgmresConfig::new(
        10,
        Horizon::Growing {
            final_length: 0.1,
            rate: 10.0,
        },
        dt,
    );
    cfg.k_max = 15;
    let mut solver: Cgmres<_, 8, 6> = Cgmres::new(p, cfg).unwrap();
    solver.set_stage_guess(&p.stage_guess());
    let mut x = [0.0, 0.0, 0.0, 0.0, 0.5, 1.0, 0.2, 0.2];
    solver.init(0.0, &x).unwrap();
    let (mut worst, mut last) = (0.0f64, f64::NAN);
    let mut worst_bound = 0.0f64;
    for step in 0..1000 {
        let t = step as f64 * dt;
        let u = *solver.control();
        let st = solver.update(t, &x, dt).unwrap();
        assert!(!st.diverging);
        worst = worst.max(st.kkt_norm);
        last = st.kkt_norm;
        worst_bound = worst_bound.max(u[0].abs()).max(u[1].abs());
        rk4(&mut x, dt, |x| {
            let mut dx = [0.0; 8];
            p.dynamics(t, x, &u, &mut dx);
            dx
        });
    }
    eprintln!("stand-in: max ‖F‖ {worst:e}, last {last:e}, max |Γ| {worst_bound}, final {x:?}");
    // ‖F‖ peaks (~3e-2) while Γ_bA swings against its bound; it must come back down.
    assert!(worst < 0.05, "max ‖F‖ = {worst:e}");
    assert!(last < 1e-4, "final ‖F‖ = {last:e}");
    assert!(worst_bound <= p.gamma_max * 1.001);
    // Assistive weights (w1 = 0.2, w3 = 0.8): θ_S moves towards θ_H.
    assert!((x[2] - p.theta_h).abs() < p.theta_h.abs() * 0.2);
}
