//! The solver's stage kernels (`OcpProblem::prepare_grid` + `stage_forward`,
//! `stage_backward`, `stage_first_hu`, `stage_terminal_gradient`, docs/nmpc.md §7):
//!
//! * the grid cache changes no bit: every cached stage call equals the same call computed
//!   directly (a stage index out of range), for the nominal and both PC problems; a time off the
//!   grid, another stage's index and a parameter change after the grid was prepared fall back
//!   to direct computation;
//! * the kernels agree with the reference methods (`dynamics`, `hx_hu`, `hu`,
//!   `terminal_gradient`: the trait's Euler step and costate recursion on them) to rounding,
//!   at the model's step and at a foreign one.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::{Rng, cfg};
use rig_cgmres::OcpProblem;
use rig_nmpc::{ImpedanceProblem, NU, StageMemo};

fn bits<const N: usize>(v: &[f64; N]) -> [u64; N] {
    v.map(f64::to_bits)
}

/// Rounding-level agreement: `|a − b| ≤ 1e-12 · max(1, ‖a‖_∞)` per entry.
fn assert_close<const N: usize>(a: &[f64; N], b: &[f64; N], what: &str) {
    let scale = a.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for i in 0..N {
        assert!(
            (a[i] - b[i]).abs() <= 1e-12 * scale,
            "{what}[{i}]: kernel {} vs reference {} (scale {scale})",
            a[i],
            b[i]
        );
    }
}

/// The four stage calls at stage `k`, time `t` and step `dtau`.
#[allow(clippy::type_complexity)]
fn stage_calls<const Q: usize, const NX: usize>(
    p: &ImpedanceProblem<Q, NX>,
    k: usize,
    t: f64,
    dtau: f64,
    x: &[f64; NX],
    u: &[f64; NU],
    lambda: &[f64; NX],
) -> ([f64; NX], [f64; NX], [f64; NU], [f64; NU], [f64; NX]) {
    let mut next = [0.0; NX];
    let mut memo = StageMemo::<Q>::default();
    p.stage_forward(k, t, dtau, x, u, &mut next, &mut memo);
    let (mut lam, mut hu, mut hu0) = ([0.0; NX], [0.0; NU], [0.0; NU]);
    p.stage_backward(k, t, dtau, x, &next, &memo, u, lambda, &mut lam, &mut hu);
    p.stage_first_hu(t, x, &next, &memo, u, lambda, &mut hu0);
    let mut phix = [0.0; NX];
    p.stage_terminal_gradient(k, t, x, &mut phix);
    (next, lam, hu, hu0, phix)
}

/// Cached and direct calls at `t` (stage `k`) agree bit for bit, and both agree with the
/// reference methods to rounding.
fn assert_same<const Q: usize, const NX: usize>(
    p: &ImpedanceProblem<Q, NX>,
    k: usize,
    t: f64,
    dtau: f64,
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
    let cached = stage_calls(p, k, t, dtau, &x, &u, &lambda);
    let direct = stage_calls(p, usize::MAX, t, dtau, &x, &u, &lambda);
    assert_eq!(bits(&cached.0), bits(&direct.0), "forward, stage {k}");
    assert_eq!(bits(&cached.1), bits(&direct.1), "costate, stage {k}");
    assert_eq!(bits(&cached.2), bits(&direct.2), "hu, stage {k}");
    assert_eq!(bits(&cached.3), bits(&direct.3), "first hu, stage {k}");
    assert_eq!(
        bits(&cached.4),
        bits(&direct.4),
        "terminal gradient, stage {k}"
    );

    // The reference: Euler on f, λ + Δτ ∂H/∂x, ∂H/∂u, ∂φ/∂x from the plain methods.
    let mut dx = [0.0; NX];
    p.dynamics(t, &x, &u, &mut dx);
    let euler: [f64; NX] = std::array::from_fn(|i| x[i] + dtau * dx[i]);
    assert_close(&cached.0, &euler, &format!("forward, stage {k}"));
    let (mut hx, mut hu) = ([0.0; NX], [0.0; NU]);
    p.hx_hu(t, &x, &u, &lambda, &mut hx, &mut hu);
    let lam: [f64; NX] = std::array::from_fn(|i| lambda[i] + dtau * hx[i]);
    assert_close(&cached.1, &lam, &format!("costate, stage {k}"));
    assert_close(&cached.2, &hu, &format!("hu, stage {k}"));
    let mut hu0 = [0.0; NU];
    p.hu(t, &x, &u, &lambda, &mut hu0);
    assert_close(&cached.3, &hu0, &format!("first hu, stage {k}"));
    let mut phix = [0.0; NX];
    p.terminal_gradient(t, &x, &mut phix);
    assert_close(&cached.4, &phix, &format!("terminal gradient, stage {k}"));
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
            assert_same(&p, k, t + k as f64 * ts, ts, &mut rng);
            // Off the grid by one ulp, and another stage's index: direct interpolation.
            let tk = t + k as f64 * ts;
            assert_same(&p, k, f64::from_bits(tk.to_bits() + 1), ts, &mut rng);
            assert_same(&p, (k + 1) % (n + 1), tk, ts, &mut rng);
            // A solver step that is not the model's (a growing horizon): Euler on f.
            assert_same(&p, k, tk, 0.37 * ts, &mut rng);
        }
        assert_same(&p, n + 1, t + (n + 1) as f64 * ts, ts, &mut rng);
    }
    // New parameters after the grid was prepared (without preparing again).
    p.prepare_grid(t0, ts, n);
    p.set_intents_with(t0, |t| [0.1 * t, 0.2, -0.05]).unwrap();
    assert_same(&p, 3, t0 + 3.0 * ts, ts, &mut rng);
    p.prepare_grid(t0, ts, n);
    p.set_driver_impedance(t0, [0.7, 1.5], [0.2, 0.1], None)
        .unwrap();
    assert_same(&p, 3, t0 + 3.0 * ts, ts, &mut rng);
    // A grid longer than the problem's horizon: the stages beyond it are computed directly.
    p.prepare_grid(t0, ts, n + 5);
    for k in 0..=n + 5 {
        assert_same(&p, k, t0 + k as f64 * ts, ts, &mut rng);
    }
}

#[test]
fn stage_kernels_cached_equal_direct_and_agree_with_the_reference() {
    for (i, preset) in ["seed-ch2-assistive", "seed-ch2-active-safety"]
        .iter()
        .enumerate()
    {
        check::<1, 4>(preset, 11 + i as u64);
        check::<9, 20>(preset, 21 + i as u64);
        check::<16, 34>(preset, 31 + i as u64);
    }
}

/// The problem's three-sweep forward rollout equals the stage-by-stage one bit for bit (the
/// `forward_rollout` contract), on a prepared grid and off it.
fn check_rollout<const Q: usize, const NX: usize>(preset: &str, seed: u64) {
    let c = cfg(preset);
    let mut p = ImpedanceProblem::<Q, NX>::from_config(&c).unwrap();
    let n = c.nmpc.horizon_steps as usize;
    let ts = c.nmpc.sample_time_s;
    let mut rng = Rng::new(seed);
    let t0 = 0.61;
    p.set_intents_with(t0, |t| [0.3 * (3.0 * t).sin(), 0.2 * t, 0.01])
        .unwrap();
    p.set_driver_impedance(t0, [0.6, 1.2], [0.1, 0.3], Some([0.2, -1.0]))
        .unwrap();
    for (prepare, t) in [(true, t0), (false, t0 + 1e-3)] {
        if prepare {
            p.prepare_grid(t, ts, n);
        }
        let mut x0 = [0.0; NX];
        for v in x0.iter_mut() {
            *v = rng.normal();
        }
        x0[2 * Q] = 0.3;
        x0[2 * Q + 1] = 0.8;
        // Inputs that drive both gains through both saturation margins.
        let u: Vec<[f64; NU]> = (0..n)
            .map(|_| [5.0 * rng.normal(), 20.0 * rng.normal()])
            .collect();
        let mut xs = vec![[0.0; NX]; n + 1];
        let mut memo = vec![StageMemo::<Q>::default(); n];
        p.forward_rollout(t, ts, &x0, &u, &mut xs, &mut memo);
        let mut x = x0;
        for k in 0..n {
            assert_eq!(bits(&xs[k]), bits(&x), "stage {k}");
            let mut next = [0.0; NX];
            let mut m = StageMemo::<Q>::default();
            p.stage_forward(k, t + k as f64 * ts, ts, &x, &u[k], &mut next, &mut m);
            x = next;
        }
        assert_eq!(bits(&xs[n]), bits(&x), "stage {n}");
    }
}

#[test]
fn three_sweep_rollout_equals_the_stage_by_stage_one() {
    check_rollout::<1, 4>("seed-ch2-active-safety", 41);
    check_rollout::<9, 20>("seed-ch2-assistive", 42);
    check_rollout::<16, 34>("seed-ch2-active-safety", 43);
}
