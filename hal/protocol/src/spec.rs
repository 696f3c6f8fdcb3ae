//! The message table: ids, DLCs, cycle times and senders, in one place. Every entry must agree
//! with `rig-config/dbc/rig.dbc` (the test `tests/dbc.rs` checks each one).

use embedded_can::StandardId;

/// A node on the rig's bus, with its CANopen node id as discriminant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Node {
    /// The rig PC (1 kHz loop, supervisor).
    Host = 1,
    /// BTN7960 H-bridge driving the AmpFlow motor through the 72:15 belt.
    Motor = 2,
    /// Wheel encoder and TAT200 differential torque sensor.
    Steering = 3,
    /// TAL220 load cell on an HX711 ADC.
    Grip = 4,
}

impl Node {
    /// All nodes, in node-id order.
    pub const ALL: [Node; 4] = [Node::Host, Node::Motor, Node::Steering, Node::Grip];

    /// The CANopen node id (1..=4).
    pub const fn node_id(self) -> u8 {
        self as u8
    }

    /// The node with this CANopen node id.
    pub const fn from_node_id(id: u8) -> Option<Node> {
        match id {
            1 => Some(Node::Host),
            2 => Some(Node::Motor),
            3 => Some(Node::Steering),
            4 => Some(Node::Grip),
            _ => None,
        }
    }

    /// The node's name as in the DBC's `BU_` line.
    pub const fn dbc_name(self) -> &'static str {
        match self {
            Node::Host => "HOST",
            Node::Motor => "MOTOR",
            Node::Steering => "STEERING",
            Node::Grip => "GRIP",
        }
    }
}

/// Which message a [`MessageSpec`] describes (e-stops and heartbeats exist once per node).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// [`crate::EStop`] sent by this node.
    EStop(Node),
    /// [`crate::MotorState`].
    MotorState,
    /// [`crate::SteeringState`].
    SteeringState,
    /// [`crate::GripForce`].
    GripForce,
    /// [`crate::MotorCommand`].
    MotorCommand,
    /// [`crate::Heartbeat`] of this node.
    Heartbeat(Node),
}

/// How a message is scheduled (the DBC's `GenMsgSendType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SendType {
    /// Sent every cycle.
    Cyclic,
    /// Sent every cycle only while its condition holds (e-stop), otherwise silent.
    IfActive,
}

/// One row of the message table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageSpec {
    /// Which message.
    pub kind: MessageKind,
    /// The message's name in the DBC.
    pub name: &'static str,
    /// 11-bit CAN id (also the E2E data id).
    pub id: u16,
    /// Data length in bytes.
    pub dlc: u8,
    /// Nominal cycle in microseconds (the DBC's `RigCycleTimeUs`; `GenMsgCycleTime` is this
    /// rounded up to whole milliseconds).
    pub cycle_us: u32,
    /// Cyclic, or cyclic while active.
    pub send_type: SendType,
    /// The sending node.
    pub sender: Node,
    /// `true` if byte 0 is an E2E CRC and byte 1 bits 0..3 an alive counter.
    pub e2e: bool,
}

impl MessageSpec {
    /// The id as an embedded-can standard id.
    pub const fn standard_id(&self) -> StandardId {
        sid(self.id)
    }

    /// The cycle rounded up to whole milliseconds (the DBC's `GenMsgCycleTime`).
    pub const fn cycle_ms_ceil(&self) -> u32 {
        self.cycle_us.div_ceil(1000)
    }

    /// Worst-case bits on the wire per frame, [`worst_case_frame_bits`].
    pub const fn worst_case_bits(&self) -> u32 {
        worst_case_frame_bits(self.dlc)
    }

    /// Worst-case bus bandwidth of this message when it is sent every cycle, bit/s.
    pub const fn worst_case_bits_per_s(&self) -> f64 {
        self.worst_case_bits() as f64 * 1e6 / self.cycle_us as f64
    }
}

/// Only ever evaluated on the constant ids below (all < 0x800), at compile time.
const fn sid(raw: u16) -> StandardId {
    match StandardId::new(raw) {
        Some(id) => id,
        None => StandardId::MAX,
    }
}

/// The CAN ids. Lower id = higher priority on the bus.
pub mod ids {
    /// E-stops: id = node id (above everything, CANopen leaves 0x001-0x07F unused).
    pub const ESTOP_BASE: u16 = 0x000;
    /// E-stop sent by HOST.
    pub const ESTOP_HOST: u16 = ESTOP_BASE + 1;
    /// E-stop sent by MOTOR.
    pub const ESTOP_MOTOR: u16 = ESTOP_BASE + 2;
    /// E-stop sent by STEERING.
    pub const ESTOP_STEERING: u16 = ESTOP_BASE + 3;
    /// E-stop sent by GRIP.
    pub const ESTOP_GRIP: u16 = ESTOP_BASE + 4;
    /// CANopen TPDO1 base (0x180 + node id).
    pub const TPDO1_BASE: u16 = 0x180;
    /// MotorState, TPDO1 of MOTOR.
    pub const MOTOR_STATE: u16 = TPDO1_BASE + 2;
    /// SteeringState, TPDO1 of STEERING.
    pub const STEERING_STATE: u16 = TPDO1_BASE + 3;
    /// GripForce, TPDO1 of GRIP.
    pub const GRIP_FORCE: u16 = TPDO1_BASE + 4;
    /// CANopen RPDO1 base (0x200 + node id).
    pub const RPDO1_BASE: u16 = 0x200;
    /// MotorCommand, RPDO1 of MOTOR.
    pub const MOTOR_COMMAND: u16 = RPDO1_BASE + 2;
    /// CANopen heartbeat base (0x700 + node id).
    pub const HEARTBEAT_BASE: u16 = 0x700;
    /// Heartbeat of HOST.
    pub const HEARTBEAT_HOST: u16 = HEARTBEAT_BASE + 1;
    /// Heartbeat of MOTOR.
    pub const HEARTBEAT_MOTOR: u16 = HEARTBEAT_BASE + 2;
    /// Heartbeat of STEERING.
    pub const HEARTBEAT_STEERING: u16 = HEARTBEAT_BASE + 3;
    /// Heartbeat of GRIP.
    pub const HEARTBEAT_GRIP: u16 = HEARTBEAT_BASE + 4;
}

/// Cycle of the 1 kHz streams (rig-config `nodes.fast_cycle_s` = 0.001).
pub const FAST_CYCLE_US: u32 = 1_000;
/// Nominal grip cycle: one frame per HX711 conversion at 80 Hz (`sensors.grip_rate_hz`).
pub const GRIP_CYCLE_US: u32 = 12_500;
/// Heartbeat cycle (rig-config `nodes.heartbeat_cycle_s` = 0.1).
pub const HEARTBEAT_CYCLE_US: u32 = 100_000;
/// Repeat cycle of an e-stop frame while the stop condition lasts.
pub const ESTOP_REPEAT_US: u32 = 10_000;
/// The motor node clears a latched e-stop only after this long without any e-stop frame.
pub const ESTOP_QUIET_US: u32 = 100_000;

const fn estop(node: Node, name: &'static str) -> MessageSpec {
    MessageSpec {
        kind: MessageKind::EStop(node),
        name,
        id: ids::ESTOP_BASE + node as u16,
        dlc: 4,
        cycle_us: ESTOP_REPEAT_US,
        send_type: SendType::IfActive,
        sender: node,
        e2e: true,
    }
}

const fn heartbeat(node: Node, name: &'static str) -> MessageSpec {
    MessageSpec {
        kind: MessageKind::Heartbeat(node),
        name,
        id: ids::HEARTBEAT_BASE + node as u16,
        dlc: 7,
        cycle_us: HEARTBEAT_CYCLE_US,
        send_type: SendType::Cyclic,
        sender: node,
        e2e: false,
    }
}

/// E-stop of HOST.
pub const ESTOP_HOST: MessageSpec = estop(Node::Host, "EStop_Host");
/// E-stop of MOTOR.
pub const ESTOP_MOTOR: MessageSpec = estop(Node::Motor, "EStop_Motor");
/// E-stop of STEERING.
pub const ESTOP_STEERING: MessageSpec = estop(Node::Steering, "EStop_Steering");
/// E-stop of GRIP.
pub const ESTOP_GRIP: MessageSpec = estop(Node::Grip, "EStop_Grip");
/// MotorState, MOTOR -> HOST, 1 kHz.
pub const MOTOR_STATE: MessageSpec = MessageSpec {
    kind: MessageKind::MotorState,
    name: "MotorState",
    id: ids::MOTOR_STATE,
    dlc: 8,
    cycle_us: FAST_CYCLE_US,
    send_type: SendType::Cyclic,
    sender: Node::Motor,
    e2e: true,
};
/// SteeringState, STEERING -> HOST, 1 kHz.
pub const STEERING_STATE: MessageSpec = MessageSpec {
    kind: MessageKind::SteeringState,
    name: "SteeringState",
    id: ids::STEERING_STATE,
    dlc: 8,
    cycle_us: FAST_CYCLE_US,
    send_type: SendType::Cyclic,
    sender: Node::Steering,
    e2e: true,
};
/// GripForce, GRIP -> HOST, 80 Hz.
pub const GRIP_FORCE: MessageSpec = MessageSpec {
    kind: MessageKind::GripForce,
    name: "GripForce",
    id: ids::GRIP_FORCE,
    dlc: 8,
    cycle_us: GRIP_CYCLE_US,
    send_type: SendType::Cyclic,
    sender: Node::Grip,
    e2e: true,
};
/// MotorCommand, HOST -> MOTOR, 1 kHz.
pub const MOTOR_COMMAND: MessageSpec = MessageSpec {
    kind: MessageKind::MotorCommand,
    name: "MotorCommand",
    id: ids::MOTOR_COMMAND,
    dlc: 4,
    cycle_us: FAST_CYCLE_US,
    send_type: SendType::Cyclic,
    sender: Node::Host,
    e2e: true,
};
/// Heartbeat of HOST.
pub const HEARTBEAT_HOST: MessageSpec = heartbeat(Node::Host, "Heartbeat_Host");
/// Heartbeat of MOTOR.
pub const HEARTBEAT_MOTOR: MessageSpec = heartbeat(Node::Motor, "Heartbeat_Motor");
/// Heartbeat of STEERING.
pub const HEARTBEAT_STEERING: MessageSpec = heartbeat(Node::Steering, "Heartbeat_Steering");
/// Heartbeat of GRIP.
pub const HEARTBEAT_GRIP: MessageSpec = heartbeat(Node::Grip, "Heartbeat_Grip");

/// Every message of the protocol, in id (= priority) order.
pub const MESSAGES: [MessageSpec; 12] = [
    ESTOP_HOST,
    ESTOP_MOTOR,
    ESTOP_STEERING,
    ESTOP_GRIP,
    MOTOR_STATE,
    STEERING_STATE,
    GRIP_FORCE,
    MOTOR_COMMAND,
    HEARTBEAT_HOST,
    HEARTBEAT_MOTOR,
    HEARTBEAT_STEERING,
    HEARTBEAT_GRIP,
];

/// The data ids (= CAN ids) of every E2E-protected message, for [`crate::e2e::Checker`]'s
/// misrouting detection.
pub const E2E_DATA_IDS: [u16; 8] = [
    ids::ESTOP_HOST,
    ids::ESTOP_MOTOR,
    ids::ESTOP_STEERING,
    ids::ESTOP_GRIP,
    ids::MOTOR_STATE,
    ids::STEERING_STATE,
    ids::GRIP_FORCE,
    ids::MOTOR_COMMAND,
];

/// The row of [`MESSAGES`] with this 11-bit id.
pub fn spec_for_id(id: u16) -> Option<&'static MessageSpec> {
    MESSAGES.iter().find(|m| m.id == id)
}

/// The e-stop row of a node.
pub const fn estop_spec(node: Node) -> &'static MessageSpec {
    match node {
        Node::Host => &ESTOP_HOST,
        Node::Motor => &ESTOP_MOTOR,
        Node::Steering => &ESTOP_STEERING,
        Node::Grip => &ESTOP_GRIP,
    }
}

/// The heartbeat row of a node.
pub const fn heartbeat_spec(node: Node) -> &'static MessageSpec {
    match node {
        Node::Host => &HEARTBEAT_HOST,
        Node::Motor => &HEARTBEAT_MOTOR,
        Node::Steering => &HEARTBEAT_STEERING,
        Node::Grip => &HEARTBEAT_GRIP,
    }
}

/// `true` for the e-stop ids 0x001..=0x004. A motor node latches its e-stop on any frame with
/// such an id, whatever its content (fail-safe).
pub const fn is_estop_id(id: u16) -> bool {
    id > ids::ESTOP_BASE && id <= ids::ESTOP_GRIP
}

/// Worst-case length on the wire of a classic CAN data frame with an 11-bit id and `dlc` data
/// bytes, including bit stuffing, the 3-bit interframe space and no error frames:
/// `55 + 10 * dlc` bits (Davis et al. 2007; can-utils `canframelen`). 135 bits for 8 bytes.
pub const fn worst_case_frame_bits(dlc: u8) -> u32 {
    55 + 10 * dlc as u32
}
