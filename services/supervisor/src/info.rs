//! What the running rig runs on: `rig up` publishes it ([`RIG_INFO`], a [`RigInfo`]) before
//! any service starts, and every command that talks to the rig (`rig estop`, `rig inject`,
//! `rig reset`, `rig status`) reads it from there ([`running_rig`]): the bus (the whole
//! `[bus]` section, in the resolved configuration), the configuration, the scenario and
//! where it came from, the clock, `--hardware`, the supervisor's pid. There is no fallback to
//! the default scenario: a domain without a rig, or a rig without this message, is an error
//! that says so.

use std::path::Path;
use std::time::{Duration, Instant};

use rig_config::{ClockMode, RigConfig, Scenario};
use rig_contract::ipc::{Domain, Writer};
use rig_contract::{RIG_INFO, RigInfo, RigInfoError, RigInfoText};
use rig_service::Resolved;

use crate::SupervisorError;

/// How long a command waits for the rig's info (the topic keeps it; the supervisor hands it
/// to a new reader at its next poll, within `host.supervisor.poll_period_s`).
pub const INFO_WAIT: Duration = Duration::from_secs(2);

/// Why the rig's info could not be had.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InfoError {
    /// No node of the domain is alive.
    #[error("rig: no rig runs on domain {domain}")]
    NoRig {
        /// The domain.
        domain: String,
    },
    /// Nodes are alive but nothing published the rig's info.
    #[error(
        "rig: the rig on domain {domain} publishes no run info on {topic} within {wait:.1} s (alive nodes: {nodes}): started by an older rig, or its supervisor is gone or hangs? Nothing was sent"
    )]
    NoInfo {
        /// The domain.
        domain: String,
        /// The topic.
        topic: &'static str,
        /// How long it waited.
        wait: f64,
        /// The domain's live nodes.
        nodes: String,
    },
    /// The rig's info is unreadable.
    #[error("rig: the run info of the rig on domain {domain} is unreadable: {reason}")]
    Bad {
        /// The domain.
        domain: String,
        /// What is wrong.
        reason: String,
    },
    /// The info does not fit the message (`rig up`).
    #[error("rig up: the run info does not fit {topic}: {source}")]
    TooBig {
        /// The topic.
        topic: &'static str,
        /// Which field.
        source: RigInfoError,
    },
}

/// The running rig as its [`RigInfo`] says.
#[derive(Debug, Clone)]
pub struct RunningRig {
    /// The domain.
    pub domain: String,
    /// The resolved configuration (bus included).
    pub config: RigConfig,
    /// The scenario's name.
    pub scenario: String,
    /// `shipped` or the scenario file.
    pub scenario_origin: String,
    /// `scenario` or the `--config` file.
    pub config_origin: String,
    /// The bus in words.
    pub bus: String,
    /// The clock.
    pub clock: ClockMode,
    /// `--hardware`.
    pub hardware: bool,
    /// The supervisor's pid.
    pub supervisor_pid: u64,
}

/// The [`RigInfo`] of a run: `scenario_arg` and `config_arg` are `rig up`'s `--scenario` and
/// `--config` (their origins).
pub fn rig_info_of(
    resolved: &Resolved,
    scenario_arg: Option<&str>,
    config_arg: Option<&Path>,
) -> Result<RigInfo, InfoError> {
    let too_big = |source| InfoError::TooBig {
        topic: RIG_INFO.spec.name,
        source,
    };
    let toml = resolved
        .config
        .to_toml_string()
        .map_err(|e| InfoError::Bad {
            domain: resolved.domain().into(),
            reason: e.to_string(),
        })?;
    let scenario_origin = match scenario_arg {
        Some(a) if !Scenario::shipped_names().contains(&a) => {
            std::fs::canonicalize(a).map_or_else(|_| a.to_string(), |p| p.display().to_string())
        }
        _ => "shipped".to_string(),
    };
    let config_origin = match config_arg {
        Some(p) => std::fs::canonicalize(p)
            .map_or_else(|_| p.display().to_string(), |p| p.display().to_string()),
        None => format!("scenario (preset {})", resolved.scenario.preset),
    };
    let bus = rig_service::describe_bus(resolved.domain(), &resolved.config.bus);
    let mut info = RigInfo {
        clock: match resolved.clock {
            ClockMode::LockStep => RigInfo::CLOCK_LOCK_STEP,
            ClockMode::RealTime => RigInfo::CLOCK_REAL_TIME,
        },
        hardware: resolved.hardware,
        supervisor_pid: u64::from(std::process::id()),
        ..RigInfo::default()
    };
    info.set_texts(&RigInfoText {
        scenario_name: &resolved.scenario.name,
        scenario_origin: &scenario_origin,
        config_origin: &config_origin,
        bus: &bus,
        config_toml: &toml,
    })
    .map_err(too_big)?;
    Ok(info)
}

/// Opens the info writer and publishes `info` (before any service starts).
pub fn publish(domain: &Domain, info: RigInfo) -> Result<Writer<RigInfo>, SupervisorError> {
    let mut w = domain.writer(RIG_INFO)?;
    w.publish(info)?;
    Ok(w)
}

/// Reads a [`RigInfo`] back into a [`RunningRig`].
pub fn parse(domain: &str, info: &RigInfo) -> Result<RunningRig, InfoError> {
    let bad = |reason: String| InfoError::Bad {
        domain: domain.into(),
        reason,
    };
    let t = info.texts().map_err(|e| bad(e.to_string()))?;
    let config = RigConfig::from_toml_str(t.config_toml, RIG_INFO.spec.name)
        .map_err(|e| bad(e.to_string()))?;
    Ok(RunningRig {
        domain: domain.into(),
        config,
        scenario: t.scenario_name.into(),
        scenario_origin: t.scenario_origin.into(),
        config_origin: t.config_origin.into(),
        bus: t.bus.into(),
        clock: if info.clock == RigInfo::CLOCK_LOCK_STEP {
            ClockMode::LockStep
        } else {
            ClockMode::RealTime
        },
        hardware: info.hardware,
        supervisor_pid: info.supervisor_pid,
    })
}

/// The rig running on `domain_name`, from its [`RigInfo`]; `node` is the name of the
/// short-lived node this opens (`rig-estop`, ...). Errors: no live node on the domain, no
/// info within [`INFO_WAIT`], an unreadable info.
pub fn running_rig(domain_name: &str, node: &str) -> Result<RunningRig, InfoError> {
    let nodes = Domain::list_nodes_in(domain_name).map_err(|e| InfoError::Bad {
        domain: domain_name.into(),
        reason: e.to_string(),
    })?;
    let mut alive: Vec<String> = nodes
        .iter()
        .filter(|n| n.alive)
        .map(|n| format!("{} (pid {})", n.name, n.pid.unwrap_or(-1)))
        .collect();
    if alive.is_empty() {
        return Err(InfoError::NoRig {
            domain: domain_name.into(),
        });
    }
    alive.sort();
    alive.dedup();
    let domain = Domain::open(domain_name, node).map_err(|e| InfoError::Bad {
        domain: domain_name.into(),
        reason: e.to_string(),
    })?;
    let info = read_info(&domain, INFO_WAIT).map_err(|e| InfoError::Bad {
        domain: domain_name.into(),
        reason: e.to_string(),
    })?;
    match info {
        Some(i) => parse(domain_name, &i),
        None => Err(InfoError::NoInfo {
            domain: domain_name.into(),
            topic: RIG_INFO.spec.name,
            wait: INFO_WAIT.as_secs_f64(),
            nodes: alive
                .into_iter()
                .filter(|n| !n.starts_with(&format!("{node} ")))
                .collect::<Vec<_>>()
                .join(", "),
        }),
    }
}

/// The newest [`RigInfo`] on `domain`, waiting up to `wait` for it (`None`: none came).
pub fn read_info(domain: &Domain, wait: Duration) -> Result<Option<RigInfo>, SupervisorError> {
    let mut r = domain.reader(RIG_INFO)?;
    let start = Instant::now();
    loop {
        if let Some(i) = r.latest()? {
            return Ok(Some(i));
        }
        let left = wait.saturating_sub(start.elapsed());
        if left.is_zero() {
            return Ok(None);
        }
        r.wait(left.min(Duration::from_millis(50)))?;
    }
}

/// A [`RunningRig`] in words (for the commands' logs).
pub fn describe(r: &RunningRig) -> String {
    format!(
        "{} ({}, scenario {} from {}, configuration from {}{}, {} pid {})",
        r.domain,
        r.bus,
        r.scenario,
        r.scenario_origin,
        r.config_origin,
        if r.hardware { ", hardware" } else { "" },
        match r.clock {
            ClockMode::LockStep => "lock-step,",
            ClockMode::RealTime => "real time,",
        },
        r.supervisor_pid
    )
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use rig_config::BusSection;
    use rig_service::CommonArgs;

    fn resolved(scenario: &str, hardware_config: Option<&Path>) -> Resolved {
        let mut args = CommonArgs {
            scenario: Some(scenario.into()),
            ..CommonArgs::default()
        };
        if let Some(c) = hardware_config {
            args.config = Some(c.into());
            args.hardware = true;
        }
        args.resolve("rig").unwrap()
    }

    #[test]
    fn rig_info_holds_every_shipped_configuration_and_reads_back_its_bus() {
        let mut largest = 0;
        for preset in rig_config::presets::names() {
            let cfg = RigConfig::preset(preset).unwrap();
            let n = cfg.to_toml_string().unwrap().len();
            largest = largest.max(n);
            // Margin: at least a quarter of the field free for a lab's own settings.
            assert!(
                n * 4 < rig_contract::RIG_INFO_CONFIG_BYTES * 3,
                "preset {preset}: {n} bytes"
            );
        }
        println!(
            "largest preset: {largest} bytes of {}",
            rig_contract::RIG_INFO_CONFIG_BYTES
        );
        for name in Scenario::shipped_names() {
            let r = resolved(name, None);
            let info = rig_info_of(&r, Some(name), None).unwrap();
            let back = parse("d", &info).unwrap();
            assert_eq!(back.config, r.config, "scenario {name}");
            assert_eq!(back.scenario, name);
            assert_eq!(back.scenario_origin, "shipped");
            assert_eq!(back.clock, r.clock);
            assert!(!back.hardware);
        }
    }

    #[test]
    fn a_hardware_rig_info_carries_its_socketcan_bus() {
        let dir = std::env::temp_dir().join(format!("rig-info-hw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("hw.toml");
        std::fs::write(
            &path,
            "preset = \"rig-hardware\"\n[bus]\nbackend = \"socketcan\"\ninterface = \"vcan0\"\n",
        )
        .unwrap();
        let r = resolved(rig_config::DEFAULT_SCENARIO, Some(&path));
        let info = rig_info_of(&r, None, Some(&path)).unwrap();
        let back = parse("d", &info).unwrap();
        assert_eq!(
            back.config.bus,
            BusSection::Socketcan {
                interface: "vcan0".into()
            }
        );
        assert!(back.hardware);
        assert_eq!(back.clock, ClockMode::RealTime);
        assert!(
            back.config_origin.ends_with("hw.toml"),
            "{}",
            back.config_origin
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_unreadable_rig_info_is_an_error_that_names_the_domain() {
        let i = RigInfo::default();
        let e = parse("dom1", &i).unwrap_err().to_string();
        assert!(e.contains("domain dom1"), "{e}");
        let i = RigInfo {
            format: 2,
            ..RigInfo::default()
        };
        let e = parse("dom1", &i).unwrap_err().to_string();
        assert!(e.contains("format 2"), "{e}");
    }
}
