//! The shared process shell of the rig's services (`rig-emu`, `sensors`, `motor-driver`,
//! `plant`, `modulator`): what every service binary does around its step function, written
//! once.
//!
//! * [`CommonArgs`]: the command line every service (and `rig up`) takes: `--domain`,
//!   `--scenario`, `--config`, `--clock`, `--hardware`; [`CommonArgs::resolve`] turns it into
//!   the run's [`Resolved`] scenario, configuration and clock mode.
//! * [`Shell`]: tracing, SIGINT/SIGTERM (ctrlc with its `termination` feature) as a
//!   [`StopFlag`], the service's iceoryx2 node ([`Domain`]), the bus ([`Shell::open_bus`]) on
//!   the run's clock (a [`SimClock`] in lock-step runs), and the [`ServiceStatus`] heartbeat
//!   (10 Hz, from a thread of its own, with the counters in [`LiveStats`]).
//! * [`Shell::run_lockstep`]: the lock-step client loop (see [`LockstepEvent`]).
//! * [`main`]: a service binary's whole `main`.
//!
//! # Lock-step protocol, as the services run it
//! The supervisor publishes one [`rig_contract::StepRequest`] per (step, phase). A service
//! sets its simulated clock to the request's `t_ns` *first* (so the virtual bus stamps its
//! frames with simulated time), runs its phase ([`LockstepEvent::Step`]) and answers with
//! `StepDone`. A request with `last = true` is the run's *finish* step: the service does not
//! step; it drives its part of the safe state ([`LockstepEvent::Finish`]), answers and exits.
//! So a run of N steps publishes exactly N of every per-step message, as the in-process
//! runner does.

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Duration;

use clap::{Args, Parser, ValueEnum};
use rig_can::AnyBus;
use rig_config::{BusSection, ClockMode, ConfigError, DEFAULT_SCENARIO, RigConfig, Scenario};
use rig_contract::ipc::{Domain, IpcError, LockstepClient, Reader, Stamped, Writer};
use rig_contract::{SERVICE_STATUS, ServiceId, ServiceStateCode, ServiceStatus, Stamp, Topic};
use rig_core::{Clock, MonotonicClock, SimClock};

/// How often the heartbeat is published.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(100);

/// How long a lock-step client sleeps for a request before it re-checks the stop flag.
const LOCKSTEP_POLL: Duration = Duration::from_millis(100);

/// The virtual bus used when `--hardware` is not given and the configuration names another
/// backend.
pub const DEFAULT_VIRTUAL_BUS: &str = "vbus0";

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
    #[error("{service}: CAN bus {bus}: {message}")]
    Bus {
        /// The service.
        service: &'static str,
        /// The bus (`virtual:<domain>/<bus>`, `socketcan:<if>`, ...).
        bus: String,
        /// What went wrong.
        message: String,
    },
    /// The SIGINT/SIGTERM handler could not be installed.
    #[error("{service}: cannot install the SIGINT/SIGTERM handler: {reason}")]
    Signal {
        /// The service.
        service: &'static str,
        /// The cause.
        reason: String,
    },
    /// The step function could not be built from the configuration.
    #[error("{service}: cannot build {what}: {reason}")]
    Build {
        /// The service.
        service: &'static str,
        /// What.
        what: &'static str,
        /// The cause.
        reason: String,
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

// ---------------------------------------------------------------- command line

/// `--clock`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClockArg {
    /// CLOCK_MONOTONIC drives the loops.
    RealTime,
    /// The supervisor's step requests drive the services, on simulated time.
    LockStep,
}

impl From<ClockArg> for ClockMode {
    fn from(c: ClockArg) -> Self {
        match c {
            ClockArg::RealTime => ClockMode::RealTime,
            ClockArg::LockStep => ClockMode::LockStep,
        }
    }
}

impl From<ClockMode> for ClockArg {
    fn from(c: ClockMode) -> Self {
        match c {
            ClockMode::RealTime => ClockArg::RealTime,
            ClockMode::LockStep => ClockArg::LockStep,
        }
    }
}

/// `--policy`: the modulator's policy (`host.modulator.policy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PolicyArg {
    /// The seed's non-adaptive baseline (Z_A fixed).
    Fixed,
    /// The NMPC of seed §2.3 (C/GMRES; nominal or PC as `[nmpc] variant` says).
    Nmpc,
}

/// `--scheme`: the sharing scheme for the whole run (replaces the scenario's schedule).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SchemeArg {
    /// The automation yields to a sufficient driver (w1 = 0.2, w2 = 0, w3 = 0.8).
    Assistive,
    /// The automation holds its own intent (w1 = 0, w2 = 0.8, w3 = 0.2).
    ActiveSafety,
}

/// How the automation modulates its impedance, chosen on the command line (the same for
/// `rig up`, every service it starts, and `rig sim`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Args)]
pub struct ModulationArgs {
    /// The modulator's policy [default: the configuration's host.modulator.policy].
    #[arg(long, value_enum)]
    pub policy: Option<PolicyArg>,
    /// The sharing scheme for the whole run [default: the scenario's schedule].
    #[arg(long, value_enum)]
    pub scheme: Option<SchemeArg>,
}

impl ModulationArgs {
    /// Applies the options to a scenario and its configuration.
    pub fn apply(&self, scenario: &mut Scenario, config: &mut RigConfig) {
        if let Some(p) = self.policy {
            config.host.modulator.policy = match p {
                PolicyArg::Fixed => rig_config::host::ModulatorPolicy::Fixed,
                PolicyArg::Nmpc => rig_config::host::ModulatorPolicy::Nmpc,
            };
        }
        if let Some(s) = self.scheme {
            scenario.automation.schemes = vec![rig_config::SchemeStep {
                at_s: 0.0,
                scheme: match s {
                    SchemeArg::Assistive => rig_config::Scheme::Assistive,
                    SchemeArg::ActiveSafety => rig_config::Scheme::ActiveSafety,
                },
            }];
        }
    }

    /// The options as arguments for a child process.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut v: Vec<OsString> = Vec::new();
        if let Some(p) = self.policy {
            v.push("--policy".into());
            v.push(
                match p {
                    PolicyArg::Fixed => "fixed",
                    PolicyArg::Nmpc => "nmpc",
                }
                .into(),
            );
        }
        if let Some(s) = self.scheme {
            v.push("--scheme".into());
            v.push(
                match s {
                    SchemeArg::Assistive => "assistive",
                    SchemeArg::ActiveSafety => "active-safety",
                }
                .into(),
            );
        }
        v
    }
}

/// The options every service and `rig up` take.
#[derive(Debug, Clone, Default, PartialEq, Eq, Args)]
pub struct CommonArgs {
    /// iceoryx2 domain of the rig (overrides rig.domain of the configuration).
    #[arg(long, value_name = "DOMAIN")]
    pub domain: Option<String>,
    /// A shipped scenario (uncooperative-assistive, uncooperative-active-safety,
    /// cooperative-assistive, cooperative-active-safety, four-modes) or a scenario file
    /// [default: uncooperative-assistive].
    #[arg(long, value_name = "NAME|FILE")]
    pub scenario: Option<String>,
    /// Rig configuration file (TOML) replacing the scenario's resolved configuration.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Clock mode [default: the scenario's].
    #[arg(long, value_enum)]
    pub clock: Option<ClockArg>,
    /// Use the configuration's bus as it is (the real rig on SocketCAN); without it the rig
    /// runs on the domain's virtual bus with emulated hardware.
    #[arg(long)]
    pub hardware: bool,
    /// The modulator's policy and scheme.
    #[command(flatten)]
    pub modulation: ModulationArgs,
}

/// What a run is: the scenario, its configuration (domain and bus applied) and the clock.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// The scenario.
    pub scenario: Scenario,
    /// The configuration in force.
    pub config: RigConfig,
    /// The clock mode.
    pub clock: ClockMode,
    /// `--hardware` was given.
    pub hardware: bool,
}

impl Resolved {
    /// The domain.
    pub fn domain(&self) -> &str {
        &self.config.rig.domain
    }
}

impl CommonArgs {
    /// Resolves the scenario (default [`DEFAULT_SCENARIO`]), the configuration (`--config`,
    /// else the scenario's), the domain override, the bus (forced to the virtual bus unless
    /// `--hardware`) and the clock (`--clock`, else the scenario's).
    pub fn resolve(&self, service: &'static str) -> Result<Resolved, ServiceError> {
        let cfg_err = |source| ServiceError::Config { service, source };
        let name = self.scenario.as_deref().unwrap_or(DEFAULT_SCENARIO);
        let mut scenario = Scenario::named_or_file(name).map_err(cfg_err)?;
        let mut config = match &self.config {
            Some(path) => RigConfig::load(path).map_err(cfg_err)?,
            None => scenario.rig_config(&scenario.name).map_err(cfg_err)?,
        };
        if let Some(d) = &self.domain {
            config.rig.domain = d.clone();
        }
        self.modulation.apply(&mut scenario, &mut config);
        if !self.hardware {
            force_virtual(&mut config);
        }
        config.check("command line").map_err(cfg_err)?;
        // Hardware cannot be stepped: a run on the real bus is real time unless the command
        // line insists (and is refused below).
        let clock = match (self.clock, self.hardware) {
            (Some(c), _) => ClockMode::from(c),
            (None, true) => ClockMode::RealTime,
            (None, false) => scenario.clock,
        };
        if self.hardware && matches!(config.bus, BusSection::Virtual { .. }) {
            return Err(ServiceError::Arg {
                service,
                arg: "--hardware",
                value: describe_bus(&config.rig.domain, &config.bus),
                reason: "the configuration's bus is the virtual bus, where no hardware is; give a configuration with a SocketCAN or socketcand bus (e.g. `preset = \"rig-hardware\"` in a file passed with --config)".into(),
            });
        }
        Ok(Resolved {
            scenario,
            config,
            clock,
            hardware: self.hardware,
        })
    }

    /// The options as command-line arguments, to hand on to a child process (with the
    /// resolved clock and domain made explicit, so every process runs the same).
    pub fn to_args(&self, resolved: &Resolved) -> Vec<OsString> {
        let mut v: Vec<OsString> = vec!["--domain".into(), resolved.domain().into()];
        v.push("--scenario".into());
        v.push(self.scenario.as_deref().unwrap_or(DEFAULT_SCENARIO).into());
        if let Some(c) = &self.config {
            v.push("--config".into());
            v.push(c.into());
        }
        v.push("--clock".into());
        v.push(
            match resolved.clock {
                ClockMode::RealTime => "real-time",
                ClockMode::LockStep => "lock-step",
            }
            .into(),
        );
        if self.hardware {
            v.push("--hardware".into());
        }
        v.extend(self.modulation.to_args());
        v
    }
}

/// Makes the configuration's bus the domain's virtual bus (keeping a virtual bus's name and
/// depth; otherwise [`DEFAULT_VIRTUAL_BUS`] with the default depth).
pub fn force_virtual(cfg: &mut RigConfig) {
    if !matches!(cfg.bus, BusSection::Virtual { .. }) {
        cfg.bus = BusSection::Virtual {
            name: DEFAULT_VIRTUAL_BUS.into(),
            reader_queue_frames: rig_can::vbus::DEFAULT_QUEUE_FRAMES,
        };
    }
}

/// The command line of a service binary that has only the common options.
#[derive(Debug, Parser)]
pub struct ServiceCli {
    /// The common options.
    #[command(flatten)]
    pub common: CommonArgs,
}

// ---------------------------------------------------------------- process basics

/// Installs the tracing subscriber (stderr; `RUST_LOG`, default `info`). Safe to call twice.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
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
        ctrlc::set_handler(move || f.store(true, Ordering::Release)).map_err(|e| {
            ServiceError::Signal {
                service,
                reason: e.to_string(),
            }
        })?;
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

// ---------------------------------------------------------------- heartbeat

/// Counters a service's loop updates and its heartbeat publishes (relaxed atomics: a few ns).
#[derive(Debug, Default)]
pub struct LiveStats {
    iterations: AtomicU64,
    published: AtomicU64,
    rejected: AtomicU64,
    state: AtomicU8,
}

impl LiveStats {
    /// One more main-loop iteration.
    pub fn iteration(&self) {
        self.iterations.fetch_add(1, Ordering::Relaxed);
    }
    /// `n` more messages published.
    pub fn published(&self, n: u64) {
        self.published.fetch_add(n, Ordering::Relaxed);
    }
    /// Sets the rejected-inputs counter.
    pub fn set_rejected(&self, n: u64) {
        self.rejected.store(n, Ordering::Relaxed);
    }
    /// `n` more inputs rejected.
    pub fn rejected(&self, n: u64) {
        self.rejected.fetch_add(n, Ordering::Relaxed);
    }
    /// Sets the lifecycle state.
    pub fn set_state(&self, s: ServiceStateCode) {
        self.state.store(s as u8, Ordering::Relaxed);
    }
    fn snapshot(&self, service: ServiceId) -> ServiceStatus {
        ServiceStatus {
            stamp: Stamp {
                seq: 0,
                t_ns: rig_core::monotonic_ns(),
            },
            service: service as u8,
            state: self.state.load(Ordering::Relaxed),
            reserved: [0; 6],
            iterations: self.iterations.load(Ordering::Relaxed),
            published: self.published.load(Ordering::Relaxed),
            rejected: self.rejected.load(Ordering::Relaxed),
            pid: u64::from(std::process::id()),
        }
    }
}

struct Heartbeat {
    stop: Option<mpsc::Sender<()>>,
    thread: Option<JoinHandle<()>>,
}

impl Heartbeat {
    fn start(mut writer: Writer<ServiceStatus>, service: ServiceId, stats: Arc<LiveStats>) -> Self {
        let (tx, rx) = mpsc::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("heartbeat".into())
            .spawn(move || {
                let mut failed = false;
                loop {
                    if let Err(e) = writer.publish(stats.snapshot(service))
                        && !failed
                    {
                        tracing::warn!("{}: heartbeat: {e}", service.name());
                        failed = true;
                    }
                    match rx.recv_timeout(HEARTBEAT_PERIOD) {
                        Err(mpsc::RecvTimeoutError::Timeout) => {}
                        // A last beat with the final state, then done.
                        Ok(()) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                            let _ = writer.publish(stats.snapshot(service));
                            return;
                        }
                    }
                }
            })
            .ok();
        Self {
            stop: Some(tx),
            thread,
        }
    }

    fn stop(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Heartbeat {
    fn drop(&mut self) {
        self.stop();
    }
}

// ---------------------------------------------------------------- the shell

/// What [`Shell::run_lockstep`] hands the service's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockstepEvent {
    /// Run the phase of step `step` at simulated time `t_ns` (the clock is already set).
    Step {
        /// Step index.
        step: u64,
        /// Simulated time, ns.
        t_ns: u64,
    },
    /// The run is over (a request with `last`): drive the safe state; do not step.
    Finish {
        /// Simulated time of the finish step, ns.
        t_ns: u64,
    },
    /// SIGINT/SIGTERM arrived: drive the safe state; the process exits afterwards.
    Stop {
        /// Simulated time of the last request seen, ns.
        t_ns: u64,
    },
}

/// One service process: its resolved run, signals, iceoryx2 node, clock and heartbeat.
pub struct Shell {
    service: ServiceId,
    resolved: Resolved,
    stop: StopFlag,
    stats: Arc<LiveStats>,
    sim: SimClock,
    // The heartbeat thread stops before the node goes.
    heartbeat: Heartbeat,
    domain: Domain,
}

impl std::fmt::Debug for Shell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shell")
            .field("service", &self.service)
            .field("domain", &self.resolved.domain())
            .field("clock", &self.resolved.clock)
            .finish_non_exhaustive()
    }
}

impl Shell {
    /// Starts the shell of `service` for a resolved run: installs the signal handler, opens
    /// the service's node (named after its binary) in the run's domain and starts the
    /// heartbeat (state `Starting` until [`Shell::running`]).
    pub fn start(service: ServiceId, resolved: Resolved) -> Result<Self, ServiceError> {
        let name = service.name();
        let stop = StopFlag::install(name)?;
        let domain = Domain::open(resolved.domain(), name).map_err(|source| ServiceError::Ipc {
            service: name,
            source,
        })?;
        let removed = domain.cleanup_dead_nodes();
        if removed > 0 {
            tracing::info!("{name}: removed {removed} dead nodes of an earlier run");
        }
        let stats = Arc::new(LiveStats::default());
        stats.set_state(ServiceStateCode::Starting);
        let writer = domain
            .writer(SERVICE_STATUS)
            .map_err(|source| ServiceError::Ipc {
                service: name,
                source,
            })?;
        let heartbeat = Heartbeat::start(writer, service, stats.clone());
        Ok(Self {
            service,
            resolved,
            stop,
            stats,
            sim: SimClock::new(0),
            heartbeat,
            domain,
        })
    }

    /// Resolves the common options and starts the shell.
    pub fn from_args(service: ServiceId, args: &CommonArgs) -> Result<Self, ServiceError> {
        Self::start(service, args.resolve(service.name())?)
    }

    /// The service.
    pub fn service(&self) -> ServiceId {
        self.service
    }

    /// The service's name (its binary's).
    pub fn name(&self) -> &'static str {
        self.service.name()
    }

    /// The resolved run.
    pub fn resolved(&self) -> &Resolved {
        &self.resolved
    }

    /// The configuration in force.
    pub fn config(&self) -> &RigConfig {
        &self.resolved.config
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.resolved.scenario
    }

    /// `true` in a lock-step run.
    pub fn lockstep(&self) -> bool {
        self.resolved.clock == ClockMode::LockStep
    }

    /// The stop flag (set by SIGINT/SIGTERM).
    pub fn stop_flag(&self) -> &StopFlag {
        &self.stop
    }

    /// A stop was requested.
    pub fn stopping(&self) -> bool {
        self.stop.is_set()
    }

    /// The counters the heartbeat publishes.
    pub fn stats(&self) -> &LiveStats {
        &self.stats
    }

    /// The counters, shared (for loops that run outside this crate's helpers).
    pub fn stats_arc(&self) -> Arc<LiveStats> {
        self.stats.clone()
    }

    /// Marks the service as running (the supervisor's start-up check waits for it).
    pub fn running(&self) {
        self.stats.set_state(ServiceStateCode::Running);
        tracing::info!(
            "{}: running on domain {} ({:?}, scenario {})",
            self.name(),
            self.resolved.domain(),
            self.resolved.clock,
            self.resolved.scenario.name
        );
    }

    /// Marks the service as stopping (safe state being driven).
    pub fn stopping_state(&self) {
        self.stats.set_state(ServiceStateCode::Stopping);
    }

    /// The iceoryx2 node.
    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    /// The run's clock: the simulated clock in lock-step runs, CLOCK_MONOTONIC otherwise.
    pub fn clock(&self) -> Arc<dyn Clock> {
        if self.lockstep() {
            Arc::new(self.sim.clone())
        } else {
            Arc::new(MonotonicClock)
        }
    }

    /// Now on the run's clock, ns.
    pub fn now_ns(&self) -> u64 {
        if self.lockstep() {
            self.sim.now_ns()
        } else {
            rig_core::monotonic_ns()
        }
    }

    /// Opens the configured bus (timestamps on the run's clock), the endpoint named after
    /// the service.
    pub fn open_bus(&self) -> Result<AnyBus, ServiceError> {
        AnyBus::open(
            self.resolved.domain(),
            &self.resolved.config.bus,
            self.name(),
            self.clock(),
        )
        .map_err(|e| ServiceError::Bus {
            service: self.name(),
            bus: describe_bus(self.resolved.domain(), &self.resolved.config.bus),
            message: e.to_string(),
        })
    }

    /// A bus error of this service.
    pub fn bus_error(&self, bus: &AnyBus, e: &dyn std::fmt::Display) -> ServiceError {
        ServiceError::Bus {
            service: self.name(),
            bus: bus.describe(),
            message: e.to_string(),
        }
    }

    /// An IPC error of this service.
    pub fn ipc_error(&self, source: IpcError) -> ServiceError {
        ServiceError::Ipc {
            service: self.name(),
            source,
        }
    }

    /// A writer on `topic`.
    pub fn writer<T: Stamped>(&self, topic: Topic<T>) -> Result<Writer<T>, ServiceError> {
        self.domain.writer(topic).map_err(|e| self.ipc_error(e))
    }

    /// A reader on `topic`.
    pub fn reader<T: Stamped>(&self, topic: Topic<T>) -> Result<Reader<T>, ServiceError> {
        self.domain.reader(topic).map_err(|e| self.ipc_error(e))
    }

    /// The lock-step client loop of a service that runs in `phase`: for every request of
    /// its phase the simulated clock is set to the request's time, then `on_event` runs
    /// ([`LockstepEvent`]) and the request is answered. Returns after a finish request or a
    /// stop (after `on_event` drove the safe state), or with the first error.
    pub fn run_lockstep(
        &self,
        phase: u8,
        mut on_event: impl FnMut(LockstepEvent) -> Result<(), ServiceError>,
    ) -> Result<(), ServiceError> {
        let mut client = LockstepClient::new(&self.domain, self.service, phase)
            .map_err(|e| self.ipc_error(e))?;
        self.running();
        loop {
            if self.stop.is_set() {
                self.stopping_state();
                return on_event(LockstepEvent::Stop {
                    t_ns: self.sim.now_ns(),
                });
            }
            let Some(req) = client
                .next_request(LOCKSTEP_POLL)
                .map_err(|e| self.ipc_error(e))?
            else {
                continue;
            };
            let t_ns = req.stamp.t_ns;
            self.sim.set_ns(t_ns);
            if req.last {
                self.stopping_state();
                on_event(LockstepEvent::Finish { t_ns })?;
                client.done(&req).map_err(|e| self.ipc_error(e))?;
                return Ok(());
            }
            on_event(LockstepEvent::Step {
                step: req.stamp.seq,
                t_ns,
            })?;
            self.stats.iteration();
            client.done(&req).map_err(|e| self.ipc_error(e))?;
        }
    }

    /// Stops the heartbeat (after a last beat with the final state).
    pub fn finish(mut self) {
        self.heartbeat.stop();
    }
}

/// A bus section as `virtual:<domain>/<bus>`, `socketcan:<if>`, `socketcand:<host>:<port>/<bus>`.
pub fn describe_bus(domain: &str, bus: &BusSection) -> String {
    match bus {
        BusSection::Virtual { name, .. } => format!("virtual:{domain}/{name}"),
        BusSection::Socketcan { interface } => format!("socketcan:{interface}"),
        BusSection::Socketcand { host, port, bus } => format!("socketcand:{host}:{port}/{bus}"),
    }
}

/// Seconds from the configuration as a [`Duration`] (at least 1 µs; non-finite or negative
/// values, impossible in a validated configuration, give 1 ms).
pub fn secs(s: f64) -> Duration {
    if s.is_finite() && s > 0.0 {
        Duration::try_from_secs_f64(s)
            .unwrap_or(Duration::from_millis(1))
            .max(Duration::from_micros(1))
    } else {
        Duration::from_millis(1)
    }
}

/// Real-time loop helper: the wall time a closure took, ns.
pub fn timed<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let start = rig_core::monotonic_ns();
    let r = f();
    (r, rig_core::monotonic_ns().saturating_sub(start))
}

/// Sends a frame; a transient failure is counted (returns `false`), a lost bus is an error.
pub fn send_frame(
    shell: &Shell,
    bus: &mut AnyBus,
    frame: &rig_can::CanFrame,
) -> Result<bool, ServiceError> {
    use rig_can::{BusError, CanBus};
    match bus.send(frame) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == rig_can::BusErrorKind::Disconnected => Err(shell.bus_error(bus, &e)),
        Err(e) => {
            tracing::debug!("{}: send failed: {e}", shell.name());
            Ok(false)
        }
    }
}

/// Publishes on `writer` every message `drain` hands out (a step function's drained faults);
/// after the first failure the rest are dropped and the failure is returned. Called every
/// cycle, it also hands the topic's history to readers that joined since the last cycle
/// ([`Writer::update_connections`]: `rig status` sees the faults at once).
pub fn publish_drained<T: Stamped>(
    shell: &Shell,
    writer: &mut Writer<T>,
    drain: impl FnOnce(&mut dyn FnMut(T)),
) -> Result<(), ServiceError> {
    if let Err(e) = writer.update_connections() {
        tracing::debug!("{}: {e}", shell.name());
    }
    let mut result = Ok(());
    drain(&mut |msg| {
        if result.is_ok() {
            result = writer
                .publish(msg)
                .map(|_| ())
                .map_err(|e| shell.ipc_error(e));
        }
    });
    result
}

/// Receives every frame waiting on the bus, handing each to `f`; returns how many.
pub fn drain_bus(
    shell: &Shell,
    bus: &mut AnyBus,
    mut f: impl FnMut(&rig_can::CanFrame),
) -> Result<usize, ServiceError> {
    use rig_can::{BusError, CanBus};
    let mut n = 0;
    loop {
        match bus.try_recv() {
            Ok(Some(frame)) => {
                f(&frame);
                n += 1;
            }
            Ok(None) => return Ok(n),
            Err(e) if e.kind() == rig_can::BusErrorKind::Disconnected => {
                return Err(shell.bus_error(bus, &e));
            }
            Err(e) => {
                tracing::debug!("{}: receive failed: {e}", shell.name());
                return Ok(n);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_resolve_to_the_default_scenario_on_a_virtual_bus() {
        let args = CommonArgs {
            domain: Some("unit-test".into()),
            ..CommonArgs::default()
        };
        let r = args.resolve("test").unwrap();
        assert_eq!(r.scenario.name, DEFAULT_SCENARIO);
        assert_eq!(r.domain(), "unit-test");
        assert_eq!(r.clock, r.scenario.clock);
        assert!(matches!(r.config.bus, BusSection::Virtual { .. }));
        let argv = args.to_args(&r);
        assert!(argv.iter().any(|a| a == "lock-step" || a == "real-time"));
    }

    #[test]
    fn a_bad_domain_is_a_config_error_naming_the_service() {
        let args = CommonArgs {
            domain: Some("Bad.Domain".into()),
            ..CommonArgs::default()
        };
        let e = args.resolve("plant").unwrap_err().to_string();
        assert!(e.starts_with("plant: "), "{e}");
        assert!(e.contains("domain"), "{e}");
    }

    #[test]
    fn an_unknown_scenario_names_it() {
        let args = CommonArgs {
            scenario: Some("no-such-scenario".into()),
            ..CommonArgs::default()
        };
        let e = args.resolve("sensors").unwrap_err().to_string();
        assert!(e.contains("no-such-scenario"), "{e}");
    }
}
