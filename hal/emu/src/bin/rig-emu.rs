//! `rig-emu`: the rig's steering, grip and motor nodes, emulated on a CAN bus.

use clap::Parser;
use rig_config::RigConfig;
use rig_emu::IntentProfile;
use rig_emu::shell::{EmuOptions, run};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Emulated steering hardware: plays the rig's three CAN nodes frame for frame, driven by the
/// seed's physics and a simulated driver. By default on a fresh virtual bus, served over
/// socketcand on 127.0.0.1:29536.
#[derive(Debug, Parser)]
#[command(name = "rig-emu", version)]
struct Cli {
    /// Rig configuration file (TOML); it may start from a preset with `preset = "..."`.
    #[arg(long, conflicts_with = "preset")]
    config: Option<PathBuf>,
    /// A shipped preset (seed-ch2-assistive, seed-ch2-active-safety, seed-ch4-assistive,
    /// seed-ch4-active-safety, rig-hardware).
    #[arg(long)]
    preset: Option<String>,
    /// iceoryx2 domain of the virtual bus (overrides rig.domain).
    #[arg(long)]
    domain: Option<String>,
    /// Virtual bus name (overrides bus.name of a virtual bus).
    #[arg(long)]
    bus: Option<String>,
    /// Port of the socketcand server on 127.0.0.1 (0 picks a free one).
    #[arg(long, default_value_t = 29536)]
    socketcand_port: u16,
    /// Do not start the socketcand server.
    #[arg(long)]
    no_socketcand: bool,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Seconds between status lines (0: none).
    #[arg(long, default_value_t = 1.0)]
    status_every: f64,
    /// Seed of the driver's and the sensors' random streams.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The driver holds this intent (rad) instead of following seed Eq. 2.24.
    #[arg(long, allow_hyphen_values = true)]
    hold_intent: Option<f64>,
}

fn seconds(name: &str, v: f64) -> Result<Option<Duration>, String> {
    if v == 0.0 {
        return Ok(None);
    }
    Duration::try_from_secs_f64(v)
        .map(Some)
        .map_err(|_| format!("--{name} {v}: expected a non-negative number of seconds"))
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match options(&cli).and_then(|o| go(&o)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rig-emu: {e}");
            ExitCode::FAILURE
        }
    }
}

fn options(cli: &Cli) -> Result<EmuOptions, String> {
    let mut config = match (&cli.config, &cli.preset) {
        (Some(path), _) => RigConfig::load(path),
        (None, Some(name)) => RigConfig::preset(name),
        (None, None) => RigConfig::preset(rig_config::presets::DEFAULT),
    }
    .map_err(|e| e.to_string())?;
    if let Some(d) = &cli.domain {
        config.rig.domain = d.clone();
    }
    if let Some(b) = &cli.bus {
        match &mut config.bus {
            rig_config::BusSection::Virtual { name, .. } => *name = b.clone(),
            other => return Err(format!("--bus {b}: the configured bus is not virtual ({other:?})")),
        }
    }
    config.check("command line").map_err(|e| e.to_string())?;
    let intent = match cli.hold_intent {
        Some(a) if a.is_finite() => Some(IntentProfile::Constant { angle_rad: a }),
        Some(a) => return Err(format!("--hold-intent {a}: expected a finite angle in rad")),
        None => None,
    };
    Ok(EmuOptions {
        config,
        intent,
        seed: cli.seed,
        socketcand_port: (!cli.no_socketcand).then_some(cli.socketcand_port),
        duration: match cli.duration {
            Some(d) => seconds("duration", d)?,
            None => None,
        },
        status_every: seconds("status-every", cli.status_every)?,
    })
}

fn go(options: &EmuOptions) -> Result<(), String> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Release))
        .map_err(|e| format!("cannot install the Ctrl-C handler: {e}"))?;
    run(options, stop).map(|_| ()).map_err(|e| e.to_string())
}
