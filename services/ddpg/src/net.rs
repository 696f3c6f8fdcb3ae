//! The actor's and the critic's network: a multilayer perceptron of ReLU hidden layers
//! (seed §4.3.3: three hidden layers of 100 ReLU units) on candle.
//!
//! Layer `i` computes `x · Wᵢ + bᵢ` with `Wᵢ` of shape `(inputs, outputs)` (the transpose of
//! PyTorch's convention) and `bᵢ` of shape `(outputs)`; in a policy file they are the
//! tensors `layer{i}.weight` and `layer{i}.bias`.

use crate::error::DdpgError;
use crate::rng::Rng;
use candle_core::{Device, Tensor, Var};

/// What the last layer's output goes through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Output {
    /// Nothing (the critic's Q value).
    Linear,
    /// `tanh`, into [-1, 1] (the actor's action).
    Tanh,
}

/// Initial weights of the last layer are uniform in ±this (Lillicrap et al. 2016, §7: so
/// that the first policy and value estimates are near zero); the other layers use
/// ±1/√fan_in.
const FINAL_LAYER_INIT: f64 = 3e-3;

/// A trainable MLP: each weight and bias is a candle [`Var`].
#[derive(Debug)]
pub(crate) struct Mlp {
    layers: Vec<(Var, Var)>,
    output: Output,
}

impl Mlp {
    /// Layers of sizes `dims[0] → dims[1] → … → dims[n]`, ReLU between, `output` after the
    /// last, weights drawn from `rng` (seeded, so the same seed gives the same network).
    pub(crate) fn new(dims: &[usize], output: Output, rng: &mut Rng) -> Result<Self, DdpgError> {
        if dims.len() < 2 || dims.contains(&0) {
            return Err(DdpgError::Invalid(format!(
                "network layer sizes must be at least two non-zero numbers, got {dims:?}"
            )));
        }
        let dev = Device::Cpu;
        let mut layers = Vec::with_capacity(dims.len() - 1);
        for (i, pair) in dims.windows(2).enumerate() {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            let bound = if i + 2 == dims.len() {
                FINAL_LAYER_INIT
            } else {
                1.0 / (fan_in as f64).sqrt()
            };
            let w: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| rng.uniform(-bound, bound) as f32)
                .collect();
            let b: Vec<f32> = (0..fan_out)
                .map(|_| rng.uniform(-bound, bound) as f32)
                .collect();
            layers.push((
                Var::from_vec(w, (fan_in, fan_out), &dev)?,
                Var::from_vec(b, fan_out, &dev)?,
            ));
        }
        Ok(Self { layers, output })
    }

    /// A copy with its own storage (a target network's start: seed Algorithm 3, "ρ_trg = ρ").
    pub(crate) fn deep_copy(&self) -> Result<Self, DdpgError> {
        let layers = self
            .layers
            .iter()
            .map(|(w, b)| {
                Ok((
                    Var::from_tensor(&w.as_tensor().copy()?)?,
                    Var::from_tensor(&b.as_tensor().copy()?)?,
                ))
            })
            .collect::<Result<Vec<_>, DdpgError>>()?;
        Ok(Self {
            layers,
            output: self.output,
        })
    }

    pub(crate) fn forward(&self, x: &Tensor) -> Result<Tensor, DdpgError> {
        Ok(forward(
            self.layers
                .iter()
                .map(|(w, b)| (w.as_tensor(), b.as_tensor())),
            self.layers.len(),
            self.output,
            x,
        )?)
    }

    /// Every weight and bias, for an optimiser.
    pub(crate) fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect()
    }

    /// Soft target update (seed Eq. 4.19-4.20): `self ← τ·online + (1 − τ)·self`.
    pub(crate) fn soft_update_from(&self, online: &Mlp, tau: f64) -> Result<(), DdpgError> {
        for ((tw, tb), (ow, ob)) in self.layers.iter().zip(&online.layers) {
            soft_update(tw, ow.as_tensor(), tau)?;
            soft_update(tb, ob.as_tensor(), tau)?;
        }
        Ok(())
    }

    /// The weights and biases as detached tensors named `layer{i}.weight`/`.bias`.
    pub(crate) fn named_tensors(&self) -> Vec<(String, Tensor)> {
        self.layers
            .iter()
            .enumerate()
            .flat_map(|(i, (w, b))| {
                [
                    (format!("layer{i}.weight"), w.as_detached_tensor()),
                    (format!("layer{i}.bias"), b.as_detached_tensor()),
                ]
            })
            .collect()
    }

    /// Every parameter tensor flattened, in layer order (weight, bias, weight, …).
    pub(crate) fn parameters(&self) -> Result<Vec<Vec<f32>>, DdpgError> {
        self.layers
            .iter()
            .flat_map(|(w, b)| [w, b])
            .map(|v| Ok(v.as_tensor().flatten_all()?.to_vec1::<f32>()?))
            .collect()
    }
}

/// `target ← τ·online + (1 − τ)·target`, elementwise in f32 as
/// `online·(τ as f32) + target·((1 − τ) as f32)` (seed Eq. 4.19-4.20).
pub fn soft_update(target: &Var, online: &Tensor, tau: f64) -> Result<(), DdpgError> {
    let mixed = ((online * tau)? + (target.as_tensor() * (1.0 - tau))?)?;
    target.set(&mixed)?;
    Ok(())
}

/// The forward pass over `(weight, bias)` pairs (shared by training and frozen policies).
pub(crate) fn forward<'a>(
    layers: impl Iterator<Item = (&'a Tensor, &'a Tensor)>,
    count: usize,
    output: Output,
    x: &Tensor,
) -> candle_core::Result<Tensor> {
    let mut h = x.clone();
    for (i, (w, b)) in layers.enumerate() {
        h = h.matmul(w)?.broadcast_add(b)?;
        if i + 1 < count {
            h = h.relu()?;
        }
    }
    Ok(match output {
        Output::Linear => h,
        Output::Tanh => h.tanh()?,
    })
}
