//! `rig inject`: the command line, its checks, and one fault applied to a running rig.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rig_config::RigConfig;
use rig_config::faults::{
    FaultErrorClass, FaultInjection, FaultIssue, FaultKind, FaultNode, FaultProblem, FaultTopic,
    MAX_STANDARD_ID,
};
use rig_contract::ServiceId;
use rig_contract::ipc::Domain;

use super::checks::RunInfo;
use super::schedule::Injector;
use crate::{DomainArg, SupervisorError};

/// `rig inject`'s options: one fault, applied now (or `--after` seconds from now) to the
/// rig running on `--domain`, in real time. The numeric options take negative numbers
/// (`--for -1`), so that the check, not the parser, names the option and its range.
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
    /// Start this many seconds from now (0 to 86400).
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "SECONDS",
        allow_negative_numbers = true
    )]
    pub after: f64,
    /// How long the fault lasts, > 0 (kill: ignored).
    #[arg(
        long = "for",
        default_value_t = 1.0,
        value_name = "SECONDS",
        allow_negative_numbers = true
    )]
    pub for_s: f64,
    /// drop, corrupt: probability per frame, in [0, 1].
    #[arg(long, allow_negative_numbers = true)]
    pub probability: Option<f64>,
    /// drop, corrupt, delay: raw CAN ids, hex with 0x or decimal, repeatable: standard
    /// (<= 0x7FF) or extended (<= 0x1FFFFFFF); standard and extended frames alike match.
    #[arg(long = "id", value_parser = parse_id, allow_negative_numbers = true)]
    pub ids: Vec<u32>,
    /// corrupt: bits flipped per frame, 1 to 64.
    #[arg(long, value_parser = parse_bits, allow_negative_numbers = true)]
    pub bits: Option<u8>,
    /// delay: seconds, in (0, 60].
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub delay: Option<f64>,
    /// silence, babble, bus-off: steering | grip | motor.
    #[arg(long, value_parser = parse_node)]
    pub node: Option<FaultNode>,
    /// babble, topic-value: per second, in (0, 100000].
    #[arg(long, allow_negative_numbers = true)]
    pub rate: Option<f64>,
    /// babble: the id babbled: standard (<= 0x7FF) or, above, an extended frame
    /// (<= 0x1FFFFFFF) [default: the node's heartbeat id].
    #[arg(long, value_parser = parse_id, allow_negative_numbers = true)]
    pub frame_id: Option<u32>,
    /// error-frame: bus-off | error-passive.
    #[arg(long, value_parser = parse_error_class)]
    pub error: Option<FaultErrorClass>,
    /// kill, pause, hang, stall: the service.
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
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
}

pub(super) fn parse_kind(s: &str) -> Result<FaultKind, String> {
    FaultKind::ALL
        .into_iter()
        .find(|k| k.name() == s)
        .ok_or_else(|| {
            let names: Vec<&str> = FaultKind::ALL.iter().map(|k| k.name()).collect();
            format!("{s:?} is not a fault kind ({})", names.join(", "))
        })
}

pub(super) fn parse_error_class(s: &str) -> Result<FaultErrorClass, String> {
    FaultErrorClass::ALL
        .into_iter()
        .find(|c| c.name() == s)
        .ok_or_else(|| format!("{s:?} is not an error-frame class (bus-off, error-passive)"))
}

pub(super) fn parse_node(s: &str) -> Result<FaultNode, String> {
    FaultNode::ALL
        .into_iter()
        .find(|n| n.name() == s)
        .ok_or_else(|| format!("{s:?} is not a node (steering, grip, motor)"))
}

pub(super) fn parse_topic(s: &str) -> Result<FaultTopic, String> {
    FaultTopic::ALL
        .into_iter()
        .find(|t| t.name() == s)
        .ok_or_else(|| {
            let all = FaultTopic::ALL.map(FaultTopic::name).join(", ");
            format!("{s:?} is not a topic ({all})")
        })
}

/// A CAN id, hex with `0x` or decimal; the range is the fault check's
/// ([`rig_config::faults::CAN_ID_RULE`]), except for a negative number.
pub(super) fn parse_id(s: &str) -> Result<u32, String> {
    if s.strip_prefix('-')
        .is_some_and(|n| n.parse::<f64>().is_ok())
    {
        return Err(format!(
            "{s} is out of range: expected {}",
            rig_config::faults::CAN_ID_RULE
        ));
    }
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u32::from_str_radix(h, 16),
        None => s.parse(),
    };
    r.map_err(|e| format!("{s:?} is not a CAN id (hex with 0x, or decimal): {e}"))
}

/// `--bits`: an integer in [1, 64] (checked here: it does not fit the field otherwise).
pub(super) fn parse_bits(s: &str) -> Result<u8, String> {
    match s.parse::<i64>() {
        Ok(b) if (1..=64).contains(&b) => Ok(b as u8),
        Ok(_) => Err(format!(
            "{s} is out of range: expected an integer in [1, 64]"
        )),
        Err(e) => Err(format!("{s:?} is not an integer: {e}")),
    }
}

/// The `rig inject` option of a `[[faults]]` key.
pub fn option_of(key: &str) -> &'static str {
    match key {
        "name" => "--name",
        "from_s" => "--after",
        "until_s" => "--for",
        "probability" => "--probability",
        "ids" => "--id",
        "bits" => "--bits",
        "delay_s" => "--delay",
        "node" => "--node",
        "rate_hz" => "--rate",
        "frame_id" => "--frame-id",
        "error" => "--error",
        "service" => "--service",
        "topic" => "--topic",
        "field" => "--field",
        "value" => "--value",
        "seed" => "--seed",
        _ => "--kind",
    }
}

impl InjectArgs {
    /// The fault these options describe (not yet checked: [`Self::problems`]).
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
        f.error = self.error;
        f.service = self.service.clone();
        f.topic = self.topic;
        f.field = self.field.clone();
        f.value = self.value;
        f
    }

    /// What is wrong with these options, one sentence each naming the options (`--node is
    /// not used by --kind drop`, `--kind pause needs --service`); empty: nothing.
    pub fn problems(&self) -> Vec<String> {
        self.fault()
            .issues()
            .iter()
            .map(|i| self.sentence(i))
            .collect()
    }

    fn sentence(&self, i: &FaultIssue) -> String {
        let opt = option_of(i.key);
        let kind = i.kind.name();
        match &i.problem {
            FaultProblem::NotUsed { .. } => {
                let users: Vec<&str> = FaultKind::taking(i.key).iter().map(|k| k.name()).collect();
                format!(
                    "{opt} is not used by --kind {kind} (only by --kind {})",
                    users.join(", ")
                )
            }
            FaultProblem::Missing { allowed } => format!("--kind {kind} needs {opt} ({allowed})"),
            // The window's end is --after + --for: name --for's own value.
            FaultProblem::OutOfRange { .. } if i.key == "until_s" => format!(
                "--for {} is out of range: expected a positive, finite number of seconds",
                self.for_s
            ),
            FaultProblem::OutOfRange { value, allowed } => {
                format!("{opt} {value} is out of range: expected {allowed}")
            }
            FaultProblem::Invalid { .. } if i.key == "ids" => format!(
                "--id is given {} times: at most {} ids are allowed",
                self.ids.len(),
                rig_config::faults::MAX_FAULT_IDS
            ),
            FaultProblem::Invalid { value, allowed } => {
                format!("{opt} {value} is not valid: expected {allowed}")
            }
        }
    }
}

/// How often `rig inject` looks whether the rig it injects into still runs.
pub(super) const RIG_CHECK_PERIOD: Duration = Duration::from_millis(50);

/// Whether the rig on `domain` runs in lock-step: its supervisor is then the lock-step
/// runner, the one writer of the request log [`rig_contract::STEP_REQUEST`] (a real-time rig
/// has none: the recorder of a recorded run reads the topic in both modes, so it may exist
/// without a writer). Looked at through a reader that is dropped at once: on a rig where
/// the topic does not exist, it is created and removed again by this call, nothing of it
/// stays.
pub fn runs_lockstep(domain: &Domain) -> Result<bool, SupervisorError> {
    let requests = domain.reader(rig_contract::STEP_REQUEST)?;
    Ok(requests.writers() > 0)
}

/// Why the rig on `domain` is gone (`None`: it still runs): the supervisor `rig inject`
/// found (`supervisor`, its pid) has no live node any more, or, without a supervisor, no
/// node but this process's is alive.
pub(super) fn rig_gone(domain: &str, supervisor: Option<i32>) -> Option<String> {
    let me = i32::try_from(std::process::id()).ok();
    let nodes = match Domain::list_nodes_in(domain) {
        Ok(n) => n,
        Err(e) => {
            tracing::debug!("rig inject: listing the nodes of domain {domain}: {e}");
            return None;
        }
    };
    match supervisor {
        Some(pid) => (!nodes
            .iter()
            .any(|n| n.alive && n.pid == Some(pid) && n.name == ServiceId::Supervisor.name()))
        .then(|| format!("its supervisor (node rig, pid {pid}) is gone")),
        None => (!nodes.iter().any(|n| n.alive && n.pid != me))
            .then(|| "no node of the domain is alive".to_string()),
    }
}

/// After `rig inject` closed everything it opened on `domain`: if nothing of the domain
/// runs any more (the rig stopped while the fault was on, and its supervisor's cleanup
/// found this process still there), removes what iceoryx2 leaves of a domain (its
/// `…_global_mgmt` file in /dev/shm, the root directory). Returns how many files were
/// removed.
pub(super) fn clean_if_gone(domain: &str) -> usize {
    match Domain::list_nodes_in(domain) {
        Ok(nodes) if !nodes.iter().any(|n| n.alive) => {}
        _ => return 0,
    }
    match rig_can::vbus::remove_domain_files(domain) {
        Ok(r) => {
            if !r.remaining_shm_files.is_empty() {
                tracing::warn!(
                    "rig inject: domain {domain}: left in /dev/shm: {:?}",
                    r.remaining_shm_files
                );
            }
            r.removed_files.len()
        }
        Err(e) => {
            tracing::warn!("rig inject: cleaning domain {domain}: {e}");
            0
        }
    }
}

/// How a `rig inject` on a running rig ended.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Ended {
    /// The fault's window passed.
    Window,
    /// Ctrl-C or SIGTERM.
    Interrupted,
    /// The rig stopped during the fault (`started`: the fault had been applied).
    RigGone {
        at_s: f64,
        why: String,
        started: bool,
    },
    /// The rig runs in lock-step: refused.
    Lockstep,
}

/// `rig inject`: applies one fault to the rig running on the domain, in real time, and
/// returns when its window has passed, on Ctrl-C/SIGTERM, or when the rig stops, each of
/// which ends the fault first (a hung main thread detached, a paused service continued, an
/// error frame's end sent). The process stays alive for the window: it is the tracer of a
/// `hang`. Refused: invalid options (named, exit code 2), a lock-step rig (its frames carry
/// simulated time: scenario `[[faults]]` are the way there), a fault that could never take
/// effect (a service that does not run). When the rig stops during the fault, `rig inject`
/// closes its endpoints and removes what is left of the domain.
pub fn inject(a: &InjectArgs) -> Result<ExitCode, SupervisorError> {
    let problems = a.problems();
    if !problems.is_empty() {
        for p in &problems {
            eprintln!("rig inject: {p}");
        }
        return Ok(ExitCode::from(2));
    }
    for id in a
        .ids
        .iter()
        .chain(&a.frame_id)
        .filter(|&&id| id > MAX_STANDARD_ID)
    {
        println!(
            "rig inject: note: {id:#x} is above 0x7FF, so it is an extended (29-bit) id; the rig's own nodes send standard ids only"
        );
    }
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
    let supervisor = pids.get(&ServiceId::Supervisor).copied();
    // The rig's bus and configuration, as its supervisor published them (never the default
    // scenario's: a rig on vbus1 would see no fault).
    let rig = crate::info::running_rig(&domain_name, "rig-inject")?;
    tracing::info!("rig inject: the rig on {}", crate::info::describe(&rig));
    let cfg = rig.config;
    let fault = a.fault();
    let interrupted = Arc::new(AtomicBool::new(false));
    let flag = interrupted.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Release)).map_err(|e| {
        SupervisorError::Setup {
            what: "installing the SIGINT/SIGTERM handler of rig inject".into(),
            reason: e.to_string(),
        }
    })?;
    let t0 = Instant::now();
    let domain = Domain::open(&domain_name, "rig-inject")?;
    let ended = inject_on(
        &domain,
        &cfg,
        &fault,
        a.seed,
        &pids,
        supervisor,
        &interrupted,
    );
    // Every port and endpoint went with the injector; the node goes now. If the rig has
    // gone meanwhile, nothing else of the domain will remove what is left.
    drop(domain);
    let removed = clean_if_gone(&domain_name);
    match ended? {
        Ended::Window => {
            println!(
                "rig inject: {} ({}) on domain {domain_name} ended after {:.3} s",
                fault.name,
                fault.kind.name(),
                t0.elapsed().as_secs_f64()
            );
            Ok(ExitCode::SUCCESS)
        }
        Ended::Interrupted => {
            println!("rig inject: interrupted: the fault was ended early");
            Ok(ExitCode::SUCCESS)
        }
        Ended::RigGone { at_s, why, started } => {
            println!(
                "rig inject: the rig on domain {domain_name} stopped at t = {at_s:.3} s: {why}. {} rig inject closed its endpoints and its node{}.",
                match (started, fault.kind) {
                    (true, FaultKind::Kill) => "The kill had been done.",
                    (true, _) => "The fault was ended early.",
                    (false, _) => "The fault never started.",
                },
                if removed > 0 {
                    format!(" and removed the {removed} files the domain had left")
                } else {
                    String::new()
                }
            );
            Ok(if started {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Ended::Lockstep => {
            let mut entry = toml::to_string(&fault).unwrap_or_default();
            entry = entry
                .lines()
                .map(|l| format!("  {l}\n"))
                .collect::<String>();
            eprintln!(
                "rig inject: the rig on domain {domain_name} runs in lock-step (its supervisor is the lock-step runner: {} has a writer), and rig inject applies faults in real time only: its windows are on CLOCK_MONOTONIC, the lock-step rig's frames and steps on simulated time, so the fault would never take effect. Put it in the scenario's [[faults]] instead (windows on simulated time since the run's start, exact and repeatable: docs/safety.md \"Fault injection\"), e.g.\n  [[faults]]\n{entry}or run the rig in real time (rig up --clock real-time).",
                rig_contract::STEP_REQUEST.spec.name
            );
            Ok(ExitCode::FAILURE)
        }
    }
}

/// The body of [`inject`] while its node on the domain is open.
pub(super) fn inject_on(
    domain: &Domain,
    cfg: &RigConfig,
    fault: &FaultInjection,
    seed: u64,
    pids: &BTreeMap<ServiceId, i32>,
    supervisor: Option<i32>,
    interrupted: &AtomicBool,
) -> Result<Ended, SupervisorError> {
    if runs_lockstep(domain)? {
        return Ok(Ended::Lockstep);
    }
    let run = RunInfo {
        duration_s: None,
        services: pids.keys().copied().collect(),
    };
    let mut inj = Injector::new(domain, cfg, std::slice::from_ref(fault), seed, false, &run)?;
    let start = Instant::now();
    let tick = Duration::from_millis(1);
    let mut checked = Instant::now();
    // The tracer of a hang is this thread: every `at` and the `stop` below run here.
    let mut printed = 0;
    let mut print_new = |inj: &Injector| {
        for (name, action) in &inj.log[printed..] {
            println!("rig inject: {name}: {action}");
        }
        printed = inj.log.len();
    };
    let mut ended = Ended::Window;
    let mut result = Ok(());
    while !inj.finished() {
        if interrupted.load(Ordering::Acquire) {
            ended = Ended::Interrupted;
            break;
        }
        if checked.elapsed() >= RIG_CHECK_PERIOD {
            checked = Instant::now();
            if let Some(why) = rig_gone(domain.name(), supervisor) {
                ended = Ended::RigGone {
                    at_s: start.elapsed().as_secs_f64(),
                    why,
                    started: inj.started(),
                };
                break;
            }
        }
        let t = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        if let Err(e) = inj.at(t, pids) {
            result = Err(e);
            break;
        }
        print_new(&inj);
        std::thread::sleep(tick);
    }
    inj.stop();
    print_new(&inj);
    drop(inj);
    result?;
    Ok(ended)
}
