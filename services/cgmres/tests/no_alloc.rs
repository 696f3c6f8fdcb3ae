//! Proof that an update performs no heap allocation: a counting global allocator around the
//! update calls (per thread, so the test harness's own allocations do not interfere).

// Test helpers outside #[test] fns may unwrap: a failure is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_testkit::alloc::{Counting, allocations};

use rig_cgmres::problems::{Pendulum, SteeringStandIn};
use rig_cgmres::{Cgmres, CgmresConfig, Horizon};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn update_does_not_allocate() {
    // Sanity: the counter sees allocations at all.
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(allocations() > before);
    drop(v);

    let p = SteeringStandIn::default();
    let dt = 0.002;
    let mut cfg = CgmresConfig::new(
        20,
        Horizon::Growing {
            final_length: 0.1,
            rate: 10.0,
        },
        dt,
    );
    cfg.k_max = 15;
    let mut s: Cgmres<_, 8, 6> = Cgmres::new(p, cfg).unwrap();
    s.set_stage_guess(&p.stage_guess());
    let x = [0.0, 0.0, 0.0, 0.0, 0.5, 1.0, 0.2, 0.2];
    s.init(0.0, &x).unwrap();

    let mut pend: Cgmres<_, 2, 1> = Cgmres::new(
        Pendulum::default(),
        CgmresConfig::new(30, Horizon::Fixed { length: 1.0 }, 0.01),
    )
    .unwrap();
    let xp = [2.0, 0.0];
    pend.init(0.0, &xp).unwrap();

    let before = allocations();
    let mut acc = 0.0;
    for k in 0..200 {
        let t = k as f64 * dt;
        let st = s.update(t, &x, dt).unwrap();
        acc += st.kkt_norm + s.control()[0];
        let st = s
            .update_with_state_derivative(t, &x, &[0.0; 8], dt)
            .unwrap();
        acc += st.gmres_residual;
        acc += pend.update(t, &xp, 0.01).unwrap().kkt_norm;
        // Error paths must not allocate either.
        assert!(s.update(t, &[f64::NAN; 8], dt).is_err());
        acc += s.evaluate_kkt(t, &x).unwrap()[0];
    }
    let after = allocations();
    std::hint::black_box(acc);
    assert_eq!(
        after - before,
        0,
        "update allocated {} times",
        after - before
    );
}
