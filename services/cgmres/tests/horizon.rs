//! Smoothly growing horizon T(t) = T_f (1 − e^{−α (t − t_0)}).

// Test helpers outside #[test] fns may unwrap: a failure is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::rk4;
use rig_cgmres::problems::Pendulum;
use rig_cgmres::{Cgmres, CgmresConfig, Horizon, OcpProblem};

#[test]
fn horizon_formula() {
    let h = Horizon::Growing {
        final_length: 2.0,
        rate: 3.0,
    };
    assert_eq!(h.length(0.0), 0.0);
    assert_eq!(h.length(-1.0), 0.0);
    for &t in &[0.01, 0.1, 0.5, 1.0, 3.0] {
        let expected = 2.0 * (1.0 - (-3.0f64 * t).exp());
        assert!((h.length(t) - expected).abs() < 1e-15);
    }
    assert!((h.length(20.0) - 2.0).abs() < 1e-12);
    assert_eq!(Horizon::Fixed { length: 0.7 }.length(5.0), 0.7);
}

#[test]
fn solver_grows_horizon_from_init_time() {
    let p = Pendulum::default();
    let dt = 0.01;
    let (t_f, alpha, t0) = (1.0, 2.0, 5.0);
    let cfg = CgmresConfig::new(
        10,
        Horizon::Growing {
            final_length: t_f,
            rate: alpha,
        },
        dt,
    );
    let mut solver: Cgmres<_, 2, 1> = Cgmres::new(p, cfg).unwrap();
    let mut x = [2.0, 0.0];
    // At zero horizon the KKT conditions decouple: Newton converges in a few steps.
    let init = solver.init(t0, &x).unwrap();
    assert!(init.newton_iterations <= 5, "{init:?}");
    assert_eq!(solver.horizon_length(t0), 0.0);
    let mut prev = -1.0;
    for step in 0..300 {
        let t = t0 + step as f64 * dt;
        let u = solver.control()[0];
        let st = solver.update(t, &x, dt).unwrap();
        let expected = t_f * (1.0 - (-alpha * (t - t0)).exp());
        assert!((st.horizon - expected).abs() < 1e-12);
        assert!(st.horizon > prev || step == 0);
        assert!(st.horizon <= t_f);
        prev = st.horizon;
        rk4(&mut x, dt, |x| {
            let mut dx = [0.0; 2];
            p.dynamics(t, x, &[u], &mut dx);
            dx
        });
    }
    assert!(prev > 0.99 * t_f);
}
