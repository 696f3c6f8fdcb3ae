//! Fault injection in scenario files: a `[[faults]]` list, each entry named, validated and
//! active in a time window `[from_s, until_s)` of the run (simulated time in lock-step, wall
//! time since the rig started in real time). `rig up` applies them (the supervisor's
//! `inject` module); `rig inject` applies one to a running rig. Random draws are seeded
//! (`seed`, default: the scenario's seed plus the entry's index), so lock-step runs with
//! faults are deterministic.
//!
//! ```toml
//! [[faults]]
//! name = "lose-steering"
//! kind = "drop"            # drop | corrupt | delay | silence | babble | bus-off | error-frame | kill | pause | hang | stall | topic-value
//! from_s = 2.0
//! until_s = 2.5
//! probability = 1.0        # drop, corrupt
//! ids = [0x183]            # drop, corrupt, delay: raw CAN ids (empty: every id)
//! # bits = 2               # corrupt: distinct payload bits flipped per frame
//! # delay_s = 0.002        # delay
//! # node = "motor"         # silence, babble, bus-off: steering | grip | motor
//! # rate_hz = 5000.0       # babble: frames per second; topic-value: messages per second
//! # frame_id = 0x702       # babble: the id babbled (default: the node's heartbeat id)
//! # error = "bus-off"      # error-frame: bus-off | error-passive
//! # service = "plant"      # kill, pause, hang, stall
//! # topic = "sensor-sample"  # topic-value: sensor-sample | impedance
//! # field = "column_angle_rad"
//! # value = nan            # topic-value: any f64 (nan, inf, or an out-of-range number)
//! ```
//!
//! Bus faults (drop, corrupt, delay, silence, bus-off) go through the virtual bus's bus-wide
//! fault block, which holds one configuration at a time: their windows must not overlap.
//!
//! CAN ids (`ids`, `frame_id`) follow one rule: a standard id is at most 0x7FF
//! ([`MAX_STANDARD_ID`]), an extended id at most 0x1FFFFFFF ([`MAX_EXTENDED_ID`]); an id
//! above 0x7FF can only be an extended one. The virtual bus's fault block matches `ids` by
//! raw id, standard and extended frames alike; a babbled `frame_id` above 0x7FF is sent as an
//! extended frame. The rig's own nodes send standard ids only.
//!
//! Every problem of an entry is a [`FaultIssue`] ([`FaultInjection::issues`]): a key set that
//! the kind does not use, a key the kind needs and is missing, a value out of range. The
//! loader reports them by key (`faults[0].node = "motor": allowed only with kind =
//! "silence", "babble" or "bus-off"; kind = "drop" does not use it`); `rig inject` names its
//! options instead (`--node is not used by --kind drop`).
//!
//! `error-frame` is not a bus-fault configuration: it is two frames (the onset at `from_s`,
//! the end at `until_s`) that the injector sends, so it is free of the bus faults' no-overlap
//! rule, with two rules of its own: error-frame windows do not overlap each other (the host
//! controller is in one state at a time), and they do not overlap a drop, corrupt or delay
//! that targets every id or id 0 (error frames carry id 0, and the bus fault would drop,
//! corrupt or hold back the error frame as any other frame). A `hang` does not overlap a
//! `pause`, `stall` or another `hang` of the same service (a traced, stopped thread and
//! SIGSTOP/SIGCONT of its process, or two tracers, do not mix).

use crate::Checker;
use serde::{Deserialize, Serialize};

/// What a fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// Drop CAN frames (by id or all) with `probability`.
    Drop,
    /// Flip `bits` payload bits of CAN frames (by id or all) with `probability`.
    Corrupt,
    /// Hold CAN frames (by id or all) back by `delay_s` (order kept).
    Delay,
    /// A node sends nothing (every id it owns is dropped).
    Silence,
    /// A node floods the bus with `frame_id` at `rate_hz`.
    Babble,
    /// A node goes bus-off: on the virtual bus, it is silenced (a bus-off controller neither
    /// sends nor acknowledges) — the same effect on the bus as `silence`, named for the log.
    BusOff,
    /// SIGKILL a service at `from_s` (`until_s` is ignored but must follow `from_s`).
    Kill,
    /// SIGSTOP a service at `from_s`, SIGCONT at `until_s`.
    Pause,
    /// The host CAN controller's state changes as SocketCAN reports it: an error frame of
    /// class `error` at `from_s` (bus-off or error-passive), the matching end frame at
    /// `until_s` (restarted, or back to error-active). Virtual bus only: on SocketCAN error
    /// frames come from the kernel.
    ErrorFrame,
    /// The service's main thread stops (ptrace-stopped) for the window while its other
    /// threads (the heartbeat) run on: a deadlocked or spinning main loop.
    Hang,
    /// Stall the 1 kHz loop: the plant is stopped (SIGSTOP) for the window, in real time
    /// only (lock-step runs are immune to stalls by design and refuse it).
    Stall,
    /// A rogue publisher of `topic`: a copy of a valid message with `field` set to `value`,
    /// `rate_hz` times per second.
    TopicValue,
}

impl FaultKind {
    /// Every kind, in the order of the module docs.
    pub const ALL: [Self; 12] = [
        Self::Drop,
        Self::Corrupt,
        Self::Delay,
        Self::Silence,
        Self::Babble,
        Self::BusOff,
        Self::ErrorFrame,
        Self::Kill,
        Self::Pause,
        Self::Hang,
        Self::Stall,
        Self::TopicValue,
    ];

    /// Whether an entry of this kind uses the optional key `key` (`probability`, `ids`,
    /// ...; `seed` is every kind's). A key a kind does not use is refused when set.
    pub fn takes(self, key: &str) -> bool {
        use FaultKind as K;
        match key {
            "seed" => true,
            "probability" => matches!(self, K::Drop | K::Corrupt),
            "ids" => matches!(self, K::Drop | K::Corrupt | K::Delay),
            "bits" => self == K::Corrupt,
            "delay_s" => self == K::Delay,
            "node" => matches!(self, K::Silence | K::Babble | K::BusOff),
            "rate_hz" => matches!(self, K::Babble | K::TopicValue),
            "frame_id" => self == K::Babble,
            "error" => self == K::ErrorFrame,
            "service" => matches!(self, K::Kill | K::Pause | K::Hang | K::Stall),
            "topic" | "field" | "value" => self == K::TopicValue,
            _ => false,
        }
    }

    /// The kinds that use the optional key `key`.
    pub fn taking(key: &str) -> Vec<Self> {
        Self::ALL.into_iter().filter(|k| k.takes(key)).collect()
    }

    /// A fault applied through the virtual bus's fault block.
    pub fn is_bus_fault(self) -> bool {
        matches!(
            self,
            Self::Drop | Self::Corrupt | Self::Delay | Self::Silence | Self::BusOff
        )
    }

    /// The name in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Drop => "drop",
            Self::Corrupt => "corrupt",
            Self::Delay => "delay",
            Self::Silence => "silence",
            Self::Babble => "babble",
            Self::BusOff => "bus-off",
            Self::Kill => "kill",
            Self::Pause => "pause",
            Self::ErrorFrame => "error-frame",
            Self::Hang => "hang",
            Self::Stall => "stall",
            Self::TopicValue => "topic-value",
        }
    }
}

/// A CAN node of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultNode {
    /// The steering node (SteeringState 0x183, e-stop 0x003, heartbeat 0x703).
    Steering,
    /// The grip node (GripForce 0x184, e-stop 0x004, heartbeat 0x704).
    Grip,
    /// The motor node (MotorState 0x182, e-stop 0x002, heartbeat 0x702).
    Motor,
}

impl FaultNode {
    /// Every node.
    pub const ALL: [Self; 3] = [Self::Steering, Self::Grip, Self::Motor];

    /// The name in scenario files and on `rig inject --node`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Steering => "steering",
            Self::Grip => "grip",
            Self::Motor => "motor",
        }
    }

    /// The CANopen node id (docs/can-protocol.md).
    pub fn node_id(self) -> u16 {
        match self {
            Self::Motor => 2,
            Self::Steering => 3,
            Self::Grip => 4,
        }
    }

    /// Every id the node sends: its e-stop, TPDO1 and heartbeat.
    pub fn ids(self) -> [u32; 3] {
        let n = u32::from(self.node_id());
        [n, 0x180 + n, 0x700 + n]
    }
}

/// The controller state an `error-frame` fault reports (`error = "..."`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultErrorClass {
    /// `CAN_ERR_BUSOFF` at `from_s`, `CAN_ERR_RESTARTED` at `until_s`.
    BusOff,
    /// `CAN_ERR_CRTL` with RX and TX passive at `from_s`, `CAN_ERR_CRTL` with
    /// `CAN_ERR_CRTL_ACTIVE` at `until_s`.
    ErrorPassive,
}

impl FaultErrorClass {
    /// Every class.
    pub const ALL: [Self; 2] = [Self::BusOff, Self::ErrorPassive];

    /// The name in scenario files and on `rig inject --error`.
    pub fn name(self) -> &'static str {
        match self {
            Self::BusOff => "bus-off",
            Self::ErrorPassive => "error-passive",
        }
    }
}

/// A topic a rogue publisher may write to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultTopic {
    /// `rig/sensors/sample` (fields `column_angle_rad`, `sensor_torque_nm`, `grip_force_n`).
    SensorSample,
    /// `rig/modulator/impedance` (fields `damping_nms_per_rad`, `stiffness_nm_per_rad`,
    /// `intent_rad`).
    Impedance,
}

impl FaultTopic {
    /// Every topic.
    pub const ALL: [Self; 2] = [Self::SensorSample, Self::Impedance];

    /// The name in scenario files and on `rig inject --topic`.
    pub fn name(self) -> &'static str {
        match self {
            Self::SensorSample => "sensor-sample",
            Self::Impedance => "impedance",
        }
    }

    /// The fields a `topic-value` fault may set.
    pub fn fields(self) -> &'static [&'static str] {
        match self {
            Self::SensorSample => &["column_angle_rad", "sensor_torque_nm", "grip_force_n"],
            Self::Impedance => &["damping_nms_per_rad", "stiffness_nm_per_rad", "intent_rad"],
        }
    }
}

/// The services a fault may kill, pause, hang or stall.
pub const FAULT_SERVICES: &[&str] = &[
    "rig-emu",
    "sensors",
    "plant",
    "motor-driver",
    "modulator",
    "recorder",
];

/// Longest window a fault may have, s.
pub const MAX_FAULT_WINDOW_S: f64 = 86_400.0;
/// Highest babble or rogue-publisher rate, per second.
pub const MAX_FAULT_RATE_HZ: f64 = 100_000.0;
/// Highest standard (11-bit) CAN id.
pub const MAX_STANDARD_ID: u32 = 0x7FF;
/// Highest extended (29-bit) CAN id.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;
/// Most `ids` an entry may target (the virtual bus's fault block holds 16).
pub const MAX_FAULT_IDS: usize = 16;
/// What a CAN id of `ids` or `frame_id` may be.
pub const CAN_ID_RULE: &str =
    "a standard id (at most 0x7FF) or an extended id (at most 0x1FFFFFFF)";

/// What is wrong with one key of a `[[faults]]` entry.
#[derive(Debug, Clone, PartialEq)]
pub enum FaultProblem {
    /// The key is set, but the entry's kind does not use it; `value` as written.
    NotUsed {
        /// The value set.
        value: String,
    },
    /// The entry's kind needs the key, and it is not set; `allowed` says what it takes.
    Missing {
        /// What the key takes.
        allowed: String,
    },
    /// The value is outside the key's range.
    OutOfRange {
        /// The value set.
        value: String,
        /// What would be accepted.
        allowed: String,
    },
    /// The value is not one the key takes (a name, a field, too many ids).
    Invalid {
        /// The value set.
        value: String,
        /// What would be accepted.
        allowed: String,
    },
}

/// One problem of a `[[faults]]` entry ([`FaultInjection::issues`]), by key.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultIssue {
    /// The entry's key: `name`, `from_s`, `until_s`, `probability`, `ids`, ...
    pub key: &'static str,
    /// The entry's kind.
    pub kind: FaultKind,
    /// What is wrong.
    pub problem: FaultProblem,
}

/// `kind = "a"`, `kind = "a" or "b"`, `kind = "a", "b" or "c"`.
fn kinds_phrase(kinds: &[FaultKind]) -> String {
    let names: Vec<String> = kinds.iter().map(|k| format!("\"{}\"", k.name())).collect();
    let list = match names.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
        Some((last, _)) => last.clone(),
        None => String::new(),
    };
    format!("kind = {list}")
}

impl FaultIssue {
    /// Reports the issue to `c` by key, as a sentence of the loader's `key = value: allowed
    /// …` form.
    pub fn report(&self, c: &mut Checker) {
        let kind = self.kind.name();
        match &self.problem {
            FaultProblem::NotUsed { value } => c.fail(
                self.key,
                value,
                format!(
                    "only with {}; kind = \"{kind}\" does not use {}",
                    kinds_phrase(&FaultKind::taking(self.key)),
                    self.key
                ),
            ),
            FaultProblem::Missing { allowed } => c.fail(
                self.key,
                "(not set)",
                format!("{allowed}; kind = \"{kind}\" needs {}", self.key),
            ),
            FaultProblem::OutOfRange { value, allowed }
            | FaultProblem::Invalid { value, allowed } => c.fail(self.key, value, allowed.as_str()),
        }
    }
}

/// A CAN id as written in messages: `0x183`.
fn hex(id: u32) -> String {
    format!("{id:#x}")
}

/// One `[[faults]]` entry. Which optional keys are required, allowed or rejected depends on
/// `kind` (see the module docs); [`FaultInjection::check`] says which is wrong.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultInjection {
    /// Short name (`[a-z0-9_-]`, unique in the scenario): logs, `rig status`.
    pub name: String,
    /// What it does.
    pub kind: FaultKind,
    /// Start of the window, s since the start of the run.
    pub from_s: f64,
    /// End of the window (exclusive), s.
    pub until_s: f64,
    /// Seed of the random draws (default: the scenario's seed + the entry's index).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// drop, corrupt: probability in `[0, 1]` per targeted frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probability: Option<f64>,
    /// drop, corrupt, delay: raw CAN ids targeted, standard or extended (at most 16; empty:
    /// every id).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ids: Vec<u32>,
    /// corrupt: distinct payload bits flipped per corrupted frame (1..=64, default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bits: Option<u8>,
    /// delay: how long frames are held back, s (0, 60].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_s: Option<f64>,
    /// silence, babble, bus-off: the node.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub node: Option<FaultNode>,
    /// babble: frames per second; topic-value: messages per second (default 1000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// babble: the id babbled (default: the node's heartbeat id); above 0x7FF an extended id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_id: Option<u32>,
    /// error-frame: the controller state reported.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<FaultErrorClass>,
    /// kill, pause, hang, stall (`plant` only): the service.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub service: Option<String>,
    /// topic-value: the topic.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub topic: Option<FaultTopic>,
    /// topic-value: the field set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// topic-value: the value written (NaN and ±∞ allowed: that is the point).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<f64>,
}

impl FaultInjection {
    /// A fault of `kind` named `name` in `[from_s, until_s)`, every optional key unset.
    pub fn new(name: &str, kind: FaultKind, from_s: f64, until_s: f64) -> Self {
        Self {
            name: name.into(),
            kind,
            from_s,
            until_s,
            seed: None,
            probability: None,
            ids: Vec::new(),
            bits: None,
            delay_s: None,
            node: None,
            rate_hz: None,
            frame_id: None,
            error: None,
            service: None,
            topic: None,
            field: None,
            value: None,
        }
    }

    /// Whether the fault is active at `t_s`.
    pub fn active_at(&self, t_s: f64) -> bool {
        self.from_s <= t_s && t_s < self.until_s
    }

    /// Checks one entry (keys relative to the entry): every [`Self::issues`] reported by
    /// key.
    pub fn check(&self, c: &mut Checker) {
        for issue in self.issues() {
            issue.report(c);
        }
    }

    /// The values of the optional keys that are set, as written (`None`: not set).
    fn written(&self, key: &str) -> Option<String> {
        let q = |s: &str| format!("{s:?}");
        match key {
            "probability" => self.probability.map(|v| v.to_string()),
            "ids" => (!self.ids.is_empty()).then(|| {
                let ids: Vec<String> = self.ids.iter().map(|&i| hex(i)).collect();
                format!("[{}]", ids.join(", "))
            }),
            "bits" => self.bits.map(|v| v.to_string()),
            "delay_s" => self.delay_s.map(|v| v.to_string()),
            "node" => self.node.map(|n| q(n.name())),
            "rate_hz" => self.rate_hz.map(|v| v.to_string()),
            "frame_id" => self.frame_id.map(hex),
            "error" => self.error.map(|e| q(e.name())),
            "service" => self.service.as_deref().map(q),
            "topic" => self.topic.map(|t| q(t.name())),
            "field" => self.field.as_deref().map(q),
            "value" => self.value.map(|v| v.to_string()),
            _ => None,
        }
    }

    /// What the optional key `key` takes, for an entry of this kind.
    fn takes_what(&self, key: &str) -> String {
        match key {
            "probability" => "a probability in [0, 1]".into(),
            "delay_s" => "seconds in (0, 60]".into(),
            "node" => "one of steering, grip, motor".into(),
            "rate_hz" => format!("a rate per second in (0, {MAX_FAULT_RATE_HZ}]"),
            "error" => "one of bus-off, error-passive".into(),
            "service" if self.kind == FaultKind::Stall => "plant (the 1 kHz loop)".into(),
            "service" => format!("one of {}", FAULT_SERVICES.join(", ")),
            "topic" => format!(
                "one of {}",
                FaultTopic::ALL.map(FaultTopic::name).join(", ")
            ),
            "field" => match self.topic {
                Some(t) => format!("one of {}", t.fields().join(", ")),
                None => "a field of the topic".into(),
            },
            "value" => "any number (nan, inf and -inf included)".into(),
            _ => String::new(),
        }
    }

    /// Every problem of this entry alone (the list's rules, unique names and overlaps, are
    /// [`check_faults`]'s).
    pub fn issues(&self) -> Vec<FaultIssue> {
        use FaultKind as K;
        let k = self.kind;
        let mut out = Vec::new();
        let mut push = |key: &'static str, problem: FaultProblem| {
            out.push(FaultIssue {
                key,
                kind: k,
                problem,
            });
        };
        let range = |value: String, allowed: String| FaultProblem::OutOfRange { value, allowed };
        if !crate::is_identifier(&self.name, 64) {
            push(
                "name",
                FaultProblem::Invalid {
                    value: format!("{:?}", self.name),
                    allowed: "1-64 characters of [a-z0-9_-]".into(),
                },
            );
        }
        let from_ok = self.from_s.is_finite() && (0.0..=MAX_FAULT_WINDOW_S).contains(&self.from_s);
        if !from_ok {
            push(
                "from_s",
                range(
                    self.from_s.to_string(),
                    format!("seconds in [0, {MAX_FAULT_WINDOW_S}]"),
                ),
            );
        }
        // The order only once from_s is valid (else from_s's issue says it).
        if !self.until_s.is_finite() || (from_ok && self.until_s <= self.from_s) {
            push(
                "until_s",
                range(
                    self.until_s.to_string(),
                    format!("a finite time after from_s = {} s", self.from_s),
                ),
            );
        }
        const OPTIONAL: [&str; 12] = [
            "probability",
            "ids",
            "bits",
            "delay_s",
            "node",
            "rate_hz",
            "frame_id",
            "error",
            "service",
            "topic",
            "field",
            "value",
        ];
        for key in OPTIONAL {
            if let Some(value) = self.written(key)
                && !k.takes(key)
            {
                push(key, FaultProblem::NotUsed { value });
            }
        }
        let needs: &[&'static str] = match k {
            K::Drop | K::Corrupt => &["probability"],
            K::Delay => &["delay_s"],
            K::Silence | K::BusOff => &["node"],
            K::Babble => &["node", "rate_hz"],
            K::ErrorFrame => &["error"],
            K::Kill | K::Pause | K::Hang | K::Stall => &["service"],
            K::TopicValue => &["topic", "field", "value"],
        };
        for &key in needs {
            if self.written(key).is_none() {
                push(
                    key,
                    FaultProblem::Missing {
                        allowed: self.takes_what(key),
                    },
                );
            }
        }
        // Values, where the kind uses them (a key it does not use was reported above).
        if let Some(p) = self.probability.filter(|_| k.takes("probability"))
            && !(0.0..=1.0).contains(&p)
        {
            push(
                "probability",
                range(p.to_string(), self.takes_what("probability")),
            );
        }
        if let Some(b) = self.bits.filter(|_| k.takes("bits"))
            && !(1..=64).contains(&b)
        {
            push("bits", range(b.to_string(), "an integer in [1, 64]".into()));
        }
        if let Some(d) = self.delay_s.filter(|_| k.takes("delay_s"))
            && !(d.is_finite() && d > 0.0 && d <= 60.0)
        {
            push("delay_s", range(d.to_string(), self.takes_what("delay_s")));
        }
        if let Some(r) = self.rate_hz.filter(|_| k.takes("rate_hz"))
            && !(r.is_finite() && r > 0.0 && r <= MAX_FAULT_RATE_HZ)
        {
            push("rate_hz", range(r.to_string(), self.takes_what("rate_hz")));
        }
        if let Some(id) = self.frame_id.filter(|_| k.takes("frame_id"))
            && id > MAX_EXTENDED_ID
        {
            push("frame_id", range(hex(id), CAN_ID_RULE.into()));
        }
        if k.takes("ids") {
            if self.ids.len() > MAX_FAULT_IDS {
                push(
                    "ids",
                    FaultProblem::Invalid {
                        value: format!("{} ids", self.ids.len()),
                        allowed: format!("at most {MAX_FAULT_IDS} ids"),
                    },
                );
            }
            if let Some(&id) = self.ids.iter().find(|&&id| id > MAX_EXTENDED_ID) {
                push("ids", range(hex(id), CAN_ID_RULE.into()));
            }
        }
        if let Some(s) = self.service.as_ref().filter(|_| k.takes("service")) {
            let ok = if k == K::Stall {
                s == "plant"
            } else {
                FAULT_SERVICES.contains(&s.as_str())
            };
            if !ok {
                push(
                    "service",
                    FaultProblem::Invalid {
                        value: format!("{s:?}"),
                        allowed: self.takes_what("service"),
                    },
                );
            }
        }
        if let (Some(t), Some(f)) = (self.topic, &self.field)
            && k.takes("field")
            && !t.fields().contains(&f.as_str())
        {
            push(
                "field",
                FaultProblem::Invalid {
                    value: format!("{f:?}"),
                    allowed: format!(
                        "a field of topic {}: {}",
                        t.name(),
                        self.takes_what("field")
                    ),
                },
            );
        }
        out
    }

    /// The seed of the entry at `index` of a scenario seeded with `scenario_seed`.
    pub fn seed_for(&self, scenario_seed: u64, index: usize) -> u64 {
        self.seed
            .unwrap_or_else(|| scenario_seed.wrapping_add(index as u64))
    }
}

/// Checks a `[[faults]]` list: every entry, unique names, and no two bus faults whose
/// windows overlap (the virtual bus holds one fault configuration at a time).
pub fn check_faults(c: &mut Checker, faults: &[FaultInjection]) {
    for (i, f) in faults.iter().enumerate() {
        c.section(&format!("faults[{i}]"), |c| f.check(c));
        if let Some(j) = faults[..i].iter().position(|g| g.name == f.name) {
            c.fail(
                &format!("faults[{i}].name"),
                format!("{:?}", f.name),
                format!("a name unique in the scenario (faults[{j}] has it too)"),
            );
        }
        if f.kind.is_bus_fault()
            && let Some((j, g)) = faults[..i].iter().enumerate().find(|(_, g)| {
                g.kind.is_bus_fault() && g.from_s < f.until_s && f.from_s < g.until_s
            })
        {
            c.fail(
                &format!("faults[{i}].from_s"),
                f.from_s,
                format!(
                    "no overlap with the window of faults[{j}] ({:?}, [{}, {}) s): the virtual bus holds one bus fault at a time",
                    g.name, g.from_s, g.until_s
                ),
            );
        }
        for (j, g) in faults[..i].iter().enumerate() {
            if let Some(why) = conflict(f, g) {
                c.fail(
                    &format!("faults[{i}].from_s"),
                    f.from_s,
                    format!(
                        "no overlap with the window of faults[{j}] ({:?}, [{}, {}) s): {why}",
                        g.name, g.from_s, g.until_s
                    ),
                );
            }
        }
    }
}

/// Whether a bus fault would act on error frames (id 0): a drop, corrupt or delay of every
/// id, or of id 0.
fn acts_on_error_frames(f: &FaultInjection) -> bool {
    matches!(
        f.kind,
        FaultKind::Drop | FaultKind::Corrupt | FaultKind::Delay
    ) && (f.ids.is_empty() || f.ids.contains(&0))
}

/// Why two faults may not overlap, beyond the bus faults' rule (`None`: they may).
fn conflict(f: &FaultInjection, g: &FaultInjection) -> Option<String> {
    use FaultKind as K;
    let open = f.from_s < g.until_s && g.from_s < f.until_s;
    // The end frame of an error-frame fault is sent at until_s: a bus fault starting there
    // would still act on it.
    let closed =
        |e: &FaultInjection, b: &FaultInjection| e.from_s < b.until_s && b.from_s <= e.until_s;
    match (f.kind, g.kind) {
        (K::ErrorFrame, K::ErrorFrame) if open => Some(
            "the host controller is in one state at a time: error-frame windows may not overlap"
                .into(),
        ),
        (K::ErrorFrame, _) if acts_on_error_frames(g) && closed(f, g) => Some(format!(
            "kind = \"{}\" of every id or id 0 would act on the error frames (id 0) too",
            g.kind.name()
        )),
        (_, K::ErrorFrame) if acts_on_error_frames(f) && closed(g, f) => Some(format!(
            "kind = \"{}\" of every id or id 0 would act on that fault's error frames (id 0) too",
            f.kind.name()
        )),
        (K::Hang, K::Hang | K::Pause | K::Stall) | (K::Pause | K::Stall, K::Hang)
            if open && f.service.is_some() && f.service == g.service =>
        {
            Some(format!(
                "a hang and a {} of the same service do not mix: one tracer per thread, and SIGSTOP/SIGCONT of a traced process",
                if f.kind == K::Hang {
                    g.kind.name()
                } else {
                    f.kind.name()
                }
            ))
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn issues(f: &[FaultInjection]) -> Vec<String> {
        let mut c = Checker::new();
        check_faults(&mut c, f);
        c.issues().iter().map(|i| i.to_string()).collect()
    }

    #[test]
    fn valid_entries_pass_and_bad_ones_name_the_key() {
        let mut drop = FaultInjection::new("d", FaultKind::Drop, 1.0, 2.0);
        drop.probability = Some(0.5);
        drop.ids = vec![0x183];
        assert!(issues(std::slice::from_ref(&drop)).is_empty());

        let mut bad = drop.clone();
        bad.probability = Some(1.5);
        bad.node = Some(FaultNode::Motor);
        let i = issues(&[bad]).join("\n");
        assert!(i.contains("faults[0].probability"), "{i}");
        assert!(i.contains("faults[0].node"), "{i}");

        let mut overlap = FaultInjection::new("s", FaultKind::Silence, 1.5, 3.0);
        overlap.node = Some(FaultNode::Motor);
        let i = issues(&[drop.clone(), overlap]).join("\n");
        assert!(i.contains("no overlap with the window of faults[0]"), "{i}");

        let missing = FaultInjection::new("t", FaultKind::TopicValue, 1.0, 0.5);
        let i = issues(&[missing]).join("\n");
        for k in ["until_s", "topic", "field", "value"] {
            assert!(i.contains(&format!("faults[0].{k}")), "{k}: {i}");
        }
        let mut stall = FaultInjection::new("st", FaultKind::Stall, 1.0, 2.0);
        stall.service = Some("sensors".into());
        assert!(issues(&[stall]).join("").contains("faults[0].service"));
        let dup = FaultInjection::new("d", FaultKind::Kill, 3.0, 4.0);
        let mut dup = dup;
        dup.service = Some("plant".into());
        assert!(issues(&[drop, dup]).join("").contains("unique"));
    }

    fn error_frame(
        name: &str,
        class: FaultErrorClass,
        from_s: f64,
        until_s: f64,
    ) -> FaultInjection {
        let mut f = FaultInjection::new(name, FaultKind::ErrorFrame, from_s, until_s);
        f.error = Some(class);
        f
    }

    #[test]
    fn an_error_frame_fault_needs_its_class_and_no_other_kind_takes_one() {
        assert!(issues(&[error_frame("b", FaultErrorClass::BusOff, 0.5, 0.7)]).is_empty());
        assert!(issues(&[error_frame("p", FaultErrorClass::ErrorPassive, 0.5, 0.7)]).is_empty());

        let missing = FaultInjection::new("e", FaultKind::ErrorFrame, 0.5, 0.7);
        let i = issues(&[missing]).join("\n");
        assert!(
            i.contains("faults[0].error = (not set)")
                && i.contains("kind = \"error-frame\" needs error"),
            "{i}"
        );

        let mut pause = FaultInjection::new("p", FaultKind::Pause, 0.5, 0.7);
        pause.service = Some("sensors".into());
        pause.error = Some(FaultErrorClass::BusOff);
        let i = issues(&[pause]).join("\n");
        assert!(
            i.contains("faults[0].error = \"bus-off\"")
                && i.contains(
                    "only with kind = \"error-frame\"; kind = \"pause\" does not use error"
                ),
            "{i}"
        );

        let mut node = error_frame("n", FaultErrorClass::BusOff, 0.5, 0.7);
        node.node = Some(FaultNode::Motor);
        let i = issues(&[node]).join("\n");
        assert!(i.contains("faults[0].node"), "{i}");
    }

    #[test]
    fn an_unknown_error_class_is_named_with_the_known_ones() {
        let base = include_str!("../scenarios/uncooperative-assistive.toml");
        let text = format!(
            "{base}\n[[faults]]\nname = \"e\"\nkind = \"error-frame\"\nerror = \"bus-of\"\nfrom_s = 0.5\nuntil_s = 0.7\n"
        );
        let e = crate::Scenario::from_toml_str(&text, "test")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bus-of"), "{e}");
        assert!(e.contains("error"), "{e}");
        for known in FaultErrorClass::ALL {
            assert!(e.contains(known.name()), "{known:?}: {e}");
        }
        // The valid spelling loads.
        let ok = text.replace("\"bus-of\"", "\"error-passive\"");
        let s = crate::Scenario::from_toml_str(&ok, "test").unwrap();
        assert_eq!(s.faults[0].error, Some(FaultErrorClass::ErrorPassive));
    }

    #[test]
    fn a_hang_takes_a_known_service() {
        let mut hang = FaultInjection::new("h", FaultKind::Hang, 0.5, 0.7);
        let i = issues(std::slice::from_ref(&hang)).join("\n");
        assert!(
            i.contains("faults[0].service = (not set)")
                && i.contains("kind = \"hang\" needs service"),
            "{i}"
        );
        hang.service = Some("nobody".into());
        let i = issues(std::slice::from_ref(&hang)).join("\n");
        assert!(
            i.contains("faults[0].service") && i.contains("nobody"),
            "{i}"
        );
        hang.service = Some("plant".into());
        assert!(issues(&[hang]).is_empty());
    }

    #[test]
    fn error_frames_and_hangs_have_their_own_overlap_rules() {
        let bus_off = error_frame("b", FaultErrorClass::BusOff, 0.5, 0.7);
        // Not a bus-fault configuration: a silence in the same window is fine.
        let mut silence = FaultInjection::new("s", FaultKind::Silence, 0.4, 0.8);
        silence.node = Some(FaultNode::Grip);
        assert!(issues(&[silence, bus_off.clone()]).is_empty());
        // A drop of one id is fine, a drop of every id would drop the error frames.
        let mut drop = FaultInjection::new("d", FaultKind::Drop, 0.6, 0.9);
        drop.probability = Some(1.0);
        drop.ids = vec![0x183];
        assert!(issues(&[bus_off.clone(), drop.clone()]).is_empty());
        drop.ids.clear();
        let i = issues(&[bus_off.clone(), drop.clone()]).join("\n");
        assert!(
            i.contains("faults[1].from_s") && i.contains("would act on that fault's error frames"),
            "{i}"
        );
        // Also when the drop starts at until_s (the end frame is sent there).
        drop.from_s = 0.7;
        let i = issues(&[drop.clone(), bus_off.clone()]).join("\n");
        assert!(i.contains("would act on the error frames (id 0)"), "{i}");
        drop.from_s = 0.71;
        assert!(issues(&[drop, bus_off.clone()]).is_empty());
        // One controller state at a time; back-to-back windows are fine.
        let passive = error_frame("p", FaultErrorClass::ErrorPassive, 0.6, 0.9);
        let i = issues(&[bus_off.clone(), passive]).join("\n");
        assert!(i.contains("one state at a time"), "{i}");
        let passive = error_frame("p", FaultErrorClass::ErrorPassive, 0.7, 0.9);
        assert!(issues(&[bus_off, passive]).is_empty());

        let mut hang = FaultInjection::new("h", FaultKind::Hang, 0.5, 0.7);
        hang.service = Some("sensors".into());
        let mut pause = FaultInjection::new("p", FaultKind::Pause, 0.6, 0.8);
        pause.service = Some("sensors".into());
        let i = issues(&[hang.clone(), pause.clone()]).join("\n");
        assert!(
            i.contains("faults[1].from_s") && i.contains("do not mix"),
            "{i}"
        );
        let mut other = hang.clone();
        other.name = "h2".into();
        assert!(
            issues(&[hang.clone(), other])
                .join("")
                .contains("do not mix")
        );
        pause.service = Some("plant".into());
        assert!(issues(&[hang, pause]).is_empty());
    }

    #[test]
    fn issues_name_the_key_and_read_as_sentences() {
        let mut drop = FaultInjection::new("d", FaultKind::Drop, 1.0, 2.0);
        drop.node = Some(FaultNode::Motor);
        let i = issues(std::slice::from_ref(&drop)).join("\n");
        assert!(
            i.contains(
                "faults[0].node = \"motor\": allowed only with kind = \"silence\", \"babble\" or \"bus-off\"; kind = \"drop\" does not use node"
            ),
            "{i}"
        );
        assert!(
            i.contains(
                "faults[0].probability = (not set): allowed a probability in [0, 1]; kind = \"drop\" needs probability"
            ),
            "{i}"
        );
        // Structured, for `rig inject`'s option names.
        let got = drop.issues();
        assert_eq!(got.len(), 2, "{got:?}");
        assert!(got.iter().any(|g| g.key == "node"
            && g.kind == FaultKind::Drop
            && matches!(&g.problem, FaultProblem::NotUsed { value } if value == "\"motor\"")));
        assert!(
            got.iter().any(
                |g| g.key == "probability" && matches!(g.problem, FaultProblem::Missing { .. })
            )
        );
        let mut pause = FaultInjection::new("p", FaultKind::Pause, 1.0, 2.0);
        let got = pause.issues();
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0].key, "service");
        assert!(
            matches!(&got[0].problem, FaultProblem::Missing { allowed } if allowed.contains("recorder"))
        );
        pause.service = Some("plant".into());
        assert!(pause.issues().is_empty());
        // A negative window start is a range issue of from_s alone (not also of until_s).
        let early = FaultInjection::new("e", FaultKind::Kill, -5.0, 1.0);
        let got = early.issues();
        assert!(got.iter().any(|g| g.key == "from_s"
            && matches!(&g.problem, FaultProblem::OutOfRange { value, allowed } if value == "-5" && allowed.contains("[0, 86400]"))), "{got:?}");
        assert!(!got.iter().any(|g| g.key == "until_s"), "{got:?}");
        let empty = FaultInjection::new("e", FaultKind::Kill, 1.0, 0.0);
        assert!(empty.issues().iter().any(|g| g.key == "until_s"));
    }

    #[test]
    fn can_ids_are_standard_up_to_0x7ff_or_extended_up_to_0x1fffffff_in_ids_and_frame_id() {
        let mut drop = FaultInjection::new("d", FaultKind::Drop, 1.0, 2.0);
        drop.probability = Some(1.0);
        let mut babble = FaultInjection::new("b", FaultKind::Babble, 1.0, 2.0);
        babble.node = Some(FaultNode::Grip);
        babble.rate_hz = Some(100.0);
        for id in [0, 0x183, MAX_STANDARD_ID, 0x9999, MAX_EXTENDED_ID] {
            drop.ids = vec![id];
            babble.frame_id = Some(id);
            assert!(drop.issues().is_empty(), "{id:#x}: {:?}", drop.issues());
            assert!(babble.issues().is_empty(), "{id:#x}: {:?}", babble.issues());
        }
        for id in [MAX_EXTENDED_ID + 1, u32::MAX] {
            drop.ids = vec![0x183, id];
            babble.frame_id = Some(id);
            let want = format!("= {id:#x}: allowed {CAN_ID_RULE}");
            let d = issues(std::slice::from_ref(&drop)).join("\n");
            assert!(d.contains(&format!("faults[0].ids {want}")), "{d}");
            let b = issues(std::slice::from_ref(&babble)).join("\n");
            assert!(b.contains(&format!("faults[0].frame_id {want}")), "{b}");
        }
        drop.ids = (0..17).collect();
        let d = issues(std::slice::from_ref(&drop)).join("\n");
        assert!(
            d.contains("faults[0].ids = 17 ids: allowed at most 16 ids"),
            "{d}"
        );
    }

    #[test]
    fn every_kind_takes_what_the_module_docs_say() {
        assert_eq!(FaultKind::ALL.len(), 12);
        for k in FaultKind::ALL {
            assert!(k.takes("seed"), "{k:?}");
            assert!(!k.takes("bogus"), "{k:?}");
        }
        assert_eq!(
            FaultKind::taking("node"),
            vec![FaultKind::Silence, FaultKind::Babble, FaultKind::BusOff]
        );
        assert_eq!(FaultKind::taking("frame_id"), vec![FaultKind::Babble]);
        for n in FaultNode::ALL {
            let back: FaultNode = toml::Value::String(n.name().into()).try_into().unwrap();
            assert_eq!(back, n);
        }
        for t in FaultTopic::ALL {
            let back: FaultTopic = toml::Value::String(t.name().into()).try_into().unwrap();
            assert_eq!(back, t);
        }
        for k in FaultKind::ALL {
            let back: FaultKind = toml::Value::String(k.name().into()).try_into().unwrap();
            assert_eq!(back, k);
        }
    }

    #[test]
    fn overlaps_and_duplicates_name_the_other_fault() {
        let mut a = FaultInjection::new("a", FaultKind::Silence, 1.0, 2.0);
        a.node = Some(FaultNode::Motor);
        let mut b = a.clone();
        b.from_s = 1.5;
        let i = issues(&[a.clone(), b]).join("\n");
        assert!(
            i.contains("faults[1].name = \"a\": allowed a name unique in the scenario (faults[0] has it too)"),
            "{i}"
        );
        assert!(
            i.contains("no overlap with the window of faults[0] (\"a\", [1, 2) s): the virtual bus holds one bus fault at a time"),
            "{i}"
        );
    }

    #[test]
    fn nodes_own_their_ids() {
        assert_eq!(FaultNode::Motor.ids(), [0x002, 0x182, 0x702]);
        assert_eq!(FaultNode::Steering.ids(), [0x003, 0x183, 0x703]);
    }
}
