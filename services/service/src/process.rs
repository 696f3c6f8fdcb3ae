//! Process basics: tracing, the SIGINT/SIGTERM [`StopFlag`] and a service binary's [`main`].

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::Parser;

use crate::ServiceError;

/// Installs the tracing subscriber (stderr; `RUST_LOG`, default `info`). Safe to call twice.
pub fn init_tracing() {
    init_tracing_with_default("info");
}

/// [`init_tracing`] with another default level when `RUST_LOG` is unset (e.g. `warn` for a
/// command that runs thousands of in-process rigs, whose services' `info` lines would bury
/// its own output).
pub fn init_tracing_with_default(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    // Colours only on a terminal: `rig up 2> run.log` gets plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(ansi)
        .try_init();
}

/// Set once SIGINT, SIGTERM or SIGHUP arrived.
#[derive(Debug, Clone, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// Installs the process's signal handler (once per process).
    pub fn install(service: &'static str) -> Result<Self, ServiceError> {
        let flag = Self::default();
        let f = flag.0.clone();
        ctrlc::set_handler(move || f.store(true, Ordering::Release))
            .map_err(|e| ServiceError::Signal { service, source: e })?;
        Ok(flag)
    }

    /// A stop was requested.
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Acquire)
    }

    /// Requests a stop (from inside the process).
    pub fn set(&self) {
        self.0.store(true, Ordering::Release);
    }

    /// The shared flag (for loops that take an `Arc<AtomicBool>`).
    pub fn arc(&self) -> Arc<AtomicBool> {
        self.0.clone()
    }
}

/// A service binary's `main`: tracing, the command line `C`, then `run`; an error is printed
/// on stderr (it names the service) and gives exit code 1. A stop by SIGINT/SIGTERM after
/// the safe state was driven is a success.
pub fn main<C: Parser>(run: impl FnOnce(C) -> Result<(), ServiceError>) -> ExitCode {
    init_tracing();
    let cli = C::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
