//! The command line: the options every service and `rig up` take ([`CommonArgs`], with
//! [`ModulationArgs`]) and their resolution into a run ([`Resolved`]).

use std::ffi::OsString;
use std::path::PathBuf;

use clap::{Args, Parser, ValueEnum};
use rig_config::{BusSection, ClockMode, DEFAULT_SCENARIO, RigConfig, Scenario};

use crate::{ServiceError, describe_bus};

/// The virtual bus used when `--hardware` is not given and the configuration names another
/// backend.
pub const DEFAULT_VIRTUAL_BUS: &str = "vbus0";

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
    /// Chapter 4's automation: θ_A from the open-loop Nash game, Z_A the mode's
    /// (`[conventions.online]`).
    Conventions,
}

/// `--scheme`: the sharing scheme for the whole run (replaces the scenario's schedule).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SchemeArg {
    /// The automation yields to a sufficient driver (w1 = 0.2, w2 = 0, w3 = 0.8).
    Assistive,
    /// The automation holds its own intent (w1 = 0, w2 = 0.8, w3 = 0.2).
    ActiveSafety,
    /// The weights follow the driver's grip level (`[nmpc.schemes.adaptive]`, seed
    /// §3.2.4.3); a study run needs the participant's grip calibration.
    Adaptive,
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
                PolicyArg::Conventions => rig_config::host::ModulatorPolicy::Conventions,
            };
        }
        if let Some(s) = self.scheme {
            scenario.automation.schemes = vec![rig_config::SchemeStep {
                at_s: 0.0,
                scheme: match s {
                    SchemeArg::Assistive => rig_config::Scheme::Assistive,
                    SchemeArg::ActiveSafety => rig_config::Scheme::ActiveSafety,
                    SchemeArg::Adaptive => rig_config::Scheme::Adaptive,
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
                    PolicyArg::Conventions => "conventions",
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
                    SchemeArg::Adaptive => "adaptive",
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
    /// cooperative-assistive, cooperative-active-safety, four-modes, study-run) or a scenario file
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
            Some(path) => {
                let mut c = RigConfig::load(path).map_err(cfg_err)?;
                scenario.apply_study(&mut c).map_err(cfg_err)?;
                c
            }
            None => scenario.rig_config(&scenario.name).map_err(cfg_err)?,
        };
        if let Some(d) = &self.domain {
            config.rig.domain = d.clone();
        }
        self.modulation.apply(&mut scenario, &mut config);
        scenario.check("command line").map_err(cfg_err)?;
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
