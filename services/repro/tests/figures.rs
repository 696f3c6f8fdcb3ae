//! Regenerates the reproduction's outputs (docs/reproduction.md) without the supervisor:
//!
//! ```text
//! REPRO_OUT=target/chapter2 REPRO_MC=10 cargo test -p rig-repro --test figures -- --ignored --nocapture
//! ```
//!
//! (`rig sim chapter2 --case all --out target/chapter2 --monte-carlo 10` does the same.)
//! Also prints the variants of docs/reproduction.md §3 (`REPRO_VARIANTS=1`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_repro::{
    Args, Case, Policy, Trace, case_config, chapter2, run_case_with, run_stats, segments,
};

fn show(name: &str, case: Case, tr: &Trace) {
    let (s, _) = case_config(case, Policy::Adaptive, None).unwrap();
    let st = run_stats(tr, &segments(&s));
    for (i, g) in st.segments.iter().enumerate() {
        println!(
            "{name} [{}] segment {i}: peak |τ_T| {:.4}, hold θ_S {:.4} (θ_A {:.2}), B_A {:.4}, K_A {:.4}; \
             fallbacks {}, max ‖F‖ {:.2e}, median solve {:.0} µs",
            case.name(),
            g.peak_abs_tau_t,
            g.hold_theta_s,
            g.hold_theta_a,
            g.hold_b_a,
            g.hold_k_a,
            st.fallbacks,
            st.max_kkt_norm,
            st.median_solve_us
        );
    }
    match &tr.latch {
        Some(l) => println!(
            "{name} [{}]: SAFE STATE latched at {:.3} s by {} (motor off from then on)",
            case.name(),
            l.t_s,
            l.cause_text()
        ),
        None => println!("{name} [{}]: no safe state", case.name()),
    }
}

#[test]
#[ignore = "writes the reproduction's files: see the module docs"]
fn chapter2_outputs() {
    let out = std::env::var("REPRO_OUT").unwrap_or_else(|_| "target/chapter2".into());
    let mc = std::env::var("REPRO_MC")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let t = std::time::Instant::now();
    let rep = chapter2(&Args {
        case: Case::All,
        out: out.clone().into(),
        monte_carlo: mc,
        variant: None,
        no_plots: false,
    })
    .unwrap();
    println!(
        "{} files in {:?} ({:.0?})",
        rep.files.len(),
        out,
        t.elapsed()
    );
    print!(
        "{}",
        std::fs::read_to_string(format!("{out}/summary.csv")).unwrap()
    );
    for l in rep.latch_lines() {
        println!("{l}");
    }
}

#[test]
#[ignore = "prints the variants of docs/reproduction.md §3"]
fn chapter2_variants() {
    for case in [
        Case::CooperativeActiveSafety,
        Case::UncooperativeActiveSafety,
    ] {
        let long = |c: &mut rig_config::RigConfig| {
            c.nmpc.horizon_steps = 50;
            c.nmpc.control_horizon_steps = 50;
            c.nmpc.max_iterations = 30;
        };
        show(
            "N = 50",
            case,
            &run_case_with(case, Policy::Adaptive, 1, long).unwrap(),
        );
        let coarse = |c: &mut rig_config::RigConfig| {
            c.nmpc.sample_time_s = 0.05;
            c.host.modulator.period_s = 0.05;
            c.host.modulator.rig_state_stale_after_s = 0.05;
            c.host.plant.impedance_stale_after_s = 0.25;
        };
        show(
            "T_s = 50 ms",
            case,
            &run_case_with(case, Policy::Adaptive, 1, coarse).unwrap(),
        );
        let spring = |c: &mut rig_config::RigConfig| c.mechanics.column_stiffness_nm_per_rad = 0.5;
        show(
            "k_S = 0.5",
            case,
            &run_case_with(case, Policy::Adaptive, 1, spring).unwrap(),
        );
        show(
            "k_S = 0.5 baseline",
            case,
            &run_case_with(case, Policy::Baseline, 1, spring).unwrap(),
        );
        let stiff_base = |c: &mut rig_config::RigConfig| {
            c.automation.initial_damping_nms_per_rad = 0.5;
            c.automation.initial_stiffness_nm_per_rad = 1.0;
        };
        show(
            "baseline Z_A = [0.5, 1]",
            case,
            &run_case_with(case, Policy::Baseline, 1, stiff_base).unwrap(),
        );
    }
    let beta = |c: &mut rig_config::RigConfig| {
        c.automation.beta_damping = 1.0;
        c.automation.beta_stiffness = 1.0;
    };
    show(
        "β_A = 1",
        Case::FourModes,
        &run_case_with(Case::FourModes, Policy::Adaptive, 1, beta).unwrap(),
    );
}
