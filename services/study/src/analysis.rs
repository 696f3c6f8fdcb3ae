//! The study's analysis (seed §3.2.6-3.3, docs/study.md "Statistics"): a metrics CSV (`rig
//! study`'s `metrics.csv`, or `rig metrics` of recordings of real runs) to the analogues of
//! Tables 3.3-3.7, a repeated-measures ANOVA per continuous metric with sequential-Bonferroni
//! post-hoc comparisons of the schemes, and a logistic regression of the hits.
//!
//! The design is the seed's 3 × 2 × 2 within-subject one: scheme (assistive, adaptive,
//! active-safety: the seed's column order) × intent (cooperative: the participant asked to
//! avoid on the automation's side; uncooperative: the other side) × the grip asked (high,
//! low). A participant's value in a cell is the mean over the obstacles of that cell in all
//! its runs; the tables' mean and standard error are over participants.

use crate::stats::{self, MeanSe, StatsError};
use nalgebra::DMatrix;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// The schemes in the seed's column order.
pub const SCHEMES: [&str; 3] = ["assistive", "adaptive", "active-safety"];
/// The seed's column titles.
pub const SCHEME_TITLES: [&str; 3] = ["Assistive", "Adaptive HSC", "Active-Safety"];
/// The four interaction modes in the seed's row order: (cooperative, high grip).
pub const MODES: [(bool, bool); 4] = [(true, true), (true, false), (false, true), (false, false)];

/// A mode's title: "cooperative, high impedance".
pub fn mode_title(m: (bool, bool)) -> &'static str {
    match m {
        (true, true) => "cooperative, high impedance",
        (true, false) => "cooperative, low impedance",
        (false, true) => "uncooperative, high impedance",
        (false, false) => "uncooperative, low impedance",
    }
}

/// A metrics CSV that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// The header lacks a column.
    #[error("{source_name}: the header has no column `{column}`")]
    MissingColumn {
        /// The file.
        source_name: String,
        /// The column.
        column: &'static str,
    },
    /// A cell does not parse.
    #[error("{source_name} line {line}, column `{column}`: {reason} (`{value}`)")]
    BadCell {
        /// The file.
        source_name: String,
        /// The 1-based line.
        line: usize,
        /// The column.
        column: &'static str,
        /// The cell.
        value: String,
        /// What is wrong.
        reason: String,
    },
    /// Nothing to analyse.
    #[error("{source_name}: no obstacle rows")]
    Empty {
        /// The file.
        source_name: String,
    },
}

/// One obstacle of one run, as the analysis needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The run's name.
    pub run: String,
    /// The participant.
    pub participant: String,
    /// The scheme's index in [`SCHEMES`].
    pub scheme: usize,
    /// The intent: the participant asked to avoid on the automation's side.
    pub cooperative: bool,
    /// The grip asked: high.
    pub high_grip: bool,
    /// Hit.
    pub hit: bool,
    /// RMS lateral deviation, m (avoided obstacles with a crossing only).
    pub rms_lateral_m: Option<f64>,
    /// Safe approach distance, m.
    pub safe_approach_m: Option<f64>,
    /// Peak excursion, m.
    pub peak_excursion_m: f64,
    /// Peak differential torque, N·m.
    pub peak_differential_torque_nm: f64,
}

const COLUMNS: [&str; 10] = [
    "run",
    "participant",
    "scheme",
    "cooperative",
    "grip",
    "hit",
    "rms_lateral_m",
    "safe_approach_m",
    "peak_excursion_m",
    "peak_differential_torque_nm",
];

/// Parses a metrics CSV (columns found by name, so extra columns and another order are fine).
pub fn parse_metrics(source_name: &str, text: &str) -> Result<Vec<Row>, AnalysisError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let header: Vec<&str> = lines
        .next()
        .map(|(_, h)| h.split(',').map(str::trim).collect())
        .unwrap_or_default();
    let mut idx = [0usize; COLUMNS.len()];
    for (k, c) in COLUMNS.iter().enumerate() {
        idx[k] =
            header
                .iter()
                .position(|h| h == c)
                .ok_or_else(|| AnalysisError::MissingColumn {
                    source_name: source_name.into(),
                    column: c,
                })?;
    }
    let mut rows = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = |k: usize, reason: &str| AnalysisError::BadCell {
            source_name: source_name.into(),
            line: i + 1,
            column: COLUMNS[k],
            value: cells.get(idx[k]).copied().unwrap_or("").into(),
            reason: reason.into(),
        };
        let cell = |k: usize| cells.get(idx[k]).copied().ok_or_else(|| bad(k, "missing"));
        let flag = |k: usize| match cell(k)? {
            "0" => Ok(false),
            "1" => Ok(true),
            _ => Err(bad(k, "expected 0 or 1")),
        };
        let num = |k: usize| -> Result<Option<f64>, AnalysisError> {
            let c = cell(k)?;
            if c.is_empty() {
                return Ok(None);
            }
            match c.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(Some(v)),
                _ => Err(bad(k, "expected a finite number or an empty cell")),
            }
        };
        let required = |k: usize| num(k)?.ok_or_else(|| bad(k, "expected a number"));
        let scheme_cell = cell(2)?;
        let scheme = SCHEMES
            .iter()
            .position(|s| *s == scheme_cell)
            .ok_or_else(|| bad(2, "expected assistive, adaptive or active-safety"))?;
        let high_grip = match cell(4)? {
            "high" => true,
            "low" => false,
            _ => return Err(bad(4, "expected high or low")),
        };
        rows.push(Row {
            run: cell(0)?.into(),
            participant: cell(1)?.into(),
            scheme,
            cooperative: flag(3)?,
            high_grip,
            hit: flag(5)?,
            rms_lateral_m: num(6)?,
            safe_approach_m: num(7)?,
            peak_excursion_m: required(8)?,
            peak_differential_torque_nm: required(9)?,
        });
    }
    if rows.is_empty() {
        return Err(AnalysisError::Empty {
            source_name: source_name.into(),
        });
    }
    Ok(rows)
}

/// A continuous metric of Tables 3.3, 3.4, 3.6, 3.7.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// Table 3.3.
    RmsLateral,
    /// Table 3.4.
    PeakTorque,
    /// Table 3.6.
    SafeApproach,
    /// Table 3.7.
    PeakExcursion,
}

impl Metric {
    /// All four, in the seed's table order.
    pub const ALL: [Metric; 4] = [
        Metric::RmsLateral,
        Metric::PeakTorque,
        Metric::SafeApproach,
        Metric::PeakExcursion,
    ];

    /// The CSV name.
    pub fn name(self) -> &'static str {
        match self {
            Metric::RmsLateral => "rms_lateral_m",
            Metric::PeakTorque => "peak_differential_torque_nm",
            Metric::SafeApproach => "safe_approach_m",
            Metric::PeakExcursion => "peak_excursion_m",
        }
    }

    /// Title and the seed's table.
    pub fn title(self) -> &'static str {
        match self {
            Metric::RmsLateral => "RMS lateral deviation, m (Table 3.3)",
            Metric::PeakTorque => "Peak differential torque, N·m (Table 3.4)",
            Metric::SafeApproach => "Safe approach distance, m (Table 3.6)",
            Metric::PeakExcursion => "Peak excursion, m (Table 3.7)",
        }
    }

    /// The row's value, if the metric exists there.
    pub fn of(self, r: &Row) -> Option<f64> {
        match self {
            Metric::RmsLateral => r.rms_lateral_m,
            Metric::PeakTorque => Some(r.peak_differential_torque_nm),
            Metric::SafeApproach => r.safe_approach_m,
            Metric::PeakExcursion => Some(r.peak_excursion_m),
        }
    }
}

/// Cell index of the 3 × 2 × 2 design (scheme slowest, then intent, then grip).
fn cell_of(r: &Row) -> usize {
    r.scheme * 4 + usize::from(!r.cooperative) * 2 + usize::from(!r.high_grip)
}

/// Per participant (sorted by id) the mean of `metric` in each of the 12 cells (None: no
/// obstacle of that cell has the metric).
pub fn cell_means(rows: &[Row], metric: Metric) -> BTreeMap<String, [Option<f64>; 12]> {
    let mut acc: BTreeMap<String, [(f64, usize); 12]> = BTreeMap::new();
    for r in rows {
        if let Some(v) = metric.of(r) {
            let e = acc.entry(r.participant.clone()).or_insert([(0.0, 0); 12]);
            e[cell_of(r)].0 += v;
            e[cell_of(r)].1 += 1;
        }
    }
    acc.into_iter()
        .map(|(p, cells)| {
            (
                p,
                cells.map(|(s, n)| if n > 0 { Some(s / n as f64) } else { None }),
            )
        })
        .collect()
}

/// One cell of a table: mean and standard error over participants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableCell {
    /// Mean and SE over the participants that have the metric there.
    pub stat: Option<MeanSe>,
    /// Obstacles that had the metric.
    pub obstacles: usize,
}

/// A continuous metric's table: `modes[m][s]` for the four modes, `total[s]` per scheme.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// The metric.
    pub metric: Metric,
    /// Rows: [`MODES`]; columns: [`SCHEMES`].
    pub modes: [[TableCell; 3]; 4],
    /// All modes of a scheme: per participant the mean over all the scheme's obstacles.
    pub total: [TableCell; 3],
}

/// The table of `metric` (Tables 3.3, 3.4, 3.6, 3.7).
pub fn table(rows: &[Row], metric: Metric) -> Table {
    let empty = TableCell {
        stat: None,
        obstacles: 0,
    };
    let mut t = Table {
        metric,
        modes: [[empty; 3]; 4],
        total: [empty; 3],
    };
    let cm = cell_means(rows, metric);
    for (mi, &(coop, high)) in MODES.iter().enumerate() {
        for s in 0..3 {
            let c = s * 4 + usize::from(!coop) * 2 + usize::from(!high);
            let xs: Vec<f64> = cm.values().filter_map(|v| v[c]).collect();
            t.modes[mi][s] = TableCell {
                stat: stats::mean_se(&xs),
                obstacles: rows
                    .iter()
                    .filter(|r| cell_of(r) == c && metric.of(r).is_some())
                    .count(),
            };
        }
    }
    for s in 0..3 {
        let mut per: BTreeMap<&str, (f64, usize)> = BTreeMap::new();
        for r in rows.iter().filter(|r| r.scheme == s) {
            if let Some(v) = metric.of(r) {
                let e = per.entry(&r.participant).or_insert((0.0, 0));
                e.0 += v;
                e.1 += 1;
            }
        }
        let xs: Vec<f64> = per.values().map(|(s, n)| s / *n as f64).collect();
        t.total[s] = TableCell {
            stat: stats::mean_se(&xs),
            obstacles: per.values().map(|(_, n)| n).sum(),
        };
    }
    t
}

/// Table 3.5: hits and obstacles per mode and scheme, and per scheme.
#[derive(Debug, Clone, PartialEq)]
pub struct HitTable {
    /// (hits, obstacles) for [`MODES`] × [`SCHEMES`].
    pub modes: [[(usize, usize); 3]; 4],
    /// (hits, obstacles) per scheme.
    pub total: [(usize, usize); 3],
}

/// Table 3.5.
pub fn hit_table(rows: &[Row]) -> HitTable {
    let mut t = HitTable {
        modes: [[(0, 0); 3]; 4],
        total: [(0, 0); 3],
    };
    for r in rows {
        let m = usize::from(!r.cooperative) * 2 + usize::from(!r.high_grip);
        let cell = &mut t.modes[m][r.scheme];
        cell.0 += usize::from(r.hit);
        cell.1 += 1;
        t.total[r.scheme].0 += usize::from(r.hit);
        t.total[r.scheme].1 += 1;
    }
    t
}

/// A pairwise comparison of two schemes.
#[derive(Debug, Clone, PartialEq)]
pub struct Pairwise {
    /// The schemes compared (indices into [`SCHEMES`]): a − b.
    pub a: usize,
    /// The second.
    pub b: usize,
    /// The difference (of means, or of log-odds).
    pub estimate: f64,
    /// The test statistic (t or z).
    pub statistic: f64,
    /// Unadjusted p.
    pub p: f64,
    /// Holm-adjusted p over the three pairs.
    pub p_holm: f64,
    /// Effect size: Cohen's d_z (continuous) or the odds ratio (hits).
    pub effect: f64,
}

/// The repeated-measures ANOVA of one continuous metric and its post-hoc comparisons.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricAnova {
    /// The metric.
    pub metric: Metric,
    /// Participants with a value in all 12 cells (the ANOVA's subjects).
    pub subjects: usize,
    /// Participants left out of the 3-factor ANOVA (a cell without the metric).
    pub left_out: Vec<String>,
    /// The ANOVA, or why it could not be done.
    pub anova: Result<stats::RmAnova, StatsError>,
    /// Participants with a value in every scheme (the scheme-only ANOVA's and the post-hoc
    /// tests' subjects).
    pub scheme_subjects: usize,
    /// The one-factor (scheme) repeated-measures ANOVA on each participant's scheme total (the
    /// mean over all its obstacles of a scheme that have the metric: the tables' "total"
    /// values), which keeps the participants the 3-factor design has to leave out.
    pub scheme_anova: Result<stats::RmAnova, StatsError>,
    /// Paired t-tests of the schemes on the same scheme totals (Fig. 3.6, 3.12, 3.15, 3.18's
    /// comparisons "for each shared control scheme containing all interaction modes"), Holm
    /// over the three pairs.
    pub pairwise: Vec<Pairwise>,
}

const PAIRS: [(usize, usize); 3] = [(1, 0), (1, 2), (0, 2)];

/// Per participant (sorted by id) the mean of `metric` over all its obstacles of each scheme
/// (None: no obstacle of that scheme has the metric).
pub fn scheme_totals(rows: &[Row], metric: Metric) -> BTreeMap<String, [Option<f64>; 3]> {
    let mut acc: BTreeMap<String, [(f64, usize); 3]> = BTreeMap::new();
    for r in rows {
        if let Some(v) = metric.of(r) {
            let e = acc.entry(r.participant.clone()).or_insert([(0.0, 0); 3]);
            e[r.scheme].0 += v;
            e[r.scheme].1 += 1;
        }
    }
    acc.into_iter()
        .map(|(p, cells)| {
            (
                p,
                cells.map(|(s, n)| if n > 0 { Some(s / n as f64) } else { None }),
            )
        })
        .collect()
}

/// The ANOVAs of `metric`: scheme × intent × grip within subjects on the cell means, scheme
/// alone on the scheme totals, and the post-hoc pairs on the scheme totals.
pub fn metric_anova(rows: &[Row], metric: Metric) -> MetricAnova {
    let cm = cell_means(rows, metric);
    let mut left_out = Vec::new();
    let mut data = Vec::new();
    for (p, cells) in &cm {
        if cells.iter().all(Option::is_some) {
            data.push(cells.map(|c| c.unwrap_or(f64::NAN)).to_vec());
        } else {
            left_out.push(p.clone());
        }
    }
    let anova = stats::rm_anova(&["scheme", "intent", "grip"], &[3, 2, 2], &data);
    let totals: Vec<Vec<f64>> = scheme_totals(rows, metric)
        .into_values()
        .filter(|t| t.iter().all(Option::is_some))
        .map(|t| t.map(|c| c.unwrap_or(f64::NAN)).to_vec())
        .collect();
    let scheme_anova = stats::rm_anova(&["scheme"], &[3], &totals);
    let mut pairwise = Vec::new();
    let mut ps = Vec::new();
    for (a, b) in PAIRS {
        let xa: Vec<f64> = totals.iter().map(|r| r[a]).collect();
        let xb: Vec<f64> = totals.iter().map(|r| r[b]).collect();
        if let Ok(t) = stats::paired_t(&xa, &xb) {
            ps.push(t.p);
            pairwise.push(Pairwise {
                a,
                b,
                estimate: t.mean_difference,
                statistic: t.t,
                p: t.p,
                p_holm: f64::NAN,
                effect: t.cohen_dz,
            });
        }
    }
    for (pw, adj) in pairwise.iter_mut().zip(stats::holm(&ps)) {
        pw.p_holm = adj;
    }
    MetricAnova {
        metric,
        subjects: data.len(),
        left_out,
        anova,
        scheme_subjects: totals.len(),
        scheme_anova,
        pairwise,
    }
}

/// The logistic regression of the hits: hit ~ scheme + intent + grip (reference: assistive,
/// cooperative, high grip), likelihood-ratio tests of each factor, Wald comparisons of the
/// schemes (Holm over the three pairs).
#[derive(Debug, Clone, PartialEq)]
pub struct HitRegression {
    /// The model.
    pub model: stats::Logistic,
    /// (factor, test) for scheme (2 df), intent, grip.
    pub factors: Vec<(&'static str, stats::LikelihoodRatio)>,
    /// The schemes' pairwise comparisons (estimate: difference of log-odds; effect: the odds
    /// ratio).
    pub pairwise: Vec<Pairwise>,
}

/// The predictors' names of [`hit_regression`]'s model.
pub const HIT_PREDICTORS: [&str; 5] = [
    "intercept",
    "scheme=adaptive",
    "scheme=active-safety",
    "intent=uncooperative",
    "grip=low",
];

/// Fits [`HitRegression`].
pub fn hit_regression(rows: &[Row]) -> Result<HitRegression, StatsError> {
    let n = rows.len();
    let column = |r: &Row, j: usize| -> f64 {
        let on = match j {
            0 => true,
            1 => r.scheme == 1,
            2 => r.scheme == 2,
            3 => !r.cooperative,
            _ => !r.high_grip,
        };
        f64::from(u8::from(on))
    };
    let y: Vec<bool> = rows.iter().map(|r| r.hit).collect();
    let fit = |cols: &[usize]| {
        let x = DMatrix::from_fn(n, cols.len(), |i, j| column(&rows[i], cols[j]));
        let names: Vec<&str> = cols.iter().map(|&c| HIT_PREDICTORS[c]).collect();
        stats::logistic(&x, &y, &names)
    };
    let model = fit(&[0, 1, 2, 3, 4])?;
    let mut factors = Vec::new();
    for (name, keep) in [
        ("scheme", &[0, 3, 4][..]),
        ("intent", &[0, 1, 2, 4][..]),
        ("grip", &[0, 1, 2, 3][..]),
    ] {
        factors.push((name, stats::likelihood_ratio(&model, &fit(keep)?)?));
    }
    // Scheme s's log-odds relative to assistive: coefficient s (0 for assistive itself).
    let coef = |s: usize| -> [f64; 5] {
        let mut c = [0.0; 5];
        if s > 0 {
            c[s] = 1.0;
        }
        c
    };
    let mut pairwise: Vec<Pairwise> = PAIRS
        .iter()
        .map(|&(a, b)| {
            let c: Vec<f64> = coef(a).iter().zip(coef(b)).map(|(x, y)| x - y).collect();
            let w = model.contrast(&c);
            Pairwise {
                a,
                b,
                estimate: w.estimate,
                statistic: w.z,
                p: w.p,
                p_holm: f64::NAN,
                effect: w.odds_ratio(),
            }
        })
        .collect();
    let adj = stats::holm(&pairwise.iter().map(|p| p.p).collect::<Vec<_>>());
    for (pw, a) in pairwise.iter_mut().zip(adj) {
        pw.p_holm = a;
    }
    Ok(HitRegression {
        model,
        factors,
        pairwise,
    })
}

/// Everything [`report`] writes.
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    /// Participants in the data.
    pub participants: usize,
    /// Runs in the data.
    pub runs: usize,
    /// Obstacle rows.
    pub obstacles: usize,
    /// Tables 3.3, 3.4, 3.6, 3.7.
    pub tables: Vec<Table>,
    /// Table 3.5.
    pub hits: HitTable,
    /// One ANOVA per continuous metric.
    pub anovas: Vec<MetricAnova>,
    /// The hits' regression, or why it could not be fitted.
    pub hit_regression: Result<HitRegression, StatsError>,
}

/// Analyses the rows.
pub fn analyse(rows: &[Row]) -> Analysis {
    let distinct = |f: &dyn Fn(&Row) -> &str| {
        let mut v: Vec<&str> = rows.iter().map(f).collect();
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    Analysis {
        participants: distinct(&|r| r.participant.as_str()),
        runs: distinct(&|r| r.run.as_str()),
        obstacles: rows.len(),
        tables: Metric::ALL.iter().map(|&m| table(rows, m)).collect(),
        hits: hit_table(rows),
        anovas: Metric::ALL.iter().map(|&m| metric_anova(rows, m)).collect(),
        hit_regression: hit_regression(rows),
    }
}

/// A float for a report: `digits` decimals, "–" for none.
fn fmt(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.digits$}"),
        _ => "–".into(),
    }
}

/// A p-value: 4 significant decimals, "< 0.0001" below.
fn fmt_p(p: f64) -> String {
    if !p.is_finite() {
        "–".into()
    } else if p < 1e-4 {
        "< 0.0001".into()
    } else {
        format!("{p:.4}")
    }
}

/// The tables as CSV: `table,mode,scheme,mean,se,participants,obstacles,hits`.
pub fn tables_csv(a: &Analysis) -> String {
    let mut out = String::from("metric,mode,scheme,mean,se,participants,obstacles,hits\n");
    let num = |v: f64| {
        if v.is_finite() {
            v.to_string()
        } else {
            String::new()
        }
    };
    for t in &a.tables {
        let mut row = |mode: &str, s: usize, c: &TableCell| {
            let (m, se, n) = c.stat.map_or((String::new(), String::new(), 0), |st| {
                (num(st.mean), num(st.se), st.n)
            });
            let _ = writeln!(
                out,
                "{},{mode},{},{m},{se},{n},{},",
                t.metric.name(),
                SCHEMES[s],
                c.obstacles
            );
        };
        for (mi, &mode) in MODES.iter().enumerate() {
            for s in 0..3 {
                row(&mode_title(mode).replace(", ", "-"), s, &t.modes[mi][s]);
            }
        }
        for s in 0..3 {
            row("total", s, &t.total[s]);
        }
    }
    let mut hit_row = |mode: &str, s: usize, (h, n): (usize, usize)| {
        let pct = if n > 0 {
            (h as f64 / n as f64).to_string()
        } else {
            String::new()
        };
        let _ = writeln!(out, "hit,{mode},{},{pct},,,{n},{h}", SCHEMES[s]);
    };
    for (mi, &mode) in MODES.iter().enumerate() {
        for s in 0..3 {
            hit_row(&mode_title(mode).replace(", ", "-"), s, a.hits.modes[mi][s]);
        }
    }
    for s in 0..3 {
        hit_row("total", s, a.hits.total[s]);
    }
    out
}

/// The scheme pairs as a markdown table under `header` (the statistic with `digits`).
fn pairwise_table(o: &mut String, header: &str, pairs: &[Pairwise], digits: usize) {
    let _ = writeln!(o, "{header}");
    let _ = writeln!(o, "|---|---|---|---|---|---|");
    for pw in pairs {
        let _ = writeln!(
            o,
            "| {} − {} | {:.3} | {:.digits$} | {} | {} | {:.2} |",
            SCHEMES[pw.a],
            SCHEMES[pw.b],
            pw.estimate,
            pw.statistic,
            fmt_p(pw.p),
            fmt_p(pw.p_holm),
            pw.effect
        );
    }
}

/// An ANOVA's effects as a markdown table, or why it was not computed.
fn anova_table(o: &mut String, anova: &Result<stats::RmAnova, StatsError>) {
    match anova {
        Ok(r) => {
            let _ = writeln!(o, "| effect | F | df | p | GG ε | p (GG) | partial η² |");
            let _ = writeln!(o, "|---|---|---|---|---|---|---|");
            for e in &r.effects {
                let _ = writeln!(
                    o,
                    "| {} | {:.3} | {}, {} | {} | {:.3} | {} | {:.3} |",
                    e.name,
                    e.f,
                    e.df,
                    e.df_error,
                    fmt_p(e.p),
                    e.gg_epsilon,
                    fmt_p(e.p_gg),
                    e.partial_eta_sq
                );
            }
        }
        Err(e) => {
            let _ = writeln!(o, "Not computed: {e}.");
        }
    }
}

/// The ANOVAs, post-hoc tests and the regression as CSV:
/// `analysis,metric,term,df,df_error,statistic,p,p_adjusted,effect,epsilon`.
pub fn tests_csv(a: &Analysis) -> String {
    let mut out =
        String::from("analysis,metric,term,df,df_error,statistic,p,p_adjusted,effect,epsilon\n");
    for ma in &a.anovas {
        for (label, anova) in [
            ("rm-anova", &ma.anova),
            ("rm-anova-scheme-totals", &ma.scheme_anova),
        ] {
            let Ok(r) = anova else { continue };
            for e in &r.effects {
                let _ = writeln!(
                    out,
                    "{label},{},{},{},{},{},{},{},{},{}",
                    ma.metric.name(),
                    e.name,
                    e.df,
                    e.df_error,
                    e.f,
                    e.p,
                    e.p_gg,
                    e.partial_eta_sq,
                    e.gg_epsilon
                );
            }
        }
        for pw in &ma.pairwise {
            let _ = writeln!(
                out,
                "paired-t,{},{} - {},{},,{},{},{},{},",
                ma.metric.name(),
                SCHEMES[pw.a],
                SCHEMES[pw.b],
                ma.scheme_subjects.saturating_sub(1),
                pw.statistic,
                pw.p,
                pw.p_holm,
                pw.effect
            );
        }
    }
    if let Ok(h) = &a.hit_regression {
        for (j, name) in h.model.names.iter().enumerate() {
            let w = h.model.wald(j);
            let _ = writeln!(
                out,
                "logistic-wald,hit,{name},1,,{},{},,{},",
                w.z,
                w.p,
                w.odds_ratio()
            );
        }
        for (name, lr) in &h.factors {
            let _ = writeln!(
                out,
                "logistic-lr,hit,{name},{},,{},{},,,",
                lr.df, lr.chi2, lr.p
            );
        }
        for pw in &h.pairwise {
            let _ = writeln!(
                out,
                "logistic-pairwise,hit,{} - {},1,,{},{},{},{},",
                SCHEMES[pw.a], SCHEMES[pw.b], pw.statistic, pw.p, pw.p_holm, pw.effect
            );
        }
    }
    out
}

/// The markdown report: the tables in the seed's layout, then the tests.
pub fn report_markdown(a: &Analysis, source: &str) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "# Study analysis of `{source}`\n");
    let _ = writeln!(
        o,
        "{} participants, {} runs, {} obstacles. Means and standard errors over participants \
         (each participant's value in a cell: the mean over its obstacles there in all its runs).\n",
        a.participants, a.runs, a.obstacles
    );
    let header = |o: &mut String, title: &str| {
        let _ = writeln!(o, "## {title}\n");
        let _ = writeln!(o, "| mode | | {} |", SCHEME_TITLES.join(" | "));
        let _ = writeln!(o, "|---|---|---|---|---|");
    };
    for t in &a.tables {
        header(&mut o, t.metric.title());
        let digits = if t.metric == Metric::PeakTorque { 3 } else { 2 };
        let mut rows: Vec<(String, &[TableCell; 3])> = MODES
            .iter()
            .zip(&t.modes)
            .map(|(&m, c)| (mode_title(m).to_string(), c))
            .collect();
        rows.push(("total".into(), &t.total));
        for (title, cells) in rows {
            let means: Vec<String> = cells
                .iter()
                .map(|c| fmt(c.stat.map(|s| s.mean), digits))
                .collect();
            let ses: Vec<String> = cells
                .iter()
                .map(|c| fmt(c.stat.map(|s| s.se), digits))
                .collect();
            let _ = writeln!(o, "| {title} | mean | {} |", means.join(" | "));
            let _ = writeln!(o, "| | S.E. | {} |", ses.join(" | "));
        }
        o.push('\n');
    }
    header(&mut o, "Obstacle hits (Table 3.5)");
    let mut hit_rows: Vec<(String, &[(usize, usize); 3])> = MODES
        .iter()
        .zip(&a.hits.modes)
        .map(|(&m, c)| (mode_title(m).to_string(), c))
        .collect();
    hit_rows.push(("total".into(), &a.hits.total));
    for (title, cells) in hit_rows {
        let counts: Vec<String> = cells.iter().map(|(h, n)| format!("{h}/{n}")).collect();
        let pct: Vec<String> = cells
            .iter()
            .map(|&(h, n)| {
                if n > 0 {
                    format!("{:.1} %", 100.0 * h as f64 / n as f64)
                } else {
                    "–".into()
                }
            })
            .collect();
        let _ = writeln!(o, "| {title} | hits | {} |", counts.join(" | "));
        let _ = writeln!(o, "| | % hit | {} |", pct.join(" | "));
    }
    o.push('\n');
    let _ = writeln!(
        o,
        "## Repeated-measures ANOVA (scheme × intent × grip, within subjects)\n"
    );
    for ma in &a.anovas {
        let _ = writeln!(o, "### {}\n", ma.metric.title());
        if !ma.left_out.is_empty() {
            let _ = writeln!(
                o,
                "{} participant(s) left out for a cell without the metric: {}.\n",
                ma.left_out.len(),
                ma.left_out.join(", ")
            );
        }
        anova_table(&mut o, &ma.anova);
        let _ = writeln!(
            o,
            "\nScheme alone, on each participant's scheme total (the mean over all its obstacles of a scheme; {} participant(s)):\n",
            ma.scheme_subjects
        );
        anova_table(&mut o, &ma.scheme_anova);
        if !ma.pairwise.is_empty() {
            let _ = writeln!(
                o,
                "\nPost-hoc (paired t on the same scheme totals, Holm over the 3 pairs):\n"
            );
            pairwise_table(
                &mut o,
                "| pair | difference | t | p | p (Holm) | d_z |",
                &ma.pairwise,
                3,
            );
        }
        o.push('\n');
    }
    let _ = writeln!(o, "## Logistic regression of the hits\n");
    match &a.hit_regression {
        Ok(h) => {
            let _ = writeln!(
                o,
                "hit ~ scheme + intent + grip over {} obstacles; deviance {:.2} (null {:.2}), \
                 McFadden R² {:.3}, {} Newton iterations{}.\n",
                h.model.n,
                h.model.deviance,
                h.model.null_deviance,
                h.model.mcfadden_r2(),
                h.model.iterations,
                if h.model.separation {
                    "; **separation**: some cell's fitted probability is 0 or 1, its Wald test is not meaningful"
                } else {
                    ""
                }
            );
            let _ = writeln!(
                o,
                "| term | log-odds | S.E. | z | p | odds ratio (95 % CI) |"
            );
            let _ = writeln!(o, "|---|---|---|---|---|---|");
            for (j, name) in h.model.names.iter().enumerate() {
                let w = h.model.wald(j);
                let (lo, hi) = w.odds_ratio_ci95();
                let _ = writeln!(
                    o,
                    "| {name} | {:.3} | {:.3} | {:.2} | {} | {:.2} ({:.2}-{:.2}) |",
                    w.estimate,
                    w.se,
                    w.z,
                    fmt_p(w.p),
                    w.odds_ratio(),
                    lo,
                    hi
                );
            }
            let _ = writeln!(o, "\n| factor | χ² | df | p (likelihood ratio) |");
            let _ = writeln!(o, "|---|---|---|---|");
            for (name, lr) in &h.factors {
                let _ = writeln!(
                    o,
                    "| {name} | {:.3} | {} | {} |",
                    lr.chi2,
                    lr.df,
                    fmt_p(lr.p)
                );
            }
            o.push('\n');
            pairwise_table(
                &mut o,
                "| pair | log-odds difference | z | p | p (Holm) | odds ratio |",
                &h.pairwise,
                2,
            );
        }
        Err(e) => {
            let _ = writeln!(o, "Not fitted: {e}.");
        }
    }
    o
}
