//! The modulator outside the nominal cases (docs/nmpc.md §4, §8): Z_A bounded by
//! construction for any iterate, the divergence monitor, the smooth fallback, and the
//! knife-edge case of Table 2.2's N = 30, k_max = 20 with a start angle of 1e-10 rad.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::rigid::rigid_step;
use common::{Rng, cfg};
use rig_config::{NmpcVariant, RigConfig};
use rig_nmpc::{FallbackReason, Measurement, Modulator, NominalProblem, PcProblem2};

#[test]
fn every_commanded_input_gives_an_impedance_within_the_bounds() {
    let mut rng = Rng::new(11);
    for preset in ["seed-ch2-assistive", "rig-hardware"] {
        let mut c = cfg(preset);
        // A non-default floor, as a config may set it.
        c.automation.min_damping_nms_per_rad = 0.05;
        c.automation.min_stiffness_nm_per_rad = 0.2;
        let nominal = NominalProblem::from_config(&c).unwrap();
        c.nmpc.variant = NmpcVariant::Pc;
        let pc = PcProblem2::from_config(&c).unwrap();
        let backoff = c.nmpc.cantelli_kappa() * c.nmpc.chance_epsilon;
        let (lo, hi) = (c.automation.impedance_min(), c.automation.impedance_max());
        for k in 0..20_000 {
            let scale = [1e-3, 1.0, 1e3, 1e12, 1e300][k % 5];
            let u = [scale * rng.normal(), scale * rng.normal()];
            // Z_A in force anywhere, inside or outside the bounds.
            let z_a = [3.0 * rng.uniform(), 10.0 * rng.uniform()];
            let z = nominal.impedance_after(z_a, &u);
            let zp = pc.impedance_after(z_a, &u);
            for i in 0..2 {
                assert!(z[i] >= lo[i] && z[i] <= hi[i], "{preset}: u {u:?} → {z:?}");
                assert!(
                    zp[i] >= lo[i] + backoff && zp[i] <= hi[i],
                    "{preset} PC: u {u:?} → {zp:?}"
                );
            }
            // The applied Γ_A is Eq. 2.3b's input from Z_A to that Z_A⁺.
            let g = nominal.input_of(z_a, &u);
            let back = nominal.model().step_impedance(z_a, g);
            for i in 0..2 {
                assert!((back[i] - z[i]).abs() <= 1e-9 * (1.0 + z[i].abs() + z_a[i].abs()));
            }
        }
        // Inside the margins the commanded input is the applied one (Eq. 2.3b unchanged).
        let z_a = [0.5, 1.0];
        let u = [3.0, -20.0];
        let g = nominal.input_of(z_a, &u);
        assert!(
            (g[0] - u[0]).abs() < 1e-9 && (g[1] - u[1]).abs() < 1e-9,
            "{g:?}"
        );
        // ±∞ and NaN: the bounds, and NaN passed on (the solver rejects non-finite values).
        let z = nominal.impedance_after(z_a, &[f64::NEG_INFINITY, f64::INFINITY]);
        assert!(z[0] >= lo[0] && z[1] <= hi[1], "{z:?}");
        assert!(nominal.impedance_after(z_a, &[f64::NAN, 0.0])[0].is_nan());
    }
}

/// The closed loop of `benches/table_2_2.rs`: a crude rigid plant, intent `0.5 − 0.5 cos(2πt/10)`,
/// θ_A = −0.9 θ_H, 200 warm-up and 1000 counted updates. Returns per counted update
/// (published Z_A, ‖F‖, fallback).
fn bench_loop(c: &RigConfig, start_rad: f64) -> Vec<([f64; 2], f64, Option<FallbackReason>)> {
    let intent = |t: f64| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * t / 10.0).cos();
    let mut m = Modulator::from_config(c).unwrap();
    let ts = c.nmpc.sample_time_s;
    let (z_h, sigma) = common::driver_mean_sigma(c);
    let (mut theta, mut omega) = (start_rad, 0.0);
    let mut z_a = [
        c.automation.initial_damping_nms_per_rad,
        c.automation.initial_stiffness_nm_per_rad,
    ];
    let mut out = Vec::new();
    for step in 0..1200 {
        let t = 1.0 + step as f64 * ts;
        m.set_intents_with(t, |tt| [intent(tt), -0.9 * intent(tt), 0.0])
            .unwrap();
        m.set_driver_impedance(t, z_h, sigma, None).unwrap();
        let o = m.update(t, &Measurement::rigid(theta, omega, z_a));
        if step >= 200 {
            out.push((o.z_a_next, o.status.kkt_norm, o.status.fallback));
        }
        let (th_h, th_a) = (intent(t), -0.9 * intent(t));
        rigid_step(c, z_h, z_a, th_h, th_a, ts, &mut theta, &mut omega);
        z_a = o.z_a_next;
    }
    out
}

#[test]
fn table_2_2s_longest_cell_stays_bounded_and_converged_with_a_perturbed_start() {
    // Was: at N = 30, k_max = 20 a start angle of 1e-10 rad gave 572 fallbacks in 1000
    // updates and an applied damping of −32 N·m·s/rad; unperturbed, B_A dipped to −5e-3.
    for preset in ["seed-ch2-active-safety", "seed-ch2-assistive"] {
        for start in [0.0, 1e-10, -1e-10] {
            let mut c = cfg(preset);
            c.nmpc.horizon_steps = 30;
            c.nmpc.control_horizon_steps = 30;
            c.nmpc.max_iterations = 20;
            let (lo, hi) = (c.automation.impedance_min(), c.automation.impedance_max());
            let run = bench_loop(&c, start);
            let fallbacks = run.iter().filter(|r| r.2.is_some()).count();
            let within = run.iter().filter(|r| r.1 <= c.nmpc.kkt_tolerance).count();
            let min = run.iter().fold([f64::INFINITY; 2], |m, r| {
                [m[0].min(r.0[0]), m[1].min(r.0[1])]
            });
            eprintln!(
                "{preset} N=30 k=20 start {start:e}: fallbacks {fallbacks}/1000, ‖F‖ ≤ tol {within}/1000, min Z_A {min:?}"
            );
            for (z, _, _) in &run {
                assert!(
                    (0..2).all(|i| z[i] >= lo[i] && z[i] <= hi[i]),
                    "{preset} {start:e}: Z_A {z:?} outside its bounds"
                );
            }
            assert!(
                fallbacks <= 10,
                "{preset} start {start:e}: {fallbacks} fallbacks in 1000 updates"
            );
            assert!(
                within >= 990,
                "{preset} start {start:e}: ‖F‖ ≤ tolerance in only {within} of 1000 updates"
            );
        }
    }
}

#[test]
fn the_monitor_falls_back_before_many_unconverged_updates_are_applied() {
    // Was: with divergence_kkt_norm = 1e3 against a normal ‖F‖ of 1e-5..1e-2, 363 updates
    // with ‖F‖ > 0.1 were applied before any fallback. Now the window decides: however
    // high the hard bound, no window of `monitor_window_updates` updates applies more than
    // `monitor_max_troubled` outputs with ‖F‖ above the tolerance.
    let mut c = cfg("seed-ch2-active-safety");
    c.nmpc.divergence_kkt_norm = 1e3;
    // A tolerance many updates miss, so the monitor has work (a non-default setting).
    c.nmpc.kkt_tolerance = 1e-7;
    c.nmpc.monitor_window_updates = 10;
    c.nmpc.monitor_max_troubled = 2;
    let run = bench_loop(&c, 0.0);
    let w = c.nmpc.monitor_window_updates as usize;
    let applied_troubled: Vec<bool> = run
        .iter()
        .map(|r| r.2.is_none() && (r.1.is_nan() || r.1 > c.nmpc.kkt_tolerance))
        .collect();
    let struggling = run
        .iter()
        .filter(|r| r.2 == Some(FallbackReason::Struggling))
        .count();
    eprintln!("struggling fallbacks: {struggling} of {}", run.len());
    assert!(
        struggling > 0,
        "the monitor never acted at a tolerance of 1e-4"
    );
    for (k, win) in applied_troubled.windows(w).enumerate() {
        let n = win.iter().filter(|b| **b).count();
        assert!(
            n <= c.nmpc.monitor_max_troubled as usize,
            "updates {k}..{}: {n} unconverged outputs applied",
            k + w
        );
    }
}

#[test]
fn a_fallback_moves_z_a_smoothly_to_the_fallback_impedance() {
    let mut c = cfg("seed-ch2-assistive");
    // Every update is troubled: the monitor falls back on the first (max_troubled = 0).
    c.nmpc.kkt_tolerance = 1e-12;
    c.nmpc.monitor_max_troubled = 0;
    c.nmpc.fallback_damping_nms_per_rad = 0.2;
    c.nmpc.fallback_stiffness_nm_per_rad = 3.0;
    c.nmpc.fallback_time_constant_s = 0.05;
    let ts = c.nmpc.sample_time_s;
    let share = 1.0 - (-ts / c.nmpc.fallback_time_constant_s).exp();
    let mut m = Modulator::from_config(&c).unwrap();
    m.set_intents_with(0.0, |t| [0.3 * t, -0.3 * t, 0.0])
        .unwrap();
    m.set_driver_impedance(0.0, [0.5, 1.0], [0.05, 0.1], None)
        .unwrap();
    let mut z = [0.5, 1.0];
    let mut saw = 0;
    for k in 0..40 {
        let t = k as f64 * ts;
        m.set_intents_with(t, |t| [0.3 * t, -0.3 * t, 0.0]).unwrap();
        let o = m.update(t, &Measurement::rigid(0.0, 0.0, z));
        if o.status.fallback.is_some() {
            saw += 1;
            for i in 0..2 {
                let fb = [0.2, 3.0][i];
                let want = z[i] + (fb - z[i]) * share;
                assert!(
                    (o.z_a_next[i] - want).abs() < 1e-12,
                    "update {k}: {:?} vs {want}",
                    o.z_a_next
                );
            }
            // Γ_A is the input of that move under Eq. 2.3b.
            let (decay, gain) = match m.engine() {
                rig_nmpc::Engine::Nominal(s) => s.problem().model().impedance_map(),
                _ => unreachable!(),
            };
            for i in 0..2 {
                assert!((decay[i] * z[i] + gain[i] * o.gamma_a[i] - o.z_a_next[i]).abs() < 1e-12);
            }
        }
        z = o.z_a_next;
    }
    // Every update but one whose ‖F‖ may be exactly 0 (the rig at rest at t = 0).
    assert!(saw >= 39, "fallback in only {saw} of 40 updates");
    assert!(
        (z[0] - 0.2).abs() < 0.01 && (z[1] - 3.0).abs() < 0.05,
        "ended at {z:?}"
    );
    let n = m.counters();
    assert_eq!(n.updates, 40);
    // A restart at the episode's start and one a window (20 updates) later; in between the
    // solver runs on through the episode.
    assert_eq!(n.fallback_updates, saw as u64, "{n:?}");
    assert!((1..=2).contains(&n.restarts), "{n:?}");
}
