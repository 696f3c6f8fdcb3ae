//! Domains: one iceoryx2 configuration per rig domain, names of bus resources, cleanup.
//!
//! Every resource of a domain carries the prefix `rig.<domain>.`: iceoryx2's files in
//! /dev/shm (its global prefix), the bus segments (`/dev/shm/rig.<domain>.vbus.<bus>`), and
//! the domain's own iceoryx2 root directory `<iceoryx2 default root>/rig.<domain>/` (on Linux
//! /tmp/iceoryx2/rig.<domain>/). Domain names cannot contain a dot, so no domain's prefix is
//! a prefix of another's.

use std::path::{Path as StdPath, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

use super::VbusError;
use super::ring::Ring;

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// `Ok` if `value` is a valid name of its kind: a domain 1 to [`rig_config::MAX_DOMAIN_LEN`],
/// a bus 1-32 characters of `[a-z0-9_-]` (rig-config's rules).
pub(crate) fn check_name(what: &'static str, value: &str) -> Result<(), VbusError> {
    let max = if what == "domain" {
        rig_config::MAX_DOMAIN_LEN
    } else {
        32
    };
    if rig_config::is_identifier(value, max) {
        Ok(())
    } else {
        Err(VbusError::InvalidName {
            what,
            max,
            value: value.chars().take(64).collect(),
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

/// The shared-memory object name (without the leading slash) of a bus segment.
pub(crate) fn bus_shm_name(domain: &str, bus: &str) -> String {
    format!("{}vbus.{bus}", domain_prefix(domain))
}

/// The iceoryx2 configuration of a rig domain: iceoryx2's defaults with the global prefix
/// `rig.<domain>.`, the root path [`domain_root`] and event ids up to 0 only. Every process and service of the rig
/// should be built with it (`NodeBuilder::new().config(&cfg)`), so two rigs or two parallel
/// tests on one host never see each other.
///
/// Fails if `domain` is not 1 to [`rig_config::MAX_DOMAIN_LEN`] characters of `[a-z0-9_-]`.
pub fn iceoryx2_config(domain: &str) -> Result<Config, VbusError> {
    check_name("domain", domain)?;
    quiet_iceoryx2_log();
    let mut cfg = Config::default();
    let invalid = |e: &dyn std::fmt::Debug| VbusError::Io {
        domain: domain.to_owned(),
        bus: String::new(),
        op: "building the iceoryx2 configuration",
        reason: format!("{e:?}"),
    };
    cfg.global.prefix = FileName::new(domain_prefix(domain).as_bytes()).map_err(|e| invalid(&e))?;
    let mut root = domain_root(domain).to_string_lossy().into_owned();
    root.push('/');
    cfg.global
        .set_root_path(&Path::new(root.as_bytes()).map_err(|e| invalid(&e))?);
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

/// What [`cleanup_domain`] / [`remove_domain_files`] found and did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// iceoryx2 nodes of dead processes whose resources were removed.
    pub dead_nodes_removed: usize,
    /// iceoryx2 nodes of the domain that are still alive (incl. this process's).
    pub alive_nodes: usize,
    /// Bus segments without a live participant that were removed.
    pub stale_buses_removed: usize,
    /// Bus segments that still have live participants.
    pub live_buses: usize,
    /// Files removed by [`remove_domain_files`].
    pub removed_files: Vec<PathBuf>,
    /// Files of the domain still in /dev/shm afterwards.
    pub remaining_shm_files: Vec<PathBuf>,
}

fn shm_files(domain: &str) -> Vec<PathBuf> {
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

/// Removes what dead processes of `domain` left behind: the iceoryx2 resources of dead
/// nodes (`try_remove_stale_resources`) and bus segments none of whose participants is alive.
/// Safe to call at any time, also while the rig runs.
///
/// Even after every process of the domain exited cleanly, iceoryx2 0.10 leaves a 16-byte
/// `rig.<domain>.…_global_mgmt` file in /dev/shm and the (empty) root directory; use
/// [`remove_domain_files`] once nothing of the domain runs any more to remove those too.
pub fn cleanup_domain(domain: &str) -> Result<CleanupReport, VbusError> {
    let cfg = iceoryx2_config(domain)?;
    let mut report = CleanupReport::default();
    if domain_root(domain).exists() {
        let mut failure = None;
        let listed = Node::<ipc_threadsafe::Service>::list(&cfg, |state| {
            match state {
                NodeState::Alive(_) => report.alive_nodes += 1,
                NodeState::Dead(view) => match view.try_remove_stale_resources() {
                    Ok(()) => report.dead_nodes_removed += 1,
                    Err(e) => failure = Some(format!("{e:?}")),
                },
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        });
        if let Err(e) = listed {
            return Err(VbusError::Cleanup {
                domain: domain.to_owned(),
                reason: format!("listing nodes: {e:?}"),
            });
        }
        if let Some(reason) = failure {
            tracing::warn!(domain, reason, "vbus: a dead node could not be cleaned up");
        }
    }
    let bus_prefix = bus_shm_name(domain, "");
    for path in shm_files(domain) {
        let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else {
            continue;
        };
        if !name.starts_with(&bus_prefix) {
            continue;
        }
        match Ring::open_existing(&name) {
            Ok(Some(ring)) => {
                if ring.remove_if_unused() {
                    report.stale_buses_removed += 1;
                } else {
                    report.live_buses += 1;
                }
            }
            Ok(None) => {}
            Err(e) => {
                return Err(VbusError::Cleanup {
                    domain: domain.to_owned(),
                    reason: format!("bus segment {name}: {e}"),
                });
            }
        }
    }
    report.remaining_shm_files = shm_files(domain);
    Ok(report)
}

/// [`cleanup_domain`], and then, if no node and no bus participant of the domain is alive,
/// removes every remaining file of the domain: its /dev/shm files (iceoryx2's
/// `…_global_mgmt`) and its root directory. Leaves everything in place while something of the
/// domain still runs (see the report's counters). Meant for the end of a test or of a rig run.
pub fn remove_domain_files(domain: &str) -> Result<CleanupReport, VbusError> {
    let mut report = cleanup_domain(domain)?;
    if report.alive_nodes > 0 || report.live_buses > 0 {
        return Ok(report);
    }
    for f in shm_files(domain) {
        if std::fs::remove_file(&f).is_ok() {
            report.removed_files.push(f);
        }
    }
    let root = domain_root(domain);
    if root.exists() && remove_tree(&root).is_ok() {
        report.removed_files.push(root);
    }
    report.remaining_shm_files = shm_files(domain);
    Ok(report)
}

fn remove_tree(p: &StdPath) -> std::io::Result<()> {
    std::fs::remove_dir_all(p)
}
