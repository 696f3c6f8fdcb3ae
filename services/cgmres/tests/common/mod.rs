//! Shared helpers for the integration tests.
#![allow(dead_code)]

use nalgebra::{Matrix2, SMatrix, Vector2};
use rig_cgmres::problems::LinearQuadratic;

/// Deterministic xorshift64* generator in [-1, 1).
pub struct Rng(pub u64);

impl Rng {
    pub fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (v >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// Double integrator `p̈ = u` with quadratic cost.
pub fn double_integrator() -> LinearQuadratic<2, 1> {
    LinearQuadratic {
        a: Matrix2::new(0.0, 1.0, 0.0, 0.0),
        b: SMatrix::<f64, 2, 1>::new(0.0, 1.0),
        q: Matrix2::from_diagonal(&Vector2::new(1.0, 0.1)),
        r: SMatrix::<f64, 1, 1>::new(0.1),
        p_f: Matrix2::from_diagonal(&Vector2::new(2.0, 0.5)),
    }
}

/// One RK4 step of `ẋ = f(x)`.
pub fn rk4<const NX: usize>(x: &mut [f64; NX], dt: f64, f: impl Fn(&[f64; NX]) -> [f64; NX]) {
    let add = |a: &[f64; NX], b: &[f64; NX], s: f64| {
        let mut o = *a;
        for i in 0..NX {
            o[i] += s * b[i];
        }
        o
    };
    let k1 = f(x);
    let k2 = f(&add(x, &k1, dt / 2.0));
    let k3 = f(&add(x, &k2, dt / 2.0));
    let k4 = f(&add(x, &k3, dt));
    for i in 0..NX {
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}
