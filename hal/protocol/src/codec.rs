//! One struct per message, with SI-unit fields, and its codec.
//!
//! Encoding never fails and never panics: physical values are divided by the signal's factor,
//! rounded to the nearest raw value (ties away from zero; not truncated) and saturated to the
//! signal's raw range as written in the DBC; NaN encodes as raw 0. Decoding checks, in this
//! order, the id, the DLC, the E2E CRC and counter (protected messages), then every signal's
//! raw range and enum value, and names the message and signal in its [`DecodeError`].

use crate::e2e::{self, AliveCounter};
use crate::spec::{self, MessageKind, MessageSpec, Node};
use embedded_can::{Frame, Id, StandardId};

/// A classic CAN data frame as the codecs produce it: 11-bit id, DLC 0..=8, data padded with
/// zeros beyond the DLC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RawFrame {
    /// The frame's id.
    pub id: StandardId,
    /// Data length, 0..=8.
    pub dlc: u8,
    /// Data; bytes at and beyond `dlc` are zero.
    pub data: [u8; 8],
}

impl RawFrame {
    /// The first `dlc` bytes.
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.dlc.min(8))]
    }

    /// The 11-bit id as an integer.
    pub fn raw_id(&self) -> u16 {
        self.id.as_raw()
    }

    /// Converts to any embedded-can frame type (socketcan's `CanFrame`, ...).
    pub fn to_frame<F: Frame>(&self) -> Option<F> {
        F::new(self.id, self.payload())
    }

    /// From any embedded-can frame; `None` for extended-id or remote frames.
    pub fn from_frame<F: Frame>(frame: &F) -> Option<RawFrame> {
        let Id::Standard(id) = frame.id() else {
            return None;
        };
        if frame.is_remote_frame() || frame.data().len() > 8 {
            return None;
        }
        let mut data = [0u8; 8];
        data[..frame.data().len()].copy_from_slice(frame.data());
        Some(RawFrame {
            id,
            dlc: frame.data().len() as u8,
            data,
        })
    }
}

/// Why a frame could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// No message of the protocol has this id.
    #[error("unknown CAN id {id:#05x}{}", if *extended { " (extended)" } else { "" })]
    UnknownId {
        /// The frame's id.
        id: u32,
        /// `true` for a 29-bit id.
        extended: bool,
    },
    /// The frame was handed to the decoder of another message.
    #[error("{message}: CAN id {id:#05x}{} is not this message's id", if *extended { " (extended)" } else { "" })]
    WrongId {
        /// The decoder's message.
        message: &'static str,
        /// The frame's id.
        id: u32,
        /// `true` for a 29-bit id.
        extended: bool,
    },
    /// The data length is not the message's DLC.
    #[error("{message}: DLC {found}, expected {expected}")]
    WrongDlc {
        /// The message.
        message: &'static str,
        /// Its DLC.
        expected: u8,
        /// The frame's data length.
        found: usize,
    },
    /// The E2E CRC in byte 0 does not match the frame.
    #[error("{message}: E2E CRC {found:#04x}, expected {expected:#04x}")]
    Crc {
        /// The message.
        message: &'static str,
        /// The CRC computed over the frame.
        expected: u8,
        /// The CRC in the frame.
        found: u8,
    },
    /// The alive counter holds 15, which no sender uses.
    #[error("{message}: alive counter 15 is invalid (0..=14)")]
    InvalidCounter {
        /// The message.
        message: &'static str,
    },
    /// A signal's raw value is outside its range in the DBC.
    #[error("{message}.{signal}: raw value {raw} outside {min}..={max}")]
    OutOfRange {
        /// The message.
        message: &'static str,
        /// The signal.
        signal: &'static str,
        /// The raw value.
        raw: i64,
        /// The smallest valid raw value.
        min: i64,
        /// The largest valid raw value.
        max: i64,
    },
    /// An enum signal holds a reserved value.
    #[error("{message}.{signal}: reserved value {raw}")]
    ReservedValue {
        /// The message.
        message: &'static str,
        /// The signal.
        signal: &'static str,
        /// The raw value.
        raw: u64,
    },
}

// ---------------------------------------------------------------------------------------------
// Bit packing (little-endian / Intel signals, as every signal of the protocol is).

/// A numeric signal: little-endian, `len` bits from `start`, physical = raw * factor (no
/// offset in this protocol), valid raw range `min..=max`.
struct Sig {
    name: &'static str,
    start: u32,
    len: u32,
    signed: bool,
    factor: f64,
    min: i64,
    max: i64,
}

const fn flag(name: &'static str, start: u32) -> Sig {
    Sig {
        name,
        start,
        len: 1,
        signed: false,
        factor: 1.0,
        min: 0,
        max: 1,
    }
}

impl Sig {
    fn get(&self, data: &[u8; 8]) -> i64 {
        let word = u64::from_le_bytes(*data);
        let mask = if self.len >= 64 {
            u64::MAX
        } else {
            (1u64 << self.len) - 1
        };
        let raw = (word >> self.start) & mask;
        if self.signed && self.len < 64 && raw & (1u64 << (self.len - 1)) != 0 {
            (raw | !mask) as i64
        } else {
            raw as i64
        }
    }

    fn put(&self, data: &mut [u8; 8], raw: i64) {
        let mut word = u64::from_le_bytes(*data);
        let mask = if self.len >= 64 {
            u64::MAX
        } else {
            (1u64 << self.len) - 1
        };
        word &= !(mask << self.start);
        word |= ((raw as u64) & mask) << self.start;
        *data = word.to_le_bytes();
    }

    /// Physical to raw: nearest raw value, saturated to `min..=max`, NaN to 0 (clamped).
    fn to_raw(&self, phys: f64) -> i64 {
        let x = phys / self.factor;
        if x.is_nan() {
            0i64.clamp(self.min, self.max)
        } else if x >= self.max as f64 {
            self.max
        } else if x <= self.min as f64 {
            self.min
        } else {
            round_half_away(x).clamp(self.min, self.max)
        }
    }

    fn encode(&self, data: &mut [u8; 8], phys: f64) {
        self.put(data, self.to_raw(phys));
    }

    fn encode_int(&self, data: &mut [u8; 8], raw: i64) {
        self.put(data, raw.clamp(self.min, self.max));
    }

    fn encode_bool(&self, data: &mut [u8; 8], b: bool) {
        self.put(data, i64::from(b));
    }

    /// The raw value, range-checked.
    fn decode_raw(&self, message: &'static str, data: &[u8; 8]) -> Result<i64, DecodeError> {
        let raw = self.get(data);
        if raw < self.min || raw > self.max {
            return Err(DecodeError::OutOfRange {
                message,
                signal: self.name,
                raw,
                min: self.min,
                max: self.max,
            });
        }
        Ok(raw)
    }

    fn decode(&self, message: &'static str, data: &[u8; 8]) -> Result<f64, DecodeError> {
        Ok(self.decode_raw(message, data)? as f64 * self.factor)
    }

    fn decode_bool(&self, data: &[u8; 8]) -> bool {
        self.get(data) != 0
    }
}

/// Rounds to the nearest integer, ties away from zero (`f64::round` is not in `core`).
/// Only called with |x| < 2^63.
fn round_half_away(x: f64) -> i64 {
    let t = x as i64;
    let frac = x - t as f64;
    if frac >= 0.5 {
        t + 1
    } else if frac <= -0.5 {
        t - 1
    } else {
        t
    }
}

/// Checks id, DLC and (for protected messages) CRC and counter; returns the data padded to 8
/// bytes and the counter.
fn open(
    spec: &MessageSpec,
    id: Id,
    data: &[u8],
) -> Result<([u8; 8], Option<AliveCounter>), DecodeError> {
    match id {
        Id::Standard(s) if s.as_raw() == spec.id => {}
        other => {
            let (id, extended) = raw_id(other);
            return Err(DecodeError::WrongId {
                message: spec.name,
                id,
                extended,
            });
        }
    }
    if data.len() != usize::from(spec.dlc) {
        return Err(DecodeError::WrongDlc {
            message: spec.name,
            expected: spec.dlc,
            found: data.len(),
        });
    }
    let mut buf = [0u8; 8];
    buf[..data.len()].copy_from_slice(data);
    if !spec.e2e {
        return Ok((buf, None));
    }
    let expected = e2e::e2e_crc(spec.id, data);
    if buf[e2e::CRC_BYTE] != expected {
        return Err(DecodeError::Crc {
            message: spec.name,
            expected,
            found: buf[e2e::CRC_BYTE],
        });
    }
    match AliveCounter::new(buf[e2e::COUNTER_BYTE] & 0x0F) {
        Some(c) => Ok((buf, Some(c))),
        None => Err(DecodeError::InvalidCounter { message: spec.name }),
    }
}

fn open_protected(
    spec: &MessageSpec,
    id: Id,
    data: &[u8],
) -> Result<([u8; 8], AliveCounter), DecodeError> {
    let (buf, counter) = open(spec, id, data)?;
    Ok((buf, counter.unwrap_or(AliveCounter::ZERO)))
}

fn seal(spec: &MessageSpec, mut data: [u8; 8], counter: AliveCounter) -> RawFrame {
    let dlc = usize::from(spec.dlc);
    if spec.e2e {
        e2e::protect(spec.id, &mut data[..dlc], counter);
    }
    RawFrame {
        id: spec.standard_id(),
        dlc: spec.dlc,
        data,
    }
}

fn raw_id(id: Id) -> (u32, bool) {
    match id {
        Id::Standard(s) => (u32::from(s.as_raw()), false),
        Id::Extended(e) => (e.as_raw(), true),
    }
}

fn reserved(message: &'static str, signal: &'static str, raw: i64) -> DecodeError {
    DecodeError::ReservedValue {
        message,
        signal,
        raw: raw as u64,
    }
}

// ---------------------------------------------------------------------------------------------
// Enumerations (the DBC's value tables).

/// Motor node mode (value table `MotorMode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum MotorMode {
    /// Bridge outputs off (motor coasts). The safe state.
    #[default]
    Disabled = 0,
    /// Apply the commanded duty (after the node's own limits).
    Duty = 1,
    /// Both low-side switches on: the motor is short-circuited (dynamic brake).
    Brake = 2,
    /// Clear latched faults and a latched e-stop (if no e-stop frame for 100 ms); output
    /// stays off while this mode is commanded.
    ClearFaults = 3,
}

impl MotorMode {
    /// From the raw 4-bit value; `None` for reserved values 4..=15.
    pub const fn from_raw(raw: u8) -> Option<MotorMode> {
        match raw {
            0 => Some(MotorMode::Disabled),
            1 => Some(MotorMode::Duty),
            2 => Some(MotorMode::Brake),
            3 => Some(MotorMode::ClearFaults),
            _ => None,
        }
    }
}

/// CANopen NMT state in a heartbeat (value table `NmtState`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum NmtState {
    /// Boot-up (sent once after reset).
    #[default]
    Boot = 0,
    /// Stopped: no cyclic frames, outputs safe.
    Stopped = 4,
    /// Operational: cyclic frames, outputs live.
    Operational = 5,
    /// Pre-operational: configured and alive, no cyclic process data, outputs safe.
    PreOperational = 0x7F,
}

impl NmtState {
    /// From the raw byte; `None` for reserved values.
    pub const fn from_raw(raw: u8) -> Option<NmtState> {
        match raw {
            0 => Some(NmtState::Boot),
            4 => Some(NmtState::Stopped),
            5 => Some(NmtState::Operational),
            0x7F => Some(NmtState::PreOperational),
            _ => None,
        }
    }
}

/// Why an e-stop was asserted (value table `EStopReason`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum EStopReason {
    /// No reason given.
    #[default]
    Unspecified = 0,
    /// The physical e-stop button or the operator's stop command.
    OperatorButton = 1,
    /// The host supervisor decided to stop.
    SupervisorCommand = 2,
    /// A node's heartbeat timed out (detail: its node id).
    HeartbeatLost = 3,
    /// A cyclic stream went stale (detail: the sender's node id).
    StreamTimeout = 4,
    /// Too many E2E errors on a stream (detail: the sender's node id).
    E2eErrors = 5,
    /// Motor overcurrent.
    Overcurrent = 6,
    /// Differential torque beyond the supervisor's limit.
    TorqueLimit = 7,
    /// Wheel angle beyond the supervisor's limit (near the end stops).
    AngleLimit = 8,
    /// A sensor reported a fault.
    SensorFault = 9,
    /// A deliberate test of the e-stop path.
    Test = 10,
}

impl EStopReason {
    /// From the raw byte; `None` for reserved values 11..=255.
    pub const fn from_raw(raw: u8) -> Option<EStopReason> {
        Some(match raw {
            0 => EStopReason::Unspecified,
            1 => EStopReason::OperatorButton,
            2 => EStopReason::SupervisorCommand,
            3 => EStopReason::HeartbeatLost,
            4 => EStopReason::StreamTimeout,
            5 => EStopReason::E2eErrors,
            6 => EStopReason::Overcurrent,
            7 => EStopReason::TorqueLimit,
            8 => EStopReason::AngleLimit,
            9 => EStopReason::SensorFault,
            10 => EStopReason::Test,
            _ => return None,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Shared signals.

const MODE: Sig = Sig {
    name: "Mode",
    start: 12,
    len: 4,
    signed: false,
    factor: 1.0,
    min: 0,
    max: 15,
};
const DUTY_FACTOR: f64 = 1e-4;

fn decode_mode(message: &'static str, data: &[u8; 8]) -> Result<MotorMode, DecodeError> {
    let raw = MODE.get(data);
    MotorMode::from_raw(raw as u8).ok_or_else(|| reserved(message, MODE.name, raw))
}

// ---------------------------------------------------------------------------------------------
// EStop

/// Emergency stop, ids 0x001..=0x004 (= sender's node id), DLC 4, repeated every 10 ms while
/// the stop condition lasts. A motor node must latch its e-stop on any frame with an e-stop id
/// without decoding it; this codec is for diagnostics and senders.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EStop {
    /// The sender (selects the id).
    pub source: Node,
    /// Why.
    pub reason: EStopReason,
    /// Reason-specific detail (a node id, a fault code), 0 = none.
    pub detail: u8,
}

const ESTOP_REASON: Sig = Sig {
    name: "Reason",
    start: 16,
    len: 8,
    signed: false,
    factor: 1.0,
    min: 0,
    max: 255,
};
const ESTOP_DETAIL: Sig = Sig {
    name: "Detail",
    start: 24,
    len: 8,
    signed: false,
    factor: 1.0,
    min: 0,
    max: 255,
};

impl EStop {
    /// This frame's row of the message table.
    pub const fn spec(&self) -> &'static MessageSpec {
        spec::estop_spec(self.source)
    }

    /// Encodes with the given alive counter.
    pub fn encode(&self, counter: AliveCounter) -> RawFrame {
        let mut d = [0u8; 8];
        ESTOP_REASON.encode_int(&mut d, i64::from(self.reason as u8));
        ESTOP_DETAIL.encode_int(&mut d, i64::from(self.detail));
        seal(self.spec(), d, counter)
    }

    /// Decodes a frame with any of the four e-stop ids.
    pub fn decode(id: impl Into<Id>, data: &[u8]) -> Result<(EStop, AliveCounter), DecodeError> {
        let id = id.into();
        let source = match id {
            Id::Standard(s) if spec::is_estop_id(s.as_raw()) => {
                Node::from_node_id((s.as_raw() - spec::ids::ESTOP_BASE) as u8)
            }
            _ => None,
        };
        let Some(source) = source else {
            let (id, extended) = raw_id(id);
            return Err(DecodeError::WrongId {
                message: "EStop",
                id,
                extended,
            });
        };
        let spec = spec::estop_spec(source);
        let (d, counter) = open_protected(spec, id, data)?;
        let raw = ESTOP_REASON.get(&d);
        let reason = EStopReason::from_raw(raw as u8)
            .ok_or_else(|| reserved(spec.name, ESTOP_REASON.name, raw))?;
        Ok((
            EStop {
                source,
                reason,
                detail: ESTOP_DETAIL.get(&d) as u8,
            },
            counter,
        ))
    }
}

// ---------------------------------------------------------------------------------------------
// MotorCommand

/// HOST -> MOTOR, 0x202, DLC 4, 1 kHz.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorCommand {
    /// Requested mode.
    pub mode: MotorMode,
    /// Requested PWM duty, -1..=1 (resolution 1e-4; saturated on encode). Positive drives
    /// the column counter-clockwise. Only applied in [`MotorMode::Duty`].
    pub duty: f64,
}

const CMD_DUTY: Sig = Sig {
    name: "Duty",
    start: 16,
    len: 16,
    signed: true,
    factor: DUTY_FACTOR,
    min: -10_000,
    max: 10_000,
};

impl MotorCommand {
    /// Its row of the message table.
    pub const SPEC: &'static MessageSpec = &spec::MOTOR_COMMAND;

    /// Encodes with the given alive counter.
    pub fn encode(&self, counter: AliveCounter) -> RawFrame {
        let mut d = [0u8; 8];
        MODE.encode_int(&mut d, i64::from(self.mode as u8));
        CMD_DUTY.encode(&mut d, self.duty);
        seal(Self::SPEC, d, counter)
    }

    /// Decodes, checking id, DLC, CRC, counter and ranges.
    pub fn decode(
        id: impl Into<Id>,
        data: &[u8],
    ) -> Result<(MotorCommand, AliveCounter), DecodeError> {
        let m = Self::SPEC.name;
        let (d, counter) = open_protected(Self::SPEC, id.into(), data)?;
        Ok((
            MotorCommand {
                mode: decode_mode(m, &d)?,
                duty: CMD_DUTY.decode(m, &d)?,
            },
            counter,
        ))
    }
}

// ---------------------------------------------------------------------------------------------
// MotorState

/// Fault bits of [`MotorState`]. Latched bits stay set until a [`MotorMode::ClearFaults`]
/// command; event bits report what happened since the previous MotorState frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct MotorFaults {
    /// Latched: `nodes.motor_watchdog_cycles` cycles without a valid command.
    pub watchdog_tripped: bool,
    /// Live: the node's current chopper limited the current during the cycle
    /// (`motor.current_limit_a`): its protection acting, not a fault; the output is not
    /// inhibited.
    pub overcurrent: bool,
    /// Live: bus voltage below the node's threshold.
    pub undervoltage: bool,
    /// Latched: an e-stop frame was received.
    pub estop_latched: bool,
    /// Event: a command with a CRC or data-id error arrived.
    pub crc_error_seen: bool,
    /// Event: a command was rejected as repeated or out of sequence (a counter jump beyond
    /// the node's max_delta); frames merely lost before an accepted one do not set it.
    pub sequence_error_seen: bool,
    /// Latched: over temperature.
    pub overtemperature: bool,
    /// Latched: the bridge reported a fault.
    pub bridge_fault: bool,
}

impl MotorFaults {
    /// `true` if any bit that zeroes the output is set (all but the two event bits and the
    /// live current-limit bit).
    pub const fn output_inhibited(&self) -> bool {
        self.watchdog_tripped
            || self.undervoltage
            || self.estop_latched
            || self.overtemperature
            || self.bridge_fault
    }
}

/// MOTOR -> HOST, 0x182, DLC 8, 1 kHz.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorState {
    /// The mode the node actually executes.
    pub mode: MotorMode,
    /// Duty applied to the bridge, -1..=1 (resolution 1e-4).
    pub applied_duty: f64,
    /// Armature current, A (resolution 0.01 A, ±327.67 A).
    pub current_a: f64,
    /// Bridge supply voltage, V (resolution 0.25 V, 0..=63.75 V).
    pub bus_voltage_v: f64,
    /// Fault bits.
    pub faults: MotorFaults,
}

const MS_DUTY: Sig = Sig {
    name: "AppliedDuty",
    ..CMD_DUTY
};
const MS_CURRENT: Sig = Sig {
    name: "Current",
    start: 32,
    len: 16,
    signed: true,
    factor: 0.01,
    min: -32_767,
    max: 32_767,
};
const MS_VOLTAGE: Sig = Sig {
    name: "BusVoltage",
    start: 48,
    len: 8,
    signed: false,
    factor: 0.25,
    min: 0,
    max: 255,
};
const MS_FAULTS: [Sig; 8] = [
    flag("WatchdogTripped", 56),
    flag("Overcurrent", 57),
    flag("Undervoltage", 58),
    flag("EStopLatched", 59),
    flag("CrcErrorSeen", 60),
    flag("SequenceErrorSeen", 61),
    flag("Overtemperature", 62),
    flag("BridgeFault", 63),
];

impl MotorState {
    /// Its row of the message table.
    pub const SPEC: &'static MessageSpec = &spec::MOTOR_STATE;

    /// Encodes with the given alive counter.
    pub fn encode(&self, counter: AliveCounter) -> RawFrame {
        let mut d = [0u8; 8];
        MODE.encode_int(&mut d, i64::from(self.mode as u8));
        MS_DUTY.encode(&mut d, self.applied_duty);
        MS_CURRENT.encode(&mut d, self.current_a);
        MS_VOLTAGE.encode(&mut d, self.bus_voltage_v);
        let f = &self.faults;
        let bits = [
            f.watchdog_tripped,
            f.overcurrent,
            f.undervoltage,
            f.estop_latched,
            f.crc_error_seen,
            f.sequence_error_seen,
            f.overtemperature,
            f.bridge_fault,
        ];
        for (sig, b) in MS_FAULTS.iter().zip(bits) {
            sig.encode_bool(&mut d, b);
        }
        seal(Self::SPEC, d, counter)
    }

    /// Decodes, checking id, DLC, CRC, counter and ranges.
    pub fn decode(
        id: impl Into<Id>,
        data: &[u8],
    ) -> Result<(MotorState, AliveCounter), DecodeError> {
        let m = Self::SPEC.name;
        let (d, counter) = open_protected(Self::SPEC, id.into(), data)?;
        let [wd, oc, uv, es, crc, seq, ot, bf] = MS_FAULTS.each_ref().map(|s| s.decode_bool(&d));
        Ok((
            MotorState {
                mode: decode_mode(m, &d)?,
                applied_duty: MS_DUTY.decode(m, &d)?,
                current_a: MS_CURRENT.decode(m, &d)?,
                bus_voltage_v: MS_VOLTAGE.decode(m, &d)?,
                faults: MotorFaults {
                    watchdog_tripped: wd,
                    overcurrent: oc,
                    undervoltage: uv,
                    estop_latched: es,
                    crc_error_seen: crc,
                    sequence_error_seen: seq,
                    overtemperature: ot,
                    bridge_fault: bf,
                },
            },
            counter,
        ))
    }
}

// ---------------------------------------------------------------------------------------------
// SteeringState

/// Status bits of [`SteeringState`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct SteeringStatus {
    /// Encoder signal fault: the count is unreliable.
    pub encoder_fault: bool,
    /// Torque sensor fault: the torque is unreliable.
    pub torque_fault: bool,
    /// |torque| above the sensor's rated range (`sensors.torque_range_nm`).
    pub torque_overrange: bool,
    /// No index pulse seen since power-on: the count is relative to the power-on position.
    pub not_homed: bool,
}

/// STEERING -> HOST, 0x183, DLC 8, 1 kHz.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SteeringState {
    /// Signed quadrature count of the wheel encoder (16384 counts/rev on the rig:
    /// `sensors.encoder_pulses_per_rev` × `encoder_edges_per_pulse`), positive
    /// counter-clockwise from the driver's view.
    pub encoder_count: i32,
    /// Differential torque across the sensor, N·m (resolution 0.002 N·m, ±65.534 N·m on the
    /// wire; the sensor's rated range is ±50 N·m).
    pub torque_nm: f64,
    /// Status bits.
    pub status: SteeringStatus,
}

const SS_FLAGS: [Sig; 4] = [
    flag("EncoderFault", 12),
    flag("TorqueFault", 13),
    flag("TorqueOverrange", 14),
    flag("NotHomed", 15),
];
const SS_COUNT: Sig = Sig {
    name: "EncoderCount",
    start: 16,
    len: 32,
    signed: true,
    factor: 1.0,
    min: i32::MIN as i64,
    max: i32::MAX as i64,
};
const SS_TORQUE: Sig = Sig {
    name: "Torque",
    start: 48,
    len: 16,
    signed: true,
    factor: 0.002,
    min: -32_767,
    max: 32_767,
};

impl SteeringState {
    /// Its row of the message table.
    pub const SPEC: &'static MessageSpec = &spec::STEERING_STATE;

    /// The encoder angle in rad for `counts_per_rev` counts per revolution (16384 on the rig).
    /// Returns 0 for `counts_per_rev == 0`.
    pub fn angle_rad(&self, counts_per_rev: u32) -> f64 {
        if counts_per_rev == 0 {
            return 0.0;
        }
        f64::from(self.encoder_count) * core::f64::consts::TAU / f64::from(counts_per_rev)
    }

    /// Encodes with the given alive counter.
    pub fn encode(&self, counter: AliveCounter) -> RawFrame {
        let mut d = [0u8; 8];
        let s = &self.status;
        let bits = [
            s.encoder_fault,
            s.torque_fault,
            s.torque_overrange,
            s.not_homed,
        ];
        for (sig, b) in SS_FLAGS.iter().zip(bits) {
            sig.encode_bool(&mut d, b);
        }
        SS_COUNT.encode_int(&mut d, i64::from(self.encoder_count));
        SS_TORQUE.encode(&mut d, self.torque_nm);
        seal(Self::SPEC, d, counter)
    }

    /// Decodes, checking id, DLC, CRC, counter and ranges.
    pub fn decode(
        id: impl Into<Id>,
        data: &[u8],
    ) -> Result<(SteeringState, AliveCounter), DecodeError> {
        let m = Self::SPEC.name;
        let (d, counter) = open_protected(Self::SPEC, id.into(), data)?;
        let [ef, tf, tor, nh] = SS_FLAGS.each_ref().map(|s| s.decode_bool(&d));
        Ok((
            SteeringState {
                encoder_count: SS_COUNT.decode_raw(m, &d)? as i32,
                torque_nm: SS_TORQUE.decode(m, &d)?,
                status: SteeringStatus {
                    encoder_fault: ef,
                    torque_fault: tf,
                    torque_overrange: tor,
                    not_homed: nh,
                },
            },
            counter,
        ))
    }
}

// ---------------------------------------------------------------------------------------------
// GripForce

/// Status bits of [`GripForce`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct GripStatus {
    /// No new conversion since the previous frame: values repeated.
    pub sample_stale: bool,
    /// The ADC reading is at its rail.
    pub adc_saturated: bool,
    /// No tare applied yet.
    pub not_tared: bool,
    /// The ADC does not answer or the load cell is disconnected.
    pub sensor_fault: bool,
}

/// GRIP -> HOST, 0x184, DLC 8, one frame per HX711 conversion (80 Hz).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GripForce {
    /// Signed 24-bit HX711 reading, -8388608..=8388607 (saturated on encode).
    pub raw_count: i32,
    /// Grip force after the node's tare and scale, N (resolution 1e-4 N, ±838.8607 N).
    pub force_n: f64,
    /// Status bits.
    pub status: GripStatus,
}

const GF_FLAGS: [Sig; 4] = [
    flag("SampleStale", 12),
    flag("AdcSaturated", 13),
    flag("NotTared", 14),
    flag("SensorFault", 15),
];
const GF_RAW: Sig = Sig {
    name: "RawCount",
    start: 16,
    len: 24,
    signed: true,
    factor: 1.0,
    min: -8_388_608,
    max: 8_388_607,
};
const GF_FORCE: Sig = Sig {
    name: "Force",
    start: 40,
    len: 24,
    signed: true,
    factor: 1e-4,
    min: -8_388_607,
    max: 8_388_607,
};

impl GripForce {
    /// Its row of the message table.
    pub const SPEC: &'static MessageSpec = &spec::GRIP_FORCE;

    /// Encodes with the given alive counter.
    pub fn encode(&self, counter: AliveCounter) -> RawFrame {
        let mut d = [0u8; 8];
        let s = &self.status;
        let bits = [s.sample_stale, s.adc_saturated, s.not_tared, s.sensor_fault];
        for (sig, b) in GF_FLAGS.iter().zip(bits) {
            sig.encode_bool(&mut d, b);
        }
        GF_RAW.encode_int(&mut d, i64::from(self.raw_count));
        GF_FORCE.encode(&mut d, self.force_n);
        seal(Self::SPEC, d, counter)
    }

    /// Decodes, checking id, DLC, CRC, counter and ranges.
    pub fn decode(
        id: impl Into<Id>,
        data: &[u8],
    ) -> Result<(GripForce, AliveCounter), DecodeError> {
        let m = Self::SPEC.name;
        let (d, counter) = open_protected(Self::SPEC, id.into(), data)?;
        let [st, sat, nt, sf] = GF_FLAGS.each_ref().map(|s| s.decode_bool(&d));
        Ok((
            GripForce {
                raw_count: GF_RAW.decode_raw(m, &d)? as i32,
                force_n: GF_FORCE.decode(m, &d)?,
                status: GripStatus {
                    sample_stale: st,
                    adc_saturated: sat,
                    not_tared: nt,
                    sensor_fault: sf,
                },
            },
            counter,
        ))
    }
}

// ---------------------------------------------------------------------------------------------
// Heartbeat

/// CANopen-style heartbeat, 0x700 + node id, DLC 7, 10 Hz. Not E2E protected (byte 0 is the
/// NMT state, as in CANopen).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Heartbeat {
    /// The sender (selects the id).
    pub node: Node,
    /// NMT state.
    pub state: NmtState,
    /// Milliseconds since boot (wraps after 49.7 days).
    pub uptime_ms: u32,
    /// Errors seen since boot, saturating.
    pub error_count: u16,
}

const HB_STATE: Sig = Sig {
    name: "State",
    start: 0,
    len: 8,
    signed: false,
    factor: 1.0,
    min: 0,
    max: 255,
};
const HB_UPTIME: Sig = Sig {
    name: "Uptime",
    start: 8,
    len: 32,
    signed: false,
    factor: 1.0,
    min: 0,
    max: u32::MAX as i64,
};
const HB_ERRORS: Sig = Sig {
    name: "ErrorCount",
    start: 40,
    len: 16,
    signed: false,
    factor: 1.0,
    min: 0,
    max: u16::MAX as i64,
};

impl Heartbeat {
    /// This frame's row of the message table.
    pub const fn spec(&self) -> &'static MessageSpec {
        spec::heartbeat_spec(self.node)
    }

    /// Encodes (no E2E).
    pub fn encode(&self) -> RawFrame {
        let mut d = [0u8; 8];
        HB_STATE.encode_int(&mut d, i64::from(self.state as u8));
        HB_UPTIME.encode_int(&mut d, i64::from(self.uptime_ms));
        HB_ERRORS.encode_int(&mut d, i64::from(self.error_count));
        seal(self.spec(), d, AliveCounter::ZERO)
    }

    /// Decodes a frame with any of the four heartbeat ids.
    pub fn decode(id: impl Into<Id>, data: &[u8]) -> Result<Heartbeat, DecodeError> {
        let id = id.into();
        let node = match id {
            Id::Standard(s) if s.as_raw() > spec::ids::HEARTBEAT_BASE => {
                u8::try_from(s.as_raw() - spec::ids::HEARTBEAT_BASE)
                    .ok()
                    .and_then(Node::from_node_id)
            }
            _ => None,
        };
        let Some(node) = node else {
            let (id, extended) = raw_id(id);
            return Err(DecodeError::WrongId {
                message: "Heartbeat",
                id,
                extended,
            });
        };
        let spec = spec::heartbeat_spec(node);
        let (d, _) = open(spec, id, data)?;
        let raw = HB_STATE.get(&d);
        let state =
            NmtState::from_raw(raw as u8).ok_or_else(|| reserved(spec.name, HB_STATE.name, raw))?;
        Ok(Heartbeat {
            node,
            state,
            uptime_ms: HB_UPTIME.get(&d) as u32,
            error_count: HB_ERRORS.get(&d) as u16,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Dispatch

/// Any message of the protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// An e-stop.
    EStop(EStop),
    /// Motor node state.
    MotorState(MotorState),
    /// Steering node state.
    SteeringState(SteeringState),
    /// Grip force.
    GripForce(GripForce),
    /// Motor command.
    MotorCommand(MotorCommand),
    /// A heartbeat.
    Heartbeat(Heartbeat),
}

impl Message {
    /// The message's row of the message table.
    pub const fn spec(&self) -> &'static MessageSpec {
        match self {
            Message::EStop(m) => m.spec(),
            Message::MotorState(_) => MotorState::SPEC,
            Message::SteeringState(_) => SteeringState::SPEC,
            Message::GripForce(_) => GripForce::SPEC,
            Message::MotorCommand(_) => MotorCommand::SPEC,
            Message::Heartbeat(m) => m.spec(),
        }
    }

    /// Encodes; `counter` is ignored for heartbeats (not E2E protected).
    pub fn encode(&self, counter: AliveCounter) -> RawFrame {
        match self {
            Message::EStop(m) => m.encode(counter),
            Message::MotorState(m) => m.encode(counter),
            Message::SteeringState(m) => m.encode(counter),
            Message::GripForce(m) => m.encode(counter),
            Message::MotorCommand(m) => m.encode(counter),
            Message::Heartbeat(m) => m.encode(),
        }
    }
}

impl From<EStop> for Message {
    fn from(m: EStop) -> Self {
        Message::EStop(m)
    }
}
impl From<MotorState> for Message {
    fn from(m: MotorState) -> Self {
        Message::MotorState(m)
    }
}
impl From<SteeringState> for Message {
    fn from(m: SteeringState) -> Self {
        Message::SteeringState(m)
    }
}
impl From<GripForce> for Message {
    fn from(m: GripForce) -> Self {
        Message::GripForce(m)
    }
}
impl From<MotorCommand> for Message {
    fn from(m: MotorCommand) -> Self {
        Message::MotorCommand(m)
    }
}
impl From<Heartbeat> for Message {
    fn from(m: Heartbeat) -> Self {
        Message::Heartbeat(m)
    }
}

/// Decodes a frame of any message by its id. The counter is `None` for heartbeats.
pub fn decode_any(
    id: impl Into<Id>,
    data: &[u8],
) -> Result<(Message, Option<AliveCounter>), DecodeError> {
    let id = id.into();
    let spec = match id {
        Id::Standard(s) => spec::spec_for_id(s.as_raw()),
        Id::Extended(_) => None,
    };
    let Some(spec) = spec else {
        let (id, extended) = raw_id(id);
        return Err(DecodeError::UnknownId { id, extended });
    };
    fn some<T>((m, c): (T, AliveCounter)) -> (T, Option<AliveCounter>) {
        (m, Some(c))
    }
    Ok(match spec.kind {
        MessageKind::EStop(_) => {
            let (m, c) = some(EStop::decode(id, data)?);
            (Message::EStop(m), c)
        }
        MessageKind::MotorState => {
            let (m, c) = some(MotorState::decode(id, data)?);
            (Message::MotorState(m), c)
        }
        MessageKind::SteeringState => {
            let (m, c) = some(SteeringState::decode(id, data)?);
            (Message::SteeringState(m), c)
        }
        MessageKind::GripForce => {
            let (m, c) = some(GripForce::decode(id, data)?);
            (Message::GripForce(m), c)
        }
        MessageKind::MotorCommand => {
            let (m, c) = some(MotorCommand::decode(id, data)?);
            (Message::MotorCommand(m), c)
        }
        MessageKind::Heartbeat(_) => (Message::Heartbeat(Heartbeat::decode(id, data)?), None),
    })
}

/// Decodes a [`RawFrame`]; see [`decode_any`].
pub fn decode_frame(frame: &RawFrame) -> Result<(Message, Option<AliveCounter>), DecodeError> {
    decode_any(frame.id, frame.payload())
}
