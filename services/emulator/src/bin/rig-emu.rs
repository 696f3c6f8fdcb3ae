//! `rig-emu`: the rig's steering, grip and motor nodes, emulated on a CAN bus.
//!
//! Two ways to run it:
//! * stand-alone (neither `--scenario` nor `--clock`): real time, the preset's (or
//!   `--config`'s) rig with the seed's Eq. 2.24 driver, as before;
//! * as a service of the rig (`rig up` starts it so): the common service options
//!   (`--scenario`, `--clock`, `--domain`, `--config`, `--hardware`) choose the scenario's
//!   driver and configuration, on the domain's virtual bus unless `--hardware`; in
//!   `--clock lock-step` it runs phase 0 of every step the supervisor requests.

use clap::Parser;
use rig_config::RigConfig;
use rig_contract::ServiceId;
use rig_emu::{DriverScenario, IntentProfile};
use rig_emulator::process::{EmuOptions, run, run_lockstep, run_with};
use rig_service::{CommonArgs, Shell, force_virtual};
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
    /// The rig service options (--scenario or --clock make it run as a service of `rig up`).
    #[command(flatten)]
    common: CommonArgs,
    /// A shipped preset (seed-ch2-assistive, seed-ch2-active-safety, seed-ch4-assistive,
    /// seed-ch4-active-safety, rig-hardware) instead of the scenario's configuration.
    #[arg(long, conflicts_with = "config")]
    preset: Option<String>,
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
    /// Seed of the driver's and the sensors' random streams [default: the scenario's, or 0].
    #[arg(long)]
    seed: Option<u64>,
    /// The driver holds this intent (rad) instead of following the scenario or seed Eq. 2.24.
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
    rig_service::init_tracing();
    let cli = Cli::parse();
    let service_mode = cli.common.scenario.is_some() || cli.common.clock.is_some();
    let result = if service_mode {
        as_service(&cli)
    } else {
        options(&cli, None).and_then(|o| stand_alone(&o))
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.starts_with("rig-emu: ") => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("rig-emu: {e}");
            ExitCode::FAILURE
        }
    }
}

fn apply_bus_override(cli: &Cli, config: &mut RigConfig) -> Result<(), String> {
    if let Some(b) = &cli.bus {
        match &mut config.bus {
            rig_config::BusSection::Virtual { name, .. } => *name = b.clone(),
            other => {
                return Err(format!(
                    "--bus {b}: the configured bus is not virtual ({other:?})"
                ));
            }
        }
    }
    Ok(())
}

fn hold_intent(cli: &Cli) -> Result<Option<IntentProfile>, String> {
    match cli.hold_intent {
        Some(a) if a.is_finite() => Ok(Some(IntentProfile::Constant { angle_rad: a })),
        Some(a) => Err(format!("--hold-intent {a}: expected a finite angle in rad")),
        None => Ok(None),
    }
}

/// The options of a stand-alone run (`driver: None`) or of a service run.
fn options(cli: &Cli, service: Option<(RigConfig, DriverScenario)>) -> Result<EmuOptions, String> {
    let (config, driver) = match service {
        Some((c, d)) => (c, Some(d)),
        None => {
            let mut config = match (&cli.common.config, &cli.preset) {
                (Some(path), _) => RigConfig::load(path),
                (None, Some(name)) => RigConfig::preset(name),
                (None, None) => RigConfig::preset(rig_config::presets::DEFAULT),
            }
            .map_err(|e| e.to_string())?;
            if let Some(d) = &cli.common.domain {
                config.rig.domain = d.clone();
            }
            apply_bus_override(cli, &mut config)?;
            config.check("command line").map_err(|e| e.to_string())?;
            (config, None)
        }
    };
    Ok(EmuOptions {
        config,
        intent: hold_intent(cli)?,
        seed: cli.seed.unwrap_or(0),
        socketcand_port: (!cli.no_socketcand).then_some(cli.socketcand_port),
        duration: match cli.duration {
            Some(d) => seconds("duration", d)?,
            None => None,
        },
        status_every: seconds("status-every", cli.status_every)?,
        driver,
        stats: None,
        scenario: None,
    })
}

fn stand_alone(options: &EmuOptions) -> Result<(), String> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Release))
        .map_err(|e| format!("cannot install the Ctrl-C handler: {e}"))?;
    run(options, stop).map(|_| ()).map_err(|e| e.to_string())
}

fn as_service(cli: &Cli) -> Result<(), String> {
    let mut resolved = cli.common.resolve("rig-emu").map_err(|e| e.to_string())?;
    if let Some(p) = &cli.preset {
        let mut config = RigConfig::preset(p).map_err(|e| e.to_string())?;
        config.rig.domain = resolved.config.rig.domain.clone();
        if !resolved.hardware {
            force_virtual(&mut config);
        }
        resolved.config = config;
    }
    apply_bus_override(cli, &mut resolved.config)?;
    resolved
        .config
        .check("command line")
        .map_err(|e| e.to_string())?;
    let mut driver = DriverScenario::from_scenario(&resolved.scenario);
    if let Some(seed) = cli.seed {
        driver.seed = seed;
    }
    if let Some(intent) = hold_intent(cli)? {
        driver.intent = intent;
    }
    let config = resolved.config.clone();
    let shell = Shell::start(ServiceId::Emulator, resolved).map_err(|e| e.to_string())?;
    let mut options = options(cli, Some((config, driver)))?;
    options.stats = Some(shell.stats_arc());
    options.scenario = Some(shell.scenario().clone());
    let result = if shell.lockstep() {
        run_lockstep(&options, &shell).map(|_| ())
    } else {
        shell.running();
        run_with(&options, shell.stop_flag().arc(), Some(&shell)).map(|_| ())
    };
    shell.stopping_state();
    shell.finish();
    result.map_err(|e| e.to_string())
}
