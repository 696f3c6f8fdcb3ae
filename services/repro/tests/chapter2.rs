//! Seed §2.4's claims (Fig. 2.5-2.9) against the rig: each case in-process, lock-step, the
//! adaptive NMPC against the non-adaptive baseline (Z_A = Z̄_H), with the seed's numbers.
//! Where the model does not produce a claim, the test pins what it does and names the
//! variant that gives the seed's picture (docs/reproduction.md).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_repro::{
    Case, CaseReport, Policy, RunStats, Trace, case_config, run_case_with, run_one_case, run_stats,
    segments,
};

/// Every adaptive run: gains never negative, ‖F‖ bounded, no fallback.
fn healthy(r: &CaseReport) {
    let s = &r.adaptive.stats;
    assert!(s.min_b_a >= 0.0 && s.min_k_a >= 0.0, "{s:?}");
    assert!(s.max_kkt_norm < 0.1, "‖F‖ = {}", s.max_kkt_norm);
    assert_eq!(s.fallbacks, 0);
    for smp in &r.adaptive.trace.samples {
        assert!(smp.b_a >= 0.0 && smp.k_a >= 0.0 && smp.kkt_norm >= 0.0);
    }
    let b = &r.baseline.stats;
    assert!(b.min_b_a >= 0.0 && b.min_k_a >= 0.0);
}

/// Z_A at time `t` of a run.
fn z_a_at(tr: &Trace, t: f64) -> [f64; 2] {
    let s = tr
        .samples
        .iter()
        .find(|s| s.t_s >= t - 1e-9)
        .expect("sample");
    [s.b_a, s.k_a]
}

#[test]
fn fig_2_5_uncooperative_assistive_yields_and_removes_the_fight() {
    // Three Monte-Carlo draws of Z̄_H ~ N([0.5, 1], (0.05, 0.1)) besides the scenario's own.
    let r = run_one_case(Case::UncooperativeAssistive, 3, None).unwrap();
    healthy(&r);
    let (a, b) = (&r.adaptive.stats.segments[0], &r.baseline.stats.segments[0]);
    // Baseline: τ_A ≈ −τ_H cancel, θ_S ≈ 0 although θ_H = 1.
    assert!(
        b.hold_theta_s.abs() < 0.1,
        "baseline θ_S = {}",
        b.hold_theta_s
    );
    // Adaptive: Z_A falls (to < 5 % of Z̄_H), θ_S follows θ_H.
    assert!(a.hold_b_a < 0.025 && a.hold_k_a < 0.05, "{a:?}");
    assert!((a.hold_theta_s - a.hold_theta_h).abs() < 0.05, "{a:?}");
    // Peak |τ_T| far below the baseline's, in every draw.
    assert!(a.peak_abs_tau_t < 0.1 * b.peak_abs_tau_t, "{a:?} vs {b:?}");
    let worst_adaptive = r.adaptive.mc_peak_abs_tau_t[0]
        .iter()
        .fold(0.0f64, |m, v| m.max(*v));
    let best_baseline = r.baseline.mc_peak_abs_tau_t[0]
        .iter()
        .fold(f64::INFINITY, |m, v| m.min(*v));
    assert_eq!(r.adaptive.mc_peak_abs_tau_t[0].len(), 4);
    assert!(
        worst_adaptive < 0.1 * best_baseline,
        "{worst_adaptive} vs {best_baseline}"
    );
    assert_eq!(r.adaptive.bands.draws, 4);
}

#[test]
fn fig_2_6_uncooperative_active_safety_raises_k_a_and_pulls_towards_theta_a() {
    let r = run_one_case(Case::UncooperativeActiveSafety, 0, None).unwrap();
    healthy(&r);
    let (a, b) = (&r.adaptive.stats.segments[0], &r.baseline.stats.segments[0]);
    let max_k = r
        .adaptive
        .trace
        .samples
        .iter()
        .map(|s| s.k_a)
        .fold(0.0f64, f64::max);
    // K_A rises above Z̄_H = 0.1 (to about 0.25 at the peak; back at ≈ 0.1 in the hold).
    assert!(max_k > 0.18 && a.hold_k_a > 0.09, "max K_A {max_k}, {a:?}");
    // θ_S ends closer to θ_A than to θ_H, and closer to θ_A than the baseline's.
    assert!(
        (a.hold_theta_s - a.hold_theta_a).abs() < (a.hold_theta_s - a.hold_theta_h).abs(),
        "{a:?}"
    );
    assert!(a.hold_theta_s < b.hold_theta_s - 0.1, "{a:?} vs {b:?}");
    // The price: the disagreement does not fall (the seed: it rises).
    assert!(a.peak_abs_tau_t > b.peak_abs_tau_t, "{a:?} vs {b:?}");
    // Pinned: B_A does not rise; it falls (≈ 0.02 in the hold), so that the wheel follows θ_A
    // faster: the stiffness carries the authority (docs/reproduction.md).
    assert!(a.hold_b_a < 0.05, "{a:?}");
}

#[test]
fn fig_2_7_cooperative_assistive_lowers_z_a_and_the_disagreement() {
    let r = run_one_case(Case::CooperativeAssistive, 0, None).unwrap();
    healthy(&r);
    let (a, b) = (&r.adaptive.stats.segments[0], &r.baseline.stats.segments[0]);
    assert!(a.hold_b_a < 0.025 && a.hold_k_a < 0.05, "{a:?}");
    assert!(a.peak_abs_tau_t < 0.2 * b.peak_abs_tau_t, "{a:?} vs {b:?}");
    assert!((a.hold_theta_s - a.hold_theta_h).abs() < 0.02, "{a:?}");
}

#[test]
fn fig_2_8_cooperative_active_safety_is_not_reproduced_with_the_seeds_horizon() {
    let r = run_one_case(Case::CooperativeActiveSafety, 0, None).unwrap();
    healthy(&r);
    let a = &r.adaptive.stats.segments[0];
    let tr = &r.adaptive.trace;
    // Before the intents move (t < 1 s) Z_A decays freely under Eq. 2.3b's memory,
    // 0.1 e^{−1} = 0.0368 (no bias: the old slack barrier raised it to ≈ 0.125, docs/nmpc.md
    // §4), then it rises by less than 0.015 over the whole manoeuvre: no task-driven rise.
    let before = z_a_at(tr, 1.0);
    let free = 0.1 * (-1.0f64).exp();
    assert!(
        (before[0] - free).abs() < 2e-3 && (before[1] - free).abs() < 2e-3,
        "{before:?}"
    );
    assert!(
        a.hold_b_a - before[0] < 0.015 && a.hold_k_a - before[1] < 0.015,
        "{a:?}"
    );
    // The weak driver still takes the frictionless wheel past θ_A towards θ_H.
    assert!(a.hold_theta_s > a.hold_theta_a + 0.02, "{a:?}");

    // The variant that gives the seed's picture: a horizon of 0.5 s (N = 50) instead of
    // Table 2.1's 10 × 10 ms sees the slow mechanics (√(J/K) ≈ 0.3 s) respond to K_A.
    let long = run_case_with(Case::CooperativeActiveSafety, Policy::Adaptive, 1, |c| {
        c.nmpc.horizon_steps = 50;
        c.nmpc.control_horizon_steps = 50;
        c.nmpc.max_iterations = 30;
    })
    .unwrap();
    let (s, _) = case_config(Case::CooperativeActiveSafety, Policy::Adaptive, None).unwrap();
    let st: RunStats = run_stats(&long, &segments(&s));
    let l = &st.segments[0];
    assert_eq!(st.fallbacks, 0);
    assert!(st.min_b_a >= 0.0 && st.min_k_a >= 0.0 && st.max_kkt_norm < 0.2);
    // K_A rises above Z̄_H = 0.1 (≈ 0.19 in the hold; with the old slack barrier's upward bias
    // both gains went above 0.3).
    assert!(l.hold_k_a > 0.15, "{l:?}");
    assert!(
        (l.hold_theta_s - l.hold_theta_a).abs() < (a.hold_theta_s - a.hold_theta_a).abs(),
        "{l:?} vs {a:?}"
    );
}

#[test]
fn fig_2_9_four_modes_z_a_direction_per_segment() {
    let r = run_one_case(Case::FourModes, 0, None).unwrap();
    healthy(&r);
    let seg = &r.adaptive.stats.segments;
    assert_eq!(seg.len(), 4);
    let tr = &r.adaptive.trace;
    // 1. cooperative-active safety (Z̄_H = 0.1): the seed has Z_A rising. The model yields
    //    from the preset's initial Z_A = [0.5, 1] (pinned; see fig_2_8).
    assert!(
        seg[0].hold_b_a < 0.1 && seg[0].hold_k_a < 0.1,
        "{:?}",
        seg[0]
    );
    assert!(seg[0].hold_theta_s > seg[0].hold_theta_a, "{:?}", seg[0]);
    // 2. uncooperative assistive (Z̄_H = [0.5, 1]): Z_A stays low, θ_S follows θ_H.
    assert!(seg[1].hold_k_a < 0.01, "{:?}", seg[1]);
    assert!(
        (seg[1].hold_theta_s - seg[1].hold_theta_h).abs() < 0.05,
        "{:?}",
        seg[1]
    );
    // 3. uncooperative active safety (Z̄_H = 0.1): K_A rises ten-fold, θ_S leaves θ_H, but
    //    with the assistive preset's β_A = 0.1 not past the midpoint (pinned).
    let k_start = z_a_at(tr, 31.0)[1];
    assert!(seg[2].hold_k_a > 5.0 * k_start, "{k_start} → {:?}", seg[2]);
    assert!(
        seg[2].hold_theta_s < seg[1].hold_theta_s - 0.3,
        "{:?}",
        seg[2]
    );
    assert!(seg[2].hold_theta_s > 0.0, "{:?}", seg[2]);
    // 4. cooperative assistive ("auto pilot"): Z_A falls back.
    let k_end = tr.samples.last().unwrap().k_a;
    assert!(k_end < 0.5 * seg[2].hold_k_a, "{k_end}");
    assert!(
        (seg[3].hold_theta_s - seg[3].hold_theta_h).abs() < 0.02,
        "{:?}",
        seg[3]
    );
    // The baseline (Z_A fixed at [0.5, 1]) against a weak driver: the wheel-column torsion
    // mode is unstable in the 1 kHz loop (pinned: a rig finding, docs/reproduction.md §4)
    // until the plant's torque range latches the safe state (seed 1: in segment 1); the
    // adaptive run never latches over the 60 s.
    assert!(r.baseline.stats.segments[0].peak_abs_tau_t > 10.0);
    let l = r.baseline.trace.latch.as_ref().expect("baseline latch");
    assert_eq!(l.cause, "torque-range");
    assert!(l.t_s > 8.0 && l.t_s < 15.0, "{l:?}");
    assert_eq!(r.adaptive.trace.latch, None);
}

#[test]
fn fig_2_9_with_the_active_safety_beta_pulls_past_the_midpoint() {
    // Table 2.1 gives β_A = 1 for active safety, 0.1 for assistive; the four-mode scenario
    // runs the assistive preset. With β_A = 1 throughout, segment 3 reaches θ_S < 0.
    let tr = run_case_with(Case::FourModes, Policy::Adaptive, 1, |c| {
        c.automation.beta_damping = 1.0;
        c.automation.beta_stiffness = 1.0;
    })
    .unwrap();
    let (s, _) = case_config(Case::FourModes, Policy::Adaptive, None).unwrap();
    let st = run_stats(&tr, &segments(&s));
    assert_eq!(st.fallbacks, 0);
    let g = &st.segments[2];
    assert!(g.hold_k_a > 0.25, "{g:?}");
    assert!(
        (g.hold_theta_s - g.hold_theta_a).abs() < (g.hold_theta_s - g.hold_theta_h).abs(),
        "{g:?}"
    );
}

#[test]
fn chapter2_writes_csv_png_and_summary() {
    let out = std::env::temp_dir().join(format!("rig-repro-test-{}", std::process::id()));
    let args = rig_repro::Args {
        case: Case::CooperativeAssistive,
        out: out.clone(),
        monte_carlo: 1,
        variant: None,
        no_plots: false,
    };
    let rep = rig_repro::chapter2(&args).unwrap();
    for f in [
        "cooperative-assistive/adaptive.csv",
        "cooperative-assistive/baseline.csv",
        "cooperative-assistive/adaptive_bands.csv",
        "cooperative-assistive/summary.csv",
        "cooperative-assistive/figure.png",
        "summary.csv",
    ] {
        let p = out.join(f);
        assert!(rep.files.contains(&p), "{f} not reported");
        assert!(std::fs::metadata(&p).unwrap().len() > 100, "{f} empty");
    }
    let csv = std::fs::read_to_string(out.join("cooperative-assistive/adaptive.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 1500, "header + 15 s at 10 ms");
    let png = std::fs::read(out.join("cooperative-assistive/figure.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let _ = std::fs::remove_dir_all(&out);
}
