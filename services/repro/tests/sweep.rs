//! The NMPC robustness sweep's CI subset (docs/nmpc.md §8), and the cases an examiner found
//! outside the seed's nominal ones, each a regression test: whole-rig runs in lock-step
//! (`rig_repro::sweep`), asserting no safe-state latch, Z_A within `automation.min_*/max_*`
//! in every update, and ‖F‖ at or below `nmpc.kkt_tolerance` in ≥ 99 % of the updates.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_repro::sweep::{
    self, CaseResult, Cell, DriverCase, IntentCase, SchemeCase, SweepCase, VariantCase,
};

const TABLE_2_1: Cell = Cell {
    horizon: 10,
    iterations: 12,
};

fn case(scheme: SchemeCase, beta: f64, driver: DriverCase, intent: IntentCase) -> SweepCase {
    SweepCase {
        scheme,
        beta,
        driver,
        intent,
        variant: VariantCase::Nominal,
        cell: TABLE_2_1,
        seed: 1,
        perturbation_rad: 0.0,
    }
}

fn jobs() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

/// The properties every adaptive run must have, with the case named on failure.
fn assert_healthy(results: &[CaseResult]) {
    for r in results {
        let c = &r.case;
        let name = format!(
            "{} seed {} start {:e} rad",
            c.group(),
            c.seed,
            c.perturbation_rad
        );
        assert!(
            r.latch.is_none(),
            "{name}: latched the safe state: {:?}",
            r.latch
        );
        assert_eq!(
            r.out_of_bounds,
            0,
            "{name}: Z_A outside its bounds: B_A {:?}, K_A {:?}",
            [r.z_min[0], r.z_max[0]],
            [r.z_min[1], r.z_max[1]]
        );
        assert!(
            r.z_min[0] >= 0.0 && r.z_min[1] >= 0.0,
            "{name}: a negative gain was published"
        );
        assert!(
            r.within_tolerance >= 0.99,
            "{name}: ‖F‖ ≤ tolerance in only {:.2} % of the updates (p99 {:e}, max {:e})",
            100.0 * r.within_tolerance,
            r.kkt[1],
            r.kkt[2]
        );
    }
}

#[test]
fn ci_subset_of_the_sweep_has_no_latch_bounded_z_a_and_converged_updates() {
    let mut cases = Vec::new();
    for scheme in [
        SchemeCase::Assistive,
        SchemeCase::ActiveSafety,
        SchemeCase::Switch,
    ] {
        for beta in [0.1, 1.0] {
            for driver in [
                DriverCase::Ch2ActiveSafety,
                DriverCase::Ch4ActiveSafety,
                DriverCase::Drift,
            ] {
                for intent in [IntentCase::Cooperative, IntentCase::Uncooperative] {
                    cases.push(case(scheme, beta, driver, intent));
                }
            }
        }
    }
    // Tiny perturbations of the start: −1e-10 rad moves the floor-quantised encoder by one count.
    for p in [-1e-10, 1e-3] {
        let mut c = case(
            SchemeCase::ActiveSafety,
            1.0,
            DriverCase::Ch4ActiveSafety,
            IntentCase::Uncooperative,
        );
        c.perturbation_rad = p;
        cases.push(c);
    }
    let results = sweep::run(&cases, 15.0, false, jobs(), |_, _, _| {}).unwrap();
    assert_eq!(results.len(), cases.len());
    eprint!("{}", sweep::table(&results));
    assert_healthy(&results);
}

#[test]
fn table_4_1_weak_driver_in_uncooperative_active_safety_does_not_latch_any_seed() {
    // Was: 2 of 4 seeds latched the safe state (7.97 s, 9.49 s) after Z_A ran away.
    let cases: Vec<SweepCase> = (1..=4)
        .map(|seed| SweepCase {
            seed,
            ..case(
                SchemeCase::ActiveSafety,
                1.0,
                DriverCase::Ch4ActiveSafety,
                IntentCase::Uncooperative,
            )
        })
        .collect();
    let results = sweep::run(&cases, 15.0, false, jobs(), |_, _, _| {}).unwrap();
    assert_healthy(&results);
}

#[test]
fn a_scheme_switch_from_active_safety_to_assistive_does_not_latch() {
    // Was: latched at 6.2 s.
    let cases: Vec<SweepCase> = [DriverCase::Ch2ActiveSafety, DriverCase::Ch4ActiveSafety]
        .into_iter()
        .map(|d| case(SchemeCase::Switch, 1.0, d, IntentCase::Uncooperative))
        .collect();
    let results = sweep::run(&cases, 15.0, false, jobs(), |_, _, _| {}).unwrap();
    assert_healthy(&results);
}

#[test]
fn beta_one_in_the_assistive_cases_does_not_latch() {
    // Was: the assistive cases latched within 1.1-3.3 s with β_A = 1.
    let cases: Vec<SweepCase> = [IntentCase::Cooperative, IntentCase::Uncooperative]
        .into_iter()
        .map(|i| case(SchemeCase::Assistive, 1.0, DriverCase::Ch2Assistive, i))
        .collect();
    let results = sweep::run(&cases, 15.0, false, jobs(), |_, _, _| {}).unwrap();
    assert_healthy(&results);
}

#[test]
fn the_pc_variant_in_fig_2_6_does_not_latch() {
    // Was: 10 of 11 Monte-Carlo draws latched (5.7-8.2 s).
    let cases: Vec<SweepCase> = (1..=3)
        .map(|seed| SweepCase {
            seed,
            variant: VariantCase::Pc,
            ..case(
                SchemeCase::ActiveSafety,
                1.0,
                DriverCase::Ch2ActiveSafety,
                IntentCase::Uncooperative,
            )
        })
        .collect();
    let results = sweep::run(&cases, 15.0, false, jobs(), |_, _, _| {}).unwrap();
    assert_healthy(&results);
}

#[test]
fn a_large_impedance_far_from_theta_a_saturates_instead_of_latching_the_current_range() {
    // Was (the full default sweep after the stage-kernel change, 2 of 2400 cases): the law
    // asked K_A·|θ_A − θ_S| ≈ 4 · 1.9 N·m of the ideal actuator, its current command was
    // clamped only at the bridge's 100 A, and host.safety.current_limit_a's 90 A latched the
    // safe state (current-range at 9.74 s and 9.80 s). host.plant.command_current_limit_a
    // now saturates the law's current below the fault's threshold.
    let cases = [
        SweepCase {
            seed: 8,
            perturbation_rad: -1e-10,
            ..case(
                SchemeCase::Assistive,
                1.0,
                DriverCase::Ch4ActiveSafety,
                IntentCase::Uncooperative,
            )
        },
        SweepCase {
            seed: 6,
            variant: VariantCase::Pc,
            ..case(
                SchemeCase::Switch,
                1.0,
                DriverCase::Ch2Assistive,
                IntentCase::Uncooperative,
            )
        },
    ];
    let results = sweep::run(&cases, 15.0, false, jobs(), |_, _, _| {}).unwrap();
    assert_healthy(&results);
}

#[test]
fn the_adaptive_scheme_does_not_latch_with_the_weak_drivers() {
    // Chapter 3's adaptive scheme (weights by grip level, seed §3.2.4.3) with the drivers of
    // Table 2.1 and 4.1 that the other schemes found hardest, both intents, both β_A.
    let mut cases = Vec::new();
    for driver in [DriverCase::Ch2ActiveSafety, DriverCase::Ch4ActiveSafety] {
        for intent in [IntentCase::Cooperative, IntentCase::Uncooperative] {
            for beta in [0.1, 1.0] {
                cases.push(case(SchemeCase::Adaptive, beta, driver, intent));
            }
        }
    }
    let results = sweep::run(&cases, 15.0, false, jobs(), |_, _, _| {}).unwrap();
    assert_eq!(results.len(), 8);
    assert_healthy(&results);
}

#[test]
fn sweep_options_are_checked_and_name_the_option() {
    use clap::Parser;
    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        a: sweep::SweepArgs,
    }
    let parse = |args: &[&str]| {
        Cli::try_parse_from(std::iter::once("sweep").chain(args.iter().copied()))
            .map(|c| c.a.cases())
    };
    // The default sweep: 4 schemes × 2 β × 5 drivers × 2 intents × 2 variants × 1 cell × 10
    // seeds × 2 perturbations.
    assert_eq!(
        parse(&[]).unwrap().unwrap().len(),
        4 * 2 * 5 * 2 * 2 * 10 * 2
    );
    assert_eq!(
        parse(&[
            "--cells",
            "table-2-2",
            "--seeds",
            "1",
            "--perturbations",
            "0"
        ])
        .unwrap()
        .unwrap()
        .len(),
        4 * 2 * 5 * 2 * 2 * 9
    );
    let e = parse(&["--cells", "10by12"]).unwrap().unwrap_err();
    assert!(e.contains("--cells") && e.contains("10by12"), "{e}");
    let e = parse(&["--betas", "0"]).unwrap().unwrap_err();
    assert!(e.contains("--betas"), "{e}");
    let e = parse(&["--perturbations", "nan"]).unwrap().unwrap_err();
    assert!(e.contains("--perturbations"), "{e}");
    assert!(parse(&["--schemes", "sideways"]).is_err());
}
