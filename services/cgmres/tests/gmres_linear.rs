//! The GMRES core (modified Gram-Schmidt Arnoldi + Givens rotations) on explicit matrices.

// Test helpers outside #[test] fns may unwrap: a failure is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::Rng;
use rig_cgmres::{GmresWorkspace, norm};

fn random_system(n: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    // A = 2 I + 0.5·G/√n (eigenvalues clustered around 2, well conditioned, non-symmetric).
    let mut rng = Rng(seed);
    let s = 0.5 / (n as f64).sqrt();
    let mut a = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            a[i * n + j] = s * rng.next_f64() + if i == j { 2.0 } else { 0.0 };
        }
    }
    let b = (0..n).map(|_| rng.next_f64()).collect();
    (a, b)
}

fn matvec(a: &[f64], n: usize) -> impl Fn(&[f64], &mut [f64]) + '_ {
    move |v, out| {
        for i in 0..n {
            out[i] = (0..n).map(|j| a[i * n + j] * v[j]).sum();
        }
    }
}

fn true_residual(a: &[f64], b: &[f64], x: &[f64]) -> f64 {
    let n = b.len();
    let mut ax = vec![0.0; n];
    matvec(a, n)(x, &mut ax);
    let r: Vec<f64> = b.iter().zip(&ax).map(|(b, a)| b - a).collect();
    norm(&r)
}

#[test]
fn solves_random_well_conditioned_system_to_tolerance() {
    let n = 40;
    let (a, b) = random_system(n, 42);
    let mut ws = GmresWorkspace::new(n, n);
    let mut x = vec![0.0; n];
    let rep = ws.solve(&mut x, &b, n, 1e-12, matvec(&a, n));
    assert!(rep.finite);
    let res = true_residual(&a, &b, &x);
    assert!(res <= 1e-10 * norm(&b), "residual {res:e}, report {rep:?}");
    assert!(rep.iterations <= n);
}

#[test]
fn residual_estimate_matches_true_residual_and_decreases() {
    let n = 30;
    let (a, b) = random_system(n, 7);
    let mut ws = GmresWorkspace::new(n, n);
    let mut last = f64::INFINITY;
    for k in 1..=12 {
        let mut x = vec![0.0; n];
        let rep = ws.solve(&mut x, &b, k, 0.0, matvec(&a, n));
        assert_eq!(rep.iterations, k);
        let res = true_residual(&a, &b, &x);
        assert!(
            (res - rep.residual).abs() <= 1e-9 * norm(&b),
            "k={k}: {res} vs {rep:?}"
        );
        assert!(res <= last * (1.0 + 1e-12), "GMRES residual must not grow");
        last = res;
    }
    // Eigenvalues near 2 with spread ~0.5: the residual falls roughly like (1/4)^k.
    assert!(last < 1e-5 * norm(&b), "12 iterations left {last:e}");
}

#[test]
fn warm_start_and_breakdown() {
    // Exact initial guess: zero residual, no iterations, x untouched.
    let n = 10;
    let (a, _) = random_system(n, 3);
    let x_true: Vec<f64> = (0..n).map(|i| i as f64 - 4.5).collect();
    let mut b = vec![0.0; n];
    matvec(&a, n)(&x_true, &mut b);
    let mut ws = GmresWorkspace::new(n, n);
    let mut x = x_true.clone();
    let rep = ws.solve(&mut x, &b, n, 0.0, matvec(&a, n));
    assert!(rep.iterations <= 1 && rep.finite);
    assert!(true_residual(&a, &b, &x) < 1e-12);

    // Identity: lucky breakdown after one iteration, exact solution.
    let id = |v: &[f64], o: &mut [f64]| o.copy_from_slice(v);
    let mut x = vec![0.0; n];
    let rep = ws.solve(&mut x, &b, n, 0.0, id);
    assert_eq!(rep.iterations, 1);
    for (xi, bi) in x.iter().zip(&b) {
        assert!((xi - bi).abs() < 1e-12);
    }
}

#[test]
fn non_finite_operator_is_reported() {
    let n = 8;
    let mut ws = GmresWorkspace::new(n, n);
    let mut x = vec![1.0; n];
    let b = vec![1.0; n];
    let rep = ws.solve(&mut x, &b, n, 0.0, |_v, o| o.fill(f64::NAN));
    assert!(!rep.finite);
    assert!(x.iter().all(|v| *v == 1.0), "x must be left unchanged");
    // Wrong lengths are reported, not a panic.
    let mut short = vec![0.0; n - 1];
    assert!(
        !ws.solve(&mut short, &b, n, 0.0, |v, o| o.copy_from_slice(v))
            .finite
    );
}
