//! The simulated driver: intent θ_H(t) (seed Eq. 2.24), arm impedance Z_H = [B_H, K_H] with
//! the dynamics of Eq. 2.3a, the per-run Monte-Carlo draw of the mean Z̄_H (§2.4), and a grip
//! force consistent with Z_H (the emulator's grip-impedance relation, the inverse of what
//! seed §3.2.3's estimator assumes).
//!
//! Everything is a function of simulated time, dt and a seeded [`Rng`]; no allocation per
//! step.

use crate::rng::Rng;
use rig_config::Driver as DriverConfig;

/// A driver parameter or intent profile is out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriverError {
    /// A value that must be finite is not.
    #[error("driver parameter {name} = {value} must be finite")]
    NotFinite {
        /// Which parameter.
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A value is outside its allowed range.
    #[error("driver parameter {name} = {value} must be {allowed}")]
    OutOfRange {
        /// Which parameter.
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
    /// A piecewise-linear profile's points are empty or not strictly ascending in time.
    #[error("piecewise-linear intent needs at least one point, strictly ascending in time")]
    BadPoints,
    /// The intent profile is invalid.
    #[error("driver intent: {0}")]
    Profile(String),
}

fn check_finite(name: &'static str, value: f64) -> Result<(), DriverError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(DriverError::NotFinite { name, value })
    }
}

fn check(
    name: &'static str,
    value: f64,
    ok: bool,
    allowed: &'static str,
) -> Result<(), DriverError> {
    check_finite(name, value)?;
    if ok {
        Ok(())
    } else {
        Err(DriverError::OutOfRange {
            name,
            value,
            allowed,
        })
    }
}

pub use rig_config::{Intent, IntentProfile};

/// An impedance pair Z = [B, K].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Impedance {
    /// B: damping.
    pub damping_nms_per_rad: f64,
    /// K: stiffness.
    pub stiffness_nm_per_rad: f64,
}

/// What the driver does at one instant: the inputs the plant needs from it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriverSample {
    /// θ_H and θ̇_H.
    pub intent: Intent,
    /// Z_H = [B_H, K_H] now.
    pub impedance: Impedance,
    /// Grip force on the rim's load cell, consistent with K_H.
    pub grip_force_n: f64,
}

impl DriverSample {
    /// Writes θ_H, θ̇_H, B_H and K_H into the plant's inputs (bridge and road untouched).
    pub fn apply_to(&self, inputs: &mut crate::physics::PlantInputs) {
        inputs.intent_rad = self.intent.angle_rad;
        inputs.intent_rate_rad_per_s = self.intent.rate_rad_per_s;
        inputs.arm_damping_nms_per_rad = self.impedance.damping_nms_per_rad;
        inputs.arm_stiffness_nm_per_rad = self.impedance.stiffness_nm_per_rad;
    }
}

/// The simulated driver of one run.
///
/// Z_H follows Eq. 2.3a per component, dZ = (α Z + β Γ) dt + σ dW, integrated exactly as an
/// Ornstein-Uhlenbeck process over each step with Γ held:
/// Z' = φ Z + (φ − 1)/α·βΓ + σ √((φ² − 1)/(2α))·N(0,1), φ = e^{αh};
/// then clamped to ≥ 0 (an arm has no negative impedance). By default the command Γ_H holds
/// the run's mean: Γ = −α Z̄/β, so the noise-free Z_H converges to Z̄_H.
#[derive(Debug, Clone, PartialEq)]
pub struct SimDriver {
    intent: IntentProfile,
    alpha: [f64; 2],
    beta: [f64; 2],
    sigma: [f64; 2],
    mean: [f64; 2],
    z: [f64; 2],
    command: [f64; 2],
    grip_at_zero_n: f64,
    grip_per_stiffness: f64,
    rng: Rng,
}

impl SimDriver {
    /// A driver for one Monte-Carlo run: draws this run's mean Z̄_H from
    /// N(config mean, config σ) per component (two normals from `rng`, damping first),
    /// clamped to ≥ 0; Z_H starts at that mean and Γ_H holds it. `rng` then drives ϱ.
    pub fn new(
        cfg: &DriverConfig,
        intent: IntentProfile,
        mut rng: Rng,
    ) -> Result<Self, DriverError> {
        let b = rng.gaussian(cfg.mean_damping_nms_per_rad, cfg.damping_sigma_nms_per_rad);
        let k = rng.gaussian(
            cfg.mean_stiffness_nm_per_rad,
            cfg.stiffness_sigma_nm_per_rad,
        );
        let mean = Impedance {
            damping_nms_per_rad: b.max(0.0),
            stiffness_nm_per_rad: k.max(0.0),
        };
        Self::with_mean(cfg, intent, mean, rng)
    }

    /// A driver with a given mean Z̄_H (no draw), e.g. the nominal driver.
    pub fn with_mean(
        cfg: &DriverConfig,
        intent: IntentProfile,
        mean: Impedance,
        rng: Rng,
    ) -> Result<Self, DriverError> {
        intent
            .check("intent")
            .map_err(|e| DriverError::Profile(e.to_string()))?;
        check(
            "alpha_damping_per_s",
            cfg.alpha_damping_per_s,
            cfg.alpha_damping_per_s < 0.0,
            "< 0",
        )?;
        check(
            "alpha_stiffness_per_s",
            cfg.alpha_stiffness_per_s,
            cfg.alpha_stiffness_per_s < 0.0,
            "< 0",
        )?;
        check_finite("beta_damping", cfg.beta_damping)?;
        check_finite("beta_stiffness", cfg.beta_stiffness)?;
        let nn = |name, v: f64| check(name, v, v >= 0.0, ">= 0");
        nn("damping_noise_per_sqrt_s", cfg.damping_noise_per_sqrt_s)?;
        nn("stiffness_noise_per_sqrt_s", cfg.stiffness_noise_per_sqrt_s)?;
        nn(
            "grip_force_at_zero_stiffness_n",
            cfg.grip_force_at_zero_stiffness_n,
        )?;
        nn(
            "grip_force_per_stiffness_n_rad_per_nm",
            cfg.grip_force_per_stiffness_n_rad_per_nm,
        )?;
        nn("mean.damping_nms_per_rad", mean.damping_nms_per_rad)?;
        nn("mean.stiffness_nm_per_rad", mean.stiffness_nm_per_rad)?;
        let mut d = Self {
            intent,
            alpha: [cfg.alpha_damping_per_s, cfg.alpha_stiffness_per_s],
            beta: [cfg.beta_damping, cfg.beta_stiffness],
            sigma: [cfg.damping_noise_per_sqrt_s, cfg.stiffness_noise_per_sqrt_s],
            mean: [mean.damping_nms_per_rad, mean.stiffness_nm_per_rad],
            z: [mean.damping_nms_per_rad, mean.stiffness_nm_per_rad],
            command: [0.0; 2],
            grip_at_zero_n: cfg.grip_force_at_zero_stiffness_n,
            grip_per_stiffness: cfg.grip_force_per_stiffness_n_rad_per_nm,
            rng,
        };
        d.command = d.command_for(d.mean);
        Ok(d)
    }

    /// The intent profile.
    pub fn intent_profile(&self) -> &IntentProfile {
        &self.intent
    }

    /// This run's mean Z̄_H.
    pub fn mean(&self) -> Impedance {
        to_imp(self.mean)
    }

    /// The current Z_H.
    pub fn impedance(&self) -> Impedance {
        to_imp(self.z)
    }

    /// Sets the current Z_H (clamped to ≥ 0; non-finite entries are ignored).
    pub fn set_impedance(&mut self, z: Impedance) {
        for (cur, new) in self
            .z
            .iter_mut()
            .zip([z.damping_nms_per_rad, z.stiffness_nm_per_rad])
        {
            if new.is_finite() {
                *cur = new.max(0.0);
            }
        }
    }

    /// Γ_H = [Γ_bH, Γ_kH], the driver's impedance command (Eq. 2.3a).
    pub fn command(&self) -> [f64; 2] {
        self.command
    }

    /// Sets Γ_H directly (non-finite entries are ignored).
    pub fn set_command(&mut self, gamma: [f64; 2]) {
        for (cur, new) in self.command.iter_mut().zip(gamma) {
            if new.is_finite() {
                *cur = new;
            }
        }
    }

    /// Sets Γ_H so that the noise-free Z_H converges to `target` (Γ = −α·target/β). A
    /// component whose β is 0 cannot be commanded: its Γ stays and Z relaxes to 0.
    pub fn set_target(&mut self, target: Impedance) {
        self.command = self.command_for([target.damping_nms_per_rad, target.stiffness_nm_per_rad]);
    }

    fn command_for(&self, target: [f64; 2]) -> [f64; 2] {
        let mut g = self.command;
        for j in 0..2 {
            if self.beta[j] != 0.0 && target[j].is_finite() {
                g[j] = -self.alpha[j] * target[j] / self.beta[j];
            }
        }
        g
    }

    /// The noise-free steady state of Z_H under the current command, −βΓ/α.
    pub fn steady_state(&self) -> Impedance {
        to_imp([
            -self.beta[0] * self.command[0] / self.alpha[0],
            -self.beta[1] * self.command[1] / self.alpha[1],
        ])
    }

    /// Grip force consistent with the current K_H:
    /// `grip_force_at_zero_stiffness_n + grip_force_per_stiffness_n_rad_per_nm · K_H`.
    pub fn grip_force_n(&self) -> f64 {
        self.grip_at_zero_n + self.grip_per_stiffness * self.z[1]
    }

    /// What the driver does at `t_s` (pure: intent at `t_s`, current Z_H and grip).
    pub fn sample(&self, t_s: f64) -> DriverSample {
        DriverSample {
            intent: self.intent.at(t_s),
            impedance: self.impedance(),
            grip_force_n: self.grip_force_n(),
        }
    }

    /// Advances Z_H by `dt_s` (exact OU step, see the type's docs; two normals per call).
    /// A non-finite or non-positive `dt_s` does nothing.
    pub fn advance(&mut self, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        for j in 0..2 {
            let a = self.alpha[j];
            let phi = (a * dt_s).exp();
            // (φ − 1)/α and (φ² − 1)/(2α), accurate for small |α h|.
            let gain = (a * dt_s).exp_m1() / a;
            let var = (2.0 * a * dt_s).exp_m1() / (2.0 * a);
            let noise = self.rng.normal();
            let z = phi * self.z[j]
                + gain * self.beta[j] * self.command[j]
                + self.sigma[j] * var.sqrt() * noise;
            self.z[j] = if z.is_finite() { z.max(0.0) } else { self.z[j] };
        }
    }

    /// [`SimDriver::sample`] at `t_s`, then [`SimDriver::advance`] by `dt_s`.
    pub fn step(&mut self, t_s: f64, dt_s: f64) -> DriverSample {
        let s = self.sample(t_s);
        self.advance(dt_s);
        s
    }
}

fn to_imp(z: [f64; 2]) -> Impedance {
    Impedance {
        damping_nms_per_rad: z[0],
        stiffness_nm_per_rad: z[1],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use proptest::prelude::*;
    use rig_config::RigConfig;
    use std::f64::consts::PI;

    fn cfg() -> DriverConfig {
        RigConfig::preset("seed-ch2-assistive").unwrap().driver
    }

    fn seed_intent() -> IntentProfile {
        IntentProfile::from_config(&cfg())
    }

    #[test]
    fn intent_matches_eq_2_24_at_sample_points() {
        let p = seed_intent();
        assert_eq!(
            p,
            IntentProfile::Eq2_24 {
                delay_s: 1.0,
                transition_s: 5.0,
                hold_s: 2.0,
                amplitude_rad: 1.0
            }
        );
        let w = 1.0;
        // (t, θ_H) straight from Eq. 2.24 with T1 = 1, T2 = 5, T3 = 2, W = 1.
        let f = |t: f64| -> f64 {
            if t < 1.0 {
                0.0
            } else if t < 6.0 {
                w / 2.0 * (PI / 5.0 * t - 6.0 / 5.0 * PI).cos() + w / 2.0
            } else if t < 8.0 {
                w
            } else if t < 13.0 {
                w / 2.0 * (PI / 5.0 * t - 8.0 / 5.0 * PI).cos() + w / 2.0
            } else {
                0.0
            }
        };
        let points = [
            (0.0, 0.0),
            (1.0, 0.0),
            (3.5, 0.5),
            (6.0, 1.0),
            (7.0, 1.0),
            (8.0, 1.0),
            (10.5, 0.5),
            (13.0, 0.0),
            (20.0, 0.0),
        ];
        for (t, expected) in points {
            let i = p.at(t);
            assert!(
                (i.angle_rad - expected).abs() < 1e-12,
                "t = {t}: {}",
                i.angle_rad
            );
            assert!((i.angle_rad - f(t)).abs() < 1e-12);
        }
        for k in 0..=1500 {
            let t = k as f64 * 0.01;
            assert!((p.at(t).angle_rad - f(t)).abs() < 1e-12, "t = {t}");
        }
        // Peak rates at the middle of each transition: ±W π / (2 T2).
        assert!((p.at(3.5).rate_rad_per_s - PI / 10.0).abs() < 1e-12);
        assert!((p.at(10.5).rate_rad_per_s + PI / 10.0).abs() < 1e-12);
        assert_eq!(p.at(7.0).rate_rad_per_s, 0.0);
        // Sign: a negative amplitude mirrors the curve.
        let m = p.scaled(-0.9);
        assert!((m.at(3.5).angle_rad + 0.45).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn intent_rate_is_the_derivative(t in 0.0f64..15.0) {
            let profiles = [
                seed_intent(),
                IntentProfile::PiecewiseLinear { points: vec![[0.5, 0.0], [2.0, 0.6], [4.0, -0.2], [9.0, 0.1]] },
            ];
            for p in &profiles {
                let h = 1e-6;
                let fd = (p.at(t + h).angle_rad - p.at(t - h).angle_rad) / (2.0 * h);
                // Away from the kinks of the piecewise-linear profile, the central difference
                // equals the analytic rate.
                let near_kink = [0.5, 2.0, 4.0, 9.0].iter().any(|k| (t - k).abs() < 2e-6);
                if !near_kink {
                    prop_assert!((fd - p.at(t).rate_rad_per_s).abs() < 1e-6, "{p:?} t={t}");
                }
            }
        }
    }

    #[test]
    fn other_profiles_evaluate() {
        let c = IntentProfile::Constant { angle_rad: 0.5 };
        assert_eq!(
            c.at(3.0),
            Intent {
                angle_rad: 0.5,
                rate_rad_per_s: 0.0
            }
        );
        let s = IntentProfile::Step {
            at_s: 1.0,
            before_rad: 0.1,
            after_rad: 0.4,
        };
        assert_eq!(s.at(0.999).angle_rad, 0.1);
        assert_eq!(s.at(1.0).angle_rad, 0.4);
        let p = IntentProfile::PiecewiseLinear {
            points: vec![[1.0, 0.0], [3.0, 1.0]],
        };
        assert_eq!(p.at(0.0).angle_rad, 0.0);
        assert!((p.at(2.0).angle_rad - 0.5).abs() < 1e-15);
        assert!((p.at(2.0).rate_rad_per_s - 0.5).abs() < 1e-15);
        assert_eq!(p.at(5.0).angle_rad, 1.0);
        assert_eq!(p.at(f64::NAN), Intent::default());
    }

    #[test]
    fn profiles_validate() {
        assert!(seed_intent().check("t").is_ok());
        let bad = IntentProfile::PiecewiseLinear {
            points: vec![[1.0, 0.0], [1.0, 1.0]],
        };
        let msg = bad.check("scenario.toml").unwrap_err().to_string();
        assert!(
            msg.contains("scenario.toml") && msg.contains("points"),
            "{msg}"
        );
        let bad = IntentProfile::PiecewiseLinear { points: vec![] };
        assert!(bad.check("t").is_err());
        let bad = IntentProfile::Eq2_24 {
            delay_s: 1.0,
            transition_s: 0.0,
            hold_s: 2.0,
            amplitude_rad: 1.0,
        };
        assert!(bad.check("t").is_err());
        assert!(SimDriver::with_mean(&cfg(), bad, Impedance::default(), Rng::new(1)).is_err());
    }

    #[test]
    fn profiles_deserialise_from_scenario_toml() {
        #[derive(serde::Deserialize)]
        struct Scenario {
            a: IntentProfile,
            b: IntentProfile,
            c: IntentProfile,
            d: IntentProfile,
        }
        let text = r#"
            a = { kind = "eq2-24", delay_s = 1.0, transition_s = 5.0, hold_s = 2.0, amplitude_rad = -1.0 }
            b = { kind = "constant", angle_rad = 0.5 }
            c = { kind = "step", at_s = 1.0, before_rad = 0.0, after_rad = 0.5 }
            d = { kind = "piecewise-linear", points = [[0.0, 0.0], [1.0, 0.5]] }
        "#;
        let s: Scenario = toml::from_str(text).unwrap();
        assert_eq!(s.a, seed_intent().scaled(-1.0));
        assert_eq!(s.b, IntentProfile::Constant { angle_rad: 0.5 });
        assert_eq!(
            s.c,
            IntentProfile::Step {
                at_s: 1.0,
                before_rad: 0.0,
                after_rad: 0.5
            }
        );
        assert_eq!(
            s.d,
            IntentProfile::PiecewiseLinear {
                points: vec![[0.0, 0.0], [1.0, 0.5]]
            }
        );
        assert!(toml::from_str::<Scenario>(&text.replace("hold_s", "hold")).is_err());
    }

    #[test]
    fn noise_free_impedance_converges_to_the_mean() {
        let mut c = cfg();
        c.damping_noise_per_sqrt_s = 0.0;
        c.stiffness_noise_per_sqrt_s = 0.0;
        let mean = Impedance {
            damping_nms_per_rad: 0.5,
            stiffness_nm_per_rad: 1.0,
        };
        let mut d = SimDriver::with_mean(&c, seed_intent(), mean, Rng::new(1)).unwrap();
        assert_eq!(d.steady_state(), mean);
        d.set_impedance(Impedance {
            damping_nms_per_rad: 2.0,
            stiffness_nm_per_rad: 0.0,
        });
        for _ in 0..10_000 {
            d.advance(1e-3);
        }
        // α = -1/s: after 10 s the initial error has shrunk by e^-10.
        let z = d.impedance();
        let tol = 2.0 * (-10.0f64).exp() * 1.0001;
        assert!((z.damping_nms_per_rad - 0.5).abs() < tol, "{z:?}");
        assert!((z.stiffness_nm_per_rad - 1.0).abs() < tol, "{z:?}");
        // The exact step matches the ODE's closed form at any dt.
        let mut d2 = SimDriver::with_mean(&c, seed_intent(), mean, Rng::new(1)).unwrap();
        d2.set_impedance(Impedance {
            damping_nms_per_rad: 2.0,
            stiffness_nm_per_rad: 0.0,
        });
        d2.advance(10.0);
        assert!(
            (d2.impedance().damping_nms_per_rad - (0.5 + 1.5 * (-10.0f64).exp())).abs() < 1e-12
        );
        // A new target moves the steady state.
        d.set_target(Impedance {
            damping_nms_per_rad: 0.1,
            stiffness_nm_per_rad: 0.1,
        });
        for _ in 0..20_000 {
            d.advance(1e-3);
        }
        assert!((d.impedance().stiffness_nm_per_rad - 0.1).abs() < 1e-6);
        assert!(
            (d.grip_force_n()
                - (c.grip_force_at_zero_stiffness_n
                    + c.grip_force_per_stiffness_n_rad_per_nm * 0.1))
                .abs()
                < 1e-4
        );
    }

    #[test]
    fn noisy_impedance_is_an_ou_process_around_the_mean() {
        let c = cfg();
        let mean = Impedance {
            damping_nms_per_rad: 0.5,
            stiffness_nm_per_rad: 1.0,
        };
        let mut d = SimDriver::with_mean(&c, seed_intent(), mean, Rng::new(77)).unwrap();
        let dt = 0.01;
        let n = 200_000; // 2000 s, ~2000 correlation times
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            d.advance(dt);
            let k = d.impedance().stiffness_nm_per_rad;
            s += k;
            s2 += k * k;
        }
        let m = s / n as f64;
        let var = s2 / n as f64 - m * m;
        // Stationary variance of dK = α(K − K̄)dt + σ dW: σ² / (2|α|).
        let expected_var =
            c.stiffness_noise_per_sqrt_s.powi(2) / (2.0 * c.alpha_stiffness_per_s.abs());
        assert!((m - 1.0).abs() < 5e-4, "mean {m}");
        assert!(
            (var / expected_var - 1.0).abs() < 0.1,
            "var {var} vs {expected_var}"
        );
    }

    #[test]
    fn same_seed_replays_bit_exactly() {
        let run = |seed| {
            let mut d = SimDriver::new(&cfg(), seed_intent(), Rng::new(seed)).unwrap();
            let mut out = [0u64; 200];
            for (k, o) in out.iter_mut().enumerate() {
                let s = d.step(k as f64 * 1e-3, 1e-3);
                *o = s.impedance.stiffness_nm_per_rad.to_bits()
                    ^ s.impedance.damping_nms_per_rad.to_bits().rotate_left(17);
            }
            out
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn monte_carlo_draw_has_the_configured_moments_and_is_non_negative() {
        let c = cfg();
        let n = 4000;
        let (mut sb, mut sb2, mut sk, mut sk2) = (0.0, 0.0, 0.0, 0.0);
        for seed in 0..n {
            let d = SimDriver::new(&c, seed_intent(), Rng::new(seed)).unwrap();
            let m = d.mean();
            assert_eq!(d.impedance(), m, "Z_H starts at the run's mean");
            sb += m.damping_nms_per_rad;
            sb2 += m.damping_nms_per_rad.powi(2);
            sk += m.stiffness_nm_per_rad;
            sk2 += m.stiffness_nm_per_rad.powi(2);
        }
        let nf = n as f64;
        let (mb, mk) = (sb / nf, sk / nf);
        let (sdb, sdk) = ((sb2 / nf - mb * mb).sqrt(), (sk2 / nf - mk * mk).sqrt());
        assert!(
            (mb - 0.5).abs() < 0.003 && (mk - 1.0).abs() < 0.006,
            "{mb} {mk}"
        );
        assert!(
            (sdb / 0.05 - 1.0).abs() < 0.05 && (sdk / 0.1 - 1.0).abs() < 0.05,
            "{sdb} {sdk}"
        );

        // A weak driver (K̄ = 0.1, σ = 0.1): the clamp keeps every draw and path ≥ 0.
        let weak = RigConfig::preset("seed-ch2-active-safety").unwrap().driver;
        let mut zeros = 0;
        for seed in 0..2000 {
            let mut d = SimDriver::new(&weak, seed_intent(), Rng::new(seed)).unwrap();
            if d.mean().stiffness_nm_per_rad == 0.0 {
                zeros += 1;
            }
            for _ in 0..50 {
                d.advance(0.01);
                let z = d.impedance();
                assert!(z.damping_nms_per_rad >= 0.0 && z.stiffness_nm_per_rad >= 0.0);
            }
        }
        // P(N(0.1, 0.1) < 0) ≈ 15.9 %.
        assert!((250..390).contains(&zeros), "{zeros}");
    }

    #[test]
    fn grip_force_follows_stiffness() {
        let c = cfg();
        let mut d = SimDriver::with_mean(
            &c,
            seed_intent(),
            Impedance {
                damping_nms_per_rad: 0.5,
                stiffness_nm_per_rad: 1.0,
            },
            Rng::new(1),
        )
        .unwrap();
        assert!((d.grip_force_n() - (5.0 + 40.0 * 1.0)).abs() < 1e-12);
        d.set_impedance(Impedance {
            damping_nms_per_rad: 0.5,
            stiffness_nm_per_rad: 0.0,
        });
        assert_eq!(d.grip_force_n(), c.grip_force_at_zero_stiffness_n);
        let s = d.sample(3.5);
        assert_eq!(s.grip_force_n, 5.0);
        assert!((s.intent.angle_rad - 0.5).abs() < 1e-12);
        let mut u = crate::physics::PlantInputs::default();
        s.apply_to(&mut u);
        assert_eq!(u.intent_rad, s.intent.angle_rad);
        assert_eq!(u.arm_damping_nms_per_rad, 0.5);
    }
}
