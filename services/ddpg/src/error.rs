//! The agent's errors.

/// What can go wrong building, running or training an agent.
#[derive(Debug, thiserror::Error)]
pub enum DdpgError {
    /// The configuration failed validation (each issue names its key).
    #[error("invalid DDPG configuration: {0}")]
    Config(#[from] rig_config::ConfigError),
    /// A value the agent cannot work with (zero dimension, zero capacity).
    #[error("{0}")]
    Invalid(String),
    /// A vector of the wrong length.
    #[error("{what} has {found} values, expected {expected}")]
    Dimension {
        what: &'static str,
        expected: usize,
        found: usize,
    },
    /// A NaN or infinite value where only finite ones make sense.
    #[error("{what} holds a non-finite value at index {index}")]
    NonFinite { what: &'static str, index: usize },
    /// The tensor library failed.
    #[error("tensor library: {0}")]
    Tensor(#[from] candle_core::Error),
}
