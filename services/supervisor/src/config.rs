//! `rig config`: check a configuration or scenario file without running it, and print the
//! configuration reference (docs/parameters.md).

use std::path::PathBuf;
use std::process::ExitCode;

use rig_config::{RigConfig, Scenario};

use crate::SupervisorError;

/// `rig config`'s subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum ConfigCommand {
    /// Load a configuration file or a scenario file (one with `duration_s`) and report every
    /// invalid value, naming the file, the key, the value and the allowed range; exit 0 when
    /// the file is valid.
    Check {
        /// The file.
        file: PathBuf,
    },
    /// Print every key with its default value, its allowed range and where the bound comes
    /// from, as Markdown (docs/parameters.md is this output).
    Reference,
    /// Print the iceoryx2 configuration of a rig's domain as TOML: saved as
    /// `config/iceoryx2.toml` (in the working directory) or `~/.config/iceoryx2/iceoryx2.toml`,
    /// it points iceoryx2's own CLI (`iox2 service list`, `iox2 node list`) at the rig.
    Iceoryx2 {
        /// The rig's domain [default: the default scenario's rig.domain].
        #[arg(long)]
        domain: Option<String>,
    },
}

/// `rig config ...`.
#[derive(Debug, clap::Args)]
pub struct ConfigArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: ConfigCommand,
}

fn cfg_err(source: rig_config::ConfigError) -> SupervisorError {
    SupervisorError::Service(rig_service::ServiceError::Config {
        service: "rig",
        source,
    })
}

/// Runs `rig config`.
pub fn config(args: &ConfigArgs) -> Result<ExitCode, SupervisorError> {
    match &args.command {
        ConfigCommand::Reference => {
            print!(
                "{}",
                rig_config::reference::reference_markdown().map_err(cfg_err)?
            );
            Ok(ExitCode::SUCCESS)
        }
        ConfigCommand::Iceoryx2 { domain } => {
            let domain = crate::DomainArg {
                domain: domain.clone(),
            }
            .resolve()?;
            print!("{}", iceoryx2_toml(&domain)?);
            Ok(ExitCode::SUCCESS)
        }
        ConfigCommand::Check { file } => {
            let text = std::fs::read_to_string(file).map_err(|source| {
                cfg_err(rig_config::ConfigError::Io {
                    file: file.display().to_string(),
                    source,
                })
            })?;
            // A scenario has a duration; a configuration file has none.
            let is_scenario = text
                .parse::<toml::Table>()
                .is_ok_and(|t| t.contains_key("duration_s"));
            let origin = file.display().to_string();
            if is_scenario {
                let s = Scenario::from_toml_str(&text, &origin).map_err(cfg_err)?;
                println!(
                    "{origin}: a valid scenario ({}: preset {}, {} s)",
                    s.name,
                    s.preset,
                    rig_config::fmt_num(s.duration_s)
                );
            } else {
                let c = RigConfig::from_toml_str(&text, &origin).map_err(cfg_err)?;
                println!("{origin}: a valid configuration ({})", c.rig.name);
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// The iceoryx2 configuration of `domain` as TOML (what every process of the rig uses).
pub fn iceoryx2_toml(domain: &str) -> Result<String, SupervisorError> {
    let cfg = rig_core::iceoryx2_config(domain).map_err(|e| SupervisorError::Setup {
        what: format!("the iceoryx2 configuration of domain {domain:?}"),
        reason: e.to_string(),
    })?;
    toml::to_string(&cfg).map_err(|e| SupervisorError::Setup {
        what: format!("the iceoryx2 configuration of domain {domain:?}"),
        reason: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_iceoryx2_config_reads_back_as_the_domain_s() {
        let text = iceoryx2_toml("cfgtest").unwrap_or_default();
        assert!(text.contains("rig.cfgtest."), "{text}");
        let back: Result<iceoryx2::config::Config, _> = toml::from_str(&text);
        let want = rig_core::iceoryx2_config("cfgtest").ok();
        assert_eq!(back.ok(), want);
    }
}
