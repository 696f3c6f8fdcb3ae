//! rig-study's statistics against published reference values.
//!
//! * Repeated-measures ANOVA: the 8-subject 2 × 3 × 2 within-subject data set of statsmodels'
//!   AnovaRM tests, whose F and p values are R's `ez::ezANOVA` (quoted there); the
//!   Greenhouse-Geisser ε and corrected p of its first two factors as pingouin's `rm_anova`
//!   gives them (pingouin 0.5, `correction=True`).
//! * Logistic regression: the 23 pre-Challenger space-shuttle launches (temperature, °F, and
//!   whether an O-ring suffered thermal distress), Dalal, Fowlkes & Hoadley (1989), as
//!   analysed in Agresti, *An Introduction to Categorical Data Analysis* (logit π = 15.043 −
//!   0.2322 x, standard errors 7.379 and 0.108; residual deviance 20.315, null 28.267).
//! * Paired t: Student's (1908) sleep data (Cushny & Peebles), R's `t.test(extra ~ group,
//!   data = sleep, paired = TRUE)`: t = −4.0621, df = 9, p = 0.002833.
//! * Holm: the adjusted p of (0.01, 0.04, 0.03, 0.005) are (0.03, 0.06, 0.06, 0.02).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::DMatrix;
use rig_study::stats::{StatsError, holm, likelihood_ratio, logistic, mean_se, paired_t, rm_anova};

mod common;
use common::DV;

/// The data as subjects × cells, factors (A: 2, B: 3, D: 2) in row-major order. The source
/// lists blocks of 8 subjects with D slowest, then A, then B.
fn three_factor() -> Vec<Vec<f64>> {
    let mut data = vec![vec![0.0; 12]; 8];
    for (r, &y) in DV.iter().enumerate() {
        let (block, subject) = (r / 8, r % 8);
        let (d, a, b) = (block / 6, (block % 6) / 3, block % 3);
        data[subject][a * 6 + b * 2 + d] = y;
    }
    data
}

fn close(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, published {want} (tolerance {tol})"
    );
}

#[test]
fn three_factor_rm_anova_matches_ez() {
    let r = rm_anova(&["A", "B", "D"], &[2, 3, 2], &three_factor()).unwrap();
    let want = [
        ("A", 1., 7., 8.7650709, 0.021087505),
        ("B", 2., 14., 8.4985785, 0.003833921),
        ("D", 1., 7., 20.5076546, 0.002704428),
        ("A:B", 2., 14., 0.8457797, 0.450021759),
        ("A:D", 1., 7., 21.7593382, 0.002301792),
        ("B:D", 2., 14., 6.2416695, 0.011536846),
        ("A:B:D", 2., 14., 5.4253359, 0.018010647),
    ];
    assert_eq!(r.subjects, 8);
    assert_eq!(r.effects.len(), want.len());
    for (e, (name, df, df_err, f, p)) in r.effects.iter().zip(want) {
        assert_eq!(e.name, name);
        assert_eq!((e.df, e.df_error), (df, df_err), "{name}");
        close(e.f, f, 1e-6, &format!("F of {name}"));
        close(e.p, p, 1e-8, &format!("p of {name}"));
        assert!(e.partial_eta_sq > 0.0 && e.partial_eta_sq < 1.0);
    }
}

#[test]
fn two_factor_rm_anova_with_greenhouse_geisser() {
    // The first half (D = a): A × B.
    let data: Vec<Vec<f64>> = three_factor()
        .iter()
        .map(|row| (0..6).map(|c| row[c * 2]).collect())
        .collect();
    let r = rm_anova(&["A", "B"], &[2, 3], &data).unwrap();
    let want = [
        ("A", 432.0, 40.14159, 3.905263e-04, 1.0, 3.905263e-04),
        ("B", 672.0, 29.21739, 1.007549e-05, 0.567783, 0.000533),
        ("A:B", 224.0, 17.10545, 1.741322e-04, 0.616255, 0.002046),
    ];
    for (e, (name, ss, f, p, eps, p_gg)) in r.effects.iter().zip(want) {
        assert_eq!(e.name, name);
        close(e.ss, ss, 1e-9, &format!("SS of {name}"));
        close(e.f, f, 1e-5, &format!("F of {name}"));
        close(e.p, p, 1e-10, &format!("p of {name}"));
        close(e.gg_epsilon, eps, 1e-6, &format!("GG ε of {name}"));
        close(e.p_gg, p_gg, 1e-6, &format!("GG p of {name}"));
    }
    // Partial η² of A from the sums of squares: 432 / (432 + SS_err), F = 432 / (SS_err / 7).
    let a = &r.effects[0];
    close(
        a.partial_eta_sq,
        432.0 / (432.0 + 432.0 * 7.0 / a.f),
        1e-12,
        "η²",
    );
}

#[test]
fn rm_anova_refuses_what_it_cannot_analyse() {
    let data = three_factor();
    let short: Vec<Vec<f64>> = data.iter().map(|r| r[..11].to_vec()).collect();
    assert!(matches!(
        rm_anova(&["A", "B", "D"], &[2, 3, 2], &short),
        Err(StatsError::Shape { .. })
    ));
    let mut nan = data.clone();
    nan[3][5] = f64::NAN;
    let e = rm_anova(&["A", "B", "D"], &[2, 3, 2], &nan).unwrap_err();
    assert!(e.to_string().contains("subject 3"), "{e}");
    assert!(matches!(
        rm_anova(
            &["A"],
            &[2],
            &data[..1]
                .iter()
                .map(|r| r[..2].to_vec())
                .collect::<Vec<_>>()
        ),
        Err(StatsError::TooFew { .. })
    ));
    assert!(matches!(
        rm_anova(&["A", "B"], &[1, 12], &data),
        Err(StatsError::Shape { .. })
    ));
    // Every subject the same shift: no error variance.
    let flat: Vec<Vec<f64>> = (0..5).map(|s| vec![s as f64, s as f64 + 1.0]).collect();
    assert!(matches!(
        rm_anova(&["A"], &[2], &flat),
        Err(StatsError::Degenerate { .. })
    ));
}

const TEMP_F: [f64; 23] = [
    66., 70., 69., 68., 67., 72., 73., 70., 57., 63., 70., 78., 67., 53., 67., 75., 70., 81., 76.,
    79., 75., 76., 58.,
];
const DISTRESS: [u8; 23] = [
    0, 1, 0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 0, 1,
];

#[test]
fn challenger_logistic_regression_matches_agresti() {
    let x = DMatrix::from_fn(23, 2, |i, j| if j == 0 { 1.0 } else { TEMP_F[i] });
    let y: Vec<bool> = DISTRESS.iter().map(|&d| d == 1).collect();
    let m = logistic(&x, &y, &["intercept", "temperature"]).unwrap();
    close(m.beta[0], 15.0429, 5e-4, "intercept");
    close(m.beta[1], -0.23216, 5e-5, "slope");
    let (b0, b1) = (m.wald(0), m.wald(1));
    close(b0.se, 7.3786, 5e-4, "SE intercept");
    close(b1.se, 0.10824, 5e-5, "SE slope");
    close(b1.p, 0.03196, 5e-5, "Wald p slope");
    close(m.deviance, 20.315, 5e-4, "deviance");
    close(m.null_deviance, 28.267, 5e-4, "null deviance");
    close(m.aic(), 24.315, 5e-4, "AIC");
    assert!(!m.separation);
    // Odds ratio per °F and its interval.
    close(b1.odds_ratio(), (-0.23216f64).exp(), 1e-4, "odds ratio");
    let (lo, hi) = b1.odds_ratio_ci95();
    assert!(lo < b1.odds_ratio() && b1.odds_ratio() < hi && hi < 1.0);
    // The likelihood-ratio test of temperature: χ²(1) = 7.952, p = 0.0048.
    let null = logistic(&x.columns(0, 1).into_owned(), &y, &["intercept"]).unwrap();
    close(null.deviance, 28.267, 5e-4, "intercept-only deviance");
    let lr = likelihood_ratio(&m, &null).unwrap();
    close(lr.chi2, 7.952, 5e-4, "LR χ²");
    assert_eq!(lr.df, 1.0);
    close(lr.p, 0.0048035, 1e-6, "LR p");
    // A contrast of one coefficient is its Wald test.
    assert_eq!(m.contrast(&[0.0, 1.0]), b1);
}

#[test]
fn logistic_regression_flags_separation_and_refuses_degenerate_input() {
    // Every launch below 65 °F failed, none above: complete separation.
    let x = DMatrix::from_fn(23, 2, |i, j| if j == 0 { 1.0 } else { TEMP_F[i] });
    let y: Vec<bool> = TEMP_F.iter().map(|&t| t < 65.0).collect();
    let m = logistic(&x, &y, &["intercept", "temperature"]).unwrap();
    assert!(m.separation, "{m:?}");
    assert!(m.deviance < 1e-3);
    let none = vec![false; 23];
    assert!(matches!(
        logistic(&x, &none, &["intercept", "temperature"]),
        Err(StatsError::Degenerate { .. })
    ));
    // Two identical columns.
    let dup = DMatrix::from_fn(23, 3, |i, j| if j == 0 { 1.0 } else { TEMP_F[i] });
    let y: Vec<bool> = DISTRESS.iter().map(|&d| d == 1).collect();
    assert!(matches!(
        logistic(&dup, &y, &["intercept", "t", "t again"]),
        Err(StatsError::Degenerate { .. })
    ));
    assert!(matches!(
        logistic(&x, &y[..5], &["intercept", "temperature"]),
        Err(StatsError::Shape { .. })
    ));
}

#[test]
fn paired_t_matches_students_sleep_data() {
    let drug1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0];
    let drug2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4];
    let t = paired_t(&drug1, &drug2).unwrap();
    close(t.t, -4.0621, 5e-5, "t");
    assert_eq!(t.df, 9.0);
    close(t.p, 0.002833, 5e-7, "p");
    close(t.mean_difference, -1.58, 1e-12, "mean difference");
    assert!(paired_t(&drug1, &drug2[..9]).is_err());
    assert!(paired_t(&[1.0, 2.0], &[0.0, 1.0]).is_err(), "no variance");
}

#[test]
fn holm_adjusts_like_the_textbook() {
    let adj = holm(&[0.01, 0.04, 0.03, 0.005]);
    for (a, w) in adj.iter().zip([0.03, 0.06, 0.06, 0.02]) {
        close(*a, w, 1e-12, "Holm");
    }
    assert_eq!(holm(&[0.5, 0.9]), vec![1.0, 1.0]);
    assert!(holm(&[]).is_empty());
}

#[test]
fn mean_and_standard_error() {
    let m = mean_se(&[1.0, 2.0, 3.0, 4.0]).unwrap();
    close(m.mean, 2.5, 1e-15, "mean");
    close(m.se, (5.0f64 / 3.0).sqrt() / 2.0, 1e-15, "se");
    assert!(mean_se(&[]).is_none());
    assert!(mean_se(&[1.0]).unwrap().se.is_nan());
}
