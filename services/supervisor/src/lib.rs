//! The rig supervisor, `rig`.
//!
//! * `rig up`: starts the rig's processes ([`up`]), checks that each comes up, shows their
//!   status once a second, and stops the rig on Ctrl-C/SIGTERM, when a service dies, at the
//!   end of `--duration`, or at the end of a lock-step run — always by driving the safe state
//!   first.
//! * `rig status`: one look at a running rig ([`status`]).
//! * `rig down`: stops a running rig ([`down`]).
//! * `rig sim`: the scenario in one process, written as CSV ([`sim`], [`record`]).
//! * `rig config`: checks a configuration or scenario file, prints the reference ([`config`]).
//!
//! # How the supervisor and the services talk
//! * *Start-up*: every service publishes a [`rig_contract::ServiceStatus`] heartbeat at
//!   10 Hz on `SERVICE_STATUS`; `rig up` waits until each child's heartbeat says `Running`
//!   (the service opened its bus and every topic, and in lock-step its client), and watches
//!   the children with `waitpid` meanwhile: one that exits is named with its exit status.
//! * *Status*: heartbeats (alive, loop iterations → rate), `LOOP_TIMING` (plant's lateness
//!   and compute quantiles, overruns, skipped ticks), `SENSOR_SAMPLE` (E2E counters),
//!   `RIG_STATE`, `MOTOR_STATUS`, `IMPEDANCE`.
//! * *Liveness*: `waitpid` on the children (every 100 ms in real time, on every phase
//!   timeout in lock-step), and the domain's iceoryx2 node list (a `Dead` node of a service).
//!   In real time also: a heartbeat silent for `host.supervisor.heartbeat_silent_after_s`, or
//!   heartbeats whose `iterations` stand still that long (a main loop that hangs while its
//!   heartbeat thread lives) — the service is hung and the rig stops; and the deadline
//!   `host.supervisor.topic_deadline_s` on the topic each service must publish
//!   ([`safety::TopicDeadlines`]: a `topic-deadline` safety fault while one is silent).
//! * *`rig down`*: the supervisor's iceoryx2 node (named `rig`) carries its pid: `rig down`
//!   finds it in the domain's node list and sends it SIGTERM, which stops the rig as Ctrl-C
//!   does; it waits until the domain's nodes are gone. Without a supervisor (it was killed)
//!   it sends SIGTERM to the services' pids from the node list and cleans the domain. No pid
//!   file to go stale.
//! * *Safe state*: an `EStop_Host` frame on the bus (every e-stop id latches the motor
//!   node's e-stop, whatever its content), repeated every 10 ms until the motor node reports
//!   zero applied duty on the bus (MotorState) or in `MOTOR_STATUS`, bounded by 2 s; then
//!   SIGTERM to every service (each drives its own part: motor-driver Disabled frames, plant
//!   a zero request, rig-emu powers down), a bounded reap, SIGKILL for stragglers, and the
//!   domain's files are removed from /dev/shm.
//! * *Lock-step*: the supervisor is the [`rig_contract::ipc::LockstepRunner`]; see [`up`].

pub mod config;
pub mod info;
pub mod inject;
pub mod offline;
pub mod record;
pub mod run;

use offline::{conventions, course, metrics, participant, recording, replay, report, sim, study};
use run::{down, safety, status, up};

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use rig_config::{DEFAULT_SCENARIO, Scenario};

/// Why `rig` failed. Every variant names what it was doing and with which input.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SupervisorError {
    /// The command line, scenario or configuration is invalid.
    #[error(transparent)]
    Service(#[from] rig_service::ServiceError),
    /// A service's binary is not next to `rig`.
    #[error(
        "rig: the binary of service {service} is missing: {path} does not exist; build it with `{build}`"
    )]
    MissingBinary {
        /// The service.
        service: &'static str,
        /// Where it was looked for.
        path: PathBuf,
        /// The cargo command that builds it.
        build: String,
    },
    /// A service could not be started.
    #[error("rig: cannot start service {service} ({path}): {reason}")]
    Spawn {
        /// The service.
        service: &'static str,
        /// Its binary.
        path: PathBuf,
        /// The cause.
        reason: String,
    },
    /// A service exited or did not report `Running` in time during start-up.
    #[error("rig: service {service} failed to start: {reason}")]
    StartUp {
        /// The service.
        service: &'static str,
        /// Its exit status or what was missing.
        reason: String,
    },
    /// A service died (or hung) while the rig ran.
    #[error("rig: service {} died: {end}", service.name())]
    ServiceDied {
        /// The service.
        service: rig_contract::ServiceId,
        /// How it ended: its exit status, or how it hung.
        end: crate::run::end::ServiceEnd,
    },
    /// A rig already runs on the domain.
    #[error(
        "rig: a rig is already running on domain {domain} (alive nodes: {nodes}); stop it with `rig down --domain {domain}`"
    )]
    AlreadyRunning {
        /// The domain.
        domain: String,
        /// Its live nodes.
        nodes: String,
    },
    /// The IPC layer failed.
    #[error("rig: {0}")]
    Ipc(#[from] rig_contract::ipc::IpcError),
    /// The bus failed.
    #[error("rig: CAN bus {bus}: {message}")]
    Bus {
        /// The bus.
        bus: String,
        /// The cause.
        message: String,
    },
    /// Writing a record failed.
    #[error(transparent)]
    Record(#[from] record::RecordError),
    /// The in-process run could not be built.
    #[error("rig sim: {0}")]
    Sim(#[from] rig_runner::RunError),
    /// The running rig's info is missing or unreadable (`rig estop`, `rig inject`, ...).
    #[error(transparent)]
    Info(#[from] info::InfoError),
    /// Anything else during set-up.
    #[error("rig: {what}: {reason}")]
    Setup {
        /// What was being done.
        what: String,
        /// The cause.
        reason: String,
    },
}

/// The command line of `rig`.
#[derive(Debug, Parser)]
#[command(name = "rig", version, about = "The steering rig's supervisor")]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// `rig`'s subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Start the rig's processes and supervise them until Ctrl-C, `--duration`, the end of a
    /// lock-step run, or a service's death.
    Up(up::UpArgs),
    /// One-shot status of a running rig.
    Status(DomainArg),
    /// Stop a running rig (safe state first).
    Down(DomainArg),
    /// Run a scenario in one process (in lock-step) and write its streams as CSV.
    Sim(sim::SimArgs),
    /// Check a recording (`rig up --record`) and export it: CSV per topic, candump -L, MCAP.
    Export(recording::ExportArgs),
    /// Replay a lock-step recording's inputs through the plant and the modulator:
    /// `--verify` checks the outputs are bit-identical; `--modulator-config` writes a new
    /// recording with another modulator.
    Replay(replay::ReplayArgs),
    /// Write a run's report: report.md with the run, the loss check, timing and faults, and
    /// PNG figures of intents, torques, impedances and duty.
    Report(report::ReportArgs),
    /// Emergency stop: EStop_Host frames on the rig's bus and the motor driver's safe-state
    /// latch (zero output until `rig reset`).
    Estop(safety::SafetyArgs),
    /// Clear the safe-state latch, if every cause is gone (the motor driver checks).
    Reset(safety::SafetyArgs),
    /// Inject one fault into a running rig (real time): CAN drop/corrupt/delay, silence,
    /// babble, bus-off, a controller error frame (bus-off, error-passive), kill/pause/stall a
    /// service or hang its main thread, a rogue value on a topic.
    Inject(inject::InjectArgs),
    /// Check a configuration or scenario file without running it (`rig config check FILE`),
    /// or print the configuration reference (`rig config reference`).
    Config(config::ConfigArgs),
    /// The chapter-3 course and run plans as files: `generate`, `plan`, `check`, `draw`
    /// (docs/world.md).
    Course(course::CourseArgs),
    /// The participants' grip calibrations (G_f,min, G_f,max of Eq. 3.3) in a store, one
    /// file per participant id: `calibrate`, `show` (docs/participants.md).
    Participant(participant::ParticipantArgs),
    /// The five per-obstacle metrics of seed §3.2.5 (hit, RMS lateral deviation, safe
    /// approach distance, peak excursion, peak differential torque) from study recordings,
    /// as CSV (docs/study.md).
    Metrics(metrics::MetricsArgs),
    /// The chapter-3 study without hardware: participants × 3 schemes × 2 runs in lock-step,
    /// in parallel, resumable, shardable; their metrics in one CSV (docs/study.md).
    Study(study::StudyArgs),
    /// Chapter 4 offline: the convention map (Fig. 4.4) and the encounters of Fig. 4.5-4.7,
    /// from both agents' Nash solutions (docs/conventions.md).
    Conventions(conventions::ConventionsArgs),
}

/// `--domain` of `rig status` and `rig down`.
#[derive(Debug, clap::Args)]
pub struct DomainArg {
    /// iceoryx2 domain of the rig [default: the default scenario's rig.domain].
    #[arg(long)]
    pub domain: Option<String>,
}

impl DomainArg {
    /// The domain named, or the default scenario's.
    pub fn resolve(&self) -> Result<String, SupervisorError> {
        if let Some(d) = &self.domain {
            if !rig_config::is_identifier(d, rig_config::MAX_DOMAIN_LEN) {
                return Err(SupervisorError::Setup {
                    what: format!("--domain {d:?}"),
                    reason: format!("expected {}", rig_config::DOMAIN_RULE),
                });
            }
            return Ok(d.clone());
        }
        let cfg_err = |source| rig_service::ServiceError::Config {
            service: "rig",
            source,
        };
        let s = Scenario::shipped(DEFAULT_SCENARIO).map_err(cfg_err)?;
        let c = s.rig_config(&s.name).map_err(cfg_err)?;
        Ok(c.rig.domain)
    }
}

/// The `[host.supervisor]` section of the default scenario's configuration (for commands
/// that have no scenario of their own: `rig down`).
pub fn default_supervisor_config() -> Result<rig_config::host::SupervisorService, SupervisorError> {
    let cfg_err = |source| rig_service::ServiceError::Config {
        service: "rig",
        source,
    };
    let s = Scenario::shipped(DEFAULT_SCENARIO).map_err(cfg_err)?;
    Ok(s.rig_config(&s.name).map_err(cfg_err)?.host.supervisor)
}

/// `rig`'s `main`.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match &cli.command {
        Command::Sim(a) if matches!(a.reproduce, Some(sim::Reproduce::Sweep(_))) => {
            rig_service::init_tracing_with_default("warn");
        }
        _ => rig_service::init_tracing(),
    }
    let result = match cli.command {
        Command::Up(a) => up::up(&a),
        Command::Status(d) => status::status(&d),
        Command::Down(d) => down::down(&d),
        Command::Sim(a) => sim::sim(&a),
        Command::Export(a) => recording::export(&a),
        Command::Replay(a) => replay::replay(&a),
        Command::Report(a) => report::report(&a),
        Command::Estop(a) => safety::estop(&a),
        Command::Reset(a) => safety::reset(&a),
        Command::Inject(a) => inject::inject(&a),
        Command::Config(a) => config::config(&a),
        Command::Course(a) => course::course(&a),
        Command::Participant(a) => participant::participant(&a),
        Command::Metrics(a) => metrics::metrics(&a),
        Command::Study(a) => study::study(&a),
        Command::Conventions(a) => conventions::conventions(&a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod cli_tests {
    /// clap's own consistency checks of every subcommand (a `required_unless` naming no
    /// argument, clashing short options, ...), which otherwise fire only when that
    /// subcommand is run.
    #[test]
    fn the_command_line_is_consistent() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
