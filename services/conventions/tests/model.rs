//! The coupled model (Eq. 4.7-4.8) and its zero-order hold: exact against a fine RK4, stable
//! at the seed's step where forward Euler is not, and the physics it must have.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::RigConfig;
use rig_conventions::model::{COLUMN, HUMAN_INTENT, LATERAL, NU, NX, WHEEL};
use rig_conventions::{CoupledModel, Impedance};

fn model(cfg: &RigConfig, ratio: f64) -> CoupledModel {
    let z = Impedance {
        damping_nms_per_rad: cfg.conventions.driver_damping_nms_per_rad,
        stiffness_nm_per_rad: cfg.conventions.driver_stiffness_nm_per_rad,
    };
    CoupledModel::new(
        &cfg.mechanics,
        cfg.driver.arm_inertia_kg_m2,
        &cfg.vehicle,
        z,
        z.scaled(ratio),
    )
    .unwrap()
}

fn rk4(m: &CoupledModel, x: &[f64; NX], u: &[f64; NU], h: f64, n: usize) -> [f64; NX] {
    let mut x = *x;
    let add = |a: &[f64; NX], b: &[f64; NX], s: f64| {
        let mut o = *a;
        for i in 0..NX {
            o[i] += s * b[i];
        }
        o
    };
    for _ in 0..n {
        let k1 = m.derivative(&x, u);
        let k2 = m.derivative(&add(&x, &k1, h / 2.0), u);
        let k3 = m.derivative(&add(&x, &k2, h / 2.0), u);
        let k4 = m.derivative(&add(&x, &k3, h), u);
        for i in 0..NX {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    x
}

#[test]
fn zero_order_hold_agrees_with_a_fine_rk4_on_every_mode() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    for ratio in [0.1, 1.0, 10.0] {
        let m = model(&cfg, ratio);
        let d = m.discretise(0.002).unwrap();
        let mut x = [0.0; NX];
        let mut xr = [0.0; NX];
        // 0.5 s of a rate pattern in both agents' inputs.
        for k in 0..250 {
            let u = [(k as f64 * 0.05).sin(), -0.3 * (k as f64 * 0.02).cos()];
            x = d.step(&x, &u);
            xr = rk4(&m, &xr, &u, 0.002 / 64.0, 64);
        }
        for i in 0..NX {
            let scale = xr[i].abs().max(1e-3);
            assert!(
                (x[i] - xr[i]).abs() <= 1e-8 * scale.max(1.0),
                "ratio {ratio} state {i}: zoh {} rk4 {}",
                x[i],
                xr[i]
            );
        }
    }
}

#[test]
fn zoh_is_stable_at_the_seeds_step_where_forward_euler_diverges() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    for ratio in [0.1, 1.0, 10.0] {
        let m = model(&cfg, ratio);
        for h in [0.002, 0.02, 0.1] {
            let rho = m.discretise(h).unwrap().spectral_radius();
            // The integrators (y_V, ψ, θ_H, θ_A) sit at 1, nothing above; y_V and ψ form a
            // Jordan block, whose computed eigenvalues are off by ~√ε.
            assert!(rho <= 1.0 + 1e-6, "ratio {ratio} h {h}: ρ(Φ) = {rho}");
        }
        // Forward Euler I + hA at 2 ms: the wheel-column mode (~426 rad/s) leaves the unit disc.
        let a = m.a();
        let euler = nalgebra::SMatrix::<f64, NX, NX>::identity() + a * 0.002;
        let rho = euler
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        assert!(rho > 1.05, "ratio {ratio}: forward Euler ρ = {rho}");
    }
}

#[test]
fn the_wheel_settles_at_the_stiffness_weighted_intent_and_the_car_turns_toward_it() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let m = model(&cfg, 10.0);
    let d = m.discretise(0.002).unwrap();
    let mut x = [0.0; NX];
    // The driver's intent to +0.5 rad at 5 rad/s for 0.1 s; the automation holds 0.
    for k in 0..400 {
        let u = if k < 50 { [5.0 * 0.2, 0.0] } else { [0.0, 0.0] };
        x = d.step(&x, &u);
    }
    assert!((x[HUMAN_INTENT] - 0.1).abs() < 1e-12, "{}", x[HUMAN_INTENT]);
    // Static split: θ_S = k_H θ_H / (k_H + k_A) with k_A = 10 k_H (K_T is stiff).
    let want = 0.1 / 11.0;
    assert!(
        (x[COLUMN] - want).abs() < 2e-4,
        "θ_S {} want {want}",
        x[COLUMN]
    );
    // τ_T = k_H (θ_H − θ_SW) at rest.
    let tau = m.sensor_torque_nm(&x);
    let kh = cfg.conventions.driver_stiffness_nm_per_rad;
    assert!(
        (tau - kh * (x[HUMAN_INTENT] - x[WHEEL])).abs() < 1e-3,
        "τ_T {tau}"
    );
    // Left steering (positive) moves the car left (positive y).
    assert!(x[LATERAL] > 0.0);
}

#[test]
fn a_bad_parameter_is_named() {
    let mut cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    cfg.mechanics.wheel_inertia_kg_m2 = f64::NAN;
    let z = Impedance {
        damping_nms_per_rad: 0.5,
        stiffness_nm_per_rad: 3.0,
    };
    let e = CoupledModel::new(&cfg.mechanics, 0.001, &cfg.vehicle, z, z).unwrap_err();
    assert!(
        e.to_string().contains("mechanics.wheel_inertia_kg_m2"),
        "{e}"
    );
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let neg = Impedance {
        damping_nms_per_rad: -1.0,
        stiffness_nm_per_rad: 3.0,
    };
    let e = CoupledModel::new(&cfg.mechanics, 0.001, &cfg.vehicle, z, neg).unwrap_err();
    assert!(e.to_string().contains("automation damping"), "{e}");
}
