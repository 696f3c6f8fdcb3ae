//! The reference data the statistics tests share: the 3-factor within-subject data set of
//! tests/stats.rs (8 subjects × 12 cells, R's ez / statsmodels' AnovaRM reference), listed in
//! blocks of 8 subjects with D slowest, then A, then B.

/// The dependent variable, 96 values.
pub const DV: [f64; 96] = [
    7., 3., 6., 6., 5., 8., 6., 7., 7., 11., 9., 11., 10., 10., 11., 11., 8., 14., 10., 11., 12.,
    10., 11., 12., 16., 7., 11., 9., 10., 11., 8., 8., 16., 10., 13., 10., 10., 14., 11., 12., 24.,
    29., 10., 22., 25., 28., 22., 24., 1., 3., 5., 8., 3., 5., 6., 8., 9., 18., 19., 1., 12., 15.,
    2., 3., 3., 4., 13., 21., 2., 11., 18., 2., 12., 7., 12., 3., 19., 1., 4., 13., 13., 14., 3.,
    4., 8., 19., 21., 2., 4., 9., 12., 2., 5., 8., 2., 4.,
];
