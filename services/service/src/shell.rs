//! [`Shell`]: one service process's resolved run, signals, iceoryx2 node, clock and heartbeat.

use std::sync::Arc;

use rig_can::AnyBus;
use rig_config::{ClockMode, RigConfig, Scenario};
use rig_contract::ipc::{Domain, IpcError, Reader, Stamped, Writer};
use rig_contract::{SERVICE_STATUS, ServiceId, ServiceStateCode, Topic};
use rig_core::{Clock, MonotonicClock, SimClock};

use crate::heartbeat::Heartbeat;
use crate::{CommonArgs, LiveStats, Resolved, ServiceError, StopFlag, describe_bus};

/// One service process: its resolved run, signals, iceoryx2 node, clock and heartbeat.
pub struct Shell {
    pub(crate) service: ServiceId,
    resolved: Resolved,
    pub(crate) stop: StopFlag,
    pub(crate) stats: Arc<LiveStats>,
    pub(crate) sim: SimClock,
    // The heartbeat thread stops before the node goes.
    heartbeat: Heartbeat,
    pub(crate) domain: Domain,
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
            source: rig_core::cause(e),
        })
    }

    /// A bus error of this service.
    pub fn bus_error(
        &self,
        bus: &AnyBus,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> ServiceError {
        ServiceError::Bus {
            service: self.name(),
            bus: bus.describe(),
            source: rig_core::cause(e),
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

    /// Stops the heartbeat (after a last beat with the final state).
    pub fn finish(mut self) {
        self.heartbeat.stop();
    }
}
