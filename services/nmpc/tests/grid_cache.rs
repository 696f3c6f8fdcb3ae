//! The stage-grid cache (`OcpProblem::prepare_grid` + `stage_*`) changes no bit: every
//! cached stage call equals the uncached method at the same time, for the nominal and both
//! PC problems; a time off the grid, a stage out of range and a parameter change after the
//! grid was prepared fall back to direct interpolation.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::{Rng, cfg};
use rig_cgmres::OcpProblem;
use rig_nmpc::{ImpedanceProblem, NU};

fn bits<const N: usize>(v: &[f64; N]) -> [u64; N] {
    v.map(f64::to_bits)
}

/// Cached and direct calls at `t` (stage `k`) agree bit for bit.
fn assert_same<const Q: usize, const NX: usize>(
    p: &ImpedanceProblem<Q, NX>,
    k: usize,
    t: f64,
    rng: &mut Rng,
) {
    let mut x = [0.0; NX];
    let mut lambda = [0.0; NX];
    let mut u = [0.0; NU];
    for v in x.iter_mut().chain(lambda.iter_mut()).chain(u.iter_mut()) {
        *v = rng.normal();
    }
    x[2 * Q] = 0.4 + 0.1 * rng.uniform();
    x[2 * Q + 1] = 0.9 + 0.1 * rng.uniform();
    let (mut a, mut b) = ([0.0; NX], [0.0; NX]);
    p.stage_dynamics(k, t, &x, &u, &mut a);
    p.dynamics(t, &x, &u, &mut b);
    assert_eq!(bits(&a), bits(&b), "dynamics, stage {k}");
    let (mut hu_a, mut hu_b) = ([0.0; NU], [0.0; NU]);
    p.stage_hx_hu(k, t, &x, &u, &lambda, &mut a, &mut hu_a);
    p.hx_hu(t, &x, &u, &lambda, &mut b, &mut hu_b);
    assert_eq!(bits(&a), bits(&b), "hx, stage {k}");
    assert_eq!(bits(&hu_a), bits(&hu_b), "hu, stage {k}");
    p.stage_hu(k, t, &x, &u, &lambda, &mut hu_a);
    p.hu(t, &x, &u, &lambda, &mut hu_b);
    assert_eq!(bits(&hu_a), bits(&hu_b), "hu alone, stage {k}");
    p.stage_terminal_gradient(k, t, &x, &mut a);
    p.terminal_gradient(t, &x, &mut b);
    assert_eq!(bits(&a), bits(&b), "terminal gradient, stage {k}");
}

fn check<const Q: usize, const NX: usize>(preset: &str, seed: u64) {
    let c = cfg(preset);
    let mut p = ImpedanceProblem::<Q, NX>::from_config(&c).unwrap();
    let n = c.nmpc.horizon_steps as usize;
    let ts = c.nmpc.sample_time_s;
    let mut rng = Rng::new(seed);
    let t0 = 0.37;
    p.set_intents_with(t0, |t| {
        [0.4 * (2.0 * t).sin(), -0.3 * (1.5 * t).cos(), 0.05 * t]
    })
    .unwrap();
    p.set_driver_impedance(t0, [0.5, 1.0], [0.1, 0.2], Some([0.3, 2.0]))
        .unwrap();
    // The grids an update uses: at t and at t + h (h = the solver's fd step).
    for t in [t0, t0 + c.nmpc.fd_step, t0 + 0.5 * ts] {
        p.prepare_grid(t, ts, n);
        for k in 0..=n {
            assert_same(&p, k, t + k as f64 * ts, &mut rng);
            // Off the grid by one ulp, and another stage's index: direct interpolation.
            let tk = t + k as f64 * ts;
            assert_same(&p, k, f64::from_bits(tk.to_bits() + 1), &mut rng);
            assert_same(&p, (k + 1) % (n + 1), tk, &mut rng);
        }
        assert_same(&p, n + 1, t + (n + 1) as f64 * ts, &mut rng);
    }
    // New parameters after the grid was prepared (without preparing again).
    p.prepare_grid(t0, ts, n);
    p.set_intents_with(t0, |t| [0.1 * t, 0.2, -0.05]).unwrap();
    assert_same(&p, 3, t0 + 3.0 * ts, &mut rng);
    p.prepare_grid(t0, ts, n);
    p.set_driver_impedance(t0, [0.7, 1.5], [0.2, 0.1], None)
        .unwrap();
    assert_same(&p, 3, t0 + 3.0 * ts, &mut rng);
    // A grid longer than the problem's horizon: the stages beyond it are computed directly.
    p.prepare_grid(t0, ts, n + 5);
    for k in 0..=n + 5 {
        assert_same(&p, k, t0 + k as f64 * ts, &mut rng);
    }
}

#[test]
fn cached_stage_calls_equal_direct_calls_bit_for_bit() {
    for (i, preset) in ["seed-ch2-assistive", "seed-ch2-active-safety"]
        .iter()
        .enumerate()
    {
        check::<1, 4>(preset, 11 + i as u64);
        check::<9, 20>(preset, 21 + i as u64);
        check::<16, 34>(preset, 31 + i as u64);
    }
}
