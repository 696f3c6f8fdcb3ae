//! Domains: one iceoryx2 configuration per rig domain, and the names of its files.
//!
//! Every resource of a domain carries the prefix `rig.<domain>.`: iceoryx2's files in
//! /dev/shm (its global prefix), the virtual buses' segments (`/dev/shm/rig.<domain>.vbus.<bus>`,
//! made by rig-can), and the domain's own iceoryx2 root directory
//! `<iceoryx2 default root>/rig.<domain>/` (on Linux /tmp/iceoryx2/rig.<domain>/). Domain names
//! cannot contain a dot, so no domain's prefix is a prefix of another's.

use std::path::PathBuf;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// Why a domain's iceoryx2 configuration cannot be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DomainError {
    /// The domain name is not 1 to `max` characters of `[a-z0-9_-]`.
    #[error("vbus: invalid domain name {value:?}: expected 1-{max} characters of [a-z0-9_-]")]
    InvalidName {
        /// The longest allowed ([`rig_config::MAX_DOMAIN_LEN`]).
        max: usize,
        /// The rejected value (truncated to 64 characters).
        value: String,
    },
    /// iceoryx2 refused the prefix or root path made from the name.
    #[error("vbus {domain}/: building the iceoryx2 configuration failed while {stage}: {source}")]
    Config {
        /// The domain.
        domain: String,
        /// What was being set.
        stage: &'static str,
        /// iceoryx2's error.
        #[source]
        source: crate::Cause,
    },
}

/// `Ok` if `domain` is a valid domain name: 1 to [`rig_config::MAX_DOMAIN_LEN`] characters of
/// `[a-z0-9_-]` (rig-config's rule).
pub fn check_domain(domain: &str) -> Result<(), DomainError> {
    let max = rig_config::MAX_DOMAIN_LEN;
    if rig_config::is_identifier(domain, max) {
        Ok(())
    } else {
        Err(DomainError::InvalidName {
            max,
            value: domain.chars().take(64).collect(),
        })
    }
}

/// The prefix of every file of `domain`: `rig.<domain>.`.
pub fn domain_prefix(domain: &str) -> String {
    format!("rig.{domain}.")
}

/// The domain's iceoryx2 root directory.
pub fn domain_root(domain: &str) -> PathBuf {
    let default = Config::default();
    let root = String::from_utf8_lossy(default.global.root_path().as_bytes()).into_owned();
    PathBuf::from(root).join(format!("rig.{domain}"))
}

/// The domain's files in [`SHM_DIR`] (those whose name starts with [`domain_prefix`]), sorted.
pub fn shm_files(domain: &str) -> Vec<PathBuf> {
    let prefix = domain_prefix(domain);
    let Ok(dir) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = dir
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    v.sort();
    v
}

/// The iceoryx2 configuration of a rig domain: iceoryx2's defaults with the global prefix
/// `rig.<domain>.`, the root path [`domain_root`] and event ids up to 0 only. Every process
/// and service of the rig is built with it (`NodeBuilder::new().config(&cfg)`), so two rigs
/// or two parallel tests on one host never see each other.
///
/// Fails if `domain` is not 1 to [`rig_config::MAX_DOMAIN_LEN`] characters of `[a-z0-9_-]`.
pub fn iceoryx2_config(domain: &str) -> Result<Config, DomainError> {
    check_domain(domain)?;
    quiet_iceoryx2_log();
    let mut cfg = Config::default();
    let invalid = |stage, e| DomainError::Config {
        domain: domain.to_owned(),
        stage,
        source: crate::cause(e),
    };
    cfg.global.prefix = FileName::new(domain_prefix(domain).as_bytes())
        .map_err(|e| invalid("naming the prefix", e))?;
    let mut root = domain_root(domain).to_string_lossy().into_owned();
    root.push('/');
    cfg.global.set_root_path(
        &Path::new(root.as_bytes()).map_err(|e| invalid("setting the root path", e))?,
    );
    // Every notification of the rig carries event id 0 (the notifiers' default), and a
    // listener's drain sweeps every id up to the maximum with one atomic swap each: with
    // iceoryx2's default maximum (255) that was 256 swaps, ~1-2 µs, per wake-up.
    cfg.defaults.event.event_id_max_value = 0;
    Ok(cfg)
}

/// iceoryx2 logs to stderr on its own, at `Info` by default; its warnings (e.g. the
/// cleanup of a dead node's resources when a service is opened after a process died) are
/// multi-kilobyte dumps of its configuration that drown the rig's own messages, which say
/// the same with context. So the rig's processes log iceoryx2's errors only, unless
/// `IOX2_LOG_LEVEL` (trace, debug, info, warn, error, fatal) asks for more. Once per
/// process.
fn quiet_iceoryx2_log() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_domain_has_its_own_prefix_and_root_and_bad_names_are_refused() {
        let a = iceoryx2_config("rig-a").unwrap();
        let b = iceoryx2_config("rig-b").unwrap();
        assert_ne!(a.global.prefix, b.global.prefix);
        assert_ne!(domain_root("rig-a"), domain_root("rig-b"));
        assert!(domain_root("rig-a").ends_with("rig.rig-a"));
        for bad in ["", "no.dots", "UPPER", "a b"] {
            let e = iceoryx2_config(bad).unwrap_err();
            assert!(matches!(e, DomainError::InvalidName { .. }), "{bad:?}: {e}");
            assert!(e.to_string().contains("invalid domain name"), "{e}");
        }
        let long = "x".repeat(rig_config::MAX_DOMAIN_LEN + 1);
        assert!(iceoryx2_config(&long).is_err());
        assert!(iceoryx2_config(&long[1..]).is_ok());
    }
}
