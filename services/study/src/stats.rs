//! The statistics of seed §3.2.6 (docs/study.md "Statistics"): repeated-measures ANOVA over
//! within-subject factors with the Greenhouse-Geisser ε, paired t-tests, Holm's sequential
//! Bonferroni adjustment, and binary logistic regression with Wald and likelihood-ratio tests.
//!
//! The distributions (F, Student's t, the normal, χ²) are statrs'; the sums of squares,
//! the Newton iterations and the linear algebra (nalgebra) are here. Each function refuses
//! input it cannot analyse ([`StatsError`]) instead of returning NaN.

use nalgebra::{DMatrix, DVector};
use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor, Normal, StudentsT};

/// Why an analysis could not be done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    /// Too few observations for the test.
    #[error("{what}: {n} observations, at least {need} needed")]
    TooFew {
        /// The analysis.
        what: String,
        /// Observations given.
        n: usize,
        /// Observations needed.
        need: usize,
    },
    /// The data's shape does not fit the design.
    #[error("{what}: {reason}")]
    Shape {
        /// The analysis.
        what: String,
        /// What does not fit.
        reason: String,
    },
    /// A NaN or an infinity in the data.
    #[error("{what}: observation {index} is not finite ({value})")]
    NotFinite {
        /// The analysis.
        what: String,
        /// The observation's index.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// No variance to test against (all differences equal, a singular design).
    #[error("{what}: {reason}")]
    Degenerate {
        /// The analysis.
        what: String,
        /// Why.
        reason: String,
    },
}

fn check_finite(what: &str, xs: &[f64]) -> Result<(), StatsError> {
    match xs.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(StatsError::NotFinite {
            what: what.into(),
            index,
            value: xs[index],
        }),
        None => Ok(()),
    }
}

/// The upper tail P(F > f) of F(d1, d2).
fn f_sf(f: f64, d1: f64, d2: f64) -> Option<f64> {
    FisherSnedecor::new(d1, d2).ok().map(|d| d.sf(f))
}

/// The two-sided p of a t statistic with `df` degrees of freedom.
fn t_two_sided(t: f64, df: f64) -> Option<f64> {
    StudentsT::new(0.0, 1.0, df)
        .ok()
        .map(|d| (2.0 * d.sf(t.abs())).min(1.0))
}

/// The two-sided p of a standard normal statistic.
fn z_two_sided(z: f64) -> f64 {
    (2.0 * Normal::standard().sf(z.abs())).min(1.0)
}

/// The mean, the standard error of the mean (sample s.d. / √n) and n.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanSe {
    /// The mean.
    pub mean: f64,
    /// The standard error (NaN for n = 1: no spread to estimate).
    pub se: f64,
    /// Observations.
    pub n: usize,
}

/// [`MeanSe`] of `xs`; `None` for no observations.
pub fn mean_se(xs: &[f64]) -> Option<MeanSe> {
    let n = xs.len();
    if n == 0 {
        return None;
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let se = if n > 1 {
        let ss: f64 = xs.iter().map(|x| (x - mean).powi(2)).sum();
        (ss / (n - 1) as f64).sqrt() / (n as f64).sqrt()
    } else {
        f64::NAN
    };
    Some(MeanSe { mean, se, n })
}

/// Holm's sequential Bonferroni adjustment (Holm 1979): the adjusted p-values, in the order
/// given. The smallest p is multiplied by m, the next by m − 1, …, made monotone and capped
/// at 1; an adjusted p below α rejects at family-wise level α.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut adjusted = vec![0.0; m];
    let mut running = 0.0f64;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * p[i]).min(1.0));
        adjusted[i] = running;
    }
    adjusted
}

/// A paired t-test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairedT {
    /// Mean of the differences a − b.
    pub mean_difference: f64,
    /// t.
    pub t: f64,
    /// Degrees of freedom (pairs − 1).
    pub df: f64,
    /// Two-sided p.
    pub p: f64,
    /// Cohen's d_z: the mean difference over the differences' s.d.
    pub cohen_dz: f64,
}

/// The paired t-test of `a` against `b` (same subjects, same order).
pub fn paired_t(a: &[f64], b: &[f64]) -> Result<PairedT, StatsError> {
    let what = "paired t-test";
    if a.len() != b.len() {
        return Err(StatsError::Shape {
            what: what.into(),
            reason: format!("{} against {} observations", a.len(), b.len()),
        });
    }
    check_finite(what, a)?;
    check_finite(what, b)?;
    if a.len() < 2 {
        return Err(StatsError::TooFew {
            what: what.into(),
            n: a.len(),
            need: 2,
        });
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    if sd == 0.0 {
        return Err(StatsError::Degenerate {
            what: what.into(),
            reason: "every pair differs by the same amount: no variance".into(),
        });
    }
    let t = mean / (sd / n.sqrt());
    let df = n - 1.0;
    let p = t_two_sided(t, df).ok_or_else(|| StatsError::Degenerate {
        what: what.into(),
        reason: format!("no t distribution with {df} degrees of freedom"),
    })?;
    Ok(PairedT {
        mean_difference: mean,
        t,
        df,
        p,
        cohen_dz: mean / sd,
    })
}

/// One effect of a repeated-measures ANOVA.
#[derive(Debug, Clone, PartialEq)]
pub struct AnovaEffect {
    /// The factors of the effect, `scheme` or `scheme:intent`.
    pub name: String,
    /// Sum of squares of the effect.
    pub ss: f64,
    /// Its degrees of freedom.
    pub df: f64,
    /// Sum of squares of its error term (the effect × subject interaction).
    pub ss_error: f64,
    /// The error term's degrees of freedom.
    pub df_error: f64,
    /// F.
    pub f: f64,
    /// p (sphericity assumed).
    pub p: f64,
    /// Greenhouse-Geisser ε (1 for a one-degree-of-freedom effect).
    pub gg_epsilon: f64,
    /// p with both degrees of freedom multiplied by ε.
    pub p_gg: f64,
    /// Partial η²: SS / (SS + SS_error).
    pub partial_eta_sq: f64,
}

/// A repeated-measures ANOVA: every effect and interaction of the within-subject factors.
#[derive(Debug, Clone, PartialEq)]
pub struct RmAnova {
    /// Subjects.
    pub subjects: usize,
    /// Effects in the order: main effects, then two-way interactions, …, each group in the
    /// factors' order (A, B, C, A:B, A:C, B:C, A:B:C).
    pub effects: Vec<AnovaEffect>,
}

/// Orthonormal Helmert contrasts of `l` levels: l × (l − 1).
fn helmert(l: usize) -> DMatrix<f64> {
    let mut h = DMatrix::zeros(l, l.saturating_sub(1));
    for j in 1..l {
        let norm = ((j * (j + 1)) as f64).sqrt();
        for i in 0..j {
            h[(i, j - 1)] = 1.0 / norm;
        }
        h[(j, j - 1)] = -(j as f64) / norm;
    }
    h
}

/// The repeated-measures ANOVA of a fully within-subject design: `levels[i]` levels of
/// factor `names[i]`; `data[s]` the subject's one value per cell, cells in row-major order
/// (the first factor varies slowest). Subjects with a missing cell must be left out by the
/// caller (the design must be balanced).
pub fn rm_anova(
    names: &[&str],
    levels: &[usize],
    data: &[Vec<f64>],
) -> Result<RmAnova, StatsError> {
    let what = "repeated-measures ANOVA";
    let k = levels.len();
    if k == 0 || names.len() != k || k > 6 {
        return Err(StatsError::Shape {
            what: what.into(),
            reason: format!(
                "{} factor names for {k} factors (1 to 6 factors)",
                names.len()
            ),
        });
    }
    if let Some(i) = levels.iter().position(|&l| l < 2) {
        return Err(StatsError::Shape {
            what: what.into(),
            reason: format!(
                "factor {} has {} level(s), at least 2 needed",
                names[i], levels[i]
            ),
        });
    }
    let cells: usize = levels.iter().product();
    let n = data.len();
    if n < 2 {
        return Err(StatsError::TooFew {
            what: what.into(),
            n,
            need: 2,
        });
    }
    for (s, row) in data.iter().enumerate() {
        if row.len() != cells {
            return Err(StatsError::Shape {
                what: what.into(),
                reason: format!(
                    "subject {s} has {} values, the design {cells} cells",
                    row.len()
                ),
            });
        }
        check_finite(&format!("{what}, subject {s}"), row)?;
    }
    // Each cell's levels (first factor slowest).
    let cell_levels: Vec<Vec<usize>> = (0..cells)
        .map(|mut c| {
            let mut lv = vec![0; k];
            for i in (0..k).rev() {
                lv[i] = c % levels[i];
                c /= levels[i];
            }
            lv
        })
        .collect();
    let total = (n * cells) as f64;
    let grand = data.iter().flatten().sum::<f64>() / total;
    // M(V): Σ over V's marginal cells of count · (mean − grand)², V a subset of the factors
    // (bits 0..k) and the subject (bit k).
    let marginal = |v: u32| -> f64 {
        let radix: Vec<usize> = (0..=k)
            .filter(|&i| v & (1 << i) != 0)
            .map(|i| if i == k { n } else { levels[i] })
            .collect();
        let size: usize = radix.iter().product();
        let mut sum = vec![0.0; size];
        let mut count = vec![0usize; size];
        for (s, row) in data.iter().enumerate() {
            for (c, &y) in row.iter().enumerate() {
                let mut key = 0;
                for i in (0..=k).filter(|&i| v & (1 << i) != 0) {
                    let (lv, r) = if i == k {
                        (s, n)
                    } else {
                        (cell_levels[c][i], levels[i])
                    };
                    key = key * r + lv;
                }
                sum[key] += y;
                count[key] += 1;
            }
        }
        sum.iter()
            .zip(&count)
            .map(|(s, &c)| c as f64 * (s / c as f64 - grand).powi(2))
            .sum()
    };
    let mut m_cache = std::collections::HashMap::new();
    let mut m = |v: u32| {
        *m_cache
            .entry(v)
            .or_insert_with(|| if v == 0 { 0.0 } else { marginal(v) })
    };
    // SS of exactly the interaction of the items in `e`: inclusion-exclusion over subsets.
    let mut ss_of = |e: u32| -> f64 {
        let mut ss = 0.0;
        let mut u = e;
        loop {
            let sign = if (e.count_ones() - u.count_ones()).is_multiple_of(2) {
                1.0
            } else {
                -1.0
            };
            ss += sign * m(u);
            if u == 0 {
                break;
            }
            u = (u - 1) & e;
        }
        ss
    };
    // The cells' covariance across subjects, for ε.
    let y = DMatrix::from_fn(n, cells, |s, c| data[s][c]);
    let means = y.row_mean();
    let centred = DMatrix::from_fn(n, cells, |s, c| y[(s, c)] - means[c]);
    let cov = centred.transpose() * &centred / (n as f64 - 1.0);
    let mut effects: Vec<u32> = (1..(1u32 << k)).collect();
    effects.sort_by_key(|e| (e.count_ones(), std::cmp::Reverse(e.reverse_bits())));
    let mut out = Vec::new();
    for e in effects {
        let ss = ss_of(e);
        let ss_error = ss_of(e | (1 << k));
        let df: f64 = (0..k)
            .filter(|&i| e & (1 << i) != 0)
            .map(|i| (levels[i] - 1) as f64)
            .product();
        let df_error = df * (n as f64 - 1.0);
        let name = (0..k)
            .filter(|&i| e & (1 << i) != 0)
            .map(|i| names[i])
            .collect::<Vec<_>>()
            .join(":");
        if ss_error <= 0.0 {
            return Err(StatsError::Degenerate {
                what: what.into(),
                reason: format!("effect {name} has no error variance (every subject alike)"),
            });
        }
        let f = (ss / df) / (ss_error / df_error);
        let p = f_sf(f, df, df_error).unwrap_or(f64::NAN);
        // Greenhouse-Geisser: the effect's orthonormal contrasts (Kronecker product of the
        // factors' Helmert contrasts, the other factors averaged).
        let mut c = DMatrix::from_element(1, 1, 1.0);
        for (i, &l) in levels.iter().enumerate() {
            let part = if e & (1 << i) != 0 {
                helmert(l)
            } else {
                DMatrix::from_element(l, 1, 1.0 / (l as f64).sqrt())
            };
            c = c.kronecker(&part);
        }
        let sigma = c.transpose() * &cov * &c;
        let tr = sigma.trace();
        let tr2 = (&sigma * &sigma).trace();
        let gg = if df > 1.0 && tr2 > 0.0 {
            (tr * tr / (df * tr2)).clamp(1.0 / df, 1.0)
        } else {
            1.0
        };
        let p_gg = f_sf(f, df * gg, df_error * gg).unwrap_or(f64::NAN);
        out.push(AnovaEffect {
            name,
            ss,
            df,
            ss_error,
            df_error,
            f,
            p,
            gg_epsilon: gg,
            p_gg,
            partial_eta_sq: ss / (ss + ss_error),
        });
    }
    Ok(RmAnova {
        subjects: n,
        effects: out,
    })
}

/// A fitted binary logistic regression.
#[derive(Debug, Clone, PartialEq)]
pub struct Logistic {
    /// The predictors' names (the intercept first).
    pub names: Vec<String>,
    /// Coefficients (log-odds).
    pub beta: Vec<f64>,
    /// Their covariance (the inverse Fisher information at the estimate).
    pub cov: DMatrix<f64>,
    /// −2 log-likelihood of the fit.
    pub deviance: f64,
    /// −2 log-likelihood of the intercept-only model.
    pub null_deviance: f64,
    /// Observations.
    pub n: usize,
    /// Newton iterations used.
    pub iterations: usize,
    /// Whether some fitted probability is 0 or 1 to 1e-8 (complete or quasi-complete
    /// separation: the coefficient concerned and its Wald test are not meaningful, the
    /// likelihood-ratio tests still are).
    pub separation: bool,
}

/// One coefficient's Wald test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wald {
    /// The estimate (log-odds, or a difference of them).
    pub estimate: f64,
    /// Its standard error.
    pub se: f64,
    /// z = estimate / se.
    pub z: f64,
    /// Two-sided p.
    pub p: f64,
}

impl Wald {
    /// The odds ratio exp(estimate).
    pub fn odds_ratio(&self) -> f64 {
        self.estimate.exp()
    }

    /// The 95 % Wald interval of the odds ratio.
    pub fn odds_ratio_ci95(&self) -> (f64, f64) {
        let q = 1.959_963_984_540_054;
        (
            (self.estimate - q * self.se).exp(),
            (self.estimate + q * self.se).exp(),
        )
    }
}

fn deviance_of(y: &[bool], mu: &DVector<f64>) -> f64 {
    y.iter()
        .zip(mu.iter())
        .map(|(&yi, &m)| {
            let p = if yi { m } else { 1.0 - m };
            -2.0 * p.max(f64::MIN_POSITIVE).ln()
        })
        .sum()
}

fn sigmoid(eta: f64) -> f64 {
    if eta >= 0.0 {
        1.0 / (1.0 + (-eta).exp())
    } else {
        let e = eta.exp();
        e / (1.0 + e)
    }
}

/// Fits P(y) = 1 / (1 + exp(−x·β)) by Newton-Raphson (iteratively reweighted least squares)
/// with step halving; `x` is n × p and must contain the intercept column if one is wanted.
pub fn logistic(x: &DMatrix<f64>, y: &[bool], names: &[&str]) -> Result<Logistic, StatsError> {
    let what = "logistic regression";
    let (n, p) = x.shape();
    if y.len() != n || names.len() != p {
        return Err(StatsError::Shape {
            what: what.into(),
            reason: format!(
                "{n} rows, {} outcomes, {p} columns, {} names",
                y.len(),
                names.len()
            ),
        });
    }
    check_finite(what, x.as_slice())?;
    if n <= p {
        return Err(StatsError::TooFew {
            what: what.into(),
            n,
            need: p + 1,
        });
    }
    let hits = y.iter().filter(|&&b| b).count();
    if hits == 0 || hits == n {
        return Err(StatsError::Degenerate {
            what: what.into(),
            reason: format!("{hits} of {n} outcomes are 1: nothing to explain"),
        });
    }
    let rate = hits as f64 / n as f64;
    let null_deviance = -2.0 * (hits as f64 * rate.ln() + (n - hits) as f64 * (1.0 - rate).ln());
    let yv = DVector::from_iterator(n, y.iter().map(|&b| f64::from(u8::from(b))));
    let mut beta = DVector::zeros(p);
    let mu_of = |b: &DVector<f64>| (x * b).map(sigmoid);
    let mut mu = mu_of(&beta);
    let mut dev = deviance_of(y, &mu);
    let singular = || StatsError::Degenerate {
        what: what.into(),
        reason: "the design's columns are linearly dependent (X'WX is singular)".into(),
    };
    let mut iterations = 0;
    let info_of = |mu: &DVector<f64>| {
        let w = mu.map(|m| (m * (1.0 - m)).max(1e-12));
        let xw = DMatrix::from_fn(n, p, |i, j| x[(i, j)] * w[i]);
        x.transpose() * xw
    };
    for it in 1..=100 {
        iterations = it;
        let info = info_of(&mu);
        let score = x.transpose() * (&yv - &mu);
        let step = info.clone().cholesky().ok_or_else(singular)?.solve(&score);
        let mut t = 1.0;
        let (mut next, mut next_mu, mut next_dev);
        loop {
            next = &beta + &step * t;
            next_mu = mu_of(&next);
            next_dev = deviance_of(y, &next_mu);
            if next_dev <= dev + 1e-12 || t < 1e-6 {
                break;
            }
            t *= 0.5;
        }
        let change = dev - next_dev;
        beta = next;
        mu = next_mu;
        dev = next_dev;
        if change.abs() < 1e-10 * (dev.abs() + 0.1) {
            break;
        }
    }
    let cov = info_of(&mu).try_inverse().ok_or_else(singular)?;
    let separation = mu.iter().any(|&m| !(1e-8..=1.0 - 1e-8).contains(&m));
    Ok(Logistic {
        names: names.iter().map(|s| s.to_string()).collect(),
        beta: beta.iter().copied().collect(),
        cov,
        deviance: dev,
        null_deviance,
        n,
        iterations,
        separation,
    })
}

impl Logistic {
    /// The Wald test of coefficient `j`.
    pub fn wald(&self, j: usize) -> Wald {
        let mut c = vec![0.0; self.beta.len()];
        if let Some(x) = c.get_mut(j) {
            *x = 1.0;
        }
        self.contrast(&c)
    }

    /// The Wald test of the linear combination c·β (e.g. the difference of two dummies).
    pub fn contrast(&self, c: &[f64]) -> Wald {
        let cv = DVector::from_iterator(
            self.beta.len(),
            (0..self.beta.len()).map(|i| c.get(i).copied().unwrap_or(0.0)),
        );
        let estimate: f64 = cv.iter().zip(&self.beta).map(|(a, b)| a * b).sum();
        let var = (cv.transpose() * &self.cov * &cv)[(0, 0)];
        let se = var.max(0.0).sqrt();
        let z = estimate / se;
        Wald {
            estimate,
            se,
            z,
            p: z_two_sided(z),
        }
    }

    /// Akaike's information criterion: deviance + 2 p.
    pub fn aic(&self) -> f64 {
        self.deviance + 2.0 * self.beta.len() as f64
    }

    /// McFadden's pseudo-R²: 1 − deviance / null deviance.
    pub fn mcfadden_r2(&self) -> f64 {
        1.0 - self.deviance / self.null_deviance
    }
}

/// A likelihood-ratio test of a reduced model nested in a full one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LikelihoodRatio {
    /// χ² = deviance(reduced) − deviance(full).
    pub chi2: f64,
    /// Degrees of freedom: the parameters dropped.
    pub df: f64,
    /// p.
    pub p: f64,
}

/// The likelihood-ratio test of `reduced` against `full` (same data).
pub fn likelihood_ratio(
    full: &Logistic,
    reduced: &Logistic,
) -> Result<LikelihoodRatio, StatsError> {
    let df = full.beta.len() as f64 - reduced.beta.len() as f64;
    if full.n != reduced.n || df < 1.0 {
        return Err(StatsError::Shape {
            what: "likelihood-ratio test".into(),
            reason: format!(
                "models of {} and {} observations with {} and {} parameters are not nested",
                full.n,
                reduced.n,
                full.beta.len(),
                reduced.beta.len()
            ),
        });
    }
    let chi2 = (reduced.deviance - full.deviance).max(0.0);
    let p = ChiSquared::new(df).map_or(f64::NAN, |d| d.sf(chi2));
    Ok(LikelihoodRatio { chi2, df, p })
}
