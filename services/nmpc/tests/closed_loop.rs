//! Closed-loop runs of the modulator against the seed's full model (Eq. 2.6a, RK4 at
//! 0.1 ms) in the §2.4 scenario (Eq. 2.24 intent, |θ_A| = 0.9 |θ_H|, τ_V = 0).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::{FullSeedModel, cfg, section_2_4_signals};
use rig_config::NmpcVariant;
use rig_nmpc::Modulator;

struct Run {
    t: Vec<f64>,
    z_a: Vec<[f64; 2]>,
    theta_s: Vec<f64>,
    tau_t: Vec<f64>,
    max_kkt: f64,
    fallbacks: usize,
    backoff: f64,
}

fn closed_loop(
    preset: &str,
    variant: NmpcVariant,
    order: u64,
    cooperative: bool,
    secs: f64,
) -> Run {
    let mut c = cfg(preset);
    c.nmpc.variant = variant;
    c.nmpc.pc_order = order;
    let ts = c.nmpc.sample_time_s;
    let (z_h, sigma) = common::driver_mean_sigma(&c);
    let sig = section_2_4_signals(&c, cooperative);
    let plant = FullSeedModel::from_config(&c);
    let mut m = Modulator::from_config(&c).unwrap();
    // Non-adaptive start: Z_A = Z̄_H (§2.4).
    let mut x = [
        0.0,
        0.0,
        0.0,
        0.0,
        c.automation.initial_damping_nms_per_rad,
        c.automation.initial_stiffness_nm_per_rad,
    ];
    let backoff = if variant == NmpcVariant::Pc {
        c.nmpc.cantelli_kappa() * c.nmpc.chance_epsilon
    } else {
        0.0
    };
    let mut run = Run {
        t: vec![],
        z_a: vec![],
        theta_s: vec![],
        tau_t: vec![],
        max_kkt: 0.0,
        fallbacks: 0,
        backoff,
    };
    let steps = (secs / ts).round() as usize;
    for k in 0..steps {
        let t = k as f64 * ts;
        m.set_intents_with(t, |tt| {
            let s = sig(tt);
            [s.theta_h, s.theta_a, 0.0]
        })
        .unwrap();
        m.set_driver_impedance(t, z_h, sigma, None).unwrap();
        let meas = common::measurement(&x);
        let out = m.update(t, &meas);
        if out.status.fallback.is_some() {
            run.fallbacks += 1;
        }
        if out.status.kkt_norm.is_finite() && k > 0 {
            run.max_kkt = run.max_kkt.max(out.status.kkt_norm);
        }
        plant.advance(&mut x, t, ts, 100, out.gamma_a, &sig);
        run.t.push(t + ts);
        run.z_a.push([x[4], x[5]]);
        run.theta_s.push(x[2]);
        run.tau_t.push(plant.sensor_torque(&x));
    }
    run
}

fn at(run: &Run, t: f64) -> usize {
    run.t
        .iter()
        .position(|&v| v >= t - 1e-9)
        .unwrap_or(run.t.len() - 1)
}

fn report(name: &str, r: &Run) {
    let mut line = format!(
        "{name}: max ‖F‖ = {:.2e}, fallbacks {}",
        r.max_kkt, r.fallbacks
    );
    for t in [0.5, 1.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0] {
        let i = at(r, t);
        line += &format!(
            "\n  t={:>4.1}: Z_A=[{:.4}, {:.4}] θ_S={:+.3} τ_T={:+.3}",
            r.t[i], r.z_a[i][0], r.z_a[i][1], r.theta_s[i], r.tau_t[i]
        );
    }
    eprintln!("{line}");
}

#[test]
fn closed_loop_keeps_kkt_bounded_and_gains_non_negative() {
    for (preset, coop) in [
        ("seed-ch2-assistive", false),
        ("seed-ch2-assistive", true),
        ("seed-ch2-active-safety", false),
        ("seed-ch2-active-safety", true),
    ] {
        let r = closed_loop(preset, NmpcVariant::Nominal, 2, coop, 12.0);
        report(&format!("{preset} cooperative={coop} nominal"), &r);
        assert_eq!(r.fallbacks, 0, "{preset}: fallback used");
        assert!(r.max_kkt < 0.05, "{preset}: ‖F‖ reached {}", r.max_kkt);
        let min = r
            .z_a
            .iter()
            .fold(f64::INFINITY, |a, z| a.min(z[0]).min(z[1]));
        assert!(min >= 0.0, "{preset}: min(B_A, K_A) = {min}");
    }
}

#[test]
fn cantelli_tightened_gains_stay_non_negative_in_closed_loop_pc() {
    for order in [2, 3] {
        let r = closed_loop("seed-ch2-assistive", NmpcVariant::Pc, order, false, 12.0);
        report(&format!("assistive uncooperative PC order {order}"), &r);
        assert_eq!(r.fallbacks, 0);
        assert!(r.max_kkt < 0.05, "‖F‖ reached {}", r.max_kkt);
        // E[Z_A] − κ √(Var[Z_A] + ε²) ≥ 0 with Var[Z_A] = 0 (Z_A is deterministic).
        let min = r
            .z_a
            .iter()
            .fold(f64::INFINITY, |a, z| a.min(z[0]).min(z[1]));
        eprintln!("  min(B_A, K_A) = {min:.5}, κ√(0+ε²) = {:.5}", r.backoff);
        assert!(
            min - r.backoff >= -1e-6,
            "min {min} below back-off {}",
            r.backoff
        );
        // Note: the slack reward r_s keeps a floor above the back-off (the dummy-input
        // barrier, docs/nmpc.md §4); the gains approach it, they do not touch κε.
    }
}

#[test]
fn smoke_uncooperative_assistive_z_a_decreases() {
    let r = closed_loop("seed-ch2-assistive", NmpcVariant::Nominal, 2, false, 12.0);
    report(
        "§2.4 uncooperative assistive (Z̄_H = [0.5, 1], w = (0.2, 0, 0.8))",
        &r,
    );
    let (i2, i6) = (at(&r, 2.0), at(&r, 6.0));
    // Free decay of Eq. 2.3b with Γ_A = 0 would give Z_A(t) = Z_A(0) e^{−t}.
    eprintln!(
        "  free decay (Γ_A = 0) at t=2: [{:.4}, {:.4}], at t=6: [{:.4}, {:.4}]",
        0.5 * (-2.0f64).exp(),
        (-2.0f64).exp(),
        0.5 * (-6.0f64).exp(),
        (-6.0f64).exp()
    );
    assert!(
        r.z_a[i2][0] < 0.5 && r.z_a[i2][1] < 1.0,
        "Z_A did not decrease by t = 2"
    );
    assert!(
        r.z_a[i6][0] < r.z_a[i2][0] && r.z_a[i6][1] < r.z_a[i2][1],
        "Z_A not decreasing"
    );
}
