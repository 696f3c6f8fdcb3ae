//! The supervisor's part of the rig's safety (docs/safety.md):
//!
//! * [`FaultBoard`]: what `rig status` and `rig up`'s status block show of the fault topic
//!   (`rig/safety/fault`): the faults active now, the safe-state latch, the last events.
//! * `rig estop`: `EStop_Host` frames on the rig's bus (every e-stop id latches the motor
//!   node, whatever its content) and a [`SafetyCommandCode::EStop`] to the motor driver,
//!   whose latch then holds the output at zero; waits for the driver's `latched` fault.
//! * `rig reset`: a [`SafetyCommandCode::Reset`] to the motor driver, which clears its latch
//!   only when every cause is gone (no active safety fault, no e-stop frame for 100 ms);
//!   prints its answer (`reset` or `reset-refused` and the cause still active).

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rig_can::{AnyBus, CanBus, Clock, MonotonicClock};
use rig_config::{DEFAULT_SCENARIO, Scenario};
use rig_contract::ipc::Domain;
use rig_contract::{
    FAULT, Fault, FaultCode, SAFETY_COMMAND, SafetyCommand, SafetyCommandCode, ServiceId, Stamp,
};
use rig_protocol::{CounterGen, EStopReason};

use crate::{DomainArg, SupervisorError};

/// Fault events kept for the status block.
pub const RECENT_FAULTS: usize = 5;

/// The faults a supervisor has seen.
#[derive(Debug, Clone, Default)]
pub struct FaultBoard {
    /// Active faults by (source, code).
    pub active: BTreeMap<(u8, u8), Fault>,
    /// The motor driver's safe-state latch: the `latched` fault (its detail is the cause's
    /// code) while set.
    pub latched: Option<Fault>,
    /// The last events, newest last.
    pub recent: Vec<Fault>,
    /// Fault messages seen.
    pub seen: u64,
}

impl FaultBoard {
    /// Books one fault message.
    pub fn on_fault(&mut self, f: &Fault) {
        self.seen += 1;
        match f.fault_code() {
            Some(FaultCode::Latched) => self.latched = Some(*f),
            Some(FaultCode::Reset) => {
                self.latched = None;
                // The driver forgot the node's latches; so does the board.
                self.active.retain(|(src, code), _| {
                    !(*src == ServiceId::MotorDriver as u8
                        && (*code == FaultCode::EStop as u8
                            || *code == FaultCode::MotorNodeFault as u8))
                });
            }
            Some(FaultCode::ResetRefused) => {}
            _ if f.active => {
                self.active.insert((f.source, f.code), *f);
            }
            _ => {
                self.active.remove(&(f.source, f.code));
            }
        }
        if self.recent.len() == RECENT_FAULTS {
            self.recent.remove(0);
        }
        self.recent.push(*f);
    }

    /// The status block's fault lines (empty when nothing was ever reported).
    pub fn report(&self) -> String {
        if self.seen == 0 {
            return "  faults: none\n".into();
        }
        let mut out = String::new();
        match &self.latched {
            Some(l) => out.push_str(&format!(
                "  SAFE STATE LATCHED since t={:.3}s by {} (motor output zero; `rig reset` clears it once the cause is gone)\n",
                l.stamp.t_ns as f64 * 1e-9,
                FaultCode::from_code(l.detail as u8).map_or("?", FaultCode::name),
            )),
            None => out.push_str("  safe-state latch: clear\n"),
        }
        out.push_str(&format!(
            "  faults: {} active, {} messages\n",
            self.active.len(),
            self.seen
        ));
        for f in self.active.values() {
            out.push_str(&format!("    active: {}\n", f.describe()));
        }
        for f in &self.recent {
            out.push_str(&format!("    event:  {}\n", f.describe()));
        }
        out
    }
}

/// Publishes the supervisor's fault for a service that died (`ServiceDead`) or hung
/// (`ServiceHung`: its `status` says its heartbeat was silent); logs a failure to publish.
pub fn publish_service_fault(domain: &Domain, service: &str, status: &str) {
    let id = ServiceId::ALL.iter().find(|s| s.name() == service).copied();
    let code = if status.starts_with("heartbeat silent") {
        FaultCode::ServiceHung
    } else {
        FaultCode::ServiceDead
    };
    let f = rig_contract::safety::FaultTracker::new(ServiceId::Supervisor).fault(
        code,
        true,
        rig_can::monotonic_ns(),
        id.map_or(u64::from(u8::MAX), |s| s as u64),
        0.0,
        0.0,
    );
    tracing::error!(fault = %f.describe(), "rig: service {service}: {status}");
    match domain.writer(FAULT).and_then(|mut w| w.publish(f)) {
        Ok(_) => {}
        Err(e) => tracing::warn!("rig: publishing the fault of {service}: {e}"),
    }
}

/// `rig estop` / `rig reset` options.
#[derive(Debug, clap::Args)]
pub struct SafetyArgs {
    /// The rig's domain.
    #[command(flatten)]
    pub domain: DomainArg,
    /// How long to wait for the motor driver's answer.
    #[arg(long, value_name = "SECONDS", default_value_t = 2.0)]
    pub timeout: f64,
}

fn timeout_of(a: &SafetyArgs) -> Result<Duration, SupervisorError> {
    if !(a.timeout.is_finite() && a.timeout > 0.0 && a.timeout <= 600.0) {
        return Err(SupervisorError::Setup {
            what: format!("--timeout {}", a.timeout),
            reason: "expected seconds in (0, 600]".into(),
        });
    }
    Ok(Duration::from_secs_f64(a.timeout))
}

fn command(code: SafetyCommandCode) -> SafetyCommand {
    SafetyCommand {
        stamp: Stamp {
            seq: 0,
            t_ns: rig_can::monotonic_ns(),
        },
        command: code as u8,
        reserved: [0; 7],
        requester_pid: u64::from(std::process::id()),
    }
}

/// Publishes `code` to the motor driver and waits for a fault message from it that
/// `answer` accepts.
fn ask(
    domain: &Domain,
    code: SafetyCommandCode,
    timeout: Duration,
    before_wait: impl FnOnce() -> Result<(), SupervisorError>,
    answer: impl Fn(&Fault) -> bool,
) -> Result<Option<Fault>, SupervisorError> {
    let mut faults = domain.reader(FAULT)?;
    // Skip the history a late joiner gets.
    faults.drain(|_| {})?;
    let mut writer = domain.writer(SAFETY_COMMAND)?;
    writer.publish(command(code))?;
    before_wait()?;
    let start = Instant::now();
    let mut found = None;
    while found.is_none() && start.elapsed() < timeout {
        faults.wait(Duration::from_millis(20))?;
        faults.drain(|f| {
            if found.is_none() && f.source == ServiceId::MotorDriver as u8 && answer(&f) {
                found = Some(f);
            }
        })?;
    }
    Ok(found)
}

fn alive_or_fail(domain_name: &str) -> Result<bool, SupervisorError> {
    let nodes = Domain::list_nodes_in(domain_name)?;
    let alive = nodes.iter().any(|n| n.alive);
    if !alive {
        println!("rig: no rig is running on domain {domain_name}");
    }
    Ok(alive)
}

/// `rig estop`.
pub fn estop(a: &SafetyArgs) -> Result<ExitCode, SupervisorError> {
    let timeout = timeout_of(a)?;
    let domain_name = a.domain.resolve()?;
    if !alive_or_fail(&domain_name)? {
        return Ok(ExitCode::FAILURE);
    }
    let cfg_err = |source| rig_service::ServiceError::Config {
        service: "rig",
        source,
    };
    let s = Scenario::shipped(DEFAULT_SCENARIO).map_err(cfg_err)?;
    let mut cfg = s.rig_config(&s.name).map_err(cfg_err)?;
    cfg.rig.domain = domain_name.clone();
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock);
    let mut bus = AnyBus::open(&domain_name, &cfg.bus, "rig-estop", clock).map_err(|e| {
        SupervisorError::Bus {
            bus: rig_service::describe_bus(&domain_name, &cfg.bus),
            message: e.to_string(),
        }
    })?;
    let domain = Domain::open(&domain_name, "rig-estop")?;
    let mut counter = CounterGen::new();
    let mut sent = 0u32;
    let repeat = Duration::from_secs_f64(cfg.host.supervisor.estop_repeat_s);
    let latched = ask(
        &domain,
        SafetyCommandCode::EStop,
        timeout,
        || {
            // The protocol: at least 3 frames, one per estop_repeat_s.
            for _ in 0..3 {
                if let Some(f) =
                    crate::up::estop_frame(counter.tick(), EStopReason::OperatorButton, 0)
                {
                    bus.send(&f).map_err(|e| SupervisorError::Bus {
                        bus: rig_service::describe_bus(&domain_name, &cfg.bus),
                        message: e.to_string(),
                    })?;
                    sent += 1;
                }
                std::thread::sleep(repeat);
            }
            Ok(())
        },
        |f| f.fault_code() == Some(FaultCode::Latched),
    )?;
    tracing::warn!("rig estop: {sent} EStop_Host frames sent on domain {domain_name}");
    match latched {
        Some(f) => {
            println!(
                "rig estop: {sent} EStop_Host frames sent; the motor driver latched the safe state ({}); clear it with `rig reset --domain {domain_name}`",
                f.describe()
            );
            Ok(ExitCode::SUCCESS)
        }
        None => {
            println!(
                "rig estop: {sent} EStop_Host frames sent (the motor node latches on them), but no `latched` answer from the motor driver within {:.1} s (it may have been latched already)",
                timeout.as_secs_f64()
            );
            Ok(ExitCode::FAILURE)
        }
    }
}

/// `rig reset`.
pub fn reset(a: &SafetyArgs) -> Result<ExitCode, SupervisorError> {
    let timeout = timeout_of(a)?;
    let domain_name = a.domain.resolve()?;
    if !alive_or_fail(&domain_name)? {
        return Ok(ExitCode::FAILURE);
    }
    let domain = Domain::open(&domain_name, "rig-reset")?;
    let answer = ask(
        &domain,
        SafetyCommandCode::Reset,
        timeout,
        || Ok(()),
        |f| {
            matches!(
                f.fault_code(),
                Some(FaultCode::Reset | FaultCode::ResetRefused)
            )
        },
    )?;
    match answer {
        Some(f) if f.fault_code() == Some(FaultCode::Reset) => {
            println!("rig reset: the safe-state latch is cleared; the motor node got ClearFaults");
            Ok(ExitCode::SUCCESS)
        }
        Some(f) => {
            println!(
                "rig reset: refused: {} (from {}) is still active",
                FaultCode::from_code(f.detail as u8).map_or("?", FaultCode::name),
                ServiceId::from_code(f.value as u8).map_or("?", ServiceId::name)
            );
            Ok(ExitCode::FAILURE)
        }
        None => {
            println!(
                "rig reset: no answer from the motor driver within {:.1} s (nothing latched, or no motor driver)",
                timeout.as_secs_f64()
            );
            Ok(ExitCode::FAILURE)
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use rig_contract::safety::FaultTracker;

    #[test]
    fn the_board_keeps_active_faults_and_the_latch() {
        let mut b = FaultBoard::default();
        let mut plant = FaultTracker::new(ServiceId::Plant);
        let md = FaultTracker::new(ServiceId::MotorDriver);
        let on = plant
            .update(FaultCode::TorqueRange, true, 1, 0, 41.0, 40.0)
            .unwrap();
        b.on_fault(&on);
        b.on_fault(&md.fault(
            FaultCode::Latched,
            true,
            1,
            FaultCode::TorqueRange as u64,
            3.0,
            0.0,
        ));
        assert_eq!(b.active.len(), 1);
        assert!(b.report().contains("SAFE STATE LATCHED"));
        assert!(b.report().contains("torque-range"));
        let off = plant
            .update(FaultCode::TorqueRange, false, 2, 0, 1.0, 40.0)
            .unwrap();
        b.on_fault(&off);
        b.on_fault(&md.fault(FaultCode::Reset, true, 3, 0, 0.0, 0.0));
        assert!(b.active.is_empty());
        assert!(b.latched.is_none());
        assert!(b.report().contains("latch: clear"));
    }
}
