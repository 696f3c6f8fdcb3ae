//! Domains: names of bus resources and cleanup (the naming and the iceoryx2 configuration
//! itself are rig-core's, [`rig_core::domain`]).
//!
//! Every resource of a domain carries the prefix `rig.<domain>.`: iceoryx2's files in
//! /dev/shm (its global prefix), the bus segments (`/dev/shm/rig.<domain>.vbus.<bus>`), and
//! the domain's own iceoryx2 root directory `<iceoryx2 default root>/rig.<domain>/` (on Linux
//! /tmp/iceoryx2/rig.<domain>/). Domain names cannot contain a dot, so no domain's prefix is
//! a prefix of another's.

use std::path::{Path as StdPath, PathBuf};

use iceoryx2::prelude::*;
use rig_core::{domain_prefix, domain_root, iceoryx2_config, shm_files};

use super::VbusError;
use super::ring::Ring;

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

/// The shared-memory object name (without the leading slash) of a bus segment.
pub(crate) fn bus_shm_name(domain: &str, bus: &str) -> String {
    format!("{}vbus.{bus}", domain_prefix(domain))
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
                stage: "listing nodes".into(),
                source: rig_core::cause(e),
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
                    stage: format!("opening bus segment {name}"),
                    source: rig_core::cause(e),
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
