//! A trained actor on disk, and the online policy the rig runs.
//!
//! A policy is two files side by side:
//!
//! * `NAME.safetensors` (any extension but `.toml`): the actor's weights, f32, tensors
//!   `layer{i}.weight` of shape `(inputs, outputs)` and `layer{i}.bias` of shape
//!   `(outputs)` for `i = 0..=hidden_layers` (the forward pass is `x · W + b`, ReLU between
//!   layers, `tanh` after the last);
//! * `NAME.toml`, the sidecar ([`PolicyMeta`]): file format version, the crate and candle
//!   versions that wrote it, the observation and action dimensions, the training seed, the
//!   per-episode training returns and the whole [`DdpgConfig`].
//!
//! [`Policy::load`] checks everything against everything (dims, shapes, dtype, finiteness,
//! the config's ranges) and refuses with a [`PolicyError`] naming the file and the fault.

use crate::agent::Agent;
use crate::net::{Output, forward};
use candle_core::{DType, Device, Tensor};
use rig_config::{Checker, DdpgConfig, Validate};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The sidecar's format version this crate writes and reads.
pub const POLICY_FORMAT_VERSION: u32 = 1;

/// The candle version this crate is built against (pinned in the workspace's Cargo.toml;
/// a test holds the two together).
pub const CANDLE_VERSION: &str = "0.9.2";

/// Why a policy could not be loaded, saved or run.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{}: cannot {action}: {source}", file.display())]
    Io {
        file: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: the weights file must not end in .toml (that name is its sidecar's)", file.display())]
    WeightsNamedToml { file: PathBuf },
    #[error("{}: not a valid policy sidecar: {reason}", file.display())]
    Sidecar { file: PathBuf, reason: String },
    #[error("{}: not a valid safetensors file: {reason}", file.display())]
    Corrupt { file: PathBuf, reason: String },
    #[error("{}: tensor `{tensor}` is missing", file.display())]
    MissingTensor { file: PathBuf, tensor: String },
    #[error("{}: tensor `{tensor}` is not part of a policy", file.display())]
    UnexpectedTensor { file: PathBuf, tensor: String },
    #[error("{}: tensor `{tensor}` is {found:?}, expected f32", file.display())]
    DType {
        file: PathBuf,
        tensor: String,
        found: DType,
    },
    #[error("{}: tensor `{tensor}` has shape {found:?}, expected {expected:?} (from the sidecar's dims and config)", file.display())]
    Shape {
        file: PathBuf,
        tensor: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    #[error("{}: tensor `{tensor}` holds a non-finite value at index {index}", file.display())]
    NonFinite {
        file: PathBuf,
        tensor: String,
        index: usize,
    },
    #[error("{}: the policy is for {found_obs} observations and {found_act} actions, expected {expected_obs} and {expected_act}", file.display())]
    Dims {
        file: PathBuf,
        expected_obs: usize,
        expected_act: usize,
        found_obs: usize,
        found_act: usize,
    },
    #[error("observation has {found} values, the policy expects {expected}")]
    Observation { expected: usize, found: usize },
    #[error("observation holds a non-finite value at index {index}")]
    NonFiniteObservation { index: usize },
    #[error("tensor library: {0}")]
    Tensor(#[from] candle_core::Error),
}

/// The sidecar of a policy file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyMeta {
    /// [`POLICY_FORMAT_VERSION`] when written.
    pub format_version: u32,
    /// `rig-ddpg`'s version that wrote the file.
    pub crate_version: String,
    /// candle's version that wrote the file.
    pub candle_version: String,
    pub observation_dim: usize,
    pub action_dim: usize,
    /// The training seed (a string: TOML integers stop at 2^63 − 1).
    #[serde(with = "u64_as_string")]
    pub seed: u64,
    /// Each training episode's total reward, in order.
    pub training_curve: Vec<f32>,
    /// The hyperparameters it was trained with.
    pub config: DdpgConfig,
}

mod u64_as_string {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &u64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&v.to_string())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
        let text = String::deserialize(d)?;
        text.parse()
            .map_err(|e| serde::de::Error::custom(format!("seed `{text}`: {e}")))
    }
}

/// A trained actor, frozen: what the rig loads ([`Policy::load`]) and runs online
/// ([`Policy::act`]).
#[derive(Debug, Clone)]
pub struct Policy {
    layers: Vec<(Tensor, Tensor)>,
    meta: PolicyMeta,
}

/// The sidecar's path for the weights file `weights`: the same name with extension `.toml`.
pub fn sidecar_path(weights: &Path) -> PathBuf {
    weights.with_extension("toml")
}

fn is_toml(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("toml"))
}

impl Policy {
    /// The agent's current actor, with `training_curve` (episode returns) for the sidecar.
    pub fn from_agent(agent: &Agent, training_curve: Vec<f32>) -> Result<Self, PolicyError> {
        let layers = agent
            .actor_tensors()
            .chunks(2)
            .map(|pair| match pair {
                [(_, w), (_, b)] => Ok((w.copy()?, b.copy()?)),
                _ => Err(PolicyError::Tensor(candle_core::Error::Msg(
                    "actor has an odd number of tensors".into(),
                ))),
            })
            .collect::<Result<Vec<_>, PolicyError>>()?;
        Ok(Self {
            layers,
            meta: PolicyMeta {
                format_version: POLICY_FORMAT_VERSION,
                crate_version: env!("CARGO_PKG_VERSION").to_string(),
                candle_version: CANDLE_VERSION.to_string(),
                observation_dim: agent.observation_dim(),
                action_dim: agent.action_dim(),
                seed: agent.seed(),
                training_curve,
                config: agent.config().clone(),
            },
        })
    }

    pub fn meta(&self) -> &PolicyMeta {
        &self.meta
    }

    pub fn observation_dim(&self) -> usize {
        self.meta.observation_dim
    }

    pub fn action_dim(&self) -> usize {
        self.meta.action_dim
    }

    /// The greedy action for `observation`, each component in [-1, 1].
    pub fn act(&self, observation: &[f32]) -> Result<Vec<f32>, PolicyError> {
        let n = self.meta.observation_dim;
        if observation.len() != n {
            return Err(PolicyError::Observation {
                expected: n,
                found: observation.len(),
            });
        }
        if let Some(index) = observation.iter().position(|x| !x.is_finite()) {
            return Err(PolicyError::NonFiniteObservation { index });
        }
        let s = Tensor::from_slice(observation, (1, n), &Device::Cpu)?;
        let out = forward(
            self.layers.iter().map(|(w, b)| (w, b)),
            self.layers.len(),
            Output::Tanh,
            &s,
        )?;
        Ok(out.flatten_all()?.to_vec1::<f32>()?)
    }

    /// The actor's parameters, each tensor flattened, in layer order (weight, bias, …).
    pub fn parameters(&self) -> Result<Vec<Vec<f32>>, PolicyError> {
        self.layers
            .iter()
            .flat_map(|(w, b)| [w, b])
            .map(|t| Ok(t.flatten_all()?.to_vec1::<f32>()?))
            .collect()
    }

    /// Writes `weights` (safetensors) and its sidecar ([`sidecar_path`]).
    pub fn save(&self, weights: &Path) -> Result<(), PolicyError> {
        if is_toml(weights) {
            return Err(PolicyError::WeightsNamedToml {
                file: weights.to_path_buf(),
            });
        }
        let tensors: HashMap<String, Tensor> = self
            .layers
            .iter()
            .enumerate()
            .flat_map(|(i, (w, b))| {
                [
                    (format!("layer{i}.weight"), w.clone()),
                    (format!("layer{i}.bias"), b.clone()),
                ]
            })
            .collect();
        candle_core::safetensors::save(&tensors, weights).map_err(|e| PolicyError::Io {
            file: weights.to_path_buf(),
            action: "write",
            source: std::io::Error::other(e.to_string()),
        })?;
        let sidecar = sidecar_path(weights);
        let text = toml::to_string(&self.meta).map_err(|e| PolicyError::Sidecar {
            file: sidecar.clone(),
            reason: e.to_string(),
        })?;
        std::fs::write(&sidecar, text).map_err(|source| PolicyError::Io {
            file: sidecar,
            action: "write",
            source,
        })
    }

    /// Reads a policy written by [`Policy::save`], checking every tensor against the
    /// sidecar's dims and config.
    pub fn load(weights: &Path) -> Result<Self, PolicyError> {
        if is_toml(weights) {
            return Err(PolicyError::WeightsNamedToml {
                file: weights.to_path_buf(),
            });
        }
        let meta = read_sidecar(&sidecar_path(weights))?;
        let file = || weights.to_path_buf();
        let bytes = std::fs::read(weights).map_err(|source| PolicyError::Io {
            file: file(),
            action: "read",
            source,
        })?;
        let mut tensors =
            candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).map_err(|e| {
                PolicyError::Corrupt {
                    file: file(),
                    reason: e.to_string(),
                }
            })?;
        let c = &meta.config;
        let dims: Vec<usize> = [meta.observation_dim]
            .into_iter()
            .chain(std::iter::repeat_n(c.hidden_units, c.hidden_layers))
            .chain([meta.action_dim])
            .collect();
        let mut layers = Vec::with_capacity(dims.len() - 1);
        for (i, pair) in dims.windows(2).enumerate() {
            let mut take = |name: String, expected: Vec<usize>| {
                let t = tensors
                    .remove(&name)
                    .ok_or_else(|| PolicyError::MissingTensor {
                        file: file(),
                        tensor: name.clone(),
                    })?;
                check_tensor(&t, &name, &expected, weights)?;
                Ok::<_, PolicyError>(t)
            };
            let w = take(format!("layer{i}.weight"), vec![pair[0], pair[1]])?;
            let b = take(format!("layer{i}.bias"), vec![pair[1]])?;
            layers.push((w, b));
        }
        let mut extra: Vec<String> = tensors.into_keys().collect();
        extra.sort();
        if let Some(tensor) = extra.into_iter().next() {
            return Err(PolicyError::UnexpectedTensor {
                file: file(),
                tensor,
            });
        }
        Ok(Self { layers, meta })
    }

    /// [`Policy::load`], then refuses a policy for other dimensions than the caller's.
    pub fn load_for(weights: &Path, obs_dim: usize, act_dim: usize) -> Result<Self, PolicyError> {
        let p = Self::load(weights)?;
        if p.meta.observation_dim != obs_dim || p.meta.action_dim != act_dim {
            return Err(PolicyError::Dims {
                file: weights.to_path_buf(),
                expected_obs: obs_dim,
                expected_act: act_dim,
                found_obs: p.meta.observation_dim,
                found_act: p.meta.action_dim,
            });
        }
        Ok(p)
    }
}

fn read_sidecar(path: &Path) -> Result<PolicyMeta, PolicyError> {
    let text = std::fs::read_to_string(path).map_err(|source| PolicyError::Io {
        file: path.to_path_buf(),
        action: "read",
        source,
    })?;
    let bad = |reason: String| PolicyError::Sidecar {
        file: path.to_path_buf(),
        reason,
    };
    let meta: PolicyMeta = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    if meta.format_version != POLICY_FORMAT_VERSION {
        return Err(bad(format!(
            "format_version {} (this build reads {POLICY_FORMAT_VERSION})",
            meta.format_version
        )));
    }
    let mut c = Checker::new();
    meta.config.validate(&mut c);
    if let Err(e) = c.finish("config") {
        return Err(bad(e.to_string()));
    }
    // Bounds that keep a hostile sidecar from asking for absurd shapes.
    for (key, v) in [
        ("observation_dim", meta.observation_dim),
        ("action_dim", meta.action_dim),
    ] {
        if !(1..=1 << 20).contains(&v) {
            return Err(bad(format!("{key} = {v}, expected in [1, 1048576]")));
        }
    }
    Ok(meta)
}

fn check_tensor(
    t: &Tensor,
    name: &str,
    expected: &[usize],
    file: &Path,
) -> Result<(), PolicyError> {
    if t.dtype() != DType::F32 {
        return Err(PolicyError::DType {
            file: file.to_path_buf(),
            tensor: name.to_string(),
            found: t.dtype(),
        });
    }
    if t.dims() != expected {
        return Err(PolicyError::Shape {
            file: file.to_path_buf(),
            tensor: name.to_string(),
            expected: expected.to_vec(),
            found: t.dims().to_vec(),
        });
    }
    let values = t.flatten_all()?.to_vec1::<f32>()?;
    if let Some(index) = values.iter().position(|x| !x.is_finite()) {
        return Err(PolicyError::NonFinite {
            file: file.to_path_buf(),
            tensor: name.to_string(),
            index,
        });
    }
    Ok(())
}
