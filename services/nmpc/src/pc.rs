//! Polynomial chaos over the driver's `(B_H, K_H)` (seed Eq. 2.13-2.14, docs/nmpc.md §5).
//!
//! `Z_H = Z̄_H + diag(σ_B, σ_K) ξ`, `ξ = (ξ_B, ξ_K) ~ N(0, I)`. Basis: normalised
//! probabilists' Hermite polynomials `Ψ_α(ξ) = He_{α₁}(ξ_B) He_{α₂}(ξ_K) / √(α₁! α₂!)` of
//! total degree `|α| ≤ p` (`L = 6` at `p = 2`, `10` at `p = 3`; the seed's
//! `L = (n+m)!/(n! m!)`). Projection (pseudo-spectral) by tensor Gauss-Hermite quadrature
//! with `p + 1` points per dimension: `c_k = Σ_q w_q y(ξ_q) Ψ_k(ξ_q)`; mean `= c_0`,
//! variance `= Σ_{k≥1} c_k²`.

/// Largest number of basis terms supported (order 3 in two variables).
pub const MAX_TERMS: usize = 10;

/// A PC rule: nodes, weights and the projection matrix `P_{kq} = w_q Ψ_k(ξ_q)`.
#[derive(Debug, Clone, PartialEq)]
pub struct PcRule<const Q: usize> {
    /// Quadrature nodes `ξ_q = (ξ_B, ξ_K)`.
    pub nodes: [[f64; 2]; Q],
    /// Quadrature weights (sum to 1).
    pub weights: [f64; Q],
    /// Number of basis terms `L`.
    pub terms: usize,
    /// Multi-indices `(α₁, α₂)` of the basis, graded order.
    pub indices: [[usize; 2]; MAX_TERMS],
    /// `P_{kq} = w_q Ψ_k(ξ_q)` for `k < terms`.
    pub projection: [[f64; Q]; MAX_TERMS],
    /// `G = PᵀP`: `E[y z] ≈ yᵀ G z` for node vectors `y`, `z` (exact for the projected
    /// polynomials).
    pub gram: [[f64; Q]; Q],
}

/// Probabilists' Hermite polynomial `He_n(x)`, `n ≤ 3`.
pub fn hermite(n: usize, x: f64) -> f64 {
    match n {
        0 => 1.0,
        1 => x,
        2 => x * x - 1.0,
        _ => x * x * x - 3.0 * x,
    }
}

/// One-dimensional Gauss-Hermite rule (probabilists', weight `e^{−x²/2}/√(2π)`) with `m`
/// points, `m ∈ {1, 3, 4}`; exact for polynomials of degree `2m − 1`.
fn gauss_hermite_1d(m: usize) -> ([f64; 4], [f64; 4]) {
    let s6 = 6f64.sqrt();
    match m {
        1 => ([0.0; 4], [1.0, 0.0, 0.0, 0.0]),
        3 => {
            let a = 3f64.sqrt();
            ([-a, 0.0, a, 0.0], [1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0, 0.0])
        }
        _ => {
            let (a, b) = ((3.0 - s6).sqrt(), (3.0 + s6).sqrt());
            let (wa, wb) = ((3.0 + s6) / 12.0, (3.0 - s6) / 12.0);
            ([-b, -a, a, b], [wb, wa, wa, wb])
        }
    }
}

fn factorial(n: usize) -> f64 {
    (1..=n).map(|k| k as f64).product()
}

impl<const Q: usize> PcRule<Q> {
    /// The rule with `Q = m²` tensor nodes: `Q = 1` (the nominal problem: one node at
    /// `ξ = 0`, order 0), `Q = 9` (order 2) or `Q = 16` (order 3). `None` for any other `Q`.
    pub fn new() -> Option<Self> {
        let (m, order) = match Q {
            1 => (1, 0),
            9 => (3, 2),
            16 => (4, 3),
            _ => return None,
        };
        let (x, w) = gauss_hermite_1d(m);
        let mut nodes = [[0.0; 2]; Q];
        let mut weights = [0.0; Q];
        for i in 0..m {
            for j in 0..m {
                nodes[i * m + j] = [x[i], x[j]];
                weights[i * m + j] = w[i] * w[j];
            }
        }
        let mut indices = [[0usize; 2]; MAX_TERMS];
        let mut terms = 0;
        for deg in 0..=order {
            for a1 in (0..=deg).rev() {
                indices[terms] = [a1, deg - a1];
                terms += 1;
            }
        }
        let mut projection = [[0.0; Q]; MAX_TERMS];
        for (k, idx) in indices.iter().enumerate().take(terms) {
            let norm = (factorial(idx[0]) * factorial(idx[1])).sqrt();
            for q in 0..Q {
                projection[k][q] =
                    weights[q] * hermite(idx[0], nodes[q][0]) * hermite(idx[1], nodes[q][1]) / norm;
            }
        }
        let mut gram = [[0.0; Q]; Q];
        for a in 0..Q {
            for b in 0..Q {
                gram[a][b] = (0..terms)
                    .map(|k| projection[k][a] * projection[k][b])
                    .sum();
            }
        }
        Some(Self {
            nodes,
            weights,
            terms,
            indices,
            projection,
            gram,
        })
    }

    /// PC coefficients `c_k` of the node values `y` (only the first `terms` are set).
    pub fn coefficients(&self, y: &[f64; Q]) -> [f64; MAX_TERMS] {
        let mut c = [0.0; MAX_TERMS];
        for (k, ck) in c.iter_mut().enumerate().take(self.terms) {
            *ck = (0..Q).map(|q| self.projection[k][q] * y[q]).sum();
        }
        c
    }

    /// `(mean, variance) = (c_0, Σ_{k≥1} c_k²)` of the node values `y`.
    pub fn moments(&self, y: &[f64; Q]) -> (f64, f64) {
        let c = self.coefficients(y);
        (c[0], c[1..self.terms].iter().map(|v| v * v).sum())
    }
}
