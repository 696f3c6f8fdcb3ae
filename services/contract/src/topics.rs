//! The rig's topics: name and QoS of every iceoryx2 service, in one table. The creator of a
//! service fixes its QoS and openers only state minimums, so every process creates and opens
//! them through [`crate::ipc`] with these specs and no process can create one differently.

use crate::messages::*;
use crate::safety::{Fault, SafetyCommand};
use std::marker::PhantomData;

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

/// `sensors` → `plant`: decoded sensor frames, 1 kHz. Two publishers: the owner and a
/// fault injector's rogue writer (`[[faults]] kind = "topic-value"`, `rig inject`); readers
/// count losses per publisher.
pub const SENSOR_SAMPLE: Topic<SensorSample> = Topic::new(TopicSpec {
    max_publishers: 2,
    ..data("rig/sensors/sample", 20)
});
/// `plant` → `motor-driver`: the loop's motor request, 1 kHz.
pub const MOTOR_REQUEST: Topic<MotorCommandRequest> = Topic::new(data("rig/motor/request", 20));
/// `motor-driver` → `plant`, supervisor: the motor node's state, 1 kHz.
pub const MOTOR_STATUS: Topic<MotorStatus> = Topic::new(data("rig/motor/status", 20));
/// `motor-driver` → supervisor, `rig status`, recorder: the safe-state latch and the motor
/// node's safety state, on change and periodically; the last value is kept for late readers.
pub const SAFETY_STATE: Topic<SafetyState> = Topic::new(data("rig/motor/safety", 1000));
/// `plant` → `modulator`, supervisor, recorder: the rig's state, 1 kHz.
pub const RIG_STATE: Topic<RigState> = Topic::new(data("rig/plant/state", 20));
/// `plant` → supervisor: loop timing, 10 Hz.
pub const LOOP_TIMING: Topic<LoopTiming> = Topic::new(data("rig/plant/timing", 1000));
/// `modulator` → `plant`: impedance gains and intent, at the modulator's rate.
/// Two publishers, as [`SENSOR_SAMPLE`]: the owner and a fault injector.
pub const IMPEDANCE: Topic<ImpedanceCommand> = Topic::new(TopicSpec {
    max_publishers: 2,
    ..data("rig/modulator/impedance", 100)
});
/// Every service → supervisor: heartbeats, 10 Hz; many publishers.
pub const SERVICE_STATUS: Topic<ServiceStatus> = Topic::new(TopicSpec {
    name: "rig/service/status",
    history: 0,
    subscriber_buffer: 256,
    max_publishers: 16,
    max_subscribers: 8,
    deadline_ns: 0,
});
/// Lock-step runner → recorder: every step request of every phase, as a log (published
/// without waking anyone; the services wait on their phase's [`STEP_REQUEST_BY_PHASE`]).
pub const STEP_REQUEST: Topic<StepRequest> = Topic::new(TopicSpec {
    name: "rig/lockstep/request",
    history: 0,
    subscriber_buffer: 16,
    max_publishers: 1,
    max_subscribers: 16,
    deadline_ns: 0,
});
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

/// Every service → lock-step runner: the phase is done; many publishers.
pub const STEP_DONE: Topic<StepDone> = Topic::new(TopicSpec {
    name: "rig/lockstep/done",
    history: 0,
    subscriber_buffer: 64,
    max_publishers: 16,
    max_subscribers: 4,
    deadline_ns: 0,
});

/// Every service → motor-driver (its safe-state latch), supervisor, `rig status`: detected
/// faults, edge-triggered; many publishers. A late joiner gets each publisher's last few.
pub const FAULT: Topic<Fault> = Topic::new(TopicSpec {
    name: "rig/safety/fault",
    history: 8,
    subscriber_buffer: 256,
    max_publishers: 16,
    max_subscribers: 8,
    deadline_ns: 0,
});
/// `rig reset` / `rig estop` → motor-driver: the operator's safety commands.
pub const SAFETY_COMMAND: Topic<SafetyCommand> = Topic::new(TopicSpec {
    name: "rig/safety/command",
    history: 0,
    subscriber_buffer: 16,
    max_publishers: 4,
    max_subscribers: 4,
    deadline_ns: 0,
});

/// `rig up` → `rig estop`, `rig inject`, `rig reset`, `rig status`: what the running rig runs
/// on (its bus, configuration, scenario, clock, hardware flag, the supervisor's pid).
/// Published once before any service starts; the last one is kept (history 1) for the
/// commands that join later. One writer; a small buffer (the message is about 17 KiB).
pub const RIG_INFO: Topic<RigInfo> = Topic::new(TopicSpec {
    name: "rig/supervisor/info",
    history: 1,
    subscriber_buffer: 2,
    max_publishers: 1,
    max_subscribers: 16,
    deadline_ns: 0,
});
/// `rig up` → `rig status`, monitors: the supervisor's fault board (active faults, the
/// latch as the supervisor knows it, every service's health), on change and periodically;
/// the last one is kept (history 1).
pub const SUPERVISOR_BOARD: Topic<SupervisorBoard> = Topic::new(TopicSpec {
    name: "rig/supervisor/board",
    history: 1,
    subscriber_buffer: 64,
    max_publishers: 1,
    max_subscribers: 16,
    deadline_ns: 0,
});

/// Every topic's spec (for `rig status`, the recorder, and the test that names are unique).
pub const ALL_TOPICS: [TopicSpec; 14] = [
    SENSOR_SAMPLE.spec,
    MOTOR_REQUEST.spec,
    MOTOR_STATUS.spec,
    SAFETY_STATE.spec,
    RIG_STATE.spec,
    LOOP_TIMING.spec,
    IMPEDANCE.spec,
    SERVICE_STATUS.spec,
    STEP_REQUEST.spec,
    STEP_DONE.spec,
    FAULT.spec,
    SAFETY_COMMAND.spec,
    RIG_INFO.spec,
    SUPERVISOR_BOARD.spec,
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
}
