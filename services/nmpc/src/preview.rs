//! Time tables of the exogenous signals over the horizon (the problem's parameters `p`).
//!
//! Interpolation is cubic Hermite with central-difference tangents, so values *and rates*
//! are continuous in `t`. This matters: the prediction's stage times `t + kΔτ` fall on the
//! table's knots, and C/GMRES differentiates `F` in `t` by a forward difference with
//! `h = 1e-8`. With piecewise-linear values the rates jump at the knots, and a perturbed
//! time straddling a knot by round-off turned a rate jump Δ into a `Δ/h` term in the GMRES
//! right-hand side (closed-loop divergence as soon as the intent curved).

/// `C` channels sampled at `t0 + j·dt`, `j < len`, cubic-Hermite interpolated; held outside.
#[derive(Debug, Clone, PartialEq)]
pub struct Table<const C: usize> {
    t0: f64,
    dt: f64,
    inv_dt: f64,
    len: usize,
    rows: Vec<[f64; C]>,
    /// Tangents `dt · dv/dt` at the knots (central differences, one-sided at the ends).
    tangents: Vec<[f64; C]>,
}

impl<const C: usize> Table<C> {
    /// A table of `capacity ≥ 2` rows at spacing `dt`, initially constant `value`.
    pub(crate) fn new(capacity: usize, dt: f64, value: [f64; C]) -> Self {
        let cap = capacity.max(2);
        Self {
            t0: 0.0,
            dt,
            inv_dt: 1.0 / dt,
            len: cap,
            rows: vec![value; cap],
            tangents: vec![[0.0; C]; cap],
        }
    }

    fn update_tangents(&mut self) {
        let n = self.rows.len();
        for j in 0..n {
            let (a, b, scale) = match j {
                0 => (0, 1, 1.0),
                _ if j == n - 1 => (n - 2, n - 1, 1.0),
                _ => (j - 1, j + 1, 0.5),
            };
            for c in 0..C {
                self.tangents[j][c] = scale * (self.rows[b][c] - self.rows[a][c]);
            }
        }
    }

    /// Rows the table can hold.
    pub fn capacity(&self) -> usize {
        self.rows.len()
    }

    /// Time of the first row.
    pub fn start(&self) -> f64 {
        self.t0
    }

    /// Refills the table from `f(t_j)` at `t_j = t0 + j·dt` for every row (`f` is called
    /// twice per row and must be deterministic). Leaves the table unchanged and returns
    /// `false` if any value is non-finite. Does not allocate.
    pub(crate) fn fill_with(&mut self, t0: f64, mut f: impl FnMut(f64) -> [f64; C]) -> bool {
        if !t0.is_finite() {
            return false;
        }
        // First pass only checks, so a rejected call leaves the table as it was.
        let len = self.rows.len();
        for j in 0..len {
            if !f(t0 + j as f64 * self.dt).iter().all(|x| x.is_finite()) {
                return false;
            }
        }
        for j in 0..len {
            self.rows[j] = f(t0 + j as f64 * self.dt);
        }
        self.t0 = t0;
        self.len = len;
        self.update_tangents();
        true
    }

    /// Refills from samples: channel `c` of row `j` is `samples[c][j]`; a channel shorter
    /// than the table is held at its last value. Rejects (returns `false`, unchanged) empty
    /// or non-finite samples.
    pub(crate) fn fill_from(&mut self, t0: f64, samples: [&[f64]; C]) -> bool {
        if !t0.is_finite()
            || samples
                .iter()
                .any(|s| s.is_empty() || !s.iter().all(|x| x.is_finite()))
        {
            return false;
        }
        for j in 0..self.rows.len() {
            for c in 0..C {
                let s = samples[c];
                self.rows[j][c] = s[j.min(s.len() - 1)];
            }
        }
        self.t0 = t0;
        self.len = self.rows.len();
        self.update_tangents();
        true
    }

    /// Values and rates at `t` (cubic Hermite, C¹ in `t`).
    #[inline]
    pub fn at(&self, t: f64) -> ([f64; C], [f64; C]) {
        let last = (self.len - 1) as f64;
        let s = ((t - self.t0) * self.inv_dt).clamp(0.0, last);
        // `s` is finite and in [0, len-1]; the cast truncates towards zero.
        let j = (s as usize).min(self.len - 2);
        let f = s - j as f64;
        let (f2, f3) = (f * f, f * f * f);
        let (h00, h10, h01, h11) = (
            2.0 * f3 - 3.0 * f2 + 1.0,
            f3 - 2.0 * f2 + f,
            3.0 * f2 - 2.0 * f3,
            f3 - f2,
        );
        let (d00, d10, d01, d11) = (
            6.0 * f2 - 6.0 * f,
            3.0 * f2 - 4.0 * f + 1.0,
            6.0 * f - 6.0 * f2,
            3.0 * f2 - 2.0 * f,
        );
        let (a, b) = (&self.rows[j], &self.rows[j + 1]);
        let (ma, mb) = (&self.tangents[j], &self.tangents[j + 1]);
        let mut v = [0.0; C];
        let mut r = [0.0; C];
        for c in 0..C {
            v[c] = h00 * a[c] + h10 * ma[c] + h01 * b[c] + h11 * mb[c];
            r[c] = (d00 * a[c] + d10 * ma[c] + d01 * b[c] + d11 * mb[c]) * self.inv_dt;
        }
        (v, r)
    }
}
