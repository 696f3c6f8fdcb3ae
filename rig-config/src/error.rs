use std::fmt;

/// One invalid value: which key, what it was, what is allowed.
#[derive(Debug, Clone, PartialEq)]
pub struct Issue {
    /// Dotted path of the key, e.g. `mechanics.torque_sensor_stiffness_nm_per_rad`.
    pub key: String,
    /// The offending value as written.
    pub value: String,
    /// What would have been accepted, e.g. `> 0 and finite`.
    pub allowed: String,
}

impl fmt::Display for Issue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}: allowed {}", self.key, self.value, self.allowed)
    }
}

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config {file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    /// Not TOML, a mistyped value, a missing or unknown key (toml's message names the key
    /// and the line).
    #[error("config {file}: {message}")]
    Parse { file: String, message: String },
    /// Parsed, but one or more values are out of range.
    #[error("config {file}: {} invalid value(s):\n  {}", issues.len(), issues.iter().map(|i| i.to_string()).collect::<Vec<_>>().join("\n  "))]
    Invalid { file: String, issues: Vec<Issue> },
    /// `preset = "..."` names no shipped preset.
    #[error("config {file}: unknown preset {name:?}; known presets: {known}")]
    UnknownPreset {
        file: String,
        name: String,
        known: String,
    },
    /// `--scenario ARG` is neither a shipped scenario's name nor a readable file.
    #[error(
        "scenario {arg:?} is neither a shipped scenario (known: {known}) nor a readable file: {source}"
    )]
    UnknownScenario {
        arg: String,
        known: String,
        #[source]
        source: std::io::Error,
    },
    /// The configuration could not be written back as TOML.
    #[error("config cannot be serialised: {0}")]
    Serialize(String),
}

impl ConfigError {
    /// The invalid values, if this is a range error.
    pub fn issues(&self) -> &[Issue] {
        match self {
            ConfigError::Invalid { issues, .. } => issues,
            _ => &[],
        }
    }
}
