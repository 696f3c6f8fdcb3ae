//! The reduced prediction model against a high-fidelity integration of the seed's full
//! model (Eq. 2.6a, K_T = 1000 N·m/rad, RK4 at 10 µs) on the same inputs, and the stability
//! of its discrete map at T_s = 10 ms and 2 ms with Table 2.1's numbers.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::{FullSeedModel, Signals, cfg};
use nalgebra::{DMatrix, SMatrix};
use rig_nmpc::{Measurement, NU, NominalProblem};

/// Exogenous inputs of the comparison: a fast uncooperative manoeuvre (0.7 Hz, faster than
/// Eq. 2.24's 0.1 Hz), a road-torque pulse, and Γ_A that varies within each horizon.
fn th_h(t: f64) -> (f64, f64) {
    let w = 2.0 * std::f64::consts::PI * 0.7;
    (0.6 * (w * t).sin(), 0.6 * w * (w * t).cos())
}
fn tau_v(t: f64) -> f64 {
    if (0.5..0.8).contains(&t) { 0.05 } else { 0.0 }
}
fn gamma(t: f64, beta: f64) -> [f64; 2] {
    [
        (0.5 + 0.4 * (3.0 * t).sin()) / beta,
        (1.0 + 0.8 * (2.0 * t).cos()) / beta,
    ]
}

struct Errors {
    angle: f64,
    angle_scale: f64,
    rate: f64,
    rate_scale: f64,
    torque: f64,
    torque_scale: f64,
    za: f64,
}

/// Predicts N steps ahead from the full model's state at several `t0` and compares.
fn compare(preset: &str, ts: f64, z_h: [f64; 2]) -> Errors {
    let mut c = cfg(preset);
    c.nmpc.sample_time_s = ts;
    let full = FullSeedModel::from_config(&c);
    let beta = c.automation.beta_damping;
    let mut p = NominalProblem::from_config(&c).unwrap();
    p.set_driver_impedance(0.0, z_h, [0.0, 0.0], None).unwrap();
    let sig = |t: f64| {
        let (h, hr) = th_h(t);
        Signals {
            theta_h: h,
            theta_h_rate: hr,
            theta_a: -0.9 * h,
            theta_a_rate: -0.9 * hr,
            tau_v: tau_v(t),
            b_h: z_h[0],
            k_h: z_h[1],
        }
    };
    let n = 10usize;
    let sub = (ts / 1e-5).round() as usize;
    // The full model starts at rest under a moving intent: the step of B_H θ̇_H at t = 0
    // rings its torsion mode (≈ 0.6 N·m, decaying at ≈ 45 1/s). Predictions start at 0.3 s.
    let mut xf = [0.0, 0.0, 0.0, 0.0, 0.5, 1.0];
    let mut t = 0.0;
    let mut e = Errors {
        angle: 0.0,
        angle_scale: 0.0,
        rate: 0.0,
        rate_scale: 0.0,
        torque: 0.0,
        torque_scale: 0.0,
        za: 0.0,
    };
    let steps_total = (2.0 / ts).round() as usize;
    let every = (0.05 / ts).round().max(1.0) as usize;
    for k in 0..steps_total {
        if k % every == 0 && t >= 0.3 - 1e-12 {
            // Predict from here with the reduced model.
            p.set_intents_with(t, |tt| {
                let s = sig(tt);
                [s.theta_h, s.theta_a, s.tau_v]
            })
            .unwrap();
            let m = Measurement {
                wheel_angle_rad: xf[0],
                wheel_rate_rad_per_s: xf[1],
                column_angle_rad: xf[2],
                column_rate_rad_per_s: xf[3],
                z_a: [xf[4], xf[5]],
            };
            let mut xr = p.state_from(&m).unwrap();
            let mut xt = xf;
            let mut tt = t;
            for _ in 0..n {
                let g = gamma(tt, beta);
                // The commanded Γ_A is the applied one inside the bounds' margins.
                let u = g;
                xr = p.step(tt, &xr, &u);
                full.advance(&mut xt, tt, ts, sub, g, &sig);
                tt += ts;
                let (tau_r, _) = p.torque_moments(tt, &xr);
                e.angle = e.angle.max((xr[0] - xt[2]).abs());
                e.angle_scale = e.angle_scale.max(xt[2].abs());
                e.rate = e.rate.max((xr[1] - xt[3]).abs());
                e.rate_scale = e.rate_scale.max(xt[3].abs());
                e.torque = e.torque.max((tau_r - full.sensor_torque(&xt)).abs());
                e.torque_scale = e.torque_scale.max(full.sensor_torque(&xt).abs());
                e.za = e.za.max((xr[2] - xt[4]).abs().max((xr[3] - xt[5]).abs()));
            }
        }
        full.advance(&mut xf, t, ts, sub, gamma(t, beta), &sig);
        t += ts;
    }
    eprintln!(
        "{preset} T_s={ts}: max |θ_red − θ_S| = {:.2e} rad (max |θ_S| {:.2}), max |θ̇ err| = {:.2e} (max {:.2}), \
         max |τ_T err| = {:.2e} N·m (max |τ_T| {:.3}), max |Z_A err| = {:.1e}",
        e.angle, e.angle_scale, e.rate, e.rate_scale, e.torque, e.torque_scale, e.za
    );
    e
}

#[test]
fn reduced_prediction_matches_full_seed_model_over_the_horizon() {
    for (preset, z_h) in [
        ("seed-ch2-assistive", [0.5, 1.0]),
        ("seed-ch2-active-safety", [0.1, 0.1]),
    ] {
        for ts in [0.01, 0.002] {
            let e = compare(preset, ts, z_h);
            // Stated tolerances (docs/nmpc.md §2): angle within 2 % of the motion plus 2 mrad,
            // rate within 5 % + 0.02 rad/s, sensor torque within 10 % of its peak + 5 mN·m
            // (the full model's torsion mode rings around the quasi-static torque), Z_A exact
            // (same exact ZOH map as the RK4 of Eq. 2.3b up to RK4's error).
            assert!(
                e.angle < 0.02 * e.angle_scale + 2e-3,
                "{preset} {ts}: angle"
            );
            assert!(e.rate < 0.05 * e.rate_scale + 0.02, "{preset} {ts}: rate");
            assert!(
                e.torque < 0.10 * e.torque_scale + 5e-3,
                "{preset} {ts}: torque"
            );
            assert!(e.za < 1e-9, "{preset} {ts}: Z_A");
        }
    }
}

fn spectral_radius<const N: usize>(a: &SMatrix<f64, N, N>) -> f64 {
    let d = DMatrix::from_column_slice(N, N, a.as_slice());
    d.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// Jacobian of the discrete map x⁺ = Φ(x) by central differences.
fn jacobian(p: &NominalProblem, x: &[f64; 4], u: &[f64; NU]) -> SMatrix<f64, 4, 4> {
    let mut j = SMatrix::<f64, 4, 4>::zeros();
    for c in 0..4 {
        let h = 1e-6 * (1.0 + x[c].abs());
        let (mut xp, mut xm) = (*x, *x);
        xp[c] += h;
        xm[c] -= h;
        let (fp, fm) = (p.step(0.0, &xp, u), p.step(0.0, &xm, u));
        for r in 0..4 {
            j[(r, c)] = (fp[r] - fm[r]) / (2.0 * h);
        }
    }
    j
}

#[test]
fn discrete_prediction_model_is_stable_at_10ms_and_2ms_with_table_2_1() {
    for preset in ["seed-ch2-assistive", "seed-ch2-active-safety"] {
        for ts in [0.01, 0.002] {
            let mut c = cfg(preset);
            c.nmpc.sample_time_s = ts;
            let p = NominalProblem::from_config(&c).unwrap();
            let mut worst = 0.0f64;
            // Z_A over [0, 20] (the fallback, the non-adaptive baseline and far beyond).
            for ba in [0.0, 0.1, 0.5, 2.0, 20.0] {
                for ka in [0.0, 0.1, 1.0, 5.0, 20.0] {
                    let x = [0.3, -0.2, ba, ka];
                    let u = [0.0; NU];
                    let rho = spectral_radius(&jacobian(&p, &x, &u));
                    worst = worst.max(rho);
                    assert!(rho < 1.0, "{preset} T_s={ts} Z_A=[{ba},{ka}]: ρ = {rho}");
                }
            }
            // The seed's forward Euler on the full model at the same step, for contrast.
            let full = FullSeedModel::from_config(&c);
            let (bh, kh) = (
                c.driver.mean_damping_nms_per_rad,
                c.driver.mean_stiffness_nm_per_rad,
            );
            let (ba, ka) = (
                c.automation.initial_damping_nms_per_rad,
                c.automation.initial_stiffness_nm_per_rad,
            );
            let n = full.n;
            let a = SMatrix::<f64, 4, 4>::from_row_slice(&[
                0.0,
                1.0,
                0.0,
                0.0,
                -(kh + full.k_t) / full.j_w,
                -bh / full.j_w,
                full.k_t / full.j_w,
                0.0,
                0.0,
                0.0,
                0.0,
                1.0,
                full.k_t / full.j_c,
                0.0,
                -(n * n * ka + full.k_t) / full.j_c,
                -n * n * ba / full.j_c,
            ]);
            let euler = SMatrix::<f64, 4, 4>::identity() + a * ts;
            let rho_euler = spectral_radius(&euler);
            eprintln!(
                "{preset} T_s={ts}: reduced map ρ_max = {worst:.4}; forward Euler on the full model ρ = {rho_euler:.3}"
            );
            assert!(
                rho_euler > 1.0,
                "the seed's forward Euler should diverge here"
            );
        }
    }
}

#[test]
fn discrete_prediction_model_response_stays_bounded_over_ten_seconds() {
    let mut c = cfg("seed-ch2-active-safety");
    // Bounds wide enough to hold the stiffest case.
    c.automation.max_damping_nms_per_rad = 25.0;
    c.automation.max_stiffness_nm_per_rad = 60.0;
    let mut p = NominalProblem::from_config(&c).unwrap();
    p.set_intents(0.0, &[1.0], &[-0.9], 0.0).unwrap();
    // Large, held impedances (Z_A⁺ = Z_A = [20, 50]): the stiffest case.
    let z = [20.0, 50.0];
    let u = p.stage_guess(z);
    let held = p.impedance_after(z, &u);
    assert!((held[0] - z[0]).abs() < 1e-9 && (held[1] - z[1]).abs() < 1e-9);
    let mut x = [0.0, 0.0, z[0], z[1]];
    let mut peak = 0.0f64;
    for k in 0..1000 {
        x = p.step(k as f64 * 0.01, &x, &u);
        peak = peak.max(x[0].abs()).max(x[1].abs());
    }
    // Static equilibrium of the step input: (K_H θ_H + n K_A θ_A)/(K_H + n² K_A).
    let eq = (0.1 * 1.0 - 50.0 * 0.9) / (0.1 + 50.0);
    assert!(peak < 10.0, "peak {peak}");
    assert!((x[0] - eq).abs() < 1e-6, "θ = {} vs equilibrium {eq}", x[0]);
}
