//! The column-rate estimator: differentiate over the actual dt, first-order low-pass,
//! exact discretisation.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

mod common;

use common::{MS, cfg, sample};
use rig_plant::{PlantLoop, RateEstimator};

const CUTOFF_HZ: f64 = 50.0;
const DTS: [f64; 6] = [1e-5, 1e-4, 1e-3, 3.3e-3, 1e-2, 1e-1];

#[test]
fn rate_of_a_ramp_converges_to_the_slope_for_dt_from_10_us_to_100_ms() {
    let slope = 0.7;
    for dt in DTS {
        let mut e = RateEstimator::new(CUTOFF_HZ);
        let n = ((1.0 / dt).ceil() as usize).max(20);
        for k in 0..=n {
            e.update(-0.3 + slope * k as f64 * dt, dt);
        }
        assert!(
            (e.rate_rad_per_s() - slope).abs() < 1e-6,
            "dt {dt}: rate {}",
            e.rate_rad_per_s()
        );
        assert!(
            e.accel_rad_per_s2().abs() < 1e-3,
            "dt {dt}: accel {}",
            e.accel_rad_per_s2()
        );
    }
}

#[test]
fn acceleration_of_a_parabola_converges_to_its_curvature() {
    let c = 2.0; // θ = ½ c t²
    for dt in [1e-4, 1e-3, 1e-2] {
        let mut e = RateEstimator::new(CUTOFF_HZ);
        let n = (1.0 / dt) as usize;
        for k in 0..=n {
            let t = k as f64 * dt;
            e.update(0.5 * c * t * t, dt);
        }
        assert!(
            (e.accel_rad_per_s2() - c).abs() < 1e-3 * c,
            "dt {dt}: {}",
            e.accel_rad_per_s2()
        );
        // The rate lags the true c·t by dt/2 (the slope over a cycle is the rate at its
        // middle) plus the discrete filter's ramp lag dt·a/(1 − a) (→ 1/ω_c − dt/2 as dt → 0).
        let t = n as f64 * dt;
        let a = (-2.0 * std::f64::consts::PI * CUTOFF_HZ * dt).exp();
        let lag = 0.5 * dt + dt * a / (1.0 - a);
        assert!(
            (e.rate_rad_per_s() - c * (t - lag)).abs() < 1e-3,
            "dt {dt}: {}",
            e.rate_rad_per_s()
        );
    }
}

#[test]
fn filter_is_stable_for_dt_from_10_us_to_100_ms() {
    // An angle step of 1 rad, then constant: the rate jumps by at most 1/dt·(1 − a) ≤ ω_c·1
    // and then decays monotonically to 0 at every dt.
    let omega = 2.0 * std::f64::consts::PI * CUTOFF_HZ;
    for dt in DTS {
        let mut e = RateEstimator::new(CUTOFF_HZ);
        e.update(0.0, dt);
        e.update(0.0, dt);
        e.update(1.0, dt);
        let peak = e.rate_rad_per_s();
        assert!(
            peak > 0.0 && peak <= omega * (1.0 + 1e-12),
            "dt {dt}: peak {peak}"
        );
        let mut prev = peak;
        for _ in 0..((2.0 / dt) as usize).max(50) {
            e.update(1.0, dt);
            let r = e.rate_rad_per_s();
            assert!(
                r.is_finite() && r.abs() <= prev.abs() + 1e-12,
                "dt {dt}: {r} after {prev}"
            );
            assert!(e.accel_rad_per_s2().is_finite());
            prev = r;
        }
        assert!(prev.abs() < 1e-6, "dt {dt}: rate did not decay ({prev})");
        assert!(
            e.accel_rad_per_s2().abs() < 1e-3,
            "dt {dt}: accel {}",
            e.accel_rad_per_s2()
        );
    }
    // Jittered dt spanning the whole range, noisy constant angle: bounded, no drift.
    let mut e = RateEstimator::new(CUTOFF_HZ);
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut max_rate: f64 = 0.0;
    for _ in 0..20_000 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let u = (x >> 11) as f64 / (1u64 << 53) as f64;
        let dt = 1e-5 * 1e4f64.powf(u); // log-uniform in [10 µs, 100 ms]
        let noise = ((x & 0xFF) as f64 / 255.0 - 0.5) * 1e-3;
        e.update(0.2 + noise, dt);
        max_rate = max_rate.max(e.rate_rad_per_s().abs());
        assert!(e.accel_rad_per_s2().is_finite());
    }
    assert!(max_rate <= omega * 1e-3 + 1e-12, "max rate {max_rate}");
}

#[test]
fn zero_dt_holds_and_the_first_sample_primes() {
    let mut e = RateEstimator::new(CUTOFF_HZ);
    e.update(5.0, 1e-3);
    assert!(e.is_primed());
    assert_eq!(e.rate_rad_per_s(), 0.0, "priming differentiates nothing");
    e.update(5.001, 1e-3);
    let r = e.rate_rad_per_s();
    assert!(r > 0.0);
    e.update(7.0, 0.0);
    assert_eq!(e.rate_rad_per_s(), r, "dt = 0 holds");
    e.update(7.0, f64::NAN);
    assert_eq!(e.rate_rad_per_s(), r, "non-finite dt holds");
    e.update(5.002, 1e-3);
    assert!(
        e.rate_rad_per_s() > 0.0 && e.rate_rad_per_s() < 2.0,
        "reference angle was held"
    );
}

#[test]
fn the_loop_estimates_the_rate_of_a_ramp_over_the_cycles_actual_dt() {
    let mut lp = PlantLoop::new(&cfg()).unwrap();
    let slope = -1.3;
    // Jittered cycle times (0.9..1.1 ms): the estimate must use each cycle's own dt.
    let mut t = 0u64;
    let mut last = None;
    for k in 0..1000u64 {
        t += MS - 100_000 + (k * 7919 % 200_001);
        let theta = slope * t as f64 * 1e-9;
        lp.on_sensor_sample(&sample(k, t, theta, 0.0, 10.0), t)
            .unwrap();
        last = Some(lp.step(t));
    }
    let s = last.unwrap().state;
    assert!(
        (s.column_rate_rad_per_s - slope).abs() < 1e-9,
        "{}",
        s.column_rate_rad_per_s
    );
    assert!(s.column_accel_rad_per_s2.abs() < 1e-6);
    assert!(!s.sensors_stale);
}
