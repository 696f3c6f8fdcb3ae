//! Non-finite and invalid inputs produce typed errors, never panics, and leave the solver state
//! unchanged.

// Test helpers outside #[test] fns may unwrap: a failure is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_cgmres::problems::Pendulum;
use rig_cgmres::{Cgmres, CgmresConfig, CgmresError, Horizon};

fn solver() -> Cgmres<Pendulum, 2, 1> {
    let cfg = CgmresConfig::new(10, Horizon::Fixed { length: 0.5 }, 0.01);
    Cgmres::new(Pendulum::default(), cfg).unwrap()
}

#[test]
fn nan_state_gives_non_finite_status() {
    let mut s = solver();
    let x = [2.0, 0.0];
    s.init(0.0, &x).unwrap();
    s.update(0.0, &x, 0.01).unwrap();
    let u_before = s.solution().to_vec();
    let du_before = s.solution_rate().to_vec();
    for bad in [[f64::NAN, 0.0], [0.0, f64::INFINITY]] {
        assert_eq!(
            s.update(0.01, &bad, 0.01),
            Err(CgmresError::NonFiniteInput("x0"))
        );
        assert_eq!(
            s.update_with_state_derivative(0.01, &bad, &[0.0, 0.0], 0.01),
            Err(CgmresError::NonFiniteInput("x0"))
        );
    }
    assert_eq!(
        s.update_with_state_derivative(0.01, &x, &[f64::NAN, 0.0], 0.01),
        Err(CgmresError::NonFiniteInput("xdot"))
    );
    assert_eq!(
        s.update(f64::NAN, &x, 0.01),
        Err(CgmresError::NonFiniteInput("t"))
    );
    for dt in [0.0, -0.01, f64::NAN] {
        assert_eq!(
            s.update(0.01, &x, dt),
            Err(CgmresError::NonFiniteInput("dt"))
        );
    }
    assert!(s.evaluate_kkt(0.0, &[f64::NAN, 0.0]).is_err());
    assert_eq!(s.solution(), &u_before[..]);
    assert_eq!(s.solution_rate(), &du_before[..]);
    // Still usable afterwards.
    assert!(s.update(0.01, &x, 0.01).is_ok());
}

#[test]
fn model_producing_nan_is_reported_and_state_kept() {
    let mut s = solver();
    let x = [2.0, 0.0];
    s.init(0.0, &x).unwrap();
    let u_before = s.solution().to_vec();
    s.problem_mut().g_over_l = f64::NAN;
    assert!(matches!(
        s.update(0.0, &x, 0.01),
        Err(CgmresError::NonFinite(_))
    ));
    assert_eq!(s.solution(), &u_before[..]);
    s.problem_mut().g_over_l = 9.81;
    assert!(s.update(0.0, &x, 0.01).is_ok());
}

#[test]
fn init_errors_and_divergence_flag() {
    let mut s = solver();
    assert_eq!(
        s.update(0.0, &[0.0, 0.0], 0.01),
        Err(CgmresError::NotInitialised)
    );
    assert_eq!(
        s.init(0.0, &[f64::NAN, 0.0]),
        Err(CgmresError::NonFiniteInput("x0"))
    );
    // No Newton steps allowed: the start cannot reach δ and says so.
    let mut cfg = *s.config();
    cfg.init_max_newton = 0;
    cfg.divergence_norm = 1e-12;
    let mut s = Cgmres::<_, 2, 1>::new(Pendulum::default(), cfg).unwrap();
    match s.init(0.0, &[2.0, 0.0]) {
        Err(CgmresError::InitNotConverged {
            kkt_norm,
            iterations: 0,
        }) => assert!(kkt_norm > 1e-6),
        other => panic!("unexpected {other:?}"),
    }
    // Usable at the caller's risk; a tiny divergence threshold raises the flag.
    let st = s.update(0.0, &[2.0, 0.0], 0.01).unwrap();
    assert!(st.diverging);
}

#[test]
fn invalid_configurations_are_rejected() {
    let base = CgmresConfig::new(10, Horizon::Fixed { length: 0.5 }, 0.01);
    let cases: [fn(&mut CgmresConfig); 7] = [
        |c| c.n_stages = 0,
        |c| c.k_max = 0,
        |c| c.horizon = Horizon::Fixed { length: 0.0 },
        |c| {
            c.horizon = Horizon::Growing {
                final_length: 1.0,
                rate: f64::NAN,
            }
        },
        |c| c.zeta = -1.0,
        |c| c.fd_step = 0.0,
        |c| c.init_tol = f64::INFINITY,
    ];
    for f in cases {
        let mut c = base;
        f(&mut c);
        assert!(matches!(
            Cgmres::<_, 2, 1>::new(Pendulum::default(), c),
            Err(CgmresError::InvalidConfig(_))
        ));
    }
    // A zero sampling period gives an infinite ζ: rejected, not a panic.
    let c = CgmresConfig::new(10, Horizon::Fixed { length: 0.5 }, 0.0);
    assert!(Cgmres::<_, 2, 1>::new(Pendulum::default(), c).is_err());
}
