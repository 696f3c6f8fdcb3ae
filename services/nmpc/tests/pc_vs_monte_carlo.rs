//! PC mean and variance (c_0, Σ c_k²) of the predicted angle and sensor torque equal
//! Monte-Carlo moments of the same reduced model over ξ ~ N(0, I), for order 2 and 3.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::{Rng, cfg};
use rig_nmpc::{ImpedanceProblem, NominalProblem};

const STEPS: usize = 30;

struct Stats {
    mean_err: f64,
    var_rel_err: f64,
}

fn run<const Q: usize, const NX: usize>(mean: [f64; 2], sigma: [f64; 2], samples: usize) -> Stats {
    let c = cfg("seed-ch2-assistive");
    let t0 = 1.0;
    let intents = |t: f64| [0.5 * (1.3 * t).sin(), -0.45 * (1.3 * t).sin(), 0.0];
    let mut pc = ImpedanceProblem::<Q, NX>::from_config(&c).unwrap();
    pc.set_intents_with(t0, intents).unwrap();
    pc.set_driver_impedance(t0, mean, sigma, None).unwrap();
    let mut nom = NominalProblem::from_config(&c).unwrap();
    nom.set_intents_with(t0, intents).unwrap();
    nom.set_driver_impedance(t0, mean, sigma, None).unwrap();
    let dt = c.nmpc.sample_time_s;
    let model = *nom.model();
    let u_at = |k: usize| {
        let t = k as f64;
        [5.0 + 3.0 * (0.3 * t).sin(), 10.0 - 4.0 * (0.2 * t).cos()]
    };
    // PC propagation.
    let mut x = [0.0; NX];
    x[2 * Q] = 0.5;
    x[2 * Q + 1] = 1.0;
    for q in 0..Q {
        x[Q + q] = 0.2;
    }
    let mut pc_moments = Vec::new();
    for k in 0..STEPS {
        let t = t0 + k as f64 * dt;
        // The commanded Γ_A is the applied one inside the bounds' margins.
        x = pc.step(t, &x, &u_at(k));
        let tn = t + dt;
        pc_moments.push((pc.angle_moments(&x), pc.torque_moments(tn, &x)));
    }
    // Monte Carlo with the same model: one trajectory per ξ.
    let mut rng = Rng::new(42);
    let mut acc = vec![[0.0f64; 4]; STEPS];
    for _ in 0..samples {
        let xi = [rng.normal(), rng.normal()];
        let (mut th, mut om, mut za) = (0.0, 0.2, [0.5, 1.0]);
        for k in 0..STEPS {
            let t = t0 + k as f64 * dt;
            let tm = t + 0.5 * dt;
            let mut e = nom.node_exo(tm, 0);
            let (mu, sd) = nom.driver_impedance_at(tm);
            e.b_h = mu[0] + sd[0] * xi[0];
            e.k_h = mu[1] + sd[1] * xi[1];
            let (a, b) = model.step_mech(th, om, za, &e);
            th = a;
            om = b;
            let u = u_at(k);
            za = model.step_impedance(za, [u[0], u[1]]);
            let tn = t + dt;
            let mut e2 = nom.node_exo(tn, 0);
            let (mu, sd) = nom.driver_impedance_at(tn);
            e2.b_h = mu[0] + sd[0] * xi[0];
            e2.k_h = mu[1] + sd[1] * xi[1];
            let tau = model.sensor_torque(th, om, za, &e2).0;
            acc[k][0] += th;
            acc[k][1] += th * th;
            acc[k][2] += tau;
            acc[k][3] += tau * tau;
        }
    }
    let m = samples as f64;
    let mut st = Stats {
        mean_err: 0.0,
        var_rel_err: 0.0,
    };
    for k in 0..STEPS {
        let (mth, vth) = (acc[k][0] / m, acc[k][1] / m - (acc[k][0] / m).powi(2));
        let (mta, vta) = (acc[k][2] / m, acc[k][3] / m - (acc[k][2] / m).powi(2));
        let ((pm, pv), (tm, tv)) = pc_moments[k];
        // Mean error in units of the MC standard error (σ/√M), variance relative.
        let e_mean = ((pm - mth).abs() / (vth / m).sqrt().max(1e-12))
            .max((tm - mta).abs() / (vta / m).sqrt().max(1e-12));
        let e_var = ((pv - vth).abs() / vth.max(1e-30)).max((tv - vta).abs() / vta.max(1e-30));
        st.mean_err = st.mean_err.max(e_mean);
        st.var_rel_err = st.var_rel_err.max(e_var);
        if k == STEPS - 1 {
            eprintln!(
                "Q={Q} σ={sigma:?}: step {STEPS}: θ mean PC {pm:.6} MC {mth:.6}, var PC {pv:.3e} MC {vth:.3e}; \
                 τ_T mean PC {tm:.5} MC {mta:.5}, var PC {tv:.3e} MC {vta:.3e}"
            );
        }
    }
    eprintln!(
        "Q={Q} σ={sigma:?}: worst mean error {:.2} MC standard errors, worst variance error {:.2} %",
        st.mean_err,
        100.0 * st.var_rel_err
    );
    st
}

#[test]
fn pc_order_2_moments_equal_monte_carlo() {
    for sigma in [[0.05, 0.1], [0.2, 0.4]] {
        let s = run::<9, 20>([0.5, 1.0], sigma, 40_000);
        assert!(
            s.mean_err < 4.0,
            "mean off by {} standard errors",
            s.mean_err
        );
        assert!(
            s.var_rel_err < 0.04,
            "variance off by {} %",
            100.0 * s.var_rel_err
        );
    }
}

#[test]
fn pc_order_3_moments_equal_monte_carlo() {
    for sigma in [[0.05, 0.1], [0.2, 0.4]] {
        let s = run::<16, 34>([0.5, 1.0], sigma, 40_000);
        assert!(
            s.mean_err < 4.0,
            "mean off by {} standard errors",
            s.mean_err
        );
        assert!(
            s.var_rel_err < 0.04,
            "variance off by {} %",
            100.0 * s.var_rel_err
        );
    }
}
