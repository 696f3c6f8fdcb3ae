//! Shared test helpers: the seed's full model (Eq. 2.6a) integrated by fine RK4, a small
//! deterministic RNG, the §2.4 intent curve (Eq. 2.24) and solver set-up.

#![allow(
    dead_code,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::needless_range_loop
)]

pub mod rigid;

use rig_cgmres::{Cgmres, CgmresConfig, Horizon};
use rig_config::RigConfig;
use rig_nmpc::{ImpedanceProblem, NU};

pub fn cfg(name: &str) -> RigConfig {
    RigConfig::preset(name).unwrap()
}

/// The seed's full model, Eq. 2.6a (Eq. 2.5a without the stray `x +`), with the driver's
/// impedance as a given parameter and `Z_A` from Eq. 2.3b:
/// `x = [θ_SW, θ̇_SW, θ_S, θ̇_S, B_A, K_A]`.
#[derive(Debug, Clone, Copy)]
pub struct FullSeedModel {
    pub j_w: f64,
    pub j_c: f64,
    pub k_t: f64,
    pub n: f64,
    pub alpha_a: [f64; 2],
    pub beta_a: [f64; 2],
}

#[derive(Debug, Clone, Copy, Default)]
pub struct Signals {
    pub theta_h: f64,
    pub theta_h_rate: f64,
    pub theta_a: f64,
    pub theta_a_rate: f64,
    pub tau_v: f64,
    pub b_h: f64,
    pub k_h: f64,
}

impl FullSeedModel {
    pub fn from_config(c: &RigConfig) -> Self {
        let m = &c.mechanics;
        Self {
            j_w: m.wheel_inertia_kg_m2 + c.driver.arm_inertia_kg_m2,
            j_c: m.column_inertia_kg_m2 + m.belt_ratio.powi(2) * m.motor_inertia_kg_m2,
            k_t: m.torque_sensor_stiffness_nm_per_rad,
            n: m.belt_ratio,
            alpha_a: [
                c.automation.alpha_damping_per_s,
                c.automation.alpha_stiffness_per_s,
            ],
            beta_a: [c.automation.beta_damping, c.automation.beta_stiffness],
        }
    }

    pub fn f(&self, x: &[f64; 6], s: &Signals, gamma: [f64; 2]) -> [f64; 6] {
        let n = self.n;
        let tau_t = self.k_t * (x[0] - x[2]);
        let tau_h = s.b_h * (s.theta_h_rate - x[1]) + s.k_h * (s.theta_h - x[0]);
        let tau_a = x[4] * (s.theta_a_rate - n * x[3]) + x[5] * (s.theta_a - n * x[2]);
        [
            x[1],
            (tau_h - tau_t) / self.j_w,
            x[3],
            (n * tau_a + tau_t + s.tau_v) / self.j_c,
            self.alpha_a[0] * x[4] + self.beta_a[0] * gamma[0],
            self.alpha_a[1] * x[5] + self.beta_a[1] * gamma[1],
        ]
    }

    /// Advances `x` over `[t, t + dt]` by RK4 with `sub` sub-steps; `sig(t)` gives the
    /// signals at any time; `gamma` is held.
    pub fn advance(
        &self,
        x: &mut [f64; 6],
        t: f64,
        dt: f64,
        sub: usize,
        gamma: [f64; 2],
        sig: &impl Fn(f64) -> Signals,
    ) {
        let h = dt / sub as f64;
        for i in 0..sub {
            let t0 = t + i as f64 * h;
            let k1 = self.f(x, &sig(t0), gamma);
            let k2 = self.f(&add(x, &k1, 0.5 * h), &sig(t0 + 0.5 * h), gamma);
            let k3 = self.f(&add(x, &k2, 0.5 * h), &sig(t0 + 0.5 * h), gamma);
            let k4 = self.f(&add(x, &k3, h), &sig(t0 + h), gamma);
            for j in 0..6 {
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
        }
    }

    pub fn sensor_torque(&self, x: &[f64; 6]) -> f64 {
        self.k_t * (x[0] - x[2])
    }
}

fn add(x: &[f64; 6], k: &[f64; 6], h: f64) -> [f64; 6] {
    let mut o = *x;
    for j in 0..6 {
        o[j] += h * k[j];
    }
    o
}

/// Seed Eq. 2.24 with T_1 = 1, T_2 = 5, T_3 = 2 s, W = 1 rad (§2.4), and its rate.
pub fn intent_2_24(t: f64) -> (f64, f64) {
    let (t1, t2, t3, w) = (1.0, 5.0, 2.0, 1.0);
    let pi = std::f64::consts::PI;
    let (t12, t123) = (t1 + t2, t1 + t2 + t3);
    if t < t1 {
        (0.0, 0.0)
    } else if t < t12 {
        let a = pi / t2 * t - t12 / t2 * pi;
        (w / 2.0 * a.cos() + w / 2.0, -w / 2.0 * a.sin() * pi / t2)
    } else if t < t123 {
        (w, 0.0)
    } else if t < t123 + t2 {
        let a = pi / t2 * t - t123 / t2 * pi;
        (w / 2.0 * a.cos() + w / 2.0, -w / 2.0 * a.sin() * pi / t2)
    } else {
        (0.0, 0.0)
    }
}

/// SplitMix64 with Box-Muller normals.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// The solver settings of the modulator from `c` (fixed horizon N·T_s).
pub fn solver_config(c: &RigConfig) -> CgmresConfig {
    let n = c.nmpc.horizon_steps as usize;
    let ts = c.nmpc.sample_time_s;
    let mut sc = CgmresConfig::new(
        n,
        Horizon::Fixed {
            length: n as f64 * ts,
        },
        ts,
    );
    sc.k_max = c.nmpc.max_iterations as usize;
    sc.zeta = c.nmpc.zeta_per_s;
    sc.fd_step = c.nmpc.fd_step;
    sc
}

/// A solver for `p` with the modulator's settings from `c` (fixed horizon N·T_s).
pub fn solver<const Q: usize, const NX: usize>(
    c: &RigConfig,
    p: ImpedanceProblem<Q, NX>,
) -> Cgmres<ImpedanceProblem<Q, NX>, NX, NU> {
    Cgmres::new(p, solver_config(c)).unwrap()
}

/// §2.4's signals with `c`'s driver: Eq. 2.24's θ_H, θ_A = ±0.9 θ_H, τ_V = 0, Z_H = Z̄_H.
pub fn section_2_4_signals(c: &RigConfig, cooperative: bool) -> impl Fn(f64) -> Signals + Copy {
    let z_h = [
        c.driver.mean_damping_nms_per_rad,
        c.driver.mean_stiffness_nm_per_rad,
    ];
    let sign = if cooperative { 0.9 } else { -0.9 };
    move |t: f64| {
        let (h, hr) = intent_2_24(t);
        Signals {
            theta_h: h,
            theta_h_rate: hr,
            theta_a: sign * h,
            theta_a_rate: sign * hr,
            tau_v: 0.0,
            b_h: z_h[0],
            k_h: z_h[1],
        }
    }
}

/// The measurement of the full model's state `[θ_SW, θ̇_SW, θ_S, θ̇_S, B_A, K_A]`.
pub fn measurement(x: &[f64; 6]) -> rig_nmpc::Measurement {
    rig_nmpc::Measurement {
        wheel_angle_rad: x[0],
        wheel_rate_rad_per_s: x[1],
        column_angle_rad: x[2],
        column_rate_rad_per_s: x[3],
        z_a: [x[4], x[5]],
    }
}

/// The configured driver's mean `[B̄_H, K̄_H]` and its σ `[σ_B, σ_K]`.
pub fn driver_mean_sigma(c: &RigConfig) -> ([f64; 2], [f64; 2]) {
    let d = &c.driver;
    (
        [d.mean_damping_nms_per_rad, d.mean_stiffness_nm_per_rad],
        [d.damping_sigma_nms_per_rad, d.stiffness_sigma_nm_per_rad],
    )
}
