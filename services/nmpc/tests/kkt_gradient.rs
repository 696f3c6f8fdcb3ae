//! `F` (the KKT vector the solver builds) equals `(1/Δτ) ∇_U J` of the discretised cost
//! (central finite differences), for the nominal and both PC problems: the saturation that
//! bounds Z_A leaves no constraint, so `F` is the plain gradient, with Z_A inside and within
//! the saturation's margins.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::{Rng, cfg, solver};
use rig_cgmres::discretised_cost;
use rig_nmpc::{ImpedanceProblem, NU};

fn check<const Q: usize, const NX: usize>(preset: &str, seed: u64) -> f64 {
    // Z_A inside, and Z_A within the saturation's margins of both bounds.
    check_at::<Q, NX>(preset, seed, [0.7, 1.3]).max(check_at::<Q, NX>(preset, seed, [0.005, 4.98]))
}

fn check_at<const Q: usize, const NX: usize>(preset: &str, seed: u64, z_a: [f64; 2]) -> f64 {
    let c = cfg(preset);
    let mut p = ImpedanceProblem::<Q, NX>::from_config(&c).unwrap();
    // Moving intents, a road torque, a driver whose impedance drifts (Γ_H given).
    p.set_intents_with(0.3, |t| {
        [0.4 * (2.0 * t).sin(), -0.3 * (1.5 * t).cos(), 0.05]
    })
    .unwrap();
    p.set_driver_impedance(0.3, [0.5, 1.0], [0.1, 0.2], Some([0.3, 2.0]))
        .unwrap();
    // Weights all non-zero so every cost term is exercised.
    let w = rig_config::SchemeWeights {
        track_driver: 0.3,
        track_automation: 0.5,
        differential_torque: 0.7,
    };
    p.set_weights(&w).unwrap();
    let mut rng = Rng::new(seed);
    let mut x0 = [0.0; NX];
    for v in x0.iter_mut() {
        *v = 0.5 * rng.normal();
    }
    x0[2 * Q] = z_a[0];
    x0[2 * Q + 1] = z_a[1];
    let mut s = solver(&c, p.clone());
    let n = c.nmpc.horizon_steps as usize;
    for stage in s.solution_mut().iter_mut() {
        *stage = [1.5 * rng.normal(), 1.5 * rng.normal()];
    }
    let t = 0.3;
    let dtau = c.nmpc.sample_time_s;
    let u: Vec<f64> = s.solution().as_flattened().to_vec();
    let f = s.evaluate_kkt(t, &x0).unwrap().to_vec();
    assert_eq!(f.len(), n * NU);
    let mut worst = 0.0f64;
    let scale = f.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-3);
    for i in 0..u.len() {
        let h = 1e-6 * (1.0 + u[i].abs());
        let mut up = u.clone();
        let mut um = u.clone();
        up[i] += h;
        um[i] -= h;
        let jp = discretised_cost::<_, NX, NU>(&p, t, dtau, &x0, &up);
        let jm = discretised_cost::<_, NX, NU>(&p, t, dtau, &x0, &um);
        let g = (jp - jm) / (2.0 * h) / dtau;
        let err = (g - f[i]).abs() / scale;
        worst = worst.max(err);
        assert!(
            err < 1e-6,
            "{preset} Q={Q}: entry {i} (stage {}, row {}): F = {}, FD gradient/Δτ = {g}",
            i / NU,
            i % NU,
            f[i]
        );
    }
    eprintln!("{preset} Q={Q}: worst |F − ∇J/Δτ| / max|F| = {worst:e} (max|F| = {scale:e})");
    worst
}

#[test]
fn kkt_vector_equals_gradient_of_discretised_cost_nominal() {
    check::<1, 4>("seed-ch2-assistive", 1);
    check::<1, 4>("seed-ch2-active-safety", 2);
    check::<1, 4>("seed-ch4-assistive", 3);
}

#[test]
fn kkt_vector_equals_gradient_of_discretised_cost_pc_order_2() {
    check::<9, 20>("seed-ch2-assistive", 4);
    check::<9, 20>("seed-ch2-active-safety", 5);
}

#[test]
fn kkt_vector_equals_gradient_of_discretised_cost_pc_order_3() {
    check::<16, 34>("seed-ch2-assistive", 6);
    check::<16, 34>("seed-ch4-active-safety", 7);
}
