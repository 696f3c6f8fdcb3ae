//! The recorded streams: every contract topic, with a fixed id.

use rig_contract::{
    FAULT, Fault, IMPEDANCE, ImpedanceCommand, LOOP_TIMING, LoopTiming, MOTOR_REQUEST,
    MOTOR_STATUS, MotorCommandRequest, MotorStatus, RIG_STATE, RigState, SAFETY_COMMAND,
    SAFETY_STATE, SENSOR_SAMPLE, SERVICE_STATUS, STEP_DONE, STEP_REQUEST, SafetyCommand,
    SafetyState, SensorSample, ServiceStatus, StepDone, StepRequest, Topic,
};

use crate::format::{FieldInfo, StreamInfo};
use crate::schema::Fields;

/// A stream's id in a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum StreamId {
    /// `rig/sensors/sample`.
    SensorSample = 0,
    /// `rig/motor/request`.
    MotorRequest = 1,
    /// `rig/motor/status`.
    MotorStatus = 2,
    /// `rig/plant/state`.
    RigState = 3,
    /// `rig/plant/timing`.
    LoopTiming = 4,
    /// `rig/modulator/impedance`.
    Impedance = 5,
    /// `rig/service/status`.
    ServiceStatus = 6,
    /// `rig/lockstep/request`.
    StepRequest = 7,
    /// `rig/lockstep/done`.
    StepDone = 8,
    /// `rig/safety/fault`.
    Fault = 9,
    /// `rig/safety/command`.
    SafetyCommand = 10,
    /// `rig/motor/safety` (recordings made before it existed lack it: their header does
    /// not list it, and every reader goes by the header).
    SafetyState = 11,
}

impl StreamId {
    /// Every stream, in id order (the order the recorder drains them in each step).
    pub const ALL: [StreamId; 12] = [
        StreamId::SensorSample,
        StreamId::MotorRequest,
        StreamId::MotorStatus,
        StreamId::RigState,
        StreamId::LoopTiming,
        StreamId::Impedance,
        StreamId::ServiceStatus,
        StreamId::StepRequest,
        StreamId::StepDone,
        StreamId::Fault,
        StreamId::SafetyCommand,
        StreamId::SafetyState,
    ];

    /// From an id.
    pub fn from_id(id: u8) -> Option<Self> {
        Self::ALL.get(usize::from(id)).copied()
    }

    /// The topic's name.
    pub fn topic(self) -> &'static str {
        match self {
            StreamId::SensorSample => SENSOR_SAMPLE.spec.name,
            StreamId::MotorRequest => MOTOR_REQUEST.spec.name,
            StreamId::MotorStatus => MOTOR_STATUS.spec.name,
            StreamId::RigState => RIG_STATE.spec.name,
            StreamId::LoopTiming => LOOP_TIMING.spec.name,
            StreamId::Impedance => IMPEDANCE.spec.name,
            StreamId::ServiceStatus => SERVICE_STATUS.spec.name,
            StreamId::StepRequest => STEP_REQUEST.spec.name,
            StreamId::StepDone => STEP_DONE.spec.name,
            StreamId::Fault => FAULT.spec.name,
            StreamId::SafetyCommand => SAFETY_COMMAND.spec.name,
            StreamId::SafetyState => SAFETY_STATE.spec.name,
        }
    }

    /// The short name: CSV file stem (`rig_state` → `rig_state.csv`) and MCAP channel.
    pub fn short_name(self) -> &'static str {
        match self {
            StreamId::SensorSample => "sensor_sample",
            StreamId::MotorRequest => "motor_request",
            StreamId::MotorStatus => "motor_status",
            StreamId::RigState => "rig_state",
            StreamId::LoopTiming => "loop_timing",
            StreamId::Impedance => "impedance",
            StreamId::ServiceStatus => "service_status",
            StreamId::StepRequest => "step_request",
            StreamId::StepDone => "step_done",
            StreamId::Fault => "fault",
            StreamId::SafetyCommand => "safety_command",
            StreamId::SafetyState => "safety_state",
        }
    }

    /// The schema.
    pub fn info(self) -> StreamInfo {
        fn info<T: Fields>(id: StreamId, _t: Topic<T>) -> StreamInfo {
            StreamInfo {
                id: id as u8,
                topic: id.topic().into(),
                type_name: T::TYPE_NAME.into(),
                fields: T::schema()
                    .into_iter()
                    .map(|(name, kind)| FieldInfo {
                        name: name.into(),
                        kind,
                    })
                    .collect(),
            }
        }
        match self {
            StreamId::SensorSample => info::<SensorSample>(self, SENSOR_SAMPLE),
            StreamId::MotorRequest => info::<MotorCommandRequest>(self, MOTOR_REQUEST),
            StreamId::MotorStatus => info::<MotorStatus>(self, MOTOR_STATUS),
            StreamId::RigState => info::<RigState>(self, RIG_STATE),
            StreamId::LoopTiming => info::<LoopTiming>(self, LOOP_TIMING),
            StreamId::Impedance => info::<ImpedanceCommand>(self, IMPEDANCE),
            StreamId::ServiceStatus => info::<ServiceStatus>(self, SERVICE_STATUS),
            StreamId::StepRequest => info::<StepRequest>(self, STEP_REQUEST),
            StreamId::StepDone => info::<StepDone>(self, STEP_DONE),
            StreamId::Fault => info::<Fault>(self, FAULT),
            StreamId::SafetyCommand => info::<SafetyCommand>(self, SAFETY_COMMAND),
            StreamId::SafetyState => info::<SafetyState>(self, SAFETY_STATE),
        }
    }

    /// The field whose value tells one writer of the stream from another (topics with many
    /// writers: heartbeats, lock-step answers), for the sequence-number check.
    pub fn publisher_field(self) -> Option<&'static str> {
        match self {
            StreamId::ServiceStatus | StreamId::StepDone => Some("service"),
            StreamId::Fault => Some("source"),
            _ => None,
        }
    }

    /// Whether `seq` numbers messages of the stream one by one (the lock-step requests
    /// carry the step index instead, the same for every phase of a step).
    pub fn seq_counts_messages(self) -> bool {
        self != StreamId::StepRequest
    }
}

/// Every stream's schema.
pub fn all_streams() -> Vec<StreamInfo> {
    StreamId::ALL.iter().map(|s| s.info()).collect()
}

/// A message type and its stream.
pub trait Recorded: Fields + rig_contract::ipc::Stamped {
    /// The stream.
    const STREAM: StreamId;
}

macro_rules! recorded {
    ($($t:ty => $s:ident),* $(,)?) => {$(
        impl Recorded for $t {
            const STREAM: StreamId = StreamId::$s;
        }
    )*};
}

recorded!(
    SensorSample => SensorSample,
    MotorCommandRequest => MotorRequest,
    MotorStatus => MotorStatus,
    RigState => RigState,
    LoopTiming => LoopTiming,
    ImpedanceCommand => Impedance,
    ServiceStatus => ServiceStatus,
    StepRequest => StepRequest,
    StepDone => StepDone,
    Fault => Fault,
    SafetyCommand => SafetyCommand,
    SafetyState => SafetyState,
);
