//! Rate and acceleration of the column from the encoder angle.
//!
//! The encoder gives θ_S only. θ̇_S and θ̈_S (needed by the impedance law, Eq. 2.2b, and by
//! the seed's voltage feedback, Eq. 3.6) come from differentiating over each cycle's actual
//! dt followed by a first-order low-pass at ω_c = 2π·`rate_filter_cutoff_hz`:
//!
//! ```text
//! s_k      = (θ_k − θ_{k−1}) / dt_k                      slope over the cycle
//! a_k      = exp(−ω_c dt_k)
//! θ̇_k     = a_k θ̇_{k−1} + (1 − a_k) s_k                 exact discretisation
//! θ̈_k     = a_k θ̈_{k−1} + (1 − a_k) (θ̇_k − θ̇_{k−1}) / dt_k
//! ```
//!
//! The rate line is the exact solution over the interval of the filtered differentiator
//! ω_c s / (s + ω_c) driven by θ_S interpolated linearly between the two samples (the slope
//! is constant within the interval, so a zero-order hold on it is exact). Because
//! 0 < a_k < 1 for every dt_k > 0 the recursion is a convex combination: stable for any dt
//! (10 µs or 100 ms alike), with unit DC gain, so the rate of a ramp converges to its slope.
//! The acceleration is the same filter applied to the differentiated rate estimate; its
//! effective gain (1 − a_k)/dt_k ≤ ω_c is bounded for every dt.
//!
//! dt = 0 (two cycles at the same time, or a clock that went backwards) holds the estimates
//! and the reference angle. The first sample after [`RateEstimator::reset`] primes the
//! estimator (rate and acceleration 0) instead of differentiating a jump from nothing.

/// Filtered differentiator of the column angle (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateEstimator {
    omega_rad_per_s: f64,
    prev_angle_rad: f64,
    rate_rad_per_s: f64,
    accel_rad_per_s2: f64,
    primed: bool,
}

impl RateEstimator {
    /// An unprimed estimator with cut-off `cutoff_hz` (must be finite and > 0: checked by
    /// [`crate::PlantLoop::new`]).
    pub fn new(cutoff_hz: f64) -> Self {
        Self {
            omega_rad_per_s: 2.0 * std::f64::consts::PI * cutoff_hz,
            prev_angle_rad: 0.0,
            rate_rad_per_s: 0.0,
            accel_rad_per_s2: 0.0,
            primed: false,
        }
    }

    /// Forgets the history: the next [`RateEstimator::update`] primes again.
    pub fn reset(&mut self) {
        self.prev_angle_rad = 0.0;
        self.rate_rad_per_s = 0.0;
        self.accel_rad_per_s2 = 0.0;
        self.primed = false;
    }

    /// `true` once an angle has been taken since construction or the last reset.
    pub fn is_primed(&self) -> bool {
        self.primed
    }

    /// θ̇_S estimate.
    pub fn rate_rad_per_s(&self) -> f64 {
        self.rate_rad_per_s
    }

    /// θ̈_S estimate.
    pub fn accel_rad_per_s2(&self) -> f64 {
        self.accel_rad_per_s2
    }

    /// Takes the angle of this cycle, `dt_s` after the previous one. A non-finite angle
    /// resets the estimator; a non-finite or non-positive `dt_s` holds it.
    pub fn update(&mut self, angle_rad: f64, dt_s: f64) {
        if !angle_rad.is_finite() {
            self.reset();
            return;
        }
        if !self.primed {
            self.prev_angle_rad = angle_rad;
            self.rate_rad_per_s = 0.0;
            self.accel_rad_per_s2 = 0.0;
            self.primed = true;
            return;
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let slope = (angle_rad - self.prev_angle_rad) / dt_s;
        // 1 − a, accurate for small ω dt.
        let one_minus_a = -(-self.omega_rad_per_s * dt_s).exp_m1();
        let a = 1.0 - one_minus_a;
        let rate = a * self.rate_rad_per_s + one_minus_a * slope;
        let accel_raw = (rate - self.rate_rad_per_s) / dt_s;
        let accel = a * self.accel_rad_per_s2 + one_minus_a * accel_raw;
        if rate.is_finite() && accel.is_finite() {
            self.rate_rad_per_s = rate;
            self.accel_rad_per_s2 = accel;
            self.prev_angle_rad = angle_rad;
        } else {
            // Unreachable with finite inputs (|slope| ≤ 200 rad / 1 ns); kept as a guard.
            self.reset();
        }
    }
}
