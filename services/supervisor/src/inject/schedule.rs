//! The [`Injector`]: a list of faults applied to a rig, driven by the run's time (lock-step
//! steps or real-time polls): each fault's window, its action at the onset and at the end.

use std::collections::BTreeMap;
use std::sync::Arc;

use rig_can::vbus::{BabbleConfig, Babbler, BusFaults, VbusOptions, VirtualBus};
use rig_can::{CanBus, CanFrame};
use rig_config::faults::{FaultErrorClass, FaultInjection, FaultKind, FaultTopic, check_faults};
use rig_config::{BusSection, Checker, RigConfig};
use rig_contract::ServiceId;
use rig_contract::ipc::Domain;
use rig_core::SimClock;

use super::InjectError;
use super::bus::{babble_frame, bus_config, error_class_of, error_frames};
use super::checks::{RunInfo, refuse_ineffective, refuse_unsupported};
use super::ptrace::Traced;
use super::topic::Rogue;
use crate::SupervisorError;

/// Where a fault is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Phase {
    Pending,
    Active,
    Done,
}

pub(super) struct Entry {
    fault: FaultInjection,
    seed: u64,
    phase: Phase,
    /// Fractional frames/messages owed (babble, topic-value).
    owed: f64,
    babbler: Option<Babbler>,
    /// The pid signalled by pause/stall (to SIGCONT it).
    stopped: Option<i32>,
    /// The main thread stopped by a hang (to detach it).
    traced: Option<Traced>,
    /// error-frame: the onset frame was sent, the end frame is owed.
    error_owed: bool,
}

/// Applies a list of faults to a rig, driven by the run's time ([`Injector::at`]).
pub struct Injector {
    entries: Vec<Entry>,
    lockstep: bool,
    /// Origin of the windows on the senders' clocks: 0 (simulated time) in lock-step,
    /// CLOCK_MONOTONIC at the start in real time.
    origin_ns: u64,
    domain: String,
    bus_name: String,
    queue_frames: u64,
    bus_faults: Option<BusFaults>,
    /// The bus fault configured now (index into `entries`).
    bus_current: Option<usize>,
    /// The injector's own bus endpoint (babble in lock-step, error frames).
    endpoint: Option<VirtualBus>,
    /// Its clock in lock-step (set to each step's time); real time: CLOCK_MONOTONIC.
    sim_clock: Option<SimClock>,
    /// topic-value: one rogue writer per topic.
    rogues: Vec<(FaultTopic, Box<dyn Rogue>)>,
    last_t_ns: Option<u64>,
    /// What was done: (fault name, action) for the report and tests.
    pub log: Vec<(String, String)>,
}

impl std::fmt::Debug for Injector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Injector")
            .field("faults", &self.entries.len())
            .field("lockstep", &self.lockstep)
            .finish_non_exhaustive()
    }
}

impl Injector {
    /// An injector for `faults` (checked again here) on the rig of `cfg` on `domain`.
    /// `lockstep`: windows on simulated time; else on CLOCK_MONOTONIC from now. `run`: what
    /// the run is; a fault that could never take effect in it is refused
    /// ([`refuse_ineffective`]), as is one the rig cannot apply ([`refuse_unsupported`]).
    pub fn new(
        domain: &Domain,
        cfg: &RigConfig,
        faults: &[FaultInjection],
        scenario_seed: u64,
        lockstep: bool,
        run: &RunInfo,
    ) -> Result<Self, SupervisorError> {
        let mut c = Checker::new();
        check_faults(&mut c, faults);
        c.finish("[[faults]]").map_err(|source| {
            SupervisorError::Service(rig_service::ServiceError::Config {
                service: "rig",
                source,
            })
        })?;
        let (bus_name, queue_frames) = match &cfg.bus {
            BusSection::Virtual {
                name,
                reader_queue_frames,
            } => (Some(name.clone()), *reader_queue_frames),
            _ => (None, 0),
        };
        refuse_unsupported(domain.name(), cfg, faults, lockstep)?;
        refuse_ineffective(faults, run)?;
        let entries = faults
            .iter()
            .enumerate()
            .map(|(i, f)| Entry {
                seed: f.seed_for(scenario_seed, i),
                fault: f.clone(),
                phase: Phase::Pending,
                owed: 0.0,
                babbler: None,
                stopped: None,
                traced: None,
                error_owed: false,
            })
            .collect::<Vec<_>>();
        let origin_ns = if lockstep {
            0
        } else {
            rig_core::monotonic_ns()
        };
        let mut inj = Self {
            entries,
            lockstep,
            origin_ns,
            domain: domain.name().to_string(),
            bus_name: bus_name.unwrap_or_default(),
            queue_frames,
            bus_faults: None,
            bus_current: None,
            endpoint: None,
            sim_clock: None,
            rogues: Vec::new(),
            last_t_ns: None,
            log: Vec::new(),
        };
        let topic_err = |f: &FaultInjection, topic: &'static str, e: &dyn std::fmt::Display| {
            InjectError::Topic {
                fault: f.name.clone(),
                topic,
                reason: e.to_string(),
            }
        };
        // Ports opened now, before the run: nothing to create mid-run.
        for f in faults {
            if f.kind.is_bus_fault() && inj.bus_faults.is_none() {
                inj.bus_faults = Some(
                    BusFaults::open(&inj.domain, &inj.bus_name, inj.queue_frames)
                        .map_err(|e| inj.bus_error(f, &e))?,
                );
            }
            let sends =
                (f.kind == FaultKind::Babble && lockstep) || f.kind == FaultKind::ErrorFrame;
            if sends && inj.endpoint.is_none() {
                let mut opts = VbusOptions::default()
                    .node_name("rig-inject")
                    .queue_frames(inj.queue_frames);
                if lockstep {
                    let clock = SimClock::new(0);
                    opts = opts.clock(Arc::new(clock.clone()));
                    inj.sim_clock = Some(clock);
                }
                let ep = VirtualBus::open(&inj.domain, &inj.bus_name, opts)
                    .map_err(|e| inj.bus_error(f, &e))?;
                inj.endpoint = Some(ep);
            }
            if f.kind == FaultKind::TopicValue
                && let Some(topic) = f.topic
                && !inj.rogues.iter().any(|(t, _)| *t == topic)
            {
                match super::topic::open(domain, topic) {
                    Some(Ok(rogue)) => inj.rogues.push((topic, rogue)),
                    Some(Err((t, e))) => return Err(topic_err(f, t, &e).into()),
                    None => {}
                }
            }
        }
        Ok(inj)
    }

    fn bus_error(&self, f: &FaultInjection, e: &dyn std::fmt::Display) -> InjectError {
        InjectError::Bus {
            fault: f.name.clone(),
            bus: format!("{}/{}", self.domain, self.bus_name),
            reason: e.to_string(),
        }
    }

    /// Whether there is nothing to inject.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Whether a fault has started (been applied) yet.
    pub fn started(&self) -> bool {
        self.entries.iter().any(|e| e.phase != Phase::Pending)
    }

    /// Whether every fault's window has passed.
    pub fn finished(&self) -> bool {
        self.entries.iter().all(|e| e.phase == Phase::Done)
    }

    fn note(&mut self, name: &str, action: String) {
        tracing::warn!(fault = name, "rig: fault injection: {action}");
        self.log.push((name.to_string(), action));
    }

    /// Applies what is due at `t_ns` since the start of the run (lock-step: the simulated
    /// time of the step about to run; real time: wall time since the rig started). `pids`:
    /// the running services.
    pub fn at(&mut self, t_ns: u64, pids: &BTreeMap<ServiceId, i32>) -> Result<(), InjectError> {
        let dt_s = self
            .last_t_ns
            .map_or(0.0, |p| t_ns.saturating_sub(p) as f64 * 1e-9);
        if self.last_t_ns.is_none() && !self.lockstep {
            // Real time: t_ns counts from the run's start, which is now - t_ns.
            self.origin_ns = rig_core::monotonic_ns().saturating_sub(t_ns);
        }
        self.last_t_ns = Some(t_ns);
        let t_s = t_ns as f64 * 1e-9;
        if let Some(clock) = &self.sim_clock {
            clock.set_ns(t_ns);
        }
        if let Some(ep) = self.endpoint.as_mut() {
            // The injector reads nothing: keep its cursor from lagging.
            while let Ok(Some(_)) = ep.try_recv() {}
        }
        self.configure_bus(t_s)?;
        // Ends first, then starts: of two back-to-back windows the first ends before the
        // second starts (an error frame's end before the next one's onset).
        for i in 0..self.entries.len() {
            if self.entries[i].phase == Phase::Active && t_s >= self.entries[i].fault.until_s {
                self.end(i)?;
                self.entries[i].phase = Phase::Done;
            }
        }
        for i in 0..self.entries.len() {
            let (from, until, phase) = {
                let e = &self.entries[i];
                (e.fault.from_s, e.fault.until_s, e.phase)
            };
            let starts = phase == Phase::Pending && t_s >= from;
            let ends = phase != Phase::Done && t_s >= until;
            if starts {
                self.entries[i].phase = Phase::Active;
                self.start(i, pids)?;
            }
            if self.entries[i].phase == Phase::Active && !ends {
                self.during(i, dt_s, starts)?;
            }
            if ends {
                self.end(i)?;
                self.entries[i].phase = Phase::Done;
            }
        }
        Ok(())
    }

    /// Keeps the next bus fault configured (its window makes it exact on the senders'
    /// clocks; windows never overlap).
    fn configure_bus(&mut self, t_s: f64) -> Result<(), InjectError> {
        let Some(bf) = &self.bus_faults else {
            return Ok(());
        };
        if let Some(i) = self.bus_current
            && t_s < self.entries[i].fault.until_s
        {
            return Ok(());
        }
        let next = self
            .entries
            .iter()
            .enumerate()
            .filter(|(_, e)| e.fault.kind.is_bus_fault() && e.fault.until_s > t_s)
            .min_by(|a, b| a.1.fault.from_s.total_cmp(&b.1.fault.from_s))
            .map(|(i, _)| i);
        match next {
            Some(i) => {
                let e = &self.entries[i];
                let cfg = bus_config(&e.fault, e.seed, self.origin_ns);
                bf.set(&cfg).map_err(|err| self.bus_error(&e.fault, &err))?;
                let name = e.fault.name.clone();
                self.bus_current = Some(i);
                self.note(&name, format!("bus faults set: {cfg:?}"));
            }
            None if self.bus_current.is_some() => {
                bf.clear();
                self.bus_current = None;
            }
            None => {}
        }
        Ok(())
    }

    fn pid_of(
        &self,
        i: usize,
        pids: &BTreeMap<ServiceId, i32>,
    ) -> Result<(ServiceId, i32), InjectError> {
        let f = &self.entries[i].fault;
        let name = f.service.clone().unwrap_or_default();
        ServiceId::ALL
            .iter()
            .find(|s| s.name() == name)
            .and_then(|s| pids.get(s).map(|p| (*s, *p)))
            .ok_or(InjectError::NoProcess {
                fault: f.name.clone(),
                service: name,
            })
    }

    fn start(&mut self, i: usize, pids: &BTreeMap<ServiceId, i32>) -> Result<(), InjectError> {
        let f = self.entries[i].fault.clone();
        match f.kind {
            FaultKind::Kill => {
                let (s, pid) = self.pid_of(i, pids)?;
                // SAFETY: kill(2) on a service of this rig (its pid from the supervisor's
                // children or the domain's node list).
                unsafe { libc::kill(pid, libc::SIGKILL) };
                self.note(&f.name, format!("SIGKILL to {} (pid {pid})", s.name()));
            }
            FaultKind::Pause | FaultKind::Stall => {
                let (s, pid) = self.pid_of(i, pids)?;
                // SAFETY: as above; SIGCONT follows at the end of the window or on drop.
                unsafe { libc::kill(pid, libc::SIGSTOP) };
                self.entries[i].stopped = Some(pid);
                self.note(&f.name, format!("SIGSTOP to {} (pid {pid})", s.name()));
            }
            FaultKind::Hang => {
                let (s, pid) = self.pid_of(i, pids)?;
                let traced =
                    Traced::stop_main_thread(pid).map_err(|reason| InjectError::Trace {
                        fault: f.name.clone(),
                        service: s.name().to_string(),
                        pid,
                        reason,
                    })?;
                let how = traced.describe_stop();
                self.entries[i].traced = Some(traced);
                self.note(
                    &f.name,
                    format!(
                        "main thread of {} (pid {pid}) stopped (PTRACE_SEIZE, PTRACE_INTERRUPT: {how})",
                        s.name()
                    ),
                );
            }
            FaultKind::ErrorFrame => {
                let class = f.error.unwrap_or(FaultErrorClass::BusOff);
                let (onset, _) = error_frames(class);
                self.send(&f, &onset)?;
                self.entries[i].error_owed = true;
                self.note(
                    &f.name,
                    format!(
                        "error frame {} (class {:#x}) sent at t = {:.6} s",
                        class.name(),
                        error_class_of(&onset),
                        self.last_t_ns.unwrap_or(0) as f64 * 1e-9
                    ),
                );
            }
            FaultKind::Babble if !self.lockstep => {
                let frame = babble_frame(&f).ok_or_else(|| InjectError::Unsupported {
                    fault: f.name.clone(),
                    kind: f.kind.name(),
                    reason: format!("frame_id is not {}", rig_config::faults::CAN_ID_RULE),
                })?;
                let cfg = BabbleConfig {
                    frame,
                    rate_hz: f.rate_hz.unwrap_or(1000.0),
                    max_frames: None,
                };
                let opts = VbusOptions::default()
                    .node_name("rig-babbler")
                    .queue_frames(self.queue_frames);
                let b = Babbler::start(&self.domain, &self.bus_name, cfg, opts)
                    .map_err(|e| self.bus_error(&f, &e))?;
                self.entries[i].babbler = Some(b);
                self.note(&f.name, format!("babbling {frame:?} at {:?} Hz", f.rate_hz));
            }
            FaultKind::Babble | FaultKind::TopicValue => {
                self.note(
                    &f.name,
                    format!("{} from t = {} s", f.kind.name(), f.from_s),
                );
            }
            _ => {}
        }
        Ok(())
    }

    fn during(&mut self, i: usize, dt_s: f64, first: bool) -> Result<(), InjectError> {
        let f = self.entries[i].fault.clone();
        let rate = f.rate_hz.unwrap_or(1000.0);
        let owed = |e: &mut Entry| -> u64 {
            // The first call of a window sends one, then rate × elapsed.
            e.owed += if first { 1.0 } else { rate * dt_s };
            let n = e.owed.floor();
            e.owed -= n;
            n as u64
        };
        match f.kind {
            FaultKind::Babble if self.lockstep => {
                let n = owed(&mut self.entries[i]);
                if let Some(frame) = babble_frame(&f) {
                    for _ in 0..n {
                        self.send(&f, &frame)?;
                    }
                }
            }
            FaultKind::TopicValue => {
                let n = owed(&mut self.entries[i]);
                let field = f.field.clone().unwrap_or_default();
                let v = f.value.unwrap_or(f64::NAN);
                let t_ns = self.last_t_ns.unwrap_or(0);
                let err = |topic: &'static str, e: &dyn std::fmt::Display| InjectError::Topic {
                    fault: f.name.clone(),
                    topic,
                    reason: e.to_string(),
                };
                let stamp_ns = self.origin_ns + t_ns;
                if let Some(topic) = f.topic
                    && let Some((_, rogue)) = self.rogues.iter_mut().find(|(t, _)| *t == topic)
                {
                    rogue
                        .inject(&field, v, n, stamp_ns)
                        .map_err(|e| err(rogue.topic(), &e))?;
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Sends one frame from the injector's endpoint (stamped by its clock: the step's time
    /// in lock-step).
    fn send(&mut self, f: &FaultInjection, frame: &CanFrame) -> Result<(), InjectError> {
        let bus = format!("{}/{}", self.domain, self.bus_name);
        let ep = self.endpoint.as_mut().ok_or_else(|| InjectError::Bus {
            fault: f.name.clone(),
            bus: bus.clone(),
            reason: "the injector has no endpoint on the bus".into(),
        })?;
        ep.send(frame).map_err(|e| InjectError::Bus {
            fault: f.name.clone(),
            bus,
            reason: e.to_string(),
        })
    }

    fn end(&mut self, i: usize) -> Result<(), InjectError> {
        let name = self.entries[i].fault.name.clone();
        if let Some(traced) = self.entries[i].traced.take() {
            let pid = traced.pid;
            let service = self.entries[i].fault.service.clone().unwrap_or_default();
            let detached = traced.detach().map_err(|reason| InjectError::Trace {
                fault: name.clone(),
                service: service.clone(),
                pid,
                reason,
            })?;
            self.note(
                &name,
                if detached {
                    format!("main thread of {service} (pid {pid}) detached (PTRACE_DETACH)")
                } else {
                    format!("{service} (pid {pid}) died while hung: nothing to detach")
                },
            );
        }
        if std::mem::take(&mut self.entries[i].error_owed) {
            let f = self.entries[i].fault.clone();
            let class = f.error.unwrap_or(FaultErrorClass::BusOff);
            let (_, end) = error_frames(class);
            self.send(&f, &end)?;
            self.note(
                &name,
                format!(
                    "error frame {} ended (class {:#x}, data[1] {:#04x}) at t = {:.6} s",
                    class.name(),
                    error_class_of(&end),
                    end.data()[1],
                    self.last_t_ns.unwrap_or(0) as f64 * 1e-9
                ),
            );
        }
        if let Some(pid) = self.entries[i].stopped.take() {
            // SAFETY: SIGCONT to the process this injector stopped.
            unsafe { libc::kill(pid, libc::SIGCONT) };
            self.note(&name, format!("SIGCONT to pid {pid}"));
        }
        if let Some(b) = self.entries[i].babbler.take() {
            let sent = b.stop().map_err(|e| InjectError::Bus {
                fault: name.clone(),
                bus: self.bus_name.clone(),
                reason: e.to_string(),
            })?;
            self.note(&name, format!("babbler stopped after {sent} frames"));
        }
        Ok(())
    }

    /// Ends every fault now: hung main threads detached, SIGCONT to stopped services,
    /// babblers stopped, owed error-frame ends sent, bus faults cleared.
    pub fn stop(&mut self) {
        for i in 0..self.entries.len() {
            if self.entries[i].phase != Phase::Done {
                if let Err(e) = self.end(i) {
                    tracing::warn!("rig: ending fault injection: {e}");
                }
                self.entries[i].phase = Phase::Done;
            }
        }
        if let Some(bf) = &self.bus_faults {
            bf.clear();
        }
        self.bus_current = None;
    }
}

impl Drop for Injector {
    fn drop(&mut self) {
        self.stop();
    }
}
