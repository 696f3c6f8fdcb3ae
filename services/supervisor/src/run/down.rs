//! `rig down`: stops the rig running on a domain.
//!
//! The supervisor's iceoryx2 node is named `rig` and carries its pid: `rig down` sends it
//! SIGTERM, which stops the rig exactly as Ctrl-C does (safe state first), and waits until
//! no node of the domain is alive. Without a live supervisor (it was killed) it sends SIGTERM
//! to the services' pids from the node list (each drives its own part of the safe state),
//! then SIGKILL to those still alive after `host.supervisor.stop_grace_s`, and removes the
//! domain's files. No pid file to go stale.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use rig_contract::ServiceId;
use rig_contract::ipc::{Domain, NodeInfo};

use crate::run::domain::release_domain;
use crate::{DomainArg, SupervisorError};

/// The live nodes of the domain, each (pid, name) once: a process has a node per iceoryx2
/// user (its IPC and its virtual-bus endpoint, both named after it), signalled once.
fn alive_nodes(domain: &str) -> Result<Vec<NodeInfo>, SupervisorError> {
    let mut nodes: Vec<NodeInfo> = Domain::list_nodes_in(domain)?
        .into_iter()
        .filter(|n| n.alive && n.pid.is_some_and(|p| p > 0))
        .collect();
    nodes.sort_by(|a, b| (a.pid, &a.name).cmp(&(b.pid, &b.name)));
    nodes.dedup_by(|a, b| a.pid == b.pid && a.name == b.name);
    Ok(nodes)
}

fn signal(pid: i32, sig: i32) {
    // SAFETY: kill(2) with a pid read from the domain's node list; a pid that has gone
    // only makes kill fail with ESRCH.
    unsafe { libc::kill(pid, sig) };
}

/// Waits until no node of the domain is alive; returns those still alive at the deadline.
fn wait_gone(domain: &str, timeout: Duration) -> Result<Vec<NodeInfo>, SupervisorError> {
    let start = Instant::now();
    loop {
        match alive_nodes(domain) {
            Ok(alive) if alive.is_empty() || start.elapsed() >= timeout => return Ok(alive),
            Ok(_) => {}
            // While the rig stops, its supervisor removes the domain's files: a listing that
            // meets a node being removed fails (iceoryx2 `InternalError`; seen once in a
            // soak run, tests/soak). That is transient: list again until the deadline, and
            // fail only if it still fails then. Any other failure ends `rig down` at once.
            Err(SupervisorError::Ipc(e)) if e.is_transient() && start.elapsed() < timeout => {
                tracing::debug!(error = %e, "rig down: listing the domain's nodes failed; again");
            }
            Err(e) => return Err(e),
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `rig down`.
pub fn down(arg: &DomainArg) -> Result<ExitCode, SupervisorError> {
    let domain = arg.resolve()?;
    let grace = Duration::from_secs_f64(crate::default_supervisor_config()?.stop_grace_s);
    let alive = alive_nodes(&domain)?;
    if alive.is_empty() {
        release_domain(&domain);
        println!("rig down: no rig is running on domain {domain}");
        return Ok(ExitCode::SUCCESS);
    }
    let me = std::process::id() as i32;
    let supervisors: Vec<&NodeInfo> = alive
        .iter()
        .filter(|n| n.name == ServiceId::Supervisor.name() && n.pid != Some(me))
        .collect();
    if !supervisors.is_empty() {
        for s in &supervisors {
            if let Some(pid) = s.pid {
                println!("rig down: SIGTERM to the supervisor (pid {pid}) on domain {domain}");
                signal(pid, libc::SIGTERM);
            }
        }
        // The supervisor drives the safe state, then gives every service its grace.
        let left = wait_gone(&domain, grace * 3)?;
        if left.is_empty() {
            println!("rig down: the rig on domain {domain} stopped");
            return Ok(ExitCode::SUCCESS);
        }
        println!(
            "rig down: still alive after {:.1} s: {}",
            (grace * 3).as_secs_f64(),
            names(&left)
        );
    }
    // No supervisor (or it did not finish): the services themselves.
    let services = alive_nodes(&domain)?;
    for n in services.iter().filter(|n| n.pid != Some(me)) {
        if let Some(pid) = n.pid {
            println!("rig down: SIGTERM to {} (pid {pid})", n.name);
            signal(pid, libc::SIGTERM);
        }
    }
    let left = wait_gone(&domain, grace)?;
    for n in left.iter().filter(|n| n.pid != Some(me)) {
        if let Some(pid) = n.pid {
            println!("rig down: SIGKILL to {} (pid {pid})", n.name);
            signal(pid, libc::SIGKILL);
        }
    }
    let left = wait_gone(&domain, grace)?;
    release_domain(&domain);
    if left.is_empty() {
        println!("rig down: the rig on domain {domain} stopped");
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "rig down: could not stop on domain {domain}: {}",
            names(&left)
        );
        Ok(ExitCode::FAILURE)
    }
}

fn names(nodes: &[NodeInfo]) -> String {
    nodes
        .iter()
        .map(|n| format!("{} (pid {})", n.name, n.pid.unwrap_or(-1)))
        .collect::<Vec<_>>()
        .join(", ")
}
