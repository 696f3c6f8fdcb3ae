//! Allocation-free restarted-free GMRES core: Arnoldi with modified Gram-Schmidt and Givens
//! rotations on plain slices (seed Alg. 1, "Forward-Difference GMRES").
//!
//! The matrix is only accessed through a caller-supplied product `v ↦ A v`; in C/GMRES that is
//! the forward difference `D_h F(x + hẋ, U, t + h : 0, v, 0)` of seed Eq. 2.23c.

/// Dot product with four independent accumulators (vectorises at these sizes).
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let (ac, ar) = a.as_chunks::<4>();
    let (bc, br) = b.as_chunks::<4>();
    let mut s = [0.0f64; 4];
    for (x, y) in ac.iter().zip(bc.iter()) {
        s[0] += x[0] * y[0];
        s[1] += x[1] * y[1];
        s[2] += x[2] * y[2];
        s[3] += x[3] * y[3];
    }
    let mut tail = 0.0;
    for (x, y) in ar.iter().zip(br.iter()) {
        tail += x * y;
    }
    (s[0] + s[2]) + (s[1] + s[3]) + tail
}

/// Euclidean norm.
#[inline]
pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// `y ← y + α x`.
#[inline]
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x.iter()) {
        *yi += alpha * xi;
    }
}

/// `y ← y + α x`, then `dot(y, z)` with the summation of [`dot`], in one sweep (all three of
/// length `y.len()`, else the shortest).
#[inline]
fn axpy_dot(alpha: f64, x: &[f64], y: &mut [f64], z: &[f64]) -> f64 {
    let n = y.len().min(x.len()).min(z.len());
    let (x, y, z) = (&x[..n], &mut y[..n], &z[..n]);
    let (xc, xr) = x.as_chunks::<4>();
    let (yc, yr) = y.as_chunks_mut::<4>();
    let (zc, zr) = z.as_chunks::<4>();
    let mut s = [0.0f64; 4];
    for ((xv, yv), zv) in xc.iter().zip(yc.iter_mut()).zip(zc.iter()) {
        for l in 0..4 {
            yv[l] += alpha * xv[l];
            s[l] += yv[l] * zv[l];
        }
    }
    let mut tail = 0.0;
    for ((xi, yi), zi) in xr.iter().zip(yr.iter_mut()).zip(zr.iter()) {
        *yi += alpha * xi;
        tail += *yi * zi;
    }
    (s[0] + s[2]) + (s[1] + s[3]) + tail
}

/// `y ← y + α x`, then `dot(y, y)` with the summation of [`dot`], in one sweep.
#[inline]
fn axpy_dot_self(alpha: f64, x: &[f64], y: &mut [f64]) -> f64 {
    let n = y.len().min(x.len());
    let (x, y) = (&x[..n], &mut y[..n]);
    let (xc, xr) = x.as_chunks::<4>();
    let (yc, yr) = y.as_chunks_mut::<4>();
    let mut s = [0.0f64; 4];
    for (xv, yv) in xc.iter().zip(yc.iter_mut()) {
        for l in 0..4 {
            yv[l] += alpha * xv[l];
            s[l] += yv[l] * yv[l];
        }
    }
    let mut tail = 0.0;
    for (xi, yi) in xr.iter().zip(yr.iter_mut()) {
        *yi += alpha * xi;
        tail += *yi * *yi;
    }
    (s[0] + s[2]) + (s[1] + s[3]) + tail
}

/// Outcome of one GMRES solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GmresReport {
    /// Arnoldi iterations performed (≤ the budget; fewer on breakdown or tolerance).
    pub iterations: usize,
    /// `‖r_0‖`, the residual of the initial guess.
    pub initial_residual: f64,
    /// Least-squares residual estimate `ρ = ‖ζ e_1 − H y‖` after the last iteration (seed Alg. 1),
    /// equal to `‖b − A x‖` in exact arithmetic.
    pub residual: f64,
    /// `false` if a non-finite number appeared; the solution vector is then left unchanged.
    pub finite: bool,
}

/// Preallocated GMRES workspace for systems of dimension `n` and at most `k_cap` iterations.
///
/// Every buffer is allocated in [`GmresWorkspace::new`]; [`GmresWorkspace::solve`] and
/// [`GmresWorkspace::solve_from_residual`] never allocate.
#[derive(Debug, Clone)]
pub struct GmresWorkspace {
    n: usize,
    k_cap: usize,
    /// Krylov basis, `k_cap + 1` columns of length `n`, column-major.
    v: Vec<f64>,
    /// Hessenberg matrix (triangularised in place), `k_cap` columns of length `k_cap + 1`.
    h: Vec<f64>,
    cs: Vec<f64>,
    sn: Vec<f64>,
    g: Vec<f64>,
    y: Vec<f64>,
}

impl GmresWorkspace {
    /// Allocates a workspace for dimension `n` and up to `k_cap` iterations (`k_cap` is clamped
    /// to `1..=n`, the largest useful Krylov dimension).
    pub fn new(n: usize, k_cap: usize) -> Self {
        let k_cap = k_cap.clamp(1, n.max(1));
        Self {
            n,
            k_cap,
            v: vec![0.0; (k_cap + 1) * n],
            h: vec![0.0; (k_cap + 1) * k_cap],
            cs: vec![0.0; k_cap],
            sn: vec![0.0; k_cap],
            g: vec![0.0; k_cap + 1],
            y: vec![0.0; k_cap],
        }
    }

    /// System dimension.
    pub fn dim(&self) -> usize {
        self.n
    }

    /// Largest iteration budget this workspace supports.
    pub fn capacity(&self) -> usize {
        self.k_cap
    }

    /// Solves `A x = b` from the initial guess in `x` (overwritten with the solution), with at
    /// most `k_max` iterations (clamped to the capacity) and relative tolerance `tol`
    /// (`tol ≤ 0` runs the full budget unless the Krylov space breaks down).
    ///
    /// `matvec(v, out)` must write `A v` into `out` (both of length `n`). Costs one extra
    /// product for the initial residual. If `x` or `b` has the wrong length the call returns a
    /// non-finite report without touching `x`.
    pub fn solve<M>(
        &mut self,
        x: &mut [f64],
        b: &[f64],
        k_max: usize,
        tol: f64,
        mut matvec: M,
    ) -> GmresReport
    where
        M: FnMut(&[f64], &mut [f64]),
    {
        let n = self.n;
        if x.len() != n || b.len() != n {
            return Self::bad_report();
        }
        let r0 = &mut self.v[..n];
        matvec(x, r0);
        for (ri, bi) in r0.iter_mut().zip(b.iter()) {
            *ri = bi - *ri;
        }
        self.run(x, k_max, tol, matvec)
    }

    /// As [`Self::solve`], but the caller supplies the initial residual `r0 = b − A x_0`
    /// directly (C/GMRES gets it from one evaluation of `F`, see seed Alg. 1, first line).
    pub fn solve_from_residual<M>(
        &mut self,
        x: &mut [f64],
        r0: &[f64],
        k_max: usize,
        tol: f64,
        matvec: M,
    ) -> GmresReport
    where
        M: FnMut(&[f64], &mut [f64]),
    {
        let n = self.n;
        if x.len() != n || r0.len() != n {
            return Self::bad_report();
        }
        self.v[..n].copy_from_slice(r0);
        self.run(x, k_max, tol, matvec)
    }

    fn bad_report() -> GmresReport {
        GmresReport {
            iterations: 0,
            initial_residual: f64::NAN,
            residual: f64::NAN,
            finite: false,
        }
    }

    /// Core loop; the initial residual is in the first basis column.
    fn run<M>(&mut self, x: &mut [f64], k_max: usize, tol: f64, mut matvec: M) -> GmresReport
    where
        M: FnMut(&[f64], &mut [f64]),
    {
        let n = self.n;
        let k_max = k_max.min(self.k_cap);
        let ld = self.k_cap + 1; // leading dimension of h
        let rho0 = norm(&self.v[..n]);
        let mut report = GmresReport {
            iterations: 0,
            initial_residual: rho0,
            residual: rho0,
            finite: rho0.is_finite(),
        };
        if !report.finite {
            return report;
        }
        if rho0 == 0.0 || k_max == 0 || n == 0 {
            return report;
        }
        let inv = 1.0 / rho0;
        for vi in &mut self.v[..n] {
            *vi *= inv;
        }
        self.g.fill(0.0);
        self.g[0] = rho0;
        let stop = if tol > 0.0 { tol * rho0 } else { 0.0 };
        let breakdown = 1e-14 * rho0.max(f64::MIN_POSITIVE);

        let mut k = 0;
        while k < k_max {
            let (head, tail) = self.v.split_at_mut((k + 1) * n);
            let w = &mut tail[..n];
            matvec(&head[k * n..(k + 1) * n], w);
            // Modified Gram-Schmidt against v_0 … v_k: h_i = ⟨w, v_i⟩, w ← w − h_i v_i in
            // turn. Each sweep subtracts h_i v_i and sums the next product (⟨w, v_{i+1}⟩, at
            // the end ⟨w, w⟩) on the fly: the same operations as `dot`/`axpy`/`norm` in the
            // same order, one pass over w fewer per basis vector.
            let hcol = &mut self.h[k * ld..(k + 1) * ld];
            let mut hij = dot(w, &head[..n]);
            let mut w_sq = 0.0;
            for (i, hi) in hcol.iter_mut().enumerate().take(k + 1) {
                let vi = &head[i * n..(i + 1) * n];
                *hi = hij;
                if i < k {
                    hij = axpy_dot(-hij, vi, w, &head[(i + 1) * n..(i + 2) * n]);
                } else {
                    w_sq = axpy_dot_self(-hij, vi, w);
                }
            }
            let hnext = w_sq.sqrt();
            if !hnext.is_finite() {
                report.finite = false;
                report.iterations = k + 1;
                return report;
            }
            hcol[k + 1] = hnext;
            let lucky = hnext <= breakdown;
            if !lucky {
                let inv = 1.0 / hnext;
                for wi in w.iter_mut() {
                    *wi *= inv;
                }
            }
            // Apply the previous rotations to the new column, then a new one. Rotation i
            // turns (h_i, h_{i+1}) into (c h_i + s h_{i+1}, −s h_i + c h_{i+1}); the second
            // entry is carried in `a` to the next rotation instead of going through memory
            // (a store-to-load round trip per rotation otherwise).
            let mut a = hcol[0];
            for i in 0..k {
                let (c, s) = (self.cs[i], self.sn[i]);
                let b = hcol[i + 1];
                hcol[i] = c * a + s * b;
                a = -s * a + c * b;
            }
            let b = hcol[k + 1];
            let r = (a * a + b * b).sqrt();
            let (c, s) = if r == 0.0 { (1.0, 0.0) } else { (a / r, b / r) };
            self.cs[k] = c;
            self.sn[k] = s;
            hcol[k] = r;
            hcol[k + 1] = 0.0;
            self.g[k + 1] = -s * self.g[k];
            self.g[k] *= c;
            k += 1;
            report.residual = self.g[k].abs();
            if lucky || report.residual <= stop {
                break;
            }
        }
        report.iterations = k;

        // Back substitution R y = g on the leading k×k triangle.
        for i in (0..k).rev() {
            let mut acc = self.g[i];
            for l in (i + 1)..k {
                acc -= self.h[l * ld + i] * self.y[l];
            }
            let rii = self.h[i * ld + i];
            self.y[i] = if rii != 0.0 { acc / rii } else { 0.0 };
        }
        if !self.y[..k].iter().all(|v| v.is_finite()) {
            report.finite = false;
            return report;
        }
        // x ← x + V_k y.
        for i in 0..k {
            axpy(self.y[i], &self.v[i * n..(i + 1) * n], x);
        }
        report
    }
}
