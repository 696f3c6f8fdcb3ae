//! The rig's topics: name and QoS of every iceoryx2 service, in one table: the message
//! registry (`registry!`, [`crate::registry`]). One entry per topic: its message type, its
//! spec, its role and, for a recorded topic, its stream. The creator of a service fixes its
//! QoS and openers only state minimums, so every process creates and opens them through
//! [`crate::ipc`] with these specs and no process can create one differently.

use crate::fields::Fields;
use crate::messages::*;
use crate::registry::{StreamRole, TopicRole};
use crate::safety::{Fault, SafetyCommand};
use crate::stamp::Stamped;
use rig_core::ServiceId;
use std::marker::PhantomData;

/// The topics a service must publish while the rig runs ([`TopicRole::watched_owner`]):
/// (owner, topic name), in the registry's order.
pub fn watched_topics() -> impl Iterator<Item = (ServiceId, &'static str)> {
    TOPIC_ROLES
        .iter()
        .filter_map(|(spec, role)| role.watched_owner.map(|owner| (owner, spec.name)))
}

/// A message type published on a topic of the registry.
pub trait Message: Stamped {
    /// Its topic.
    const TOPIC: Topic<Self>;
    /// What the rig does with the topic.
    const ROLE: TopicRole;
    /// The check on receipt (the type's `validate`; `Ok` for types without one).
    fn check(&self) -> Result<(), InvalidMessage>;
}

/// A message type that is recorded: its stream, and its fields.
pub trait Recorded: Message + Fields {
    /// The stream.
    const STREAM: StreamId;
}

/// Something done once per recorded type ([`for_each_stream`](for_each_stream)).
pub trait StreamVisitor {
    /// Called with every recorded type, in stream-id order.
    fn visit<T: Recorded>(&mut self);
}

/// Name and QoS of one publish-subscribe topic (and of the event service paired with it,
/// which wakes the topic's readers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicSpec {
    /// Service name under the rig's domain, e.g. `rig/sensors/sample`.
    pub name: &'static str,
    /// Samples a late-joining subscriber receives on connect.
    pub history: usize,
    /// Samples a subscriber buffers before the oldest are overwritten (safe overflow): the
    /// recorder must keep up within this many samples.
    pub subscriber_buffer: usize,
    /// Publishers allowed (1 for every data topic: one writer per topic).
    pub max_publishers: usize,
    /// Subscribers allowed.
    pub max_subscribers: usize,
    /// A reader that sees nothing for this long treats the writer as silent (deadline of the
    /// paired event service), ns; 0 = no deadline.
    pub deadline_ns: u64,
}

/// A typed topic.
#[derive(Debug)]
pub struct Topic<T> {
    /// Name and QoS.
    pub spec: TopicSpec,
    _t: PhantomData<fn() -> T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    const fn new(spec: TopicSpec) -> Self {
        Self {
            spec,
            _t: PhantomData,
        }
    }
}

const fn data(name: &'static str, deadline_ms: u64) -> TopicSpec {
    TopicSpec {
        name,
        history: 1,
        subscriber_buffer: 1024,
        max_publishers: 1,
        max_subscribers: 16,
        deadline_ns: deadline_ms * 1_000_000,
    }
}

registry! {
    /// `sensors` → `plant`: decoded sensor frames, 1 kHz. Two publishers: the owner and a
    /// fault injector's rogue writer (`[[faults]] kind = "topic-value"`, `rig inject`); readers
    /// count losses per publisher.
    SENSOR_SAMPLE: SensorSample {
        spec: TopicSpec {
            max_publishers: 2,
            ..data("rig/sensors/sample", 20)
        },
        role: TopicRole {
            watched_owner: Some(ServiceId::Sensors),
            inject: Some("sensor-sample"),
        },
        check: validate,
        stream: SensorSample = 0, StreamRole {
            stop_drain: true,
            ..StreamRole::named("sensor_sample")
        },
    }
    /// `plant` → `motor-driver`: the loop's motor request, 1 kHz.
    MOTOR_REQUEST: MotorCommandRequest {
        spec: data("rig/motor/request", 20),
        check: validate,
        stream: MotorRequest = 1, StreamRole {
            stop_drain: true,
            ..StreamRole::named("motor_request")
        },
    }
    /// `motor-driver` → `plant`, supervisor: the motor node's state, 1 kHz.
    MOTOR_STATUS: MotorStatus {
        spec: data("rig/motor/status", 20),
        role: TopicRole {
            watched_owner: Some(ServiceId::MotorDriver),
            ..TopicRole::NONE
        },
        stream: MotorStatus = 2, StreamRole {
            stop_drain: true,
            ..StreamRole::named("motor_status")
        },
    }
    /// `plant` → `modulator`, supervisor, recorder: the rig's state, 1 kHz.
    RIG_STATE: RigState {
        spec: data("rig/plant/state", 20),
        role: TopicRole {
            watched_owner: Some(ServiceId::Plant),
            ..TopicRole::NONE
        },
        stream: RigState = 3, StreamRole {
            stop_drain: true,
            ..StreamRole::named("rig_state")
        },
    }
    /// `plant` → supervisor: loop timing, 10 Hz.
    LOOP_TIMING: LoopTiming {
        spec: data("rig/plant/timing", 1000),
        stream: LoopTiming = 4, StreamRole::named("loop_timing"),
    }
    /// `modulator` → `plant`: impedance gains and intent, at the modulator's rate.
    /// Two publishers, as [`SENSOR_SAMPLE`]: the owner and a fault injector.
    IMPEDANCE: ImpedanceCommand {
        spec: TopicSpec {
            max_publishers: 2,
            ..data("rig/modulator/impedance", 100)
        },
        role: TopicRole {
            watched_owner: Some(ServiceId::Modulator),
            inject: Some("impedance"),
        },
        check: validate,
        stream: Impedance = 5, StreamRole::named("impedance"),
    }
    /// Every service → supervisor: heartbeats, 10 Hz; many publishers.
    SERVICE_STATUS: ServiceStatus {
        spec: TopicSpec {
            name: "rig/service/status",
            history: 0,
            subscriber_buffer: 256,
            max_publishers: 16,
            max_subscribers: 8,
            deadline_ns: 0,
        },
        stream: ServiceStatus = 6, StreamRole {
            publisher_field: Some("service"),
            ..StreamRole::named("service_status")
        },
    }
    /// Lock-step runner → recorder: every step request of every phase, as a log (published
    /// without waking anyone; the services wait on their phase's [`STEP_REQUEST_BY_PHASE`]).
    STEP_REQUEST: StepRequest {
        spec: TopicSpec {
            name: "rig/lockstep/request",
            history: 0,
            subscriber_buffer: 16,
            max_publishers: 1,
            max_subscribers: 16,
            deadline_ns: 0,
        },
        stream: StepRequest = 7, StreamRole {
            seq_counts_messages: false,
            ..StreamRole::named("step_request")
        },
    }
    /// Every service → lock-step runner: the phase is done; many publishers.
    STEP_DONE: StepDone {
        spec: TopicSpec {
            name: "rig/lockstep/done",
            history: 0,
            subscriber_buffer: 64,
            max_publishers: 16,
            max_subscribers: 4,
            deadline_ns: 0,
        },
        stream: StepDone = 8, StreamRole {
            publisher_field: Some("service"),
            ..StreamRole::named("step_done")
        },
    }
    /// Every service → motor-driver (its safe-state latch), supervisor, `rig status`: detected
    /// faults, edge-triggered; many publishers. A late joiner gets each publisher's last few.
    FAULT: Fault {
        spec: TopicSpec {
            name: "rig/safety/fault",
            history: 8,
            subscriber_buffer: 256,
            max_publishers: 16,
            max_subscribers: 8,
            deadline_ns: 0,
        },
        stream: Fault = 9, StreamRole {
            publisher_field: Some("source"),
            ..StreamRole::named("fault")
        },
    }
    /// `rig reset` / `rig estop` → motor-driver: the operator's safety commands.
    SAFETY_COMMAND: SafetyCommand {
        spec: TopicSpec {
            name: "rig/safety/command",
            history: 0,
            subscriber_buffer: 16,
            max_publishers: 4,
            max_subscribers: 4,
            deadline_ns: 0,
        },
        stream: SafetyCommand = 10, StreamRole::named("safety_command"),
    }
    /// `motor-driver` → supervisor, `rig status`, recorder: the safe-state latch and the motor
    /// node's safety state, on change and periodically; the last value is kept for late readers.
    /// Recorded as stream 11: recordings made before it existed lack it (their header does not
    /// list it, and every reader goes by the header).
    SAFETY_STATE: SafetyState {
        spec: data("rig/motor/safety", 1000),
        stream: SafetyState = 11, StreamRole::named("safety_state"),
    }
    /// `plant` → `modulator`, `rig-emu`, recorder, display: the chapter-3 world (vehicle pose,
    /// course position, θ_A and θ̂_H, the next obstacle with what the run plan asks there),
    /// 1 kHz, only in a study run (a scenario with `[study]`). The emulator's simulated
    /// participant reads it as a person reads the display: in lock-step the state of the
    /// previous step (phase 0 runs before the plant's phase 2).
    WORLD_STATE: WorldState {
        spec: data("rig/world/state", 20),
        check: validate,
        stream: WorldState = 12, StreamRole {
            stop_drain: true,
            ..StreamRole::named("world_state")
        },
    }
    /// `rig up` → `rig estop`, `rig inject`, `rig reset`, `rig status`: what the running rig runs
    /// on (its bus, configuration, scenario, clock, hardware flag, the supervisor's pid).
    /// Published once before any service starts; the last one is kept (history 1) for the
    /// commands that join later. One writer; a small buffer (the message is about 17 KiB).
    /// Not recorded.
    RIG_INFO: RigInfo {
        spec: TopicSpec {
            name: "rig/supervisor/info",
            history: 1,
            subscriber_buffer: 2,
            max_publishers: 1,
            max_subscribers: 16,
            deadline_ns: 0,
        },
    }
    /// `rig up` → `rig status`, monitors: the supervisor's fault board (active faults, the
    /// latch as the supervisor knows it, every service's health), on change and periodically;
    /// the last one is kept (history 1). Not recorded.
    SUPERVISOR_BOARD: SupervisorBoard {
        spec: TopicSpec {
            name: "rig/supervisor/board",
            history: 1,
            subscriber_buffer: 64,
            max_publishers: 1,
            max_subscribers: 16,
            deadline_ns: 0,
        },
    }
}

/// The most lock-step phases a run can have.
pub const MAX_LOCKSTEP_PHASES: usize = 8;

const fn phase_request(name: &'static str) -> Topic<StepRequest> {
    Topic::new(TopicSpec {
        name,
        history: 0,
        subscriber_buffer: 16,
        max_publishers: 1,
        max_subscribers: 4,
        deadline_ns: 0,
    })
}

/// Lock-step runner → the services of one phase: run this phase of one step. One topic per
/// phase, so a request wakes only the services that run it (one topic for all woke all five
/// services for every phase: 25 wake-ups a step instead of 5).
pub const STEP_REQUEST_BY_PHASE: [Topic<StepRequest>; MAX_LOCKSTEP_PHASES] = [
    phase_request("rig/lockstep/request/0"),
    phase_request("rig/lockstep/request/1"),
    phase_request("rig/lockstep/request/2"),
    phase_request("rig/lockstep/request/3"),
    phase_request("rig/lockstep/request/4"),
    phase_request("rig/lockstep/request/5"),
    phase_request("rig/lockstep/request/6"),
    phase_request("rig/lockstep/request/7"),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_names_are_unique_and_under_rig() {
        let mut names: Vec<_> = ALL_TOPICS
            .iter()
            .chain(STEP_REQUEST_BY_PHASE.iter().map(|t| &t.spec))
            .map(|t| t.name)
            .collect();
        assert!(names.iter().all(|n| n.starts_with("rig/")));
        names.sort();
        let n = names.len();
        names.dedup();
        assert_eq!(names.len(), n);
    }

    /// Every recorded type, checked against its registry entry.
    struct Check(Vec<StreamId>);
    impl crate::topics::StreamVisitor for Check {
        fn visit<T: crate::topics::Recorded>(&mut self) {
            let id = T::STREAM;
            assert_eq!(id.topic(), T::TOPIC.spec.name);
            assert_eq!(id.type_name(), T::TYPE_NAME);
            assert_eq!(id.schema(), T::schema());
            let names: Vec<_> = T::schema().into_iter().map(|(n, _)| n).collect();
            if let Some(f) = id.publisher_field() {
                assert!(names.contains(&f), "{}: {f}", T::TYPE_NAME);
            }
            let mut sorted = names.clone();
            sorted.sort_unstable();
            sorted.dedup();
            assert_eq!(
                sorted.len(),
                names.len(),
                "{}: a field name twice",
                T::TYPE_NAME
            );
            assert_eq!(&names[..2], ["seq", "t_ns"], "{}", T::TYPE_NAME);
            self.0.push(id);
        }
    }

    #[test]
    fn every_stream_is_its_registry_entry_s_type_and_topic_in_id_order() {
        let mut c = Check(Vec::new());
        for_each_stream(&mut c);
        assert_eq!(c.0, StreamId::ALL);
        for (i, id) in StreamId::ALL.iter().enumerate() {
            assert_eq!(StreamId::from_id(i as u8), Some(*id));
        }
        assert_eq!(StreamId::from_id(StreamId::ALL.len() as u8), None);
        let mut short: Vec<_> = StreamId::ALL.iter().map(|s| s.short_name()).collect();
        short.sort_unstable();
        short.dedup();
        assert_eq!(short.len(), StreamId::ALL.len());
    }

    /// The injectable topics (`rig_config::faults::FaultTopic`, which cannot see the
    /// contract) against the registry's `TopicRole::inject`.
    type Schema = Vec<(&'static str, crate::fields::Kind)>;
    struct Injectable(Vec<(&'static str, &'static str, Schema)>);
    impl crate::topics::StreamVisitor for Injectable {
        fn visit<T: crate::topics::Recorded>(&mut self) {
            if let Some(name) = T::ROLE.inject {
                self.0.push((name, T::TOPIC.spec.name, T::schema()));
            }
        }
    }

    #[test]
    fn every_fault_topic_is_one_injectable_registry_entry_with_its_f64_fields() {
        use rig_config::faults::FaultTopic;
        let mut inj = Injectable(Vec::new());
        for_each_stream(&mut inj);
        for ft in FaultTopic::ALL {
            let entries: Vec<_> = inj.0.iter().filter(|(n, _, _)| *n == ft.name()).collect();
            assert_eq!(entries.len(), 1, "{}: one registry entry", ft.name());
            let (_, topic, schema) = entries[0];
            for field in ft.fields() {
                assert!(
                    schema.contains(&(*field, crate::fields::Kind::F64)),
                    "{}: {field} is no f64 field of {topic}",
                    ft.name()
                );
            }
        }
        for (name, topic, _) in &inj.0 {
            assert!(
                FaultTopic::ALL.iter().any(|t| t.name() == *name),
                "{topic}: inject {name:?} is no FaultTopic"
            );
        }
    }
}
