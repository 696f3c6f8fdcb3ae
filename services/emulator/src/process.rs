//! The `rig-emu` process: [`Hardware`] in real time on a CAN bus (the virtual bus by default,
//! or kernel SocketCAN), with an optional socketcand server so python-can, cantools and
//! SavvyCAN can watch the bus.
//!
//! Two clocks: [`run`] in real time, and [`run_lockstep`], phase 0 of the multi-process
//! lock-step run (the `rig` supervisor's step requests drive the hardware on simulated time;
//! see `rig_service` for the protocol).
//!
//! Missed-tick policy: the 1 kHz cycle runs on an absolute-deadline [`Ticker`]. After a stall
//! the missed cycles are skipped and counted (the emulated hardware's time then runs behind
//! the wall clock by the skipped cycles); they are never run as a burst, which would flood
//! the bus with stale frames.

use crate::NashDriver;
use rig_can::socketcan::{ReceiveClock, SocketCanBus, SocketCanOptions};
use rig_can::socketcand::{ServerConfig, ServerError, ServerHandle, SocketcandServer};
use rig_can::vbus::{VbusOptions, VirtualBus};
use rig_can::{BusError, CanBus, CanFrame};
use rig_config::{BusSection, ConfigError, RigConfig};
use rig_contract::ipc::Reader;
use rig_contract::{IMPEDANCE, ImpedanceCommand, RIG_STATE, RigState, WORLD_STATE, WorldState};
use rig_core::Cycle;
use rig_core::Ticker;
use rig_emu::{DriverScenario, EmuError, Hardware, HardwarePorts, IntentProfile};
use rig_service::{LiveStats, LockstepEvent, ServiceError, Shell};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Everything the process is told on its command line, already parsed.
#[derive(Debug, Clone)]
pub struct EmuOptions {
    /// The rig configuration (preset or file, with overrides applied).
    pub config: RigConfig,
    /// The driver's intent; `None` uses the seed's Eq. 2.24 curve.
    pub intent: Option<IntentProfile>,
    /// Seed of all random streams.
    pub seed: u64,
    /// Serve the bus over socketcand on this port (127.0.0.1); `None` for no server.
    pub socketcand_port: Option<u16>,
    /// Stop after this much wall time; `None` runs until Ctrl-C.
    pub duration: Option<Duration>,
    /// Print a status line this often; `None` prints none.
    pub status_every: Option<Duration>,
    /// The driver of a scenario (`DriverScenario::from_scenario`); when set it replaces
    /// `intent` and `seed`.
    pub driver: Option<DriverScenario>,
    /// Counters for the service heartbeat (cycles, frames sent), when run as a service.
    pub stats: Option<Arc<LiveStats>>,
    /// The scenario, when run as a service: a study run's (`[study]`) simulated participant
    /// replaces the driver and steers by the plant's `WORLD_STATE`.
    pub scenario: Option<rig_config::Scenario>,
}

impl EmuOptions {
    /// The driver scenario of the run: [`EmuOptions::driver`], else `intent` (or the seed's
    /// Eq. 2.24 curve) with `seed`.
    pub fn driver_scenario(&self) -> DriverScenario {
        self.driver.clone().unwrap_or_else(|| DriverScenario {
            intent: self
                .intent
                .clone()
                .unwrap_or_else(|| IntentProfile::from_config(&self.config.driver)),
            seed: self.seed,
            road_torque_nm: 0.0,
            impedance: Vec::new(),
        })
    }

    /// Chapter 4's Nash driver, if the scenario's driver plays the game.
    pub fn nash_driver(&self) -> Result<Option<NashDriver>, ShellError> {
        match &self.scenario {
            Some(s) => Ok(NashDriver::for_scenario(&self.config, s)?),
            None => Ok(None),
        }
    }

    /// The hardware of the run (with a study's participant, [`Hardware::for_scenario`]).
    pub fn hardware(&self) -> Result<Hardware, EmuError> {
        match &self.scenario {
            Some(s) => Hardware::for_scenario(&self.config, s, &self.driver_scenario()),
            None => Hardware::new(&self.config, &self.driver_scenario()),
        }
    }
}

/// What the emulated driver sees: a study run's participant the newest world state on
/// `WORLD_STATE`; chapter 4's Nash driver ([`NashDriver`]) the newest rig state on
/// `RIG_STATE`.
pub struct Views {
    reader: Option<Reader<WorldState>>,
    nash: Option<(Reader<RigState>, Reader<ImpedanceCommand>, NashDriver)>,
    failed: bool,
    last_seq: Option<u64>,
    seen: u64,
}

impl Views {
    /// The views of `shell`'s domain, if `hw` has a participant or the scenario's driver
    /// plays the Nash game.
    pub fn for_hardware(
        shell: &Shell,
        hw: &Hardware,
        nash: Option<NashDriver>,
    ) -> Result<Option<Self>, ServiceError> {
        if hw.participant().is_none() && nash.is_none() {
            return Ok(None);
        }
        let reader = match hw.participant() {
            Some(_) => Some(shell.reader(WORLD_STATE)?),
            None => None,
        };
        let nash = match nash {
            Some(d) => Some((shell.reader(RIG_STATE)?, shell.reader(IMPEDANCE)?, d)),
            None => None,
        };
        Ok(Some(Self {
            reader,
            nash,
            failed: false,
            last_seq: None,
            seen: 0,
        }))
    }

    /// Gives `hw` the newest world state received (the old view stays when none arrived;
    /// an invalid one is ignored, a read error logged once), and lets the Nash driver
    /// decide θ_H on the newest rig state.
    pub fn update(&mut self, hw: &mut Hardware) {
        if let Some(reader) = &mut self.reader {
            match reader.latest() {
                Ok(Some(w)) if w.validate().is_ok() => {
                    if self.last_seq != Some(w.stamp.seq) {
                        self.last_seq = Some(w.stamp.seq);
                        self.seen += 1;
                    }
                    hw.set_view(crate::world_view(&w));
                }
                Ok(_) => {}
                Err(e) if !self.failed => {
                    self.failed = true;
                    tracing::error!(
                        "rig-emu: the world state cannot be read ({e}); the participant steers by its last view"
                    );
                }
                Err(_) => {}
            }
        }
        if let Some((reader, commands, driver)) = &mut self.nash {
            match commands.latest() {
                Ok(Some(c)) if c.validate().is_ok() => driver.on_command(&c),
                Ok(_) => {}
                Err(e) => tracing::debug!("rig-emu: impedance command: {e}"),
            }
            match reader.latest() {
                Ok(Some(s)) => {
                    if self.last_seq != Some(s.stamp.seq) {
                        self.last_seq = Some(s.stamp.seq);
                        self.seen += 1;
                    }
                    driver.on_rig_state(&s);
                }
                Ok(None) => {}
                Err(e) if !self.failed => {
                    self.failed = true;
                    tracing::error!(
                        "rig-emu: the rig state cannot be read ({e}); the Nash driver plays on its last one"
                    );
                }
                Err(_) => {}
            }
            driver.drive(hw);
        }
    }

    /// World (or rig) states seen so far (each new one once).
    pub fn seen(&self) -> u64 {
        self.seen
    }

    /// Says how many world states the participant saw (rig states the Nash driver saw).
    fn report(&self) {
        match &self.nash {
            Some((_, _, d)) => {
                let (updates, failures) = d.counts();
                println!(
                    "rig-emu: the Nash driver saw {} rig states; {updates} updates, {failures} failed",
                    self.seen
                );
            }
            None => println!(
                "rig-emu: the simulated participant saw {} world states",
                self.seen
            ),
        }
    }
}

/// Why the emulator stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ShellError {
    /// The configuration could not be loaded.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The hardware model could not be built.
    #[error(transparent)]
    Emu(#[from] EmuError),
    /// The bus could not be opened or failed during the run.
    #[error("CAN bus {bus}: {source}")]
    Bus {
        /// Which bus.
        bus: String,
        /// The backend's error.
        #[source]
        source: rig_core::Cause,
    },
    /// The socketcand server failed.
    #[error("socketcand server: {0}")]
    Server(String),
    /// The socketcand server's port cannot be listened on (another program holds it).
    #[error(
        "cannot serve the bus over socketcand on {addr} ({source}): stop what holds the port, \
         pass --no-socketcand, or another port with --socketcand-port PORT (0 picks a free one)"
    )]
    SocketcandPort {
        /// The address asked for.
        addr: std::net::SocketAddr,
        /// Why it could not be bound.
        source: std::io::Error,
    },
    /// The backend named in the configuration cannot carry emulated hardware.
    #[error("bus.backend {0:?} cannot host emulated hardware: use \"virtual\" or \"socketcan\"")]
    Backend(String),
    /// Ctrl-C handler could not be installed.
    #[error("cannot install the Ctrl-C handler: {0}")]
    Signal(String),
    /// The service shell (IPC, lock-step protocol) failed.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// Chapter 4's Nash driver could not be built.
    #[error("the Nash driver: {0}")]
    NashDriver(#[from] rig_conventions::OnlineError),
}

/// Summary of a finished run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunSummary {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles skipped after stalls.
    pub skipped: u64,
    /// Frames sent.
    pub frames_sent: u64,
    /// Frames received.
    pub frames_received: u64,
    /// Send failures (counted, the run goes on).
    pub send_errors: u64,
}

/// Runs the emulator until `stop` is set, the duration ends, or the bus fails.
pub fn run(options: &EmuOptions, stop: Arc<AtomicBool>) -> Result<RunSummary, ShellError> {
    run_with(options, stop, None)
}

/// [`run`], as a service of the rig: with the shell, a study run's participant sees the
/// newest world state every cycle.
pub fn run_with(
    options: &EmuOptions,
    stop: Arc<AtomicBool>,
    shell: Option<&Shell>,
) -> Result<RunSummary, ShellError> {
    let cfg = &options.config;
    let hw = options.hardware()?;
    let views = match shell {
        Some(sh) => Views::for_hardware(sh, &hw, options.nash_driver()?)?,
        None => None,
    };
    match &cfg.bus {
        BusSection::Virtual { name, .. } => {
            let domain = cfg.rig.domain.clone();
            let bus_err = |source: rig_core::Cause| ShellError::Bus {
                bus: format!("virtual:{domain}/{name}"),
                source,
            };
            let report =
                rig_can::vbus::cleanup_domain(&domain).map_err(|e| bus_err(rig_core::cause(e)))?;
            if report.dead_nodes_removed > 0 || report.stale_buses_removed > 0 {
                tracing::info!(
                    dead_nodes = report.dead_nodes_removed,
                    stale_buses = report.stale_buses_removed,
                    "removed what a crashed run left in domain {domain}"
                );
            }
            // The server's port first: if it is taken, nothing of the domain is opened. (The
            // server itself starts after the emulator's endpoint: its thread opens its own.)
            if let Some(port) = options.socketcand_port {
                probe_port(port)?;
            }
            let bus = VirtualBus::open_section(
                &domain,
                &cfg.bus,
                VbusOptions::default().node_name("rig-emu"),
            )
            .map_err(|e| bus_err(rig_core::cause(e)))?;
            let server = match options.socketcand_port {
                Some(port) => {
                    let (d, n, q) = (domain.clone(), name.clone(), cfg.bus.clone());
                    Some(start_server(port, name, move || {
                        VirtualBus::open_section(
                            &d,
                            &q,
                            VbusOptions::default().node_name("socketcand"),
                        )
                        .inspect_err(|e| tracing::error!("socketcand endpoint on {d}/{n}: {e}"))
                    })?)
                }
                None => None,
            };
            println!(
                "rig-emu: emulated steering, grip and motor nodes on virtual bus {domain}/{name} ({})",
                cfg.rig.name
            );
            drive(hw, bus, options, stop, server, views)
        }
        BusSection::Socketcan { interface } => {
            let bus = SocketCanBus::open(interface).map_err(|e| ShellError::Bus {
                bus: format!("socketcan:{interface}"),
                source: rig_core::cause(e),
            })?;
            let server = match options.socketcand_port {
                Some(port) => {
                    let iface = interface.clone();
                    Some(start_server(port, interface, move || {
                        SocketCanBus::open(&iface)
                    })?)
                }
                None => None,
            };
            println!("rig-emu: emulated steering, grip and motor nodes on SocketCAN {interface}");
            drive(hw, bus, options, stop, server, views)
        }
        BusSection::Socketcand { .. } => Err(ShellError::Backend("socketcand".into())),
    }
}

/// Fails with [`ShellError::SocketcandPort`] if the server could not listen on `port`.
fn probe_port(port: u16) -> Result<(), ShellError> {
    let addr = std::net::SocketAddr::new(ServerConfig::default().bind, port);
    std::net::TcpListener::bind(addr)
        .map(drop)
        .map_err(|source| ShellError::SocketcandPort { addr, source })
}

fn start_server<B, E, F>(port: u16, bus_name: &str, make: F) -> Result<ServerHandle, ShellError>
where
    B: CanBus + 'static,
    E: BusError,
    F: FnOnce() -> Result<B, E> + Send + 'static,
{
    let config = ServerConfig {
        port,
        bus_name: bus_name.to_string(),
        ..ServerConfig::default()
    };
    let handle = SocketcandServer::spawn(config, make).map_err(|e| match e {
        ServerError::Bind { addr, source } => ShellError::SocketcandPort { addr, source },
        other => ShellError::Server(other.to_string()),
    })?;
    println!(
        "rig-emu: socketcand server on {} (bus {bus_name}): python-can `interface='socketcand', host='{}', port={}, channel='{bus_name}'`",
        handle.local_addr(),
        handle.local_addr().ip(),
        handle.local_addr().port()
    );
    Ok(handle)
}

fn drive<B: CanBus>(
    mut hw: Hardware,
    mut bus: B,
    options: &EmuOptions,
    stop: Arc<AtomicBool>,
    mut server: Option<ServerHandle>,
    mut views: Option<Views>,
) -> Result<RunSummary, ShellError> {
    let mut summary = RunSummary::default();
    let mut ticker = Ticker::new(Duration::from_nanos(hw.cycle_ns()));
    let start = Instant::now();
    let mut next_status = options.status_every.map(|d| start + d);
    let mut out: Vec<CanFrame> = Vec::with_capacity(16);
    let bus_failure = |source: rig_core::Cause| ShellError::Bus {
        bus: "emulator bus".into(),
        source,
    };
    let result = loop {
        if stop.load(Ordering::Acquire) || options.duration.is_some_and(|d| start.elapsed() >= d) {
            break Ok(());
        }
        let tick = ticker.wait();
        summary.skipped += tick.skipped;
        // Everything that arrived since the last cycle reaches the nodes first.
        loop {
            match bus.try_recv() {
                Ok(Some(f)) => {
                    summary.frames_received += 1;
                    hw.receive(&f);
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::error!("receive failed: {e}");
                    break;
                }
            }
        }
        if let Some(v) = &mut views {
            v.update(&mut hw);
        }
        out.clear();
        hw.tick(&mut |f| out.push(f));
        summary.cycles += 1;
        if let Some(s) = &options.stats {
            s.iteration();
            s.published(out.len() as u64);
        }
        let mut failed = None;
        for f in &out {
            match bus.send(f) {
                Ok(()) => summary.frames_sent += 1,
                Err(e) => {
                    summary.send_errors += 1;
                    if e.kind() == rig_can::BusErrorKind::Disconnected {
                        failed = Some(rig_core::cause(e));
                    }
                }
            }
        }
        if let Some(msg) = failed {
            break Err(bus_failure(msg));
        }
        // The socketcand server only watches the bus: if it ends, say so, and go on.
        if server.as_ref().is_some_and(ServerHandle::is_finished)
            && let Some(s) = server.take()
        {
            match s.join() {
                Ok(stats) => tracing::error!(
                    ?stats,
                    "rig-emu: the socketcand server stopped; the emulated nodes go on without it"
                ),
                Err(e) => tracing::error!(
                    "rig-emu: the socketcand server failed ({e}); the emulated nodes go on without it"
                ),
            }
        }
        if let Some(at) = next_status
            && Instant::now() >= at
        {
            print_status(&hw, &summary, &bus);
            next_status = options.status_every.map(|d| at + d);
        }
    };
    // Safe state first: the motor node's output goes to zero, and says so on the bus.
    out.clear();
    hw.power_down(&mut |f| out.push(f));
    for f in &out {
        if bus.send(f).is_ok() {
            summary.frames_sent += 1;
        }
    }
    if let Some(v) = &views {
        v.report();
    }
    if let Some(s) = server
        && let Err(e) = s.stop()
    {
        tracing::warn!("socketcand server stopped with: {e}");
    }
    println!(
        "rig-emu: stopped after {} cycles ({} skipped after stalls); {} frames sent, {} received, {} send errors; motor output zero",
        summary.cycles,
        summary.skipped,
        summary.frames_sent,
        summary.frames_received,
        summary.send_errors
    );
    result.map(|()| summary)
}

/// The lock-step phase of the emulated hardware ([`rig_core::PHASES`]).
pub const LOCKSTEP_PHASE: u8 = rig_core::phase::phase_number(rig_contract::ServiceId::Emulator);

/// Phase 0 of the multi-process lock-step run, until the run's finish request or a stop:
/// on each step request (the shell has set the bus's simulated clock to the step's time)
/// the frames sent in earlier steps reach the nodes, then one fast cycle runs and its frames
/// go on the bus stamped with the step's time, exactly as `rig_runner::InProcessRig` does.
/// On the finish request, or SIGINT/SIGTERM, the hardware powers down (the motor node's
/// output goes to zero and its last MotorState says so).
///
/// On the virtual bus, or on kernel SocketCAN (a vcan: `--hardware` with a `socketcan`
/// bus). Lock-step needs every frame of a phase to be at its receivers before the next
/// phase starts; both give that: the virtual bus writes the frame into the shared ring
/// within `send`, and the kernel queues a vcan frame at every other socket of the interface
/// within the sender's `send(2)`, before the phase's answer reaches the supervisor
/// (`frames_reach_every_other_socket_within_the_send_call` in `hal/can/tests/socketcan_vcan.rs`
/// checks this on a real kernel). A real CAN controller does not (the frame is on the wire
/// later), so lock-step on `can0` is not meaningful; the emulator only serves as the
/// hardware on a bus it owns. Received frames are stamped on the run's clock, as every
/// service's are (`rig_can::AnyBus::open`); the nodes do not use the stamps.
pub fn run_lockstep(options: &EmuOptions, shell: &Shell) -> Result<RunSummary, ShellError> {
    let cfg = &options.config;
    let hw = options.hardware()?;
    let nash = options.nash_driver()?;
    let bus_name = rig_service::describe_bus(&cfg.rig.domain, &cfg.bus);
    let open_err = |source: rig_core::Cause| ShellError::Bus {
        bus: bus_name.clone(),
        source,
    };
    match &cfg.bus {
        BusSection::Virtual { .. } => {
            let bus = VirtualBus::open_section(
                &cfg.rig.domain,
                &cfg.bus,
                VbusOptions::default()
                    .node_name("rig-emu")
                    .clock(shell.clock()),
            )
            .map_err(|e| open_err(rig_core::cause(e)))?;
            lockstep_on(hw, nash, bus, &bus_name, cfg, shell)
        }
        BusSection::Socketcan { interface } => {
            let sc = SocketCanOptions {
                receive_clock: Some(ReceiveClock(shell.clock())),
                ..SocketCanOptions::default()
            };
            let bus = SocketCanBus::open_with(interface, &sc)
                .map_err(|e| open_err(rig_core::cause(e)))?;
            lockstep_on(hw, nash, bus, &bus_name, cfg, shell)
        }
        BusSection::Socketcand { .. } => Err(ShellError::Backend(format!(
            "{bus_name} (lock-step runs need the virtual bus or a vcan)"
        ))),
    }
}

/// The emulated hardware's ports on a CAN bus (lock-step): any receive error ends the run, a
/// send error counts unless the bus is gone.
struct BusPorts<'a, B: CanBus> {
    bus: &'a mut B,
    out: &'a mut Vec<CanFrame>,
    summary: &'a mut RunSummary,
    bus_err: &'a dyn Fn(rig_core::Cause) -> ServiceError,
}

impl<B: CanBus> HardwarePorts for BusPorts<'_, B> {
    type Error = ServiceError;
    fn frames(&mut self, mut f: impl FnMut(&CanFrame)) -> Result<(), ServiceError> {
        self.out.clear();
        loop {
            match self.bus.try_recv() {
                Ok(Some(frame)) => {
                    self.summary.frames_received += 1;
                    f(&frame);
                }
                Ok(None) => return Ok(()),
                Err(e) => return Err((self.bus_err)(rig_core::cause(e))),
            }
        }
    }
    fn emit(&mut self, f: CanFrame) {
        self.out.push(f);
    }
    fn flush(&mut self) -> Result<(), ServiceError> {
        for f in self.out.iter() {
            match self.bus.send(f) {
                Ok(()) => self.summary.frames_sent += 1,
                Err(e) if e.kind() == rig_can::BusErrorKind::Disconnected => {
                    return Err((self.bus_err)(rig_core::cause(e)));
                }
                Err(_) => self.summary.send_errors += 1,
            }
        }
        Ok(())
    }
}

fn lockstep_on<B: CanBus>(
    mut hw: Hardware,
    nash: Option<NashDriver>,
    mut bus: B,
    bus_name: &str,
    cfg: &RigConfig,
    shell: &Shell,
) -> Result<RunSummary, ShellError> {
    // A study run's participant sees the world state of the previous step (the plant's
    // phase 2 comes after this phase 0), as `rig_runner::InProcessRig` gives it.
    let mut views = Views::for_hardware(shell, &hw, nash)?;
    println!(
        "rig-emu: emulated steering, grip and motor nodes on {bus_name} ({}), lock-step phase {LOCKSTEP_PHASE}",
        cfg.rig.name
    );
    let mut summary = RunSummary::default();
    let mut out: Vec<CanFrame> = Vec::with_capacity(16);
    let bus_err = |source: rig_core::Cause| ServiceError::Bus {
        service: "rig-emu",
        bus: bus_name.to_string(),
        source,
    };
    shell.run_lockstep(LOCKSTEP_PHASE, |ev| {
        let mut ports = BusPorts {
            bus: &mut bus,
            out: &mut out,
            summary: &mut summary,
            bus_err: &bus_err,
        };
        match ev {
            LockstepEvent::Step { step, t_ns } => {
                if hw.time_ns() != t_ns {
                    return Err(ServiceError::Lockstep {
                        service: "rig-emu",
                        reason: format!(
                            "step {step} requested at t = {t_ns} ns, but the emulated hardware is at {} ns (steps of {} ns)",
                            hw.time_ns(),
                            hw.cycle_ns()
                        ),
                    });
                }
                if let Some(v) = &mut views {
                    v.update(&mut hw);
                }
                hw.cycle(t_ns, &mut ports)?;
                ports.summary.cycles += 1;
            }
            LockstepEvent::Finish { .. } | LockstepEvent::Stop { .. } => {
                hw.power_down_cycle(&mut ports)?;
            }
        }
        shell.stats().published(out.len() as u64);
        Ok(())
    })?;
    if let Some(v) = &views {
        v.report();
    }
    println!(
        "rig-emu: stopped after {} lock-step cycles; {} frames sent, {} received, {} send errors; motor output zero",
        summary.cycles, summary.frames_sent, summary.frames_received, summary.send_errors
    );
    Ok(summary)
}

fn print_status<B: CanBus>(hw: &Hardware, s: &RunSummary, bus: &B) {
    let t = hw.truth();
    let p = &t.plant;
    let st = bus.stats();
    println!(
        "t={:7.2}s θ_H={:+.3} θ_SW={:+.3} θ_S={:+.3} rad | τ_H={:+.3} τ_T={:+.3} τ_A={:+.3} N·m | duty={:+.3} i={:+.2} A | B_H={:.2} K_H={:.2} grip={:.1} N | tx={} rx={} lost={} skipped={}",
        t.t_ns as f64 * 1e-9,
        t.driver.intent.angle_rad,
        p.state.wheel_angle_rad,
        p.state.column_angle_rad,
        p.driver_torque_nm,
        p.sensor_torque_nm,
        p.column_motor_torque_nm,
        t.bridge.duty(),
        p.state.current_a,
        t.driver.impedance.damping_nms_per_rad,
        t.driver.impedance.stiffness_nm_per_rad,
        t.driver.grip_force_n,
        st.tx_frames,
        st.rx_frames,
        st.rx_lost,
        s.skipped,
    );
}
