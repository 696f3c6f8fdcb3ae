//! The study analysis on metrics CSVs with known answers: the reference ANOVA data set of
//! tests/stats.rs relabelled onto the study's design (B → scheme, A → intent, D → grip), so
//! the published F and p values must come out of rows → cells → ANOVA; hand-counted tables;
//! bad CSVs refused naming the line and column.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_study::analysis::{
    self, Metric, SCHEMES, analyse, hit_table, parse_metrics, report_markdown, table, tables_csv,
    tests_csv,
};
use std::fmt::Write as _;

mod common;
use common::DV;

const HEADER: &str = "run,participant,scheme,obstacle,station_m,cooperative,grip,human_side,automation_side,hit,min_clearance_m,a_station_m,b_station_m,rms_lateral_m,approach_m,safe_approach_m,peak_excursion_m,passed_side,peak_differential_torque_nm";

/// The reference values as a metrics CSV: each value split into two obstacles (v − 1, v + 1)
/// in two runs of the participant's scheme, so the cell mean is v. Hits: subject 0 hits
/// every obstacle of the uncooperative-low cells of adaptive; subject 1 one of assistive.
fn reference_csv() -> String {
    let mut out = format!("{HEADER}\n");
    for (r, &y) in DV.iter().enumerate() {
        let (block, subject) = (r / 8, r % 8);
        let (d, a, b) = (block / 6, (block % 6) / 3, block % 3);
        let scheme = SCHEMES[b];
        let (coop, grip) = (u8::from(a == 0), if d == 0 { "high" } else { "low" });
        for (k, v) in [y - 1.0, y + 1.0].into_iter().enumerate() {
            let hit = u8::from(
                (subject == 0 && b == 1 && a == 1 && d == 1)
                    || (subject == 1 && b == 0 && k == 0 && a == 0 && d == 0),
            );
            let rms = if hit == 1 {
                String::new()
            } else {
                format!("{}", v / 10.0)
            };
            let _ = writeln!(
                out,
                "r{subject}-{scheme}-{k},sim-{subject:03},{scheme},{block},0,{coop},{grip},left,left,{hit},0.5,1,2,{rms},20,5,{},left,{v}",
                2.0 + f64::from(u8::try_from(k).unwrap())
            );
        }
    }
    out
}

#[test]
fn the_reference_anova_comes_out_of_the_rows() {
    let rows = parse_metrics("reference.csv", &reference_csv()).unwrap();
    assert_eq!(rows.len(), 192);
    let ma = analysis::metric_anova(&rows, Metric::PeakTorque);
    assert_eq!(ma.subjects, 8);
    assert!(ma.left_out.is_empty());
    let r = ma.anova.unwrap();
    // ez's values for A, B, D, A:B, A:D, B:D, A:B:D in the study's names and order.
    let want = [
        ("scheme", 8.4985785, 0.003833921),
        ("intent", 8.7650709, 0.021087505),
        ("grip", 20.5076546, 0.002704428),
        ("scheme:intent", 0.8457797, 0.450021759),
        ("scheme:grip", 6.2416695, 0.011536846),
        ("intent:grip", 21.7593382, 0.002301792),
        ("scheme:intent:grip", 5.4253359, 0.018010647),
    ];
    for (name, f, p) in want {
        let e = r.effects.iter().find(|e| e.name == name).unwrap();
        assert!((e.f - f).abs() < 1e-6, "{name}: F {} vs {f}", e.f);
        assert!((e.p - p).abs() < 1e-8, "{name}: p {} vs {p}", e.p);
    }
    // Scheme alone on the scheme totals: with every cell equally filled the totals are the
    // marginal means, whose one-way F and p are the 3-factor design's scheme effect.
    assert_eq!(ma.scheme_subjects, 8);
    let one = ma.scheme_anova.as_ref().unwrap();
    assert_eq!(one.effects.len(), 1);
    assert_eq!((one.effects[0].df, one.effects[0].df_error), (2.0, 14.0));
    assert!(
        (one.effects[0].f - 8.4985785).abs() < 1e-6,
        "{}",
        one.effects[0].f
    );
    assert!((one.effects[0].p - 0.003833921).abs() < 1e-8);
    // Post-hoc: three pairs, Holm-adjusted p ≥ the raw p, monotone in the raw p.
    assert_eq!(ma.pairwise.len(), 3);
    for pw in &ma.pairwise {
        assert!(pw.p_holm >= pw.p && pw.p_holm <= 1.0);
    }
    // The RMS metric is missing for subject 0's hit cell: that subject is left out.
    let rms = analysis::metric_anova(&rows, Metric::RmsLateral);
    assert_eq!(rms.left_out, vec!["sim-000".to_string()]);
    assert_eq!(rms.subjects, 7);
    // ... but not of the scheme totals, where it has the obstacles of its other cells.
    assert_eq!(rms.scheme_subjects, 8);
    assert!(rms.scheme_anova.is_ok() && rms.pairwise.len() == 3);
}

#[test]
fn tables_count_and_average_by_hand() {
    let rows = parse_metrics("reference.csv", &reference_csv()).unwrap();
    let t = table(&rows, Metric::PeakTorque);
    // Cooperative-high (a = 0, d = 0) assistive (b = 0): block 0, the first 8 values.
    let c = t.modes[0][0].stat.unwrap();
    let first: Vec<f64> = DV[..8].to_vec();
    let mean = first.iter().sum::<f64>() / 8.0;
    assert!((c.mean - mean).abs() < 1e-12);
    assert_eq!((c.n, t.modes[0][0].obstacles), (8, 16));
    let sd = (first.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 7.0).sqrt();
    assert!((c.se - sd / 8f64.sqrt()).abs() < 1e-12);
    // Peak excursion: 2 and 3 alternate, so every cell's mean is 2.5 with no spread.
    let pe = table(&rows, Metric::PeakExcursion);
    assert!(
        pe.total
            .iter()
            .all(|c| c.stat.unwrap().mean == 2.5 && c.stat.unwrap().se == 0.0)
    );
    let h = hit_table(&rows);
    // Adaptive (b = 1) uncooperative-low: subject 0's two obstacles of 16.
    assert_eq!(h.modes[3][1], (2, 16));
    assert_eq!(h.modes[0][0], (1, 16));
    assert_eq!(h.total, [(1, 64), (2, 64), (0, 64)]);
}

#[test]
fn the_report_and_csvs_carry_every_table_and_test() {
    let rows = parse_metrics("reference.csv", &reference_csv()).unwrap();
    let a = analyse(&rows);
    assert_eq!((a.participants, a.runs, a.obstacles), (8, 48, 192));
    let md = report_markdown(&a, "reference.csv");
    for needle in [
        "Table 3.3",
        "Table 3.4",
        "Table 3.5",
        "Table 3.6",
        "Table 3.7",
        "| scheme | 8.499 | 2, 14 | 0.0038 |",
        "Post-hoc",
        "Logistic regression",
        "| 0/64 |",
    ] {
        assert!(md.contains(needle), "report lacks {needle:?}:\n{md}");
    }
    let tables = tables_csv(&a);
    assert_eq!(tables.lines().count(), 1 + 4 * 15 + 15);
    assert!(tables.contains("hit,uncooperative-low impedance,adaptive,0.125,,,16,2"));
    let tests = tests_csv(&a);
    // Safe approach (5 everywhere) and peak excursion (2.5 in every cell) have no error
    // variance: two ANOVAs of seven effects, the other two not computed, and said so (for
    // the 3-factor and the scheme-only ANOVA).
    assert_eq!(
        tests.lines().filter(|l| l.starts_with("rm-anova,")).count(),
        2 * 7
    );
    assert_eq!(
        tests
            .lines()
            .filter(|l| l.starts_with("rm-anova-scheme-totals,"))
            .count(),
        2
    );
    assert_eq!(
        md.matches("Not computed: repeated-measures ANOVA: effect")
            .count(),
        4
    );
    assert!(tests.contains("logistic-lr,hit,scheme,2,"));
}

#[test]
fn bad_metrics_csvs_are_refused_naming_line_and_column() {
    let good = reference_csv();
    let no_col = good.replacen("peak_excursion_m", "peak_x", 1);
    let e = parse_metrics("m.csv", &no_col).err().unwrap().to_string();
    assert!(e.contains("m.csv") && e.contains("peak_excursion_m"), "{e}");
    let mut lines: Vec<String> = good.lines().map(String::from).collect();
    lines[3] = lines[3].replacen(",assistive,", ",manual,", 1);
    let e = parse_metrics("m.csv", &lines.join("\n"))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("line 4") && e.contains("scheme") && e.contains("manual"),
        "{e}"
    );
    let mut lines: Vec<String> = good.lines().map(String::from).collect();
    lines[2] = lines[2].replacen(",1,high,", ",2,high,", 1);
    let e = parse_metrics("m.csv", &lines.join("\n"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("line 3") && e.contains("cooperative"), "{e}");
    let nan = good.replacen(",left,7", ",left,NaN", 1);
    let e = parse_metrics("m.csv", &nan).err().unwrap().to_string();
    assert!(e.contains("peak_differential_torque_nm"), "{e}");
    let e = parse_metrics("m.csv", HEADER).err().unwrap().to_string();
    assert!(e.contains("no obstacle rows"), "{e}");
    assert!(parse_metrics("m.csv", "").is_err());
}
