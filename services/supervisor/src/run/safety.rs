//! The supervisor's part of the rig's safety (docs/safety.md):
//!
//! * [`FaultBoard`]: what `rig status` and `rig up`'s status block show of the fault topic
//!   (`rig/safety/fault`): the faults active now, the safe-state latch, the last events.
//! * `rig estop`: `EStop_Host` frames on the rig's bus (every e-stop id latches the motor
//!   node, whatever its content) and a [`SafetyCommandCode::EStop`] to the motor driver,
//!   whose latch then holds the output at zero; waits for the driver's `latched` answer.
//! * `rig reset`: a [`SafetyCommandCode::Reset`] to the motor driver, which clears its latch
//!   only when every cause is gone (no active safety fault, no e-stop frame for 100 ms);
//!   prints its answer (`reset` or `reset-refused` and the cause still active).
//!
//! Both take as the answer only the motor driver's message carrying their command's token
//! ([`SafetyCommand::token`], in the answer's `limit`; printed as `[request N]`), keep the
//! command's writer until it arrives, and report "no answer" (exit 1) when it does not
//! come within `--timeout`.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rig_can::{AnyBus, CanBus};
use rig_contract::ipc::Domain;
use rig_contract::{
    FAULT, Fault, FaultCode, HealthCode, LatchCode, SAFETY_COMMAND, SafetyCommand,
    SafetyCommandCode, SafetyState, ServiceId, Stamp, SupervisorBoard,
};
use rig_core::{Clock, MonotonicClock};
use rig_protocol::spec::Node;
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
    /// Active faults in all (the board of `rig status` may list fewer).
    pub active_total: usize,
    /// The active faults are not known (`rig status` without a board from the supervisor).
    pub active_unknown: bool,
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
            active_total: 0,
            active_unknown: false,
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

    /// The status block's latch and fault lines: the latch as `latch` says (never from the
    /// fault events, which age out of the fault topic's history), the active faults, the
    /// last events.
    pub fn report(&self, latch: &Latch) -> String {
        let mut out = latch.line();
        if self.seen == 0 && self.active.is_empty() {
            out.push_str(if self.active_unknown {
                "  faults: active ones unknown (no board from the supervisor)\n"
            } else {
                "  faults: none\n"
            });
            return out;
        }
        if self.active_unknown {
            out.push_str(&format!(
                "  faults: active ones unknown (no board from the supervisor), {} messages\n",
                self.seen
            ));
        } else {
            out.push_str(&format!(
                "  faults: {} active, {} messages\n",
                self.active.len().max(self.active_total),
                self.seen
            ));
        }
        for f in self.active.values() {
            out.push_str(&format!("    active: {} — {}\n", f.describe(), meaning(f)));
        }
        if self.active_total > self.active.len() {
            out.push_str(&format!(
                "    ... and {} more active faults than the board lists\n",
                self.active_total - self.active.len()
            ));
        }
        // In time order (a late reader gets each publisher's history one after the other).
        let mut recent: Vec<&Fault> = self.recent.iter().collect();
        recent.sort_by_key(|f| (f.stamp.t_ns, f.source, f.stamp.seq));
        for f in recent {
            out.push_str(&format!("    event:  {} — {}\n", f.describe(), meaning(f)));
        }
        out
    }

    /// Takes the active faults from the supervisor's board (`rig status`): the board keeps
    /// every fault of the run, the fault topic only the last few of each publisher.
    pub fn take_active_from(&mut self, board: &SupervisorBoard) {
        self.active = board
            .active_faults()
            .iter()
            .map(|f| ((f.source, f.code), *f))
            .collect();
        self.active_total = usize::try_from(board.active_total).unwrap_or(usize::MAX);
        self.seen = self.seen.max(board.faults_seen);
        self.active_unknown = false;
    }
}

/// The safe-state latch as far as it is known: from the motor driver's [`SafetyState`]
/// (the last value kept), unknown when there is none, when it is stale, or when the
/// motor driver died or hung. Never "clear" without a fresh `SafetyState` that says so.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Latch {
    /// What is known.
    pub code: LatchCode,
    /// The cause (`FaultCode`) of the latch, or of the last known latch.
    pub cause_code: u8,
    /// The cause's source (`ServiceId`).
    pub cause_source: u8,
    /// When it was set (the motor driver's clock).
    pub since_ns: u64,
    /// Times set in this run.
    pub count: u64,
    /// The last known state said latched (for an unknown latch).
    pub last_known_latched: bool,
    /// Age of the newest `SafetyState` (for [`LatchCode::Stale`]), ns.
    pub age_ns: u64,
    /// A `SafetyState` was ever received (else there is no last known state).
    pub ever_known: bool,
}

impl Latch {
    /// The latch from the newest `SafetyState` (`None`: none received), whether it is
    /// fresh (`age_ns` old, newer than the staleness bound), and the motor driver's health.
    pub fn of(safety: Option<&SafetyState>, fresh: bool, age_ns: u64, driver: HealthCode) -> Self {
        let mut l = Latch {
            code: LatchCode::NoSafetyState,
            cause_code: 0,
            cause_source: 0,
            since_ns: 0,
            count: 0,
            last_known_latched: false,
            age_ns,
            ever_known: safety.is_some(),
        };
        if let Some(s) = safety {
            l.cause_code = s.cause_code;
            l.cause_source = s.cause_source;
            l.since_ns = s.latched_since_ns;
            l.count = s.latch_count;
            l.last_known_latched = s.latched;
            l.code = match (fresh, s.latched) {
                (false, _) => LatchCode::Stale,
                (true, true) => LatchCode::Latched,
                (true, false) => LatchCode::Clear,
            };
        }
        match driver {
            HealthCode::Dead => l.code = LatchCode::DriverDead,
            HealthCode::Hung => l.code = LatchCode::DriverHung,
            _ => {}
        }
        l
    }

    /// The latch as a board of the supervisor states it.
    pub fn of_board(b: &SupervisorBoard) -> Self {
        Latch {
            code: b.latch_code().unwrap_or(LatchCode::NoSafetyState),
            cause_code: b.latch_cause_code,
            cause_source: b.latch_cause_source,
            since_ns: b.latched_since_ns,
            count: b.latch_count,
            last_known_latched: b.last_known_latched,
            age_ns: 0,
            ever_known: b.last_known_latched || b.latch_code() != Some(LatchCode::NoSafetyState),
        }
    }

    /// `true` only when a fresh `SafetyState` says clear.
    pub fn is_clear(&self) -> bool {
        self.code == LatchCode::Clear
    }

    fn cause(&self) -> String {
        format!(
            "{} from {}",
            FaultCode::from_code(self.cause_code).map_or("?", FaultCode::name),
            ServiceId::from_code(self.cause_source).map_or("?", ServiceId::name)
        )
    }

    fn last_known(&self) -> String {
        if !self.ever_known {
            "no safety state was ever received".into()
        } else if self.last_known_latched {
            format!(
                "last known: LATCHED since t={:.3}s by {}",
                self.since_ns as f64 * 1e-9,
                self.cause()
            )
        } else {
            "last known: clear".into()
        }
    }

    /// The status block's latch line.
    pub fn line(&self) -> String {
        match self.code {
            LatchCode::Latched => format!(
                "  SAFE STATE LATCHED since t={:.3}s by {} (motor output zero; `rig reset` clears it once the cause is gone)\n",
                self.since_ns as f64 * 1e-9,
                self.cause()
            ),
            LatchCode::Clear => "  safe-state latch: clear\n".into(),
            LatchCode::NoSafetyState => {
                "  safe-state latch: unknown (no safety state from the motor driver)\n".into()
            }
            LatchCode::Stale => format!(
                "  safe-state latch: unknown (the motor driver's safety state is {:.1} s old: stopped or hung?; {})\n",
                self.age_ns as f64 * 1e-9,
                self.last_known()
            ),
            LatchCode::DriverDead => format!(
                "  safe-state latch: unknown (the motor driver died; {})\n",
                self.last_known()
            ),
            LatchCode::DriverHung => format!(
                "  safe-state latch: unknown (the motor driver hung; {})\n",
                self.last_known()
            ),
        }
    }
}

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
            t_ns: rig_core::monotonic_ns(),
        },
        command: code as u8,
        reserved: [0; 7],
        requester_pid: u64::from(std::process::id()),
    }
}

/// How often [`ask`] looks for the answer (and connects a motor driver that joined late).
const ASK_POLL: Duration = Duration::from_millis(20);

/// Publishes `cmd` to the motor driver and waits up to `timeout` (counted after
/// `before_wait`) for **its** answer: the motor driver's fault message with `cmd`'s token
/// ([`SafetyCommand::is_answered_by`]). Anything else on the fault topic — the history a
/// late reader is handed (which arrives in a later cycle of each writer, not at once), older
/// answers, other requesters' answers — is ignored. The command's writer lives until the
/// answer arrived or the time is up: a writer that is gone before the motor driver read
/// its sample takes the sample with it. `None`: no answer in time.
fn ask(
    domain: &Domain,
    cmd: SafetyCommand,
    timeout: Duration,
    before_wait: impl FnOnce() -> Result<(), SupervisorError>,
) -> Result<Option<Fault>, SupervisorError> {
    // The reader first, so that the answer cannot come before it exists.
    let mut faults = domain.reader(FAULT)?;
    let mut writer = domain.writer(SAFETY_COMMAND)?;
    writer.publish(cmd)?;
    before_wait()?;
    let mut found = None;
    let start = Instant::now();
    loop {
        faults.drain(|f| {
            if found.is_none() && cmd.is_answered_by(&f) {
                found = Some(f);
            }
        })?;
        if found.is_some() || start.elapsed() >= timeout {
            break;
        }
        // A motor driver that subscribed after the publish gets the command from the
        // writer's history, if the topic keeps one (`SAFETY_COMMAND.history`).
        if let Err(e) = writer.update_connections() {
            tracing::debug!("rig: {e}");
        }
        faults.wait(ASK_POLL.min(timeout.saturating_sub(start.elapsed())))?;
    }
    drop(writer);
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

/// The names of the services whose bits (`1 << ServiceId`) are set.
fn service_names(bits: u64) -> String {
    let names: Vec<_> = ServiceId::ALL
        .iter()
        .filter(|s| bits & (1 << (**s as u8)) != 0)
        .map(|s| s.name())
        .collect();
    if names.is_empty() {
        "?".into()
    } else {
        names.join(", ")
    }
}

/// The names of the motor node's fault bits (MotorState byte 7, docs/can-protocol.md).
fn motor_fault_names(bits: u64) -> String {
    const NAMES: [&str; 8] = [
        "WatchdogTripped",
        "Overcurrent",
        "Undervoltage",
        "EStopLatched",
        "CrcErrorSeen",
        "SequenceErrorSeen",
        "Overtemperature",
        "BridgeFault",
    ];
    let names: Vec<_> = (0..8)
        .filter(|i| bits & (1 << i) != 0)
        .map(|i| NAMES[i])
        .collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// What a fault message means, in words, from its code-specific `detail`, `value` and
/// `limit` (the raw fields stay in [`Fault::describe`]): what the operator reads in
/// `rig status`.
pub fn meaning(f: &Fault) -> String {
    use FaultCode as C;
    let Some(code) = f.fault_code() else {
        return format!("unknown fault code {}", f.code);
    };
    let (v, l, d) = (f.value, f.limit, f.detail);
    let text = match code {
        C::SteeringTimeout | C::GripTimeout | C::MotorStateTimeout => {
            format!("no usable frame for {v:.3} s (limit {l:.3} s)")
        }
        C::SteeringE2eBurst | C::GripE2eBurst | C::MotorStateE2eBurst => {
            format!("{d} E2E errors (CRC, counter) in the window, more than {l}")
        }
        C::LoopOverrun => format!(
            "compute above the period {d} cycles in a row (last {:.3} ms, period {:.3} ms)",
            v * 1e3,
            l * 1e3
        ),
        C::LoopStall => {
            format!("the loop woke {v:.3} s late ({d} periods skipped, limit {l:.3} s)")
        }
        C::AngleRange => format!("|θ_S| = {:.3} rad beyond {l:.3} rad", v.abs()),
        C::RateRange => format!("|θ̇_S| = {:.2} rad/s beyond {l:.2} rad/s", v.abs()),
        C::TorqueRange => format!("|τ_T| = {:.2} N·m beyond {l:.2} N·m", v.abs()),
        C::CurrentRange => format!("|i| = {:.2} A beyond {l:.2} A", v.abs()),
        C::BusVoltageRange => format!("bus voltage {v:.2} V outside the allowed range"),
        C::ModulatorFallback => {
            let why = rig_contract::FallbackCode::from_code(d as u8)
                .map_or_else(|| format!("code {d}"), |c| format!("{c:?}"));
            format!("the modulator runs its fallback impedance ({why})")
        }
        C::EStop => match small(d as f64).and_then(Node::from_node_id) {
            Some(node) => format!("an e-stop frame from node {}", node.dbc_name()),
            None if d == 0 => "the motor node reports its e-stop latched".into(),
            None => format!("an e-stop frame from node id {d}"),
        },
        C::MotorNodeFault => format!("the motor node latched: {}", motor_fault_names(d)),
        C::ServiceDead => format!(
            "service {} exited",
            small(d as f64)
                .and_then(ServiceId::from_code)
                .map_or("?", ServiceId::name)
        ),
        C::ServiceHung => format!(
            "service {} hung",
            small(d as f64)
                .and_then(ServiceId::from_code)
                .map_or("?", ServiceId::name)
        ),
        C::TopicDeadline => format!(
            "no message from {} for more than {l:.3} s",
            service_names(d)
        ),
        C::Latched => format!(
            "safe state latched (motor output zero) by {} from {}",
            FaultCode::from_code(d as u8).map_or("?", FaultCode::name),
            small(v)
                .and_then(ServiceId::from_code)
                .map_or("?", ServiceId::name)
        ),
        C::Reset if d == 0 => "rig reset: nothing was latched".into(),
        C::Reset => format!(
            "rig reset cleared the latch (its cause was {})",
            FaultCode::from_code(d as u8).map_or("?", FaultCode::name)
        ),
        C::ResetRefused => format!("rig reset refused: {} is still active", refused_cause(f)),
        C::BabbleLoopId | C::BabbleOtherId => {
            format!("CAN id {d:#05x}: {v} frames in the window, more than {l}")
        }
        C::BusOff => format!("the host's CAN controller is bus-off (class {d:#x})"),
        C::ErrorPassive => format!("the host's CAN controller is error-passive ({d:#x})"),
        C::NodeRejections => {
            let mut why = Vec::new();
            if d & 1 != 0 {
                why.push("bad CRC");
            }
            if d & 2 != 0 {
                why.push("repeated or out of sequence");
            }
            if d & 4 != 0 {
                why.push("its error count rose");
            }
            format!(
                "the motor node rejected {v} commands in the window ({}), more than {l}: a second sender on the bus?",
                why.join(", ")
            )
        }
        C::NodeHeartbeatLost => match small(d as f64).and_then(Node::from_node_id) {
            Some(node) => format!(
                "no heartbeat from node {} for {v:.3} s (limit {l:.3} s)",
                node.dbc_name()
            ),
            None => format!("no heartbeat from node id {d} for {v:.3} s (limit {l:.3} s)"),
        },
        C::MotorNodeMismatch => format!(
            "the motor node reports mode {} with applied duty {v:.4} while the host commands Disabled ({l} cycles allowed)",
            rig_contract::MotorModeCode::from_code(d as u8)
                .map_or_else(|| format!("code {d}"), |m| format!("{m:?}"))
        ),
        C::ImpedanceRange => format!(
            "an impedance command's {} outside automation.min_*/max_*: {v} beyond {l}; not applied",
            match d {
                1 => "B_A",
                2 => "K_A",
                _ => "B_A and K_A",
            }
        ),
    };
    if f.active || matches!(code, C::Latched | C::Reset | C::ResetRefused) {
        text
    } else if matches!(
        code,
        C::SteeringTimeout | C::GripTimeout | C::MotorStateTimeout
    ) {
        // The end's value is the age of the frame that ended it, not a silence.
        "ended: usable frames again".into()
    } else {
        format!("ended: {text}")
    }
}

/// A small integer (a `ServiceId` code, a node id) carried in a fault's `value`.
fn small(value: f64) -> Option<u8> {
    (value.is_finite() && (0.0..=255.0).contains(&value)).then_some(value as u8)
}

/// What a `reset-refused` answer names as the cause still active: the code and its source
/// service; for `e-stop` (value: the CAN node id of the e-stop frames the motor driver
/// heard within `ESTOP_QUIET_US`) the node by its protocol name and the frame's name.
fn refused_cause(f: &Fault) -> String {
    let code = FaultCode::from_code(f.detail as u8);
    let name = code.map_or("?", FaultCode::name);
    if code == Some(FaultCode::EStop) {
        match small(f.value).and_then(Node::from_node_id) {
            Some(node) => format!(
                "{name} ({} frames from node {} within the last {} ms)",
                rig_protocol::spec::estop_spec(node).name,
                node.dbc_name(),
                rig_protocol::spec::ESTOP_QUIET_US / 1000
            ),
            None => format!("{name} (e-stop frames from node id {})", f.value),
        }
    } else {
        let source = small(f.value)
            .and_then(ServiceId::from_code)
            .map_or("?", ServiceId::name);
        format!("{name} (from {source})")
    }
}

/// The text of `rig estop`'s answer (`answer`: the motor driver's `latched` with the
/// token of the request, which the text ends with, as `[request N]`: the `limit` of the
/// answer in `rig status`).
fn estop_text(
    sent: u32,
    request: u64,
    answer: Option<&Fault>,
    timeout: Duration,
    domain: &str,
) -> String {
    let text = match answer {
        Some(f) => format!(
            "rig estop: {sent} EStop_Host frames sent; the motor driver confirms the safe state is latched (since t={:.3}s, by {} from {}); clear it with `rig reset --domain {domain}`",
            f.stamp.t_ns as f64 * 1e-9,
            FaultCode::from_code(f.detail as u8).map_or("?", FaultCode::name),
            small(f.value)
                .and_then(ServiceId::from_code)
                .map_or("?", ServiceId::name),
        ),
        None => format!(
            "rig estop: {sent} EStop_Host frames sent (the motor node latches on them), but no answer from the motor driver within {:.1} s: its latch is not confirmed (is the motor driver stopped or hung?); see `rig status --domain {domain}`",
            timeout.as_secs_f64()
        ),
    };
    format!("{text} [request {request}]")
}

/// `rig estop`.
pub fn estop(a: &SafetyArgs) -> Result<ExitCode, SupervisorError> {
    let timeout = timeout_of(a)?;
    let domain_name = a.domain.resolve()?;
    if !alive_or_fail(&domain_name)? {
        return Ok(ExitCode::FAILURE);
    }
    // The bus the rig runs on, as its supervisor published it (never the default
    // scenario's: a rig on vbus1 or on can0 would never see the frames).
    let rig = crate::info::running_rig(&domain_name, "rig-estop")?;
    tracing::info!("rig estop: the rig on {}", crate::info::describe(&rig));
    let cfg = rig.config;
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
    let cmd = command(SafetyCommandCode::EStop);
    let latched = ask(&domain, cmd, timeout, || {
        // The protocol: at least 3 frames, one per estop_repeat_s.
        for _ in 0..3 {
            if let Some(f) =
                crate::run::safe_state::estop_frame(counter.tick(), EStopReason::OperatorButton, 0)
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
    })?;
    tracing::warn!("rig estop: {sent} EStop_Host frames sent on domain {domain_name}");
    println!(
        "{}",
        estop_text(sent, cmd.token(), latched.as_ref(), timeout, &domain_name)
    );
    Ok(if latched.is_some() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// The text of `rig reset`'s answer (ending with `[request N]`, as `rig estop`'s) and
/// whether it succeeded (the latch is clear).
fn reset_text(
    request: u64,
    answer: Option<&Fault>,
    timeout: Duration,
    domain: &str,
) -> (String, bool) {
    let (text, ok) = match answer {
        Some(f) if f.fault_code() == Some(FaultCode::Reset) && f.detail == 0 => (
            "rig reset: nothing was latched (the motor driver's safe-state latch is clear)".into(),
            true,
        ),
        Some(f) if f.fault_code() == Some(FaultCode::Reset) => (
            format!(
                "rig reset: the safe-state latch is cleared (it was set by {}); the motor node got ClearFaults",
                FaultCode::from_code(f.detail as u8).map_or("?", FaultCode::name)
            ),
            true,
        ),
        Some(f) => (
            format!("rig reset: refused: {} is still active", refused_cause(f)),
            false,
        ),
        None => (
            format!(
                "rig reset: no answer from the motor driver within {:.1} s: the latch may still be set (is the motor driver stopped or hung?); see `rig status --domain {domain}`",
                timeout.as_secs_f64()
            ),
            false,
        ),
    };
    (format!("{text} [request {request}]"), ok)
}

/// `rig reset`.
pub fn reset(a: &SafetyArgs) -> Result<ExitCode, SupervisorError> {
    let timeout = timeout_of(a)?;
    let domain_name = a.domain.resolve()?;
    if !alive_or_fail(&domain_name)? {
        return Ok(ExitCode::FAILURE);
    }
    // Only a rig that says what it is gets commands.
    crate::info::running_rig(&domain_name, "rig-reset")?;
    let domain = Domain::open(&domain_name, "rig-reset")?;
    let cmd = command(SafetyCommandCode::Reset);
    let answer = ask(&domain, cmd, timeout, || Ok(()))?;
    let (text, ok) = reset_text(cmd.token(), answer.as_ref(), timeout, &domain_name);
    println!("{text}");
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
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
    fn the_board_says_in_words_what_each_fault_means() {
        let t = FaultTracker::new(ServiceId::MotorDriver);
        let f = |code, active, detail, value, limit| t.fault(code, active, 0, detail, value, limit);
        let cases = [
            (
                f(FaultCode::MotorNodeFault, true, 0x21, 0.0, 0.0),
                "the motor node latched: WatchdogTripped, SequenceErrorSeen",
            ),
            (
                f(
                    FaultCode::Latched,
                    true,
                    FaultCode::MotorNodeFault as u64,
                    2.0,
                    0.0,
                ),
                "safe state latched (motor output zero) by motor-node-fault from motor-driver",
            ),
            (
                f(FaultCode::TopicDeadline, true, 0b1010, 0.6, 0.5),
                "no message from sensors, plant for more than 0.500 s",
            ),
            (
                f(
                    FaultCode::ServiceDead,
                    true,
                    ServiceId::Modulator as u64,
                    0.0,
                    0.0,
                ),
                "service modulator exited",
            ),
            (
                f(FaultCode::SteeringTimeout, false, 0, 0.0098, 0.01),
                "ended: usable frames again",
            ),
            (
                f(FaultCode::BabbleLoopId, true, 0x182, 301.0, 300.0),
                "CAN id 0x182: 301 frames in the window, more than 300",
            ),
            (
                f(FaultCode::Reset, true, 0, 0.0, 0.0),
                "rig reset: nothing was latched",
            ),
        ];
        for (fault, want) in cases {
            assert_eq!(meaning(&fault), want);
        }
        let unknown = Fault {
            code: 200,
            ..Fault::default()
        };
        assert_eq!(meaning(&unknown), "unknown fault code 200");
        // The board prints both: the raw fields and the words.
        let mut b = FaultBoard::default();
        b.on_fault(&cases_fault());
        assert!(
            b.report(&Latch::of(None, false, 0, HealthCode::Alive))
                .contains("detail 33 value 0 limit 0 — the motor node latched"),
            "{}",
            b.report(&Latch::of(None, false, 0, HealthCode::Alive))
        );
    }

    fn cases_fault() -> Fault {
        FaultTracker::new(ServiceId::MotorDriver).fault(
            FaultCode::MotorNodeFault,
            true,
            0,
            0x21,
            0.0,
            0.0,
        )
    }

    #[test]
    fn a_refused_reset_names_the_estop_frames_node_by_its_protocol_name() {
        let md = FaultTracker::new(ServiceId::MotorDriver);
        let refused = |detail: FaultCode, value: f64| {
            md.fault(FaultCode::ResetRefused, true, 1, detail as u64, value, 7.0)
        };
        let t = Duration::from_secs(2);
        // After `rig estop`: the EStop_Host frames (node id 1, which as a ServiceId would
        // read "sensors").
        let (text, ok) = reset_text(7, Some(&refused(FaultCode::EStop, 1.0)), t, "d");
        assert!(!ok);
        assert_eq!(
            text,
            "rig reset: refused: e-stop (EStop_Host frames from node HOST within the last 100 ms) is still active [request 7]"
        );
        assert!(!text.contains("sensors"), "{text}");
        let (text, _) = reset_text(7, Some(&refused(FaultCode::EStop, 3.0)), t, "d");
        assert!(
            text.contains("EStop_Steering frames from node STEERING"),
            "{text}"
        );
        let (text, _) = reset_text(7, Some(&refused(FaultCode::EStop, 9.0)), t, "d");
        assert!(text.contains("from node id 9"), "{text}");
        // Any other cause: the code and its source service.
        let (text, ok) = reset_text(
            7,
            Some(&refused(
                FaultCode::BusOff,
                f64::from(ServiceId::Sensors as u8),
            )),
            t,
            "d",
        );
        assert!(!ok);
        assert_eq!(
            text,
            "rig reset: refused: bus-off (from sensors) is still active [request 7]"
        );
    }

    #[test]
    fn reset_and_estop_texts_say_what_the_answer_says_and_no_answer_is_a_failure() {
        let md = FaultTracker::new(ServiceId::MotorDriver);
        let t = Duration::from_millis(1500);
        let cleared = md.fault(FaultCode::Reset, true, 1, FaultCode::EStop as u64, 0.0, 5.0);
        let (text, ok) = reset_text(7, Some(&cleared), t, "d");
        assert!(ok);
        assert!(text.contains("the safe-state latch is cleared (it was set by e-stop)"));
        let nothing = md.fault(FaultCode::Reset, true, 1, 0, 0.0, 5.0);
        let (text, ok) = reset_text(7, Some(&nothing), t, "d");
        assert!(ok);
        assert!(text.contains("nothing was latched"), "{text}");
        let (text, ok) = reset_text(7, None, t, "d");
        assert!(!ok);
        assert!(text.contains("no answer from the motor driver within 1.5 s"));
        assert!(!text.contains("cleared"), "{text}");
        let latched = md.fault(
            FaultCode::Latched,
            true,
            2_500_000_000,
            FaultCode::TorqueRange as u64,
            f64::from(ServiceId::Plant as u8),
            5.0,
        );
        let text = estop_text(3, 7, Some(&latched), t, "d");
        assert!(
            text.contains(
                "confirms the safe state is latched (since t=2.500s, by torque-range from plant)"
            ),
            "{text}"
        );
        let text = estop_text(3, 7, None, t, "d");
        assert!(
            text.contains("no answer from the motor driver within 1.5 s"),
            "{text}"
        );
        assert!(text.contains("not confirmed"), "{text}");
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
        assert!(b.latched.is_some());
        let fresh_latched = Latch::of(
            Some(&SafetyState {
                latched: true,
                ..SafetyState::default()
            }),
            true,
            0,
            HealthCode::Alive,
        );
        assert!(b.report(&fresh_latched).contains("SAFE STATE LATCHED"));
        assert!(b.report(&fresh_latched).contains("torque-range"));
        let off = plant
            .update(FaultCode::TorqueRange, false, 2, 0, 1.0, 40.0)
            .unwrap();
        b.on_fault(&off);
        b.on_fault(&md.fault(FaultCode::Reset, true, 3, 0, 0.0, 0.0));
        assert!(b.active.is_empty());
        assert!(b.latched.is_none());
    }

    fn safety(latched: bool) -> SafetyState {
        SafetyState {
            latched,
            cause_code: if latched { FaultCode::EStop as u8 } else { 0 },
            cause_source: if latched {
                ServiceId::MotorDriver as u8
            } else {
                0
            },
            latched_since_ns: if latched { 2_000_000_000 } else { 0 },
            latch_count: 1,
            ..SafetyState::default()
        }
    }

    #[test]
    fn the_latch_comes_from_the_safety_state_and_is_never_clear_without_a_fresh_one() {
        let alive = HealthCode::Alive;
        // No safety state: unknown, whatever the fault events said.
        let l = Latch::of(None, false, 0, alive);
        assert_eq!(l.code, LatchCode::NoSafetyState);
        assert_eq!(
            l.line(),
            "  safe-state latch: unknown (no safety state from the motor driver)\n"
        );
        // Fresh: latched or clear as it says.
        let l = Latch::of(Some(&safety(true)), true, 0, alive);
        assert_eq!(l.code, LatchCode::Latched);
        assert!(
            l.line()
                .contains("SAFE STATE LATCHED since t=2.000s by e-stop from motor-driver"),
            "{}",
            l.line()
        );
        let l = Latch::of(Some(&safety(false)), true, 0, alive);
        assert!(l.is_clear());
        assert_eq!(l.line(), "  safe-state latch: clear\n");
        // A stale clear is no clear.
        let l = Latch::of(Some(&safety(false)), false, 3_000_000_000, alive);
        assert_eq!(l.code, LatchCode::Stale);
        assert!(
            l.line()
                .contains("unknown (the motor driver's safety state is 3.0 s old")
        );
        assert!(l.line().contains("last known: clear"), "{}", l.line());
        // A dead or hung motor driver: unknown, even with a fresh-looking last state.
        for (h, code, word) in [
            (HealthCode::Dead, LatchCode::DriverDead, "died"),
            (HealthCode::Hung, LatchCode::DriverHung, "hung"),
        ] {
            for latched in [false, true] {
                let l = Latch::of(Some(&safety(latched)), true, 0, h);
                assert_eq!(l.code, code);
                assert!(!l.is_clear());
                assert!(
                    l.line()
                        .contains(&format!("unknown (the motor driver {word}")),
                    "{}",
                    l.line()
                );
                assert_eq!(l.line().contains("last known: LATCHED"), latched);
            }
        }
        // Dead before any safety state: nothing is claimed as last known.
        let l = Latch::of(None, false, 0, HealthCode::Dead);
        assert_eq!(
            l.line(),
            "  safe-state latch: unknown (the motor driver died; no safety state was ever received)\n"
        );
        // Through the board: the same.
        let mut b = SupervisorBoard {
            latch: LatchCode::DriverDead as u8,
            last_known_latched: true,
            latch_cause_code: FaultCode::EStop as u8,
            ..SupervisorBoard::default()
        };
        assert_eq!(Latch::of_board(&b).code, LatchCode::DriverDead);
        b.latch = 250;
        assert_eq!(Latch::of_board(&b).code, LatchCode::NoSafetyState);
    }

    #[test]
    fn the_board_lists_faults_that_aged_out_of_the_fault_topic_history() {
        // The reproduction: an e-stop latched, then five short drop faults, each an
        // onset and an end: the latch's event is long gone from the last 8 of the motor
        // driver, but the board (kept since the start) and the safety state still hold.
        let md = FaultTracker::new(ServiceId::MotorDriver);
        let mut sensors = FaultTracker::new(ServiceId::Sensors);
        let mut all = FaultBoard::default();
        let mut history: Vec<Fault> = Vec::new();
        let mut book = |f: Fault, all: &mut FaultBoard| {
            all.on_fault(&f);
            history.push(f);
        };
        book(md.fault(FaultCode::EStop, true, 1, 1, 0.0, 0.0), &mut all);
        book(
            md.fault(
                FaultCode::Latched,
                true,
                1,
                FaultCode::EStop as u64,
                2.0,
                0.0,
            ),
            &mut all,
        );
        for i in 0..5u64 {
            for active in [true, false] {
                let f = sensors
                    .update(
                        FaultCode::SteeringTimeout,
                        active,
                        10 + 2 * i,
                        0,
                        0.02,
                        0.01,
                    )
                    .unwrap();
                book(f, &mut all);
                book(
                    md.fault(
                        FaultCode::MotorStateTimeout,
                        active,
                        11 + 2 * i,
                        0,
                        0.02,
                        0.01,
                    ),
                    &mut all,
                );
            }
        }
        // What a late reader of the fault topic gets: the last 8 of each publisher.
        let mut late = FaultBoard::default();
        for src in [ServiceId::MotorDriver as u8, ServiceId::Sensors as u8] {
            let of: Vec<_> = history.iter().filter(|f| f.source == src).collect();
            for f in &of[of.len().saturating_sub(8)..] {
                late.on_fault(f);
            }
        }
        assert!(late.latched.is_none(), "the old way loses the latch");
        // The supervisor's board has it.
        let mut m = crate::run::status::Monitor::board_of(&all, Some(&safety(true)));
        assert_eq!(m.latch, LatchCode::Latched as u8);
        assert_eq!(m.active_total, 1, "{:?}", m.active_faults());
        assert_eq!(m.active_faults()[0].code, FaultCode::EStop as u8);
        // `rig status` takes the active faults from the board.
        let mut shown = late.clone();
        shown.take_active_from(&m);
        let text = shown.report(&Latch::of_board(&m));
        assert!(text.contains("SAFE STATE LATCHED"), "{text}");
        assert!(text.contains("faults: 1 active"), "{text}");
        assert!(
            text.contains("active: ") && text.contains("e-stop"),
            "{text}"
        );
        // The motor driver dies: unknown, never clear.
        m.latch = LatchCode::DriverDead as u8;
        let text = shown.report(&Latch::of_board(&m));
        assert!(
            text.contains("safe-state latch: unknown (the motor driver died; last known: LATCHED"),
            "{text}"
        );
        assert!(!text.contains("clear"), "{text}");
        // No board: the active faults are unknown, not "0 active".
        let mut none = late.clone();
        none.active.clear();
        none.active_unknown = true;
        let text = none.report(&Latch::of(None, false, 0, HealthCode::Alive));
        assert!(
            text.contains("active ones unknown (no board from the supervisor)"),
            "{text}"
        );
        assert!(!text.contains("0 active"), "{text}");
    }
}
