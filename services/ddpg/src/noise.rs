//! Ornstein-Uhlenbeck exploration noise (seed Algorithm 3, step 1; Lillicrap et al. 2016).

use crate::rng::Rng;

/// A vector Ornstein-Uhlenbeck process, one independent component per action, stepped by
/// Euler-Maruyama: `x ← x + θ (μ − x) dt + σ √dt N(0, 1)`. Starts (and [`Self::reset`]s) at μ.
#[derive(Debug, Clone)]
pub struct OuNoise {
    theta: f64,
    sigma: f64,
    mean: f64,
    dt: f64,
    state: Vec<f64>,
    rng: Rng,
}

impl OuNoise {
    /// A process of `dim` components with the given parameters, drawing from `rng`.
    pub fn new(dim: usize, theta: f64, sigma: f64, mean: f64, dt: f64, rng: Rng) -> Self {
        Self {
            theta,
            sigma,
            mean,
            dt,
            state: vec![mean; dim],
            rng,
        }
    }

    /// Back to μ (at the start of each episode). The random stream goes on.
    pub fn reset(&mut self) {
        self.state.iter_mut().for_each(|x| *x = self.mean);
    }

    /// Advances one step and returns the new state.
    pub fn sample(&mut self) -> &[f64] {
        let sd = self.sigma * self.dt.sqrt();
        for x in &mut self.state {
            *x += self.theta * (self.mean - *x) * self.dt + sd * self.rng.normal();
        }
        &self.state
    }

    /// The current state (without stepping).
    pub fn state(&self) -> &[f64] {
        &self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stationary_variance_matches_theory() {
        // The Euler-discretised process x' = (1 - θdt) x + σ√dt n has stationary variance
        // σ² dt / (1 - (1 - θ dt)²).
        let (theta, sigma, dt) = (0.15, 0.3, 1.0);
        let mut n = OuNoise::new(1, theta, sigma, 0.0, dt, Rng::new(9));
        for _ in 0..1000 {
            n.sample();
        }
        let mut sq = 0.0;
        let count = 200_000;
        for _ in 0..count {
            let x = n.sample()[0];
            sq += x * x;
        }
        let var = sq / count as f64;
        let a: f64 = 1.0 - theta * dt;
        let expected = sigma * sigma * dt / (1.0 - a * a);
        assert!((var / expected - 1.0).abs() < 0.05, "{var} vs {expected}");
        n.reset();
        assert_eq!(n.state(), &[0.0]);
    }
}
