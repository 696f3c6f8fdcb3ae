//! `rig-socketcand`: exposes one CAN bus to socketcand clients (python-can's `socketcand`
//! interface, cantools monitor, SavvyCAN) over TCP.
//!
//! ```text
//! rig-socketcand --bus virtual:<domain>/<name> | socketcan:<iface>
//!                [--port 29536] [--bind 127.0.0.1] [--bus-name NAME] [--beacon] [--wall-clock]
//! ```
//!
//! Clients `< open >` the bus by its name (the interface or virtual bus name unless
//! `--bus-name` says otherwise). Ctrl-C (or SIGTERM) closes every connection and exits. The
//! first line on stdout is `listening on ADDR:PORT` (useful with `--port 0`).

use clap::Parser;
use rig_can::socketcan::SocketCanBus;
use rig_can::socketcand::{DEFAULT_PORT, ServerConfig, SocketcandServer};
use rig_can::vbus::{VbusOptions, VirtualBus};
use rig_can::{BusError, CanBus};
use std::net::IpAddr;
use std::process::ExitCode;

/// Serve a CAN bus over the socketcand protocol.
#[derive(Debug, Parser)]
#[command(name = "rig-socketcand", version)]
struct Args {
    /// The bus to expose: `socketcan:<iface>` (kernel SocketCAN) or
    /// `virtual:<domain>/<name>` (the rig's virtual bus in iceoryx2 shared memory).
    #[arg(long)]
    bus: String,
    /// TCP port (0 = any free port; the bound port is logged).
    #[arg(long, default_value_t = DEFAULT_PORT)]
    port: u16,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1")]
    bind: IpAddr,
    /// Name clients `< open >` (default: the interface or virtual bus name).
    #[arg(long)]
    bus_name: Option<String>,
    /// Send a discovery beacon every 3 s (unicast to 127.0.0.1:42000 only).
    #[arg(long)]
    beacon: bool,
    /// Send wall-clock frame timestamps (as socketcand does) instead of the bus clock.
    #[arg(long)]
    wall_clock: bool,
}

enum BusSpec {
    SocketCan(String),
    Virtual { domain: String, name: String },
}

fn parse_bus(spec: &str) -> Result<BusSpec, String> {
    match spec.split_once(':') {
        Some(("socketcan", iface)) if !iface.is_empty() => Ok(BusSpec::SocketCan(iface.into())),
        Some(("virtual", rest)) => match rest.split_once('/') {
            Some((domain, name)) if !domain.is_empty() && !name.is_empty() => {
                Ok(BusSpec::Virtual {
                    domain: domain.into(),
                    name: name.into(),
                })
            }
            _ => Err(format!("--bus '{spec}': expected virtual:<domain>/<name>")),
        },
        _ => Err(format!(
            "--bus '{spec}': expected socketcan:<iface> or virtual:<domain>/<name>"
        )),
    }
}

fn serve<B: CanBus>(config: ServerConfig, bus: B) -> Result<(), String> {
    let server = SocketcandServer::bind(config, bus).map_err(|e| e.to_string())?;
    let handle = server.shutdown_handle();
    ctrlc::set_handler(move || handle.shutdown())
        .map_err(|e| format!("cannot install the Ctrl-C handler: {e}"))?;
    // Scripts that start us with --port 0 read the port from this line.
    println!("listening on {}", server.local_addr());
    let stats = server.run().map_err(|e| e.to_string())?;
    tracing::info!(?stats, "bye");
    Ok(())
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let args = Args::parse();
    let spec = match parse_bus(&args.bus) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("rig-socketcand: {e}");
            return ExitCode::from(2);
        }
    };
    let mut config = ServerConfig {
        bind: args.bind,
        port: args.port,
        beacon: args.beacon,
        wall_clock_timestamps: args.wall_clock,
        ..ServerConfig::default()
    };
    let result = match spec {
        BusSpec::SocketCan(iface) => {
            config.bus_name = args.bus_name.unwrap_or_else(|| iface.clone());
            match SocketCanBus::open(&iface) {
                Ok(bus) => serve(config, bus),
                Err(e) => Err(format!("{e} [{:?}]", e.kind())),
            }
        }
        BusSpec::Virtual { domain, name } => {
            config.bus_name = args.bus_name.unwrap_or_else(|| name.clone());
            let options = VbusOptions::default().node_name("rig-socketcand");
            match VirtualBus::open(&domain, &name, options) {
                Ok(bus) => serve(config, bus),
                Err(e) => Err(format!("{e} [{:?}]", e.kind())),
            }
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rig-socketcand: {e}");
            ExitCode::FAILURE
        }
    }
}
