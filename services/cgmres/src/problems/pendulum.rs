use crate::problem::{OcpCost, OcpProblem};

/// Damped pendulum `θ̈ = −(g/l) sin θ − c θ̇ + u` (x = [θ, θ̇], θ = 0 hanging), regulated to
/// `θ = π` with `L = ½(q_θ (θ−π)² + q_ω θ̇² + r u²)`, `φ = ½(q_θf (θ−π)² + q_ωf θ̇²)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pendulum {
    /// `g/l` (1/s²).
    pub g_over_l: f64,
    /// Viscous damping `c` (1/s).
    pub damping: f64,
    /// Angle weight.
    pub q_theta: f64,
    /// Rate weight.
    pub q_omega: f64,
    /// Input weight.
    pub r: f64,
    /// Terminal angle weight.
    pub qf_theta: f64,
    /// Terminal rate weight.
    pub qf_omega: f64,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self {
            g_over_l: 9.81,
            damping: 0.1,
            q_theta: 10.0,
            q_omega: 1.0,
            r: 0.1,
            qf_theta: 10.0,
            qf_omega: 1.0,
        }
    }
}

impl OcpProblem<2, 1> for Pendulum {
    type StageMemo = ();

    fn dynamics(&self, _t: f64, x: &[f64; 2], u: &[f64; 1], dx: &mut [f64; 2]) {
        dx[0] = x[1];
        dx[1] = -self.g_over_l * x[0].sin() - self.damping * x[1] + u[0];
    }

    fn hx(&self, _t: f64, x: &[f64; 2], _u: &[f64; 1], l: &[f64; 2], hx: &mut [f64; 2]) {
        hx[0] = self.q_theta * (x[0] - std::f64::consts::PI) - l[1] * self.g_over_l * x[0].cos();
        hx[1] = self.q_omega * x[1] + l[0] - self.damping * l[1];
    }

    fn hu(&self, _t: f64, _x: &[f64; 2], u: &[f64; 1], l: &[f64; 2], hu: &mut [f64; 1]) {
        hu[0] = self.r * u[0] + l[1];
    }

    fn terminal_gradient(&self, _t: f64, x: &[f64; 2], phix: &mut [f64; 2]) {
        phix[0] = self.qf_theta * (x[0] - std::f64::consts::PI);
        phix[1] = self.qf_omega * x[1];
    }
}

impl OcpCost<2, 1> for Pendulum {
    fn stage_lagrangian(&self, _t: f64, x: &[f64; 2], u: &[f64; 1]) -> f64 {
        let e = x[0] - std::f64::consts::PI;
        0.5 * (self.q_theta * e * e + self.q_omega * x[1] * x[1] + self.r * u[0] * u[0])
    }

    fn terminal_cost(&self, _t: f64, x: &[f64; 2]) -> f64 {
        let e = x[0] - std::f64::consts::PI;
        0.5 * (self.qf_theta * e * e + self.qf_omega * x[1] * x[1])
    }
}
