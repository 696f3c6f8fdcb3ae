//! [`ServiceError`]: why a service could not start or stopped with an error.

use rig_config::ConfigError;
use rig_contract::ipc::IpcError;

/// Why a service could not start or stopped with an error. Every variant names the service.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServiceError {
    /// The command line, scenario or configuration is invalid.
    #[error("{service}: {source}")]
    Config {
        /// The service.
        service: &'static str,
        /// The cause (names the file, key and value).
        #[source]
        source: ConfigError,
    },
    /// A command-line value is invalid.
    #[error("{service}: {arg} {value:?}: {reason}")]
    Arg {
        /// The service.
        service: &'static str,
        /// The option.
        arg: &'static str,
        /// Its value.
        value: String,
        /// What is wrong.
        reason: String,
    },
    /// The IPC layer failed (names domain and topic).
    #[error("{service}: {source}")]
    Ipc {
        /// The service.
        service: &'static str,
        /// The cause.
        #[source]
        source: IpcError,
    },
    /// The CAN bus could not be opened or failed.
    #[error("{service}: CAN bus {bus}: {source}")]
    Bus {
        /// The service.
        service: &'static str,
        /// The bus (`virtual:<domain>/<bus>`, `socketcan:<if>`, ...).
        bus: String,
        /// The backend's error.
        #[source]
        source: rig_core::Cause,
    },
    /// The SIGINT/SIGTERM handler could not be installed.
    #[error("{service}: cannot install the SIGINT/SIGTERM handler: {source}")]
    Signal {
        /// The service.
        service: &'static str,
        /// ctrlc's error.
        #[source]
        source: ctrlc::Error,
    },
    /// The step function could not be built from the configuration.
    #[error("{service}: cannot build {what}: {source}")]
    Build {
        /// The service.
        service: &'static str,
        /// What.
        what: &'static str,
        /// The cause (the step's own error type).
        #[source]
        source: rig_core::Cause,
    },
    /// The lock-step protocol was violated (e.g. a step at an unexpected time).
    #[error("{service}: lock-step: {reason}")]
    Lockstep {
        /// The service.
        service: &'static str,
        /// What happened.
        reason: String,
    },
}
