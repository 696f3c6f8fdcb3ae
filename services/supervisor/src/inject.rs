//! Fault injection (docs/safety.md, "Fault injection"): the scenario's `[[faults]]` during
//! `rig up`, and `rig inject` on a running rig.
//!
//! | kind | how | lock-step | real time |
//! |---|---|---|---|
//! | drop, corrupt, delay, silence, bus-off | the virtual bus's bus-wide fault block ([`BusFaults`]) with the fault's window on the senders' clocks | exact: windows on simulated time, draws seeded | windows on CLOCK_MONOTONIC from the rig's start |
//! | babble | frames from the injector's own bus endpoint | `rate_hz × step` frames (accumulated) between two steps, stamped with the step's time | a [`Babbler`] thread for the window |
//! | kill / pause | SIGKILL / SIGSTOP … SIGCONT to the service's pid | at the first step at or after `from_s`; a paused service does not answer its phase: the supervisor names it hung | at the first poll at or after `from_s` |
//! | stall | SIGSTOP of the plant for the window: the loop wakes up late, skips, and reports it | refused (lock-step runs are immune by design) | as pause |
//! | topic-value | a rogue writer on the topic: the newest valid message with `field = value` | `rate_hz × step` messages between two steps | per poll, `rate_hz × elapsed` messages |
//!
//! Every action is logged (tracing `warn`) with the fault's name.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rig_can::vbus::{BabbleConfig, Babbler, BusFaults, FaultConfig, VbusOptions, VirtualBus};
use rig_can::{CanBus, CanFrame, SimClock};
use rig_config::faults::{FaultInjection, FaultKind, FaultNode, FaultTopic, check_faults};
use rig_config::{BusSection, Checker, DEFAULT_SCENARIO, RigConfig, Scenario};
use rig_contract::ipc::{Domain, Reader, Writer};
use rig_contract::{IMPEDANCE, ImpedanceCommand, SENSOR_SAMPLE, SensorSample, ServiceId};

use crate::{DomainArg, SupervisorError};

/// Why an injection failed. Every variant names the fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InjectError {
    /// The fault cannot be applied to this rig.
    #[error("fault {fault:?} (kind {kind}): {reason}")]
    Unsupported {
        /// The fault's name.
        fault: String,
        /// Its kind.
        kind: &'static str,
        /// Why not.
        reason: String,
    },
    /// The virtual bus refused the fault or an endpoint.
    #[error("fault {fault:?}: virtual bus {bus}: {reason}")]
    Bus {
        /// The fault's name.
        fault: String,
        /// The bus.
        bus: String,
        /// The cause.
        reason: String,
    },
    /// The service to signal is not running.
    #[error("fault {fault:?}: service {service} has no running process on this rig")]
    NoProcess {
        /// The fault's name.
        fault: String,
        /// The service.
        service: String,
    },
    /// Publishing on a topic failed.
    #[error("fault {fault:?}: topic {topic}: {reason}")]
    Topic {
        /// The fault's name.
        fault: String,
        /// The topic.
        topic: &'static str,
        /// The cause.
        reason: String,
    },
}

impl From<InjectError> for SupervisorError {
    fn from(e: InjectError) -> Self {
        SupervisorError::Setup {
            what: "fault injection".into(),
            reason: e.to_string(),
        }
    }
}

/// Where a fault is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Pending,
    Active,
    Done,
}

struct Entry {
    fault: FaultInjection,
    seed: u64,
    phase: Phase,
    /// Fractional frames/messages owed (babble, topic-value).
    owed: f64,
    babbler: Option<Babbler>,
    /// The pid signalled by pause/stall (to SIGCONT it).
    stopped: Option<i32>,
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
    endpoint: Option<(VirtualBus, SimClock)>,
    samples: Option<(Reader<SensorSample>, Writer<SensorSample>, SensorSample)>,
    impedance: Option<(
        Reader<ImpedanceCommand>,
        Writer<ImpedanceCommand>,
        ImpedanceCommand,
    )>,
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

fn s_to_ns(s: f64) -> u64 {
    if s.is_finite() && s > 0.0 {
        (s * 1e9).round().min(u64::MAX as f64) as u64
    } else {
        0
    }
}

/// The bus-wide fault configuration of a bus fault, its window on the senders' clocks.
pub fn bus_config(f: &FaultInjection, seed: u64, origin_ns: u64) -> FaultConfig {
    let mut c = FaultConfig {
        seed,
        ..FaultConfig::none()
    };
    match f.kind {
        FaultKind::Drop => {
            c.drop_probability = f.probability.unwrap_or(1.0);
            c.target_ids = f.ids.clone();
        }
        FaultKind::Corrupt => {
            c.corrupt_probability = f.probability.unwrap_or(1.0);
            c.corrupt_bits = f.bits.unwrap_or(1);
            c.target_ids = f.ids.clone();
        }
        FaultKind::Delay => {
            c.delay = Duration::from_nanos(s_to_ns(f.delay_s.unwrap_or(0.0)));
            c.target_ids = f.ids.clone();
        }
        FaultKind::Silence | FaultKind::BusOff => {
            c.silenced_ids = f.node.map(|n| n.ids().to_vec()).unwrap_or_default();
        }
        _ => {}
    }
    c.with_window(
        origin_ns.saturating_add(s_to_ns(f.from_s)),
        origin_ns.saturating_add(s_to_ns(f.until_s)),
    )
}

fn babble_frame(f: &FaultInjection) -> Option<CanFrame> {
    let id = f
        .frame_id
        .or_else(|| f.node.map(|n| 0x700 + u32::from(n.node_id())))
        .unwrap_or(0x7FF);
    CanFrame::standard(u16::try_from(id).ok()?, &[0xFF; 8])
}

fn set_field_sample(s: &mut SensorSample, field: &str, v: f64) {
    match field {
        "column_angle_rad" => s.column_angle_rad = v,
        "sensor_torque_nm" => s.sensor_torque_nm = v,
        _ => s.grip_force_n = v,
    }
}

fn set_field_impedance(c: &mut ImpedanceCommand, field: &str, v: f64) {
    match field {
        "damping_nms_per_rad" => c.damping_nms_per_rad = v,
        "stiffness_nm_per_rad" => c.stiffness_nm_per_rad = v,
        _ => c.intent_rad = v,
    }
}

impl Injector {
    /// An injector for `faults` (checked again here) on the rig of `cfg` on `domain`.
    /// `lockstep`: windows on simulated time; else on CLOCK_MONOTONIC from now.
    pub fn new(
        domain: &Domain,
        cfg: &RigConfig,
        faults: &[FaultInjection],
        scenario_seed: u64,
        lockstep: bool,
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
        for f in faults {
            let unsupported = |reason: &str| InjectError::Unsupported {
                fault: f.name.clone(),
                kind: f.kind.name(),
                reason: reason.into(),
            };
            if lockstep && f.kind == FaultKind::Stall {
                return Err(unsupported(
                    "lock-step runs are immune to stalls by design (the plant never checks its timing on simulated time); run with --clock real-time",
                )
                .into());
            }
            if bus_name.is_none() && (f.kind.is_bus_fault() || f.kind == FaultKind::Babble) {
                return Err(unsupported(
                    "bus faults need the virtual bus (`[bus] backend = \"virtual\"`)",
                )
                .into());
            }
        }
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
            })
            .collect::<Vec<_>>();
        let origin_ns = if lockstep { 0 } else { rig_can::monotonic_ns() };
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
            samples: None,
            impedance: None,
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
            if f.kind == FaultKind::Babble && lockstep && inj.endpoint.is_none() {
                let clock = SimClock::new(0);
                let opts = VbusOptions::default()
                    .node_name("rig-inject")
                    .queue_frames(inj.queue_frames)
                    .clock(Arc::new(clock.clone()));
                let ep = VirtualBus::open(&inj.domain, &inj.bus_name, opts)
                    .map_err(|e| inj.bus_error(f, &e))?;
                inj.endpoint = Some((ep, clock));
            }
            if f.kind == FaultKind::TopicValue {
                match f.topic {
                    Some(FaultTopic::SensorSample) if inj.samples.is_none() => {
                        let t = SENSOR_SAMPLE.spec.name;
                        let r = domain
                            .reader(SENSOR_SAMPLE)
                            .map_err(|e| topic_err(f, t, &e))?;
                        let w = domain
                            .writer(SENSOR_SAMPLE)
                            .map_err(|e| topic_err(f, t, &e))?;
                        inj.samples = Some((r, w, SensorSample::default()));
                    }
                    Some(FaultTopic::Impedance) if inj.impedance.is_none() => {
                        let t = IMPEDANCE.spec.name;
                        let r = domain.reader(IMPEDANCE).map_err(|e| topic_err(f, t, &e))?;
                        let w = domain.writer(IMPEDANCE).map_err(|e| topic_err(f, t, &e))?;
                        inj.impedance = Some((r, w, ImpedanceCommand::default()));
                    }
                    _ => {}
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
            self.origin_ns = rig_can::monotonic_ns().saturating_sub(t_ns);
        }
        self.last_t_ns = Some(t_ns);
        let t_s = t_ns as f64 * 1e-9;
        self.configure_bus(t_s)?;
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
            FaultKind::Babble if !self.lockstep => {
                let frame = babble_frame(&f).ok_or_else(|| InjectError::Unsupported {
                    fault: f.name.clone(),
                    kind: f.kind.name(),
                    reason: "frame_id is not a standard id".into(),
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
                let frame = babble_frame(&f);
                let t_ns = self.last_t_ns.unwrap_or(0);
                if let (Some((ep, clock)), Some(frame)) = (self.endpoint.as_mut(), frame) {
                    clock.set_ns(t_ns);
                    for _ in 0..n {
                        ep.send(&frame).map_err(|e| InjectError::Bus {
                            fault: f.name.clone(),
                            bus: self.bus_name.clone(),
                            reason: e.to_string(),
                        })?;
                    }
                    // The injector reads nothing: keep its cursor from lagging.
                    while let Ok(Some(_)) = ep.try_recv() {}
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
                match f.topic {
                    Some(FaultTopic::SensorSample) => {
                        if let Some((r, w, tmpl)) = self.samples.as_mut() {
                            let t = SENSOR_SAMPLE.spec.name;
                            // The newest sample of the real writer (ours are skipped).
                            r.drain(|s| {
                                if s.validate().is_ok() {
                                    *tmpl = s;
                                }
                            })
                            .map_err(|e| err(t, &e))?;
                            for _ in 0..n {
                                let mut s = *tmpl;
                                set_field_sample(&mut s, &field, v);
                                s.stamp.t_ns = self.origin_ns + t_ns;
                                w.publish(s).map_err(|e| err(t, &e))?;
                            }
                        }
                    }
                    Some(FaultTopic::Impedance) => {
                        if let Some((r, w, tmpl)) = self.impedance.as_mut() {
                            let t = IMPEDANCE.spec.name;
                            r.drain(|c| {
                                if c.validate().is_ok() {
                                    *tmpl = c;
                                }
                            })
                            .map_err(|e| err(t, &e))?;
                            for _ in 0..n {
                                let mut c = *tmpl;
                                set_field_impedance(&mut c, &field, v);
                                c.stamp.t_ns = self.origin_ns + t_ns;
                                w.publish(c).map_err(|e| err(t, &e))?;
                            }
                        }
                    }
                    None => {}
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn end(&mut self, i: usize) -> Result<(), InjectError> {
        let name = self.entries[i].fault.name.clone();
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

    /// Ends every fault now: SIGCONT to stopped services, babblers stopped, bus faults
    /// cleared.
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

/// `rig inject`'s options: one fault, applied now (or `--after` seconds from now) to the
/// rig running on `--domain`, in real time.
#[derive(Debug, clap::Args)]
pub struct InjectArgs {
    /// The rig's domain.
    #[command(flatten)]
    pub domain: DomainArg,
    /// What to inject.
    #[arg(long, value_parser = parse_kind)]
    pub kind: FaultKind,
    /// A name for the logs [default: the kind].
    #[arg(long)]
    pub name: Option<String>,
    /// Start this many seconds from now.
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub after: f64,
    /// How long the fault lasts (kill: ignored).
    #[arg(long = "for", default_value_t = 1.0, value_name = "SECONDS")]
    pub for_s: f64,
    /// drop, corrupt: probability per frame.
    #[arg(long)]
    pub probability: Option<f64>,
    /// drop, corrupt, delay: raw CAN ids (hex with 0x, or decimal; repeatable).
    #[arg(long = "id", value_parser = parse_id)]
    pub ids: Vec<u32>,
    /// corrupt: bits flipped per frame.
    #[arg(long)]
    pub bits: Option<u8>,
    /// delay: seconds.
    #[arg(long)]
    pub delay: Option<f64>,
    /// silence, babble, bus-off: steering | grip | motor.
    #[arg(long, value_parser = parse_node)]
    pub node: Option<FaultNode>,
    /// babble, topic-value: per second.
    #[arg(long)]
    pub rate: Option<f64>,
    /// babble: the id babbled.
    #[arg(long, value_parser = parse_id)]
    pub frame_id: Option<u32>,
    /// kill, pause, stall: the service.
    #[arg(long)]
    pub service: Option<String>,
    /// topic-value: sensor-sample | impedance.
    #[arg(long, value_parser = parse_topic)]
    pub topic: Option<FaultTopic>,
    /// topic-value: the field.
    #[arg(long)]
    pub field: Option<String>,
    /// topic-value: the value (nan, inf, -inf or a number).
    #[arg(long, allow_hyphen_values = true)]
    pub value: Option<f64>,
    /// Seed of the random draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

fn parse_kind(s: &str) -> Result<FaultKind, String> {
    use FaultKind as K;
    [
        K::Drop,
        K::Corrupt,
        K::Delay,
        K::Silence,
        K::Babble,
        K::BusOff,
        K::Kill,
        K::Pause,
        K::Stall,
        K::TopicValue,
    ]
    .into_iter()
    .find(|k| k.name() == s)
    .ok_or_else(|| {
        format!(
            "{s:?} is not a fault kind (drop, corrupt, delay, silence, babble, bus-off, kill, pause, stall, topic-value)"
        )
    })
}

fn parse_node(s: &str) -> Result<FaultNode, String> {
    match s {
        "steering" => Ok(FaultNode::Steering),
        "grip" => Ok(FaultNode::Grip),
        "motor" => Ok(FaultNode::Motor),
        _ => Err(format!("{s:?} is not a node (steering, grip, motor)")),
    }
}

fn parse_topic(s: &str) -> Result<FaultTopic, String> {
    match s {
        "sensor-sample" => Ok(FaultTopic::SensorSample),
        "impedance" => Ok(FaultTopic::Impedance),
        _ => Err(format!("{s:?} is not a topic (sensor-sample, impedance)")),
    }
}

fn parse_id(s: &str) -> Result<u32, String> {
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u32::from_str_radix(h, 16),
        None => s.parse(),
    };
    r.map_err(|e| format!("{s:?} is not a CAN id: {e}"))
}

impl InjectArgs {
    /// The fault these options describe (not yet checked).
    pub fn fault(&self) -> FaultInjection {
        let mut f = FaultInjection::new(
            self.name.as_deref().unwrap_or(self.kind.name()),
            self.kind,
            self.after,
            self.after + self.for_s,
        );
        f.seed = Some(self.seed);
        f.probability = self.probability;
        f.ids = self.ids.clone();
        f.bits = self.bits;
        f.delay_s = self.delay;
        f.node = self.node;
        f.rate_hz = self.rate;
        f.frame_id = self.frame_id;
        f.service = self.service.clone();
        f.topic = self.topic;
        f.field = self.field.clone();
        f.value = self.value;
        f
    }
}

/// `rig inject`: applies one fault to the rig running on the domain, in real time, and
/// returns when its window has passed.
pub fn inject(a: &InjectArgs) -> Result<ExitCode, SupervisorError> {
    let domain_name = a.domain.resolve()?;
    let nodes = Domain::list_nodes_in(&domain_name)?;
    if !nodes.iter().any(|n| n.alive) {
        println!("rig inject: no rig is running on domain {domain_name}");
        return Ok(ExitCode::FAILURE);
    }
    let pids: BTreeMap<ServiceId, i32> = nodes
        .iter()
        .filter(|n| n.alive)
        .filter_map(|n| {
            let s = ServiceId::ALL.iter().find(|s| s.name() == n.name)?;
            Some((*s, n.pid?))
        })
        .collect();
    let cfg_err = |source| rig_service::ServiceError::Config {
        service: "rig",
        source,
    };
    let s = Scenario::shipped(DEFAULT_SCENARIO).map_err(cfg_err)?;
    let mut cfg = s.rig_config(&s.name).map_err(cfg_err)?;
    cfg.rig.domain = domain_name.clone();
    let domain = Domain::open(&domain_name, "rig-inject")?;
    let fault = a.fault();
    let mut inj = Injector::new(&domain, &cfg, std::slice::from_ref(&fault), a.seed, false)?;
    let start = Instant::now();
    let tick = Duration::from_millis(1);
    while !inj.finished() {
        let t = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        inj.at(t, &pids)?;
        std::thread::sleep(tick);
    }
    inj.stop();
    for (name, action) in &inj.log {
        println!("rig inject: {name}: {action}");
    }
    println!(
        "rig inject: {} ({}) on domain {domain_name} ended after {:.3} s",
        fault.name,
        fault.kind.name(),
        start.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn bus_faults_map_to_a_windowed_configuration() {
        let mut f = FaultInjection::new("d", FaultKind::Drop, 1.0, 1.5);
        f.probability = Some(0.25);
        f.ids = vec![0x183];
        let c = bus_config(&f, 7, 0);
        assert_eq!(c.drop_probability, 0.25);
        assert_eq!(c.target_ids, vec![0x183]);
        assert_eq!(c.window, Some((1_000_000_000, 1_500_000_000)));
        assert_eq!(c.seed, 7);
        c.validate().unwrap();
        let mut s = FaultInjection::new("s", FaultKind::Silence, 0.0, 1.0);
        s.node = Some(FaultNode::Motor);
        let c = bus_config(&s, 0, 10);
        assert_eq!(c.silenced_ids, vec![0x002, 0x182, 0x702]);
        assert_eq!(c.window, Some((10, 1_000_000_010)));
    }

    #[test]
    fn cli_values_parse() {
        assert_eq!(parse_id("0x183"), Ok(0x183));
        assert_eq!(parse_id("387"), Ok(387));
        assert!(parse_id("0xZZ").is_err());
        assert_eq!(parse_kind("topic-value"), Ok(FaultKind::TopicValue));
        assert!(parse_kind("explode").unwrap_err().contains("explode"));
        assert_eq!(parse_node("motor"), Ok(FaultNode::Motor));
    }
}
