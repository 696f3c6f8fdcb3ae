//! The rig's domain for a run: claimed before it starts (what a crashed run left is removed;
//! a domain something still runs on is refused), released after it (its files removed).

use crate::SupervisorError;
use rig_contract::ipc::Domain;

/// Removes what a crashed earlier run left in the domain; refuses when something of the
/// domain still runs.
pub fn claim_domain(domain: &str) -> Result<(), SupervisorError> {
    let nodes = Domain::list_nodes_in(domain)?;
    // A process has a node per iceoryx2 user (its IPC and its virtual-bus endpoint): named once.
    let mut alive: Vec<String> = nodes
        .iter()
        .filter(|n| n.alive)
        .map(|n| format!("{} (pid {})", n.name, n.pid.unwrap_or(-1)))
        .collect();
    alive.sort();
    alive.dedup();
    if !alive.is_empty() {
        return Err(SupervisorError::AlreadyRunning {
            domain: domain.into(),
            nodes: alive.join(", "),
        });
    }
    let report =
        rig_can::vbus::remove_domain_files(domain).map_err(|e| SupervisorError::Setup {
            what: format!("cleaning domain {domain}"),
            reason: e.to_string(),
        })?;
    if report.alive_nodes > 0 || report.live_buses > 0 {
        return Err(SupervisorError::AlreadyRunning {
            domain: domain.into(),
            nodes: format!(
                "{} live nodes, {} live buses",
                report.alive_nodes, report.live_buses
            ),
        });
    }
    Ok(())
}

/// Removes the domain's files after a run; says what it could not remove.
pub fn release_domain(domain: &str) {
    match rig_can::vbus::remove_domain_files(domain) {
        Ok(r) if r.alive_nodes > 0 || r.live_buses > 0 => tracing::warn!(
            "rig: domain {domain} still has {} live nodes and {} live buses; its files stay",
            r.alive_nodes,
            r.live_buses
        ),
        Ok(_) => {}
        Err(e) => tracing::warn!("rig: cleaning domain {domain}: {e}"),
    }
}
