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
    ///
    /// `inline(always)` here and below: with plain `#[inline]` the compiler left these as
    /// calls returning arrays through memory; forcing them took the N = 10 / k = 15 update
    /// from 10.4 to 9.6 µs (docs/nmpc.md §7).
    #[inline(always)]
    pub fn at(&self, t: f64) -> ([f64; C], [f64; C]) {
        let (j, f) = self.segment(t);
        let (f2, f3) = (f * f, f * f * f);
        let v = self.combine(j, hermite_basis(f, f2, f3));
        let r = self.combine(
            j,
            [
                6.0 * f2 - 6.0 * f,
                3.0 * f2 - 4.0 * f + 1.0,
                6.0 * f - 6.0 * f2,
                3.0 * f2 - 2.0 * f,
            ],
        );
        let mut rate = [0.0; C];
        for c in 0..C {
            rate[c] = r[c] * self.inv_dt;
        }
        (v, rate)
    }

    /// The values of [`Self::at`] alone (the same numbers, without the rates' work).
    #[inline(always)]
    pub fn values_at(&self, t: f64) -> [f64; C] {
        let (j, f) = self.segment(t);
        let (f2, f3) = (f * f, f * f * f);
        self.combine(j, hermite_basis(f, f2, f3))
    }

    /// Segment `j` (rows `j`, `j + 1`) and the fraction `f ∈ [0, 1]` of `t` in it.
    #[inline(always)]
    fn segment(&self, t: f64) -> (usize, f64) {
        let last = (self.len - 1) as f64;
        let s = ((t - self.t0) * self.inv_dt).clamp(0.0, last);
        // `s` is finite and in [0, len-1]; the cast truncates towards zero.
        let j = (s as usize).min(self.len - 2);
        (j, s - j as f64)
    }

    /// `w_0 a + w_1 m_a + w_2 b + w_3 m_b` per channel on segment `j`.
    #[inline(always)]
    fn combine(&self, j: usize, w: [f64; 4]) -> [f64; C] {
        let (a, b) = (&self.rows[j], &self.rows[j + 1]);
        let (ma, mb) = (&self.tangents[j], &self.tangents[j + 1]);
        let mut out = [0.0; C];
        for c in 0..C {
            out[c] = w[0] * a[c] + w[1] * ma[c] + w[2] * b[c] + w[3] * mb[c];
        }
        out
    }
}

/// The cubic Hermite basis `(h00, h10, h01, h11)` at `f` (with `f2 = f²`, `f3 = f³`).
#[inline(always)]
fn hermite_basis(f: f64, f2: f64, f3: f64) -> [f64; 4] {
    [
        2.0 * f3 - 3.0 * f2 + 1.0,
        f3 - 2.0 * f2 + f,
        3.0 * f2 - 2.0 * f3,
        f3 - f2,
    ]
}
