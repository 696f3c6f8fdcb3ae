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
#[derive(Debug, Clone)]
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
    /// How many events `recent` keeps.
    keep: usize,
}

impl Default for FaultBoard {
    fn default() -> Self {
        Self::keeping(RECENT_FAULTS)
    }
}

impl FaultBoard {
    /// A board that keeps the last `keep` events (at least 1).
    pub fn keeping(keep: usize) -> Self {
        Self {
            active: BTreeMap::new(),
            latched: None,
            recent: Vec::new(),
            seen: 0,
            keep: keep.max(1),
        }
    }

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
        if self.recent.len() >= self.keep {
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
        // In time order (a late reader gets each publisher's history one after the other).
        let mut recent: Vec<&Fault> = self.recent.iter().collect();
        recent.sort_by_key(|f| f.stamp.t_ns);
        for f in recent {
            out.push_str(&format!("    event:  {}\n", f.describe()));
        }
        out
    }
}

/// `true` for the status of a service that hangs (heartbeat silent, a main loop that makes
/// no progress, no answer to its lock-step phase), `false` for one that exited.
pub fn is_hang(status: &str) -> bool {
    status.starts_with("heartbeat silent")
        || status.starts_with(LOOP_STUCK)
        || status.starts_with(LOCKSTEP_NO_ANSWER)
}

/// How the status of a service that did not answer its lock-step phase begins (stopped,
/// stuck in its loop, or its main thread hung: lock-step cannot tell them apart).
pub const LOCKSTEP_NO_ANSWER: &str = "hung: no answer to lock-step step";

/// How the status of a service whose main loop stopped while its heartbeat lives begins.
pub const LOOP_STUCK: &str = "main loop stuck";

/// The supervisor's deadlines on the topics the services must publish, in real time: one
/// `topic-deadline` fault (SAFETY) while any of them is silent for longer than the
/// deadline (detail: the silent services as bits `1 << ServiceId`), a new message when
/// that set changes, its end when all flow again.
#[derive(Debug)]
pub struct TopicDeadlines {
    deadline_ns: u64,
    since_ns: u64,
    silent: u64,
    seq: u64,
}

impl TopicDeadlines {
    /// Deadlines of `deadline` from `since_ns` (CLOCK_MONOTONIC) on: a topic that has not
    /// been received since is silent from then.
    pub fn new(deadline: Duration, since_ns: u64) -> Self {
        Self {
            deadline_ns: u64::try_from(deadline.as_nanos()).unwrap_or(u64::MAX),
            since_ns,
            silent: 0,
            seq: 0,
        }
    }

    /// The silent services now, as bits `1 << ServiceId`.
    pub fn silent(&self) -> u64 {
        self.silent
    }

    /// Checks the receipt times (CLOCK_MONOTONIC of the last message taken) of the watched
    /// services' topics at `now_ns`; returns the fault message to publish when the set of
    /// silent services changed.
    pub fn check(&mut self, now_ns: u64, last_rx: &[(ServiceId, u64)]) -> Option<Fault> {
        let mut silent = 0u64;
        let mut longest = 0u64;
        for &(service, rx) in last_rx {
            let silence = now_ns.saturating_sub(rx.max(self.since_ns));
            if silence > self.deadline_ns {
                silent |= 1 << (service as u8);
                longest = longest.max(silence);
            }
        }
        if silent == self.silent {
            return None;
        }
        let was = self.silent;
        self.silent = silent;
        let f = Fault {
            stamp: Stamp {
                seq: self.seq,
                t_ns: now_ns,
            },
            source: ServiceId::Supervisor as u8,
            code: FaultCode::TopicDeadline as u8,
            severity: FaultCode::TopicDeadline.severity() as u8,
            active: silent != 0,
            detail: if silent != 0 { silent } else { was },
            value: longest as f64 * 1e-9,
            limit: self.deadline_ns as f64 * 1e-9,
            ..Fault::default()
        };
        self.seq += 1;
        let names = |bits: u64| {
            ServiceId::ALL
                .iter()
                .filter(|s| bits & (1 << (**s as u8)) != 0)
                .map(|s| s.name())
                .collect::<Vec<_>>()
                .join(", ")
        };
        if silent != 0 {
            tracing::error!(
                fault = %f.describe(),
                "rig: topic deadline: no message from {} for more than {:.3} s",
                names(silent),
                f.limit
            );
        } else {
            tracing::info!("rig: topic deadline: {} publish again", names(was));
        }
        Some(f)
    }
}

/// Publishes the supervisor's fault for a service that died (`ServiceDead`) or hung
/// (`ServiceHung`: its `status` says its heartbeat was silent); logs a failure to publish.
pub fn publish_service_fault(domain: &Domain, service: &str, status: &str) {
    let id = ServiceId::ALL.iter().find(|s| s.name() == service).copied();
    let code = if is_hang(status) {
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
    use rig_contract::safety::{FaultTracker, Severity};

    const MS: u64 = 1_000_000;

    #[test]
    fn topic_deadlines_raise_one_fault_for_the_silent_set_and_end_when_all_flow() {
        let mut d = TopicDeadlines::new(Duration::from_millis(500), 1000 * MS);
        let rx = |s, p, m, o| {
            [
                (ServiceId::Sensors, s),
                (ServiceId::Plant, p),
                (ServiceId::MotorDriver, m),
                (ServiceId::Modulator, o),
            ]
        };
        // Nothing received yet: silent from `since` on, not before the deadline.
        assert_eq!(d.check(1500 * MS, &rx(0, 0, 0, 0)), None);
        // All flowing.
        assert_eq!(
            d.check(1600 * MS, &rx(1590 * MS, 1599 * MS, 1600 * MS, 1595 * MS)),
            None
        );
        // The plant's state 501 ms old: the onset, naming the plant.
        let on = d
            .check(2101 * MS, &rx(2100 * MS, 1600 * MS, 2100 * MS, 2095 * MS))
            .unwrap();
        assert!(on.active);
        assert_eq!(on.fault_code(), Some(FaultCode::TopicDeadline));
        assert_eq!(on.source_service(), Some(ServiceId::Supervisor));
        assert_eq!(on.severity, Severity::Safety as u8);
        assert_eq!(on.detail, 1 << (ServiceId::Plant as u8));
        assert!((on.value - 0.501).abs() < 1e-9, "{}", on.value);
        assert!((on.limit - 0.5).abs() < 1e-12);
        // Unchanged set: no new message.
        assert_eq!(
            d.check(2200 * MS, &rx(2200 * MS, 1600 * MS, 2200 * MS, 2195 * MS)),
            None
        );
        // The modulator goes silent too: a new active message with both.
        let both = d
            .check(2800 * MS, &rx(2800 * MS, 1600 * MS, 2800 * MS, 2200 * MS))
            .unwrap();
        assert!(both.active);
        assert_eq!(
            both.detail,
            (1 << (ServiceId::Plant as u8)) | (1 << (ServiceId::Modulator as u8))
        );
        assert_eq!(both.stamp.seq, on.stamp.seq + 1);
        // Exactly at the deadline is not silent; all flow: the end, naming who was silent.
        let end = d
            .check(3000 * MS, &rx(2500 * MS, 2999 * MS, 3000 * MS, 2990 * MS))
            .unwrap();
        assert!(!end.active);
        assert_eq!(end.detail, both.detail);
        assert_eq!(d.silent(), 0);
        assert_eq!(
            d.check(3001 * MS, &rx(3001 * MS, 3001 * MS, 3001 * MS, 3001 * MS)),
            None
        );
    }

    #[test]
    fn hangs_and_deaths_are_told_apart_by_their_status() {
        assert!(is_hang("heartbeat silent for 2.1 s"));
        assert!(is_hang(&format!("{LOOP_STUCK}: no iteration for 2.1 s")));
        assert!(is_hang(&format!("{LOCKSTEP_NO_ANSWER} 500 within 2.0 s")));
        assert!(!is_hang("killed by signal 9 (SIGKILL)"));
        assert!(!is_hang("exit code 1"));
    }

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
