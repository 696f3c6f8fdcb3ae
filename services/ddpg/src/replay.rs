//! The experience buffer (seed §4.3.3: "a circular buffer"; Table 4.1: 1e5 transitions).

use crate::error::DdpgError;
use crate::rng::Rng;

/// One transition `(s, a, r, s', terminal)` as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub observation: Vec<f32>,
    pub action: Vec<f32>,
    pub reward: f32,
    pub next_observation: Vec<f32>,
    /// The episode ended in `s'` for good: its value is not bootstrapped.
    pub terminal: bool,
}

/// A minibatch in row-major flat arrays (`len` rows).
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    pub len: usize,
    pub observations: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_observations: Vec<f32>,
    /// 1 where the transition was terminal, else 0.
    pub terminals: Vec<f32>,
}

/// A circular buffer of transitions: once `capacity` is reached each push overwrites the
/// oldest. Storage grows as transitions arrive, up to `capacity`.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    observations: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_observations: Vec<f32>,
    terminals: Vec<f32>,
    len: usize,
    /// Slot the next push writes.
    next: usize,
    pushed: u64,
}

impl ReplayBuffer {
    /// An empty buffer for `capacity` (≥ 1) transitions of the given dimensions.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Result<Self, DdpgError> {
        if capacity == 0 {
            return Err(DdpgError::Invalid(
                "replay buffer capacity must be at least 1".into(),
            ));
        }
        Ok(Self {
            capacity,
            obs_dim,
            act_dim,
            observations: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_observations: Vec::new(),
            terminals: Vec::new(),
            len: 0,
            next: 0,
            pushed: 0,
        })
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Transitions held now (at most the capacity).
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Transitions pushed since creation (including overwritten ones).
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Stores one transition, overwriting the oldest when full. Refuses wrong lengths and
    /// non-finite values (they would poison every later minibatch).
    pub fn push(
        &mut self,
        observation: &[f32],
        action: &[f32],
        reward: f32,
        next_observation: &[f32],
        terminal: bool,
    ) -> Result<(), DdpgError> {
        check_len("observation", observation, self.obs_dim)?;
        check_len("action", action, self.act_dim)?;
        check_len("next observation", next_observation, self.obs_dim)?;
        check_finite("observation", observation)?;
        check_finite("action", action)?;
        check_finite("next observation", next_observation)?;
        check_finite("reward", &[reward])?;
        let t = if terminal { 1.0 } else { 0.0 };
        if self.len < self.capacity {
            self.observations.extend_from_slice(observation);
            self.actions.extend_from_slice(action);
            self.rewards.push(reward);
            self.next_observations.extend_from_slice(next_observation);
            self.terminals.push(t);
            self.len += 1;
        } else {
            let i = self.next;
            self.observations[i * self.obs_dim..(i + 1) * self.obs_dim]
                .copy_from_slice(observation);
            self.actions[i * self.act_dim..(i + 1) * self.act_dim].copy_from_slice(action);
            self.rewards[i] = reward;
            self.next_observations[i * self.obs_dim..(i + 1) * self.obs_dim]
                .copy_from_slice(next_observation);
            self.terminals[i] = t;
        }
        self.next = (self.next + 1) % self.capacity;
        self.pushed += 1;
        Ok(())
    }

    /// The transition in slot `i` (slots are in push order until the buffer wraps).
    pub fn get(&self, i: usize) -> Option<Transition> {
        if i >= self.len {
            return None;
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        Some(Transition {
            observation: self.observations[i * o..(i + 1) * o].to_vec(),
            action: self.actions[i * a..(i + 1) * a].to_vec(),
            reward: self.rewards[i],
            next_observation: self.next_observations[i * o..(i + 1) * o].to_vec(),
            terminal: self.terminals[i] != 0.0,
        })
    }

    /// `n` transitions drawn uniformly, with replacement, with `rng`. `None` if empty.
    pub fn sample(&self, n: usize, rng: &mut Rng) -> Option<Batch> {
        if self.len == 0 {
            return None;
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut b = Batch {
            len: n,
            observations: Vec::with_capacity(n * o),
            actions: Vec::with_capacity(n * a),
            rewards: Vec::with_capacity(n),
            next_observations: Vec::with_capacity(n * o),
            terminals: Vec::with_capacity(n),
        };
        for _ in 0..n {
            let i = rng.below(self.len);
            b.observations
                .extend_from_slice(&self.observations[i * o..(i + 1) * o]);
            b.actions
                .extend_from_slice(&self.actions[i * a..(i + 1) * a]);
            b.rewards.push(self.rewards[i]);
            b.next_observations
                .extend_from_slice(&self.next_observations[i * o..(i + 1) * o]);
            b.terminals.push(self.terminals[i]);
        }
        Some(b)
    }
}

pub(crate) fn check_len(what: &'static str, v: &[f32], expected: usize) -> Result<(), DdpgError> {
    if v.len() == expected {
        Ok(())
    } else {
        Err(DdpgError::Dimension {
            what,
            expected,
            found: v.len(),
        })
    }
}

pub(crate) fn check_finite(what: &'static str, v: &[f32]) -> Result<(), DdpgError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(DdpgError::NonFinite { what, index }),
    }
}
