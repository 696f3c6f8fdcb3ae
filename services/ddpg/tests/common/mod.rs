//! Toy environments whose optimal policy is known.
#![allow(dead_code)]

use rig_ddpg::{Environment, Rng, Step};

/// A contextual bandit: the observation is a target `t` in [-1, 1]; one action `a`, reward
/// `−(a − t)²`, then the episode ends (terminal). The optimal policy is `a = t`, return 0.
#[derive(Debug, Default)]
pub struct Reach {
    target: f32,
}

impl Reach {
    /// Sets the target directly (for evaluating a policy on a fixed grid).
    pub fn with_target(target: f32) -> Self {
        Self { target }
    }
}

#[derive(Debug, thiserror::Error)]
#[error("toy environment failed")]
pub struct ToyError;

impl Environment for Reach {
    type Error = ToyError;
    fn observation_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, ToyError> {
        self.target = Rng::new(seed).uniform(-1.0, 1.0) as f32;
        Ok(vec![self.target])
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, ToyError> {
        let e = action[0] - self.target;
        Ok(Step {
            observation: vec![self.target],
            reward: -e * e,
            terminal: true,
            truncated: false,
        })
    }
}

/// The mean return of `act` on [`Reach`] over 21 targets evenly spaced in [-1, 1].
pub fn reach_score(mut act: impl FnMut(&[f32]) -> Vec<f32>) -> f32 {
    let n = 21;
    let mut total = 0.0;
    for i in 0..n {
        let t = -1.0 + 2.0 * i as f32 / (n - 1) as f32;
        let mut env = Reach::with_target(t);
        let a = act(&[t]);
        total += env.step(&a).unwrap().reward;
    }
    total / n as f32
}

/// A 1-D point that moves by `0.25·a` per step (clipped to [-1, 1]) toward a target;
/// observation `[x, target]`, reward `−|x' − target|`, truncated after `len` steps.
#[derive(Debug)]
pub struct Walk {
    pub x: f32,
    pub target: f32,
    pub t: usize,
    pub len: usize,
}

impl Walk {
    pub fn new(len: usize) -> Self {
        Self {
            x: 0.0,
            target: 0.0,
            t: 0,
            len,
        }
    }
}

impl Environment for Walk {
    type Error = ToyError;
    fn observation_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, ToyError> {
        let mut r = Rng::new(seed);
        self.x = r.uniform(-1.0, 1.0) as f32;
        self.target = r.uniform(-1.0, 1.0) as f32;
        self.t = 0;
        Ok(vec![self.x, self.target])
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, ToyError> {
        self.x = (self.x + 0.25 * action[0]).clamp(-1.0, 1.0);
        self.t += 1;
        Ok(Step {
            observation: vec![self.x, self.target],
            reward: -(self.x - self.target).abs(),
            terminal: false,
            truncated: self.t >= self.len,
        })
    }
}
