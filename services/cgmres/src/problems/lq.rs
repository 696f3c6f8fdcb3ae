use nalgebra::{SMatrix, SVector};

use crate::problem::{OcpCost, OcpProblem};

/// Linear-quadratic problem `ẋ = A x + B u`,
/// `J = ½ x_Nᵀ P_f x_N + Σ Δτ ½ (x_kᵀ Q x_k + u_kᵀ R u_k)`.
///
/// `H = ½(xᵀQx + uᵀRu) + λᵀ(Ax + Bu)`, so `∂H/∂x = Qx + Aᵀλ`, `∂H/∂u = Ru + Bᵀλ`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearQuadratic<const NX: usize, const NU: usize> {
    /// State matrix.
    pub a: SMatrix<f64, NX, NX>,
    /// Input matrix.
    pub b: SMatrix<f64, NX, NU>,
    /// State weight (symmetric).
    pub q: SMatrix<f64, NX, NX>,
    /// Input weight (symmetric positive definite).
    pub r: SMatrix<f64, NU, NU>,
    /// Terminal weight (symmetric).
    pub p_f: SMatrix<f64, NX, NX>,
}

impl<const NX: usize, const NU: usize> LinearQuadratic<NX, NU> {
    fn xv(x: &[f64; NX]) -> SVector<f64, NX> {
        SVector::from_column_slice(x)
    }
    fn uv(u: &[f64; NU]) -> SVector<f64, NU> {
        SVector::from_column_slice(u)
    }
}

impl<const NX: usize, const NU: usize> OcpProblem<NX, NU> for LinearQuadratic<NX, NU> {
    type StageMemo = ();

    fn dynamics(&self, _t: f64, x: &[f64; NX], u: &[f64; NU], dx: &mut [f64; NX]) {
        let d = self.a * Self::xv(x) + self.b * Self::uv(u);
        dx.copy_from_slice(d.as_slice());
    }

    fn hx(&self, _t: f64, x: &[f64; NX], _u: &[f64; NU], l: &[f64; NX], hx: &mut [f64; NX]) {
        let d = self.q * Self::xv(x) + self.a.transpose() * Self::xv(l);
        hx.copy_from_slice(d.as_slice());
    }

    fn hu(&self, _t: f64, _x: &[f64; NX], u: &[f64; NU], l: &[f64; NX], hu: &mut [f64; NU]) {
        let d = self.r * Self::uv(u) + self.b.transpose() * Self::xv(l);
        hu.copy_from_slice(d.as_slice());
    }

    fn terminal_gradient(&self, _t: f64, x: &[f64; NX], phix: &mut [f64; NX]) {
        let d = self.p_f * Self::xv(x);
        phix.copy_from_slice(d.as_slice());
    }
}

impl<const NX: usize, const NU: usize> OcpCost<NX, NU> for LinearQuadratic<NX, NU> {
    fn stage_lagrangian(&self, _t: f64, x: &[f64; NX], u: &[f64; NU]) -> f64 {
        let (x, u) = (Self::xv(x), Self::uv(u));
        0.5 * ((x.transpose() * self.q * x)[0] + (u.transpose() * self.r * u)[0])
    }

    fn terminal_cost(&self, _t: f64, x: &[f64; NX]) -> f64 {
        let x = Self::xv(x);
        0.5 * (x.transpose() * self.p_f * x)[0]
    }
}
