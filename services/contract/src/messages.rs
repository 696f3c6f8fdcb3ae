//! The messages. Every one is `#[repr(C)]`, [`ZeroCopySend`], has no pointers, carries its
//! units in its field names, and starts with a [`Stamp`]: a per-publisher sequence number
//! (gap = lost sample) and a timestamp in ns of the rig's clock (CLOCK_MONOTONIC in real
//! time, simulated time in lock-step runs).
//!
//! Booleans are `bool`; enumerations are `u8` codes with a typed accessor, so a message from
//! a newer or corrupted writer can be checked (`validate`) rather than trusted.

pub use crate::stamp::Stamp;
use iceoryx2::prelude::ZeroCopySend;
pub use rig_core::ServiceId;

/// Why a message is rejected on receipt.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InvalidMessage {
    /// A field that must be finite is NaN or infinite.
    #[error("{message}.{field} is not finite ({value})")]
    NotFinite {
        /// Message type.
        message: &'static str,
        /// Field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// A field is outside its physical range.
    #[error("{message}.{field} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// Message type.
        message: &'static str,
        /// Field.
        field: &'static str,
        /// The value.
        value: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// An enumeration code is not known.
    #[error("{message}.{field} has unknown code {code}")]
    UnknownCode {
        /// Message type.
        message: &'static str,
        /// Field.
        field: &'static str,
        /// The code.
        code: u8,
    },
}

/// Checks one field; used by the `validate` methods.
pub(crate) fn finite(
    message: &'static str,
    field: &'static str,
    value: f64,
) -> Result<(), InvalidMessage> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(InvalidMessage::NotFinite {
            message,
            field,
            value,
        })
    }
}

/// Checks one field against a range.
pub(crate) fn in_range(
    message: &'static str,
    field: &'static str,
    value: f64,
    min: f64,
    max: f64,
) -> Result<(), InvalidMessage> {
    finite(message, field, value)?;
    if value < min || value > max {
        return Err(InvalidMessage::OutOfRange {
            message,
            field,
            value,
            min,
            max,
        });
    }
    Ok(())
}

/// Per-stream counters of a CAN input (E2E verdicts of `rig_protocol::e2e`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
pub struct StreamCounters {
    /// Frames received with a usable verdict.
    pub ok: u64,
    /// Frames lost (sum of counter gaps).
    pub lost: u64,
    /// Repeated (stale) frames.
    pub repeated: u64,
    /// Frames with a bad CRC (or misrouted).
    pub corrupt: u64,
    /// Frames out of sequence.
    pub wrong_sequence: u64,
    /// Frames that passed E2E but did not decode (bad DLC, out-of-range value).
    pub undecodable: u64,
}

/// `sensors` → `plant`, recorder: the decoded sensor frames of one cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_contract::SensorSample")]
pub struct SensorSample {
    /// Sequence number and time of publication.
    pub stamp: Stamp,
    /// Receive time of the SteeringState frame used (0: none yet).
    pub steering_rx_ns: u64,
    /// θ_S from the column encoder.
    pub column_angle_rad: f64,
    /// The raw encoder count.
    pub encoder_count: i64,
    /// τ_T from the differential torque sensor.
    pub sensor_torque_nm: f64,
    /// The steering node's status bits (SteeringStatus: encoder fault, torque fault,
    /// torque over range, not homed → bits 0..3).
    pub steering_status_bits: u8,
    /// No usable SteeringState frame for longer than the staleness bound.
    pub steering_stale: bool,
    /// The grip node's status bits (sample stale, ADC saturated, not tared, sensor fault).
    pub grip_status_bits: u8,
    /// No usable GripForce frame for longer than the staleness bound.
    pub grip_stale: bool,
    /// Padding, zero.
    pub reserved: [u8; 4],
    /// Receive time of the GripForce frame used (0: none yet).
    pub grip_rx_ns: u64,
    /// Grip force.
    pub grip_force_n: f64,
    /// Raw HX711 count.
    pub grip_raw_count: i64,
    /// Counters of the SteeringState stream.
    pub steering: StreamCounters,
    /// Counters of the GripForce stream.
    pub grip: StreamCounters,
}

fields!(SensorSample {
    stamp: stamp,
    steering_rx_ns: u64,
    column_angle_rad: f64,
    encoder_count: i64,
    sensor_torque_nm: f64,
    steering_status_bits: u8,
    steering_stale: bool,
    grip_status_bits: u8,
    grip_stale: bool,
    reserved: skip,
    grip_rx_ns: u64,
    grip_force_n: f64,
    grip_raw_count: i64,
    steering: counters,
    grip: counters,
});

impl SensorSample {
    /// Checks that every physical value is finite and in range.
    pub fn validate(&self) -> Result<(), InvalidMessage> {
        const M: &str = "SensorSample";
        in_range(M, "column_angle_rad", self.column_angle_rad, -100.0, 100.0)?;
        in_range(M, "sensor_torque_nm", self.sensor_torque_nm, -100.0, 100.0)?;
        in_range(M, "grip_force_n", self.grip_force_n, -1000.0, 1000.0)
    }
}

/// Motor mode as carried in [`MotorCommandRequest`] and [`MotorStatus`] (the codes of the
/// CAN protocol's MotorMode).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MotorModeCode {
    /// Bridge off.
    Disabled = 0,
    /// PWM at the given duty.
    Duty = 1,
    /// Motor shorted.
    Brake = 2,
    /// Clear latched faults.
    ClearFaults = 3,
}

impl MotorModeCode {
    /// From a code; `None` if unknown.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::Disabled,
            1 => Self::Duty,
            2 => Self::Brake,
            3 => Self::ClearFaults,
            _ => return None,
        })
    }
}

/// `plant` → `motor-driver`: what the 1 kHz loop wants the motor to do.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_contract::MotorCommandRequest")]
pub struct MotorCommandRequest {
    /// Sequence number and the loop cycle's time.
    pub stamp: Stamp,
    /// Requested PWM duty in [-1, 1] (before the motor driver's own limits).
    pub duty: f64,
    /// The column torque τ_A the impedance law asked for.
    pub column_torque_nm: f64,
    /// [`MotorModeCode`].
    pub mode: u8,
    /// Padding, zero.
    pub reserved: [u8; 7],
}

fields!(MotorCommandRequest {
    stamp: stamp,
    duty: f64,
    column_torque_nm: f64,
    mode: u8,
    reserved: skip,
});

impl MotorCommandRequest {
    /// Checks duty and torque are finite and in range, and the mode is known.
    pub fn validate(&self) -> Result<(), InvalidMessage> {
        const M: &str = "MotorCommandRequest";
        in_range(M, "duty", self.duty, -1.0, 1.0)?;
        finite(M, "column_torque_nm", self.column_torque_nm)?;
        MotorModeCode::from_code(self.mode).ok_or(InvalidMessage::UnknownCode {
            message: M,
            field: "mode",
            code: self.mode,
        })?;
        Ok(())
    }
}

/// `motor-driver` → `plant`, supervisor, recorder: what the motor node reports, and what the
/// motor driver itself did.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_contract::MotorStatus")]
pub struct MotorStatus {
    /// Sequence number and time.
    pub stamp: Stamp,
    /// Receive time of the MotorState frame used (0: none yet).
    pub motor_rx_ns: u64,
    /// Duty the motor node reports as applied.
    pub applied_duty: f64,
    /// Motor current.
    pub current_a: f64,
    /// Bridge supply voltage.
    pub bus_voltage_v: f64,
    /// Duty the motor driver sent in its last MotorCommand frame (after its limits).
    pub commanded_duty: f64,
    /// The motor node's fault bits (MotorFaults, bit 0 watchdog .. bit 7 bridge fault).
    pub node_fault_bits: u8,
    /// The motor node's mode ([`MotorModeCode`]).
    pub node_mode: u8,
    /// The motor driver's input (the request topic) is stale: it commands zero output.
    pub request_stale: bool,
    /// No usable MotorState frame for longer than the staleness bound.
    pub motor_state_stale: bool,
    /// The motor driver limited the requested duty (magnitude or slew) this cycle.
    pub limited: bool,
    /// Padding, zero.
    pub reserved: [u8; 3],
    /// Counters of the MotorState stream.
    pub motor_state: StreamCounters,
    /// MotorCommand frames sent.
    pub commands_sent: u64,
}

fields!(MotorStatus {
    stamp: stamp,
    motor_rx_ns: u64,
    applied_duty: f64,
    current_a: f64,
    bus_voltage_v: f64,
    commanded_duty: f64,
    node_fault_bits: u8,
    node_mode: u8,
    request_stale: bool,
    motor_state_stale: bool,
    limited: bool,
    reserved: skip,
    motor_state: counters,
    commands_sent: u64,
});

/// `motor-driver` → supervisor, `rig status`, recorder: the host's safe-state latch and what
/// the motor driver knows of the motor node's own safety state. Published on every change
/// and at least every `host.motor_driver.safety_state_period_s`; the topic keeps the last
/// value (history 1), so a late reader (`rig status`) always gets the current state and
/// never has to rebuild it from fault events that age out of the fault topic's history.
/// The counters are per run (since the motor driver started).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("rig_contract::SafetyState")]
pub struct SafetyState {
    /// Sequence number and time (the motor driver's clock).
    pub stamp: Stamp,
    /// The host's safe-state latch is set: every MotorCommand says `Disabled`, and
    /// `EStop_Host` frames keep the motor node latched.
    pub latched: bool,
    /// The newest usable MotorState reports `EStopLatched`.
    pub node_estop_latched: bool,
    /// The newest usable MotorState is fresh (within the staleness bound); when `false` the
    /// node's bits here are the last known, not the current ones.
    pub node_state_fresh: bool,
    /// The code of the fault that set the latch (`FaultCode`), 0 when clear.
    pub cause_code: u8,
    /// The source of that fault (`ServiceId` code), 0 when clear.
    pub cause_source: u8,
    /// The newest usable MotorState's mode (`MotorModeCode`).
    pub node_mode: u8,
    /// The newest usable MotorState's fault bits (as `MotorStatus::node_fault_bits`).
    pub node_fault_bits: u8,
    /// The NMT state of the motor node's newest heartbeat (`Heartbeat_Motor` byte 0: 0
    /// Boot, 4 Stopped, 5 Operational, 127 PreOperational); 0 before the first.
    pub node_nmt_state: u8,
    /// When the latch was set (the cause's time), 0 when clear.
    pub latched_since_ns: u64,
    /// Times the latch was set in this run.
    pub latch_count: u64,
    /// MotorState frames in this run with the node's `CrcErrorSeen` bit (a command the
    /// node rejected for its CRC).
    pub node_crc_error_reports: u64,
    /// MotorState frames in this run with the node's `SequenceErrorSeen` bit (a command
    /// rejected as repeated or out of sequence).
    pub node_sequence_error_reports: u64,
    /// `ErrorCount` of the motor node's newest heartbeat (since the node's boot).
    pub node_error_count: u64,
    /// Increase of the node's `ErrorCount` since the first heartbeat of this run.
    pub node_errors_this_run: u64,
    /// `EStop_Host` frames the motor driver sent in this run (while latched).
    pub estop_frames_sent: u64,
    /// `Heartbeat_Host` frames the motor driver sent in this run.
    pub host_heartbeats_sent: u64,
}

fields!(SafetyState {
    stamp: stamp,
    latched: bool,
    node_estop_latched: bool,
    node_state_fresh: bool,
    cause_code: u8,
    cause_source: u8,
    node_mode: u8,
    node_fault_bits: u8,
    // Not recorded (recordings have never carried it; recording it would change their
    // bytes): `skip` keeps the columns as they are.
    node_nmt_state: skip,
    latched_since_ns: u64,
    latch_count: u64,
    node_crc_error_reports: u64,
    node_sequence_error_reports: u64,
    node_error_count: u64,
    node_errors_this_run: u64,
    estop_frames_sent: u64,
    host_heartbeats_sent: u64,
});

/// `modulator` → `plant`: the automation's impedance gains Z_A and its intent θ_A.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_contract::ImpedanceCommand")]
pub struct ImpedanceCommand {
    /// Sequence number and the time the command is valid from.
    pub stamp: Stamp,
    /// B_A.
    pub damping_nms_per_rad: f64,
    /// K_A.
    pub stiffness_nm_per_rad: f64,
    /// θ_A: the automation's intent.
    pub intent_rad: f64,
    /// θ̇_A (the plant extrapolates θ_A with it between commands).
    pub intent_rate_rad_per_s: f64,
    /// θ̈_A (for the seed's voltage feedback, Eq. 3.6).
    pub intent_accel_rad_per_s2: f64,
    /// Γ_A = [Γ_bA, Γ_kA], the modulator's input (0 for fixed-impedance policies).
    pub gamma: [f64; 2],
    /// ‖F‖ of the last C/GMRES update (0 for fixed-impedance policies).
    pub kkt_norm: f64,
    /// Solve time of the last update, ns.
    pub solve_ns: u64,
    /// GMRES iterations of the last update.
    pub iterations: u32,
    /// [`PolicyCode`].
    pub policy: u8,
    /// The modulator is in its fallback (fixed safe impedance) and why ([`FallbackCode`]).
    pub fallback: u8,
    /// The sharing scheme in force ([`SchemeCode`]; `None` for a fixed-impedance policy).
    pub scheme: u8,
    /// Padding, zero.
    pub reserved: [u8; 1],
    /// `[w_1, w_2, w_3]` in force (Eq. 2.18: track the driver, track the automation, the
    /// differential torque); the adaptive scheme moves them with the grip level. Zero for a
    /// fixed-impedance policy.
    pub weights: [f64; 3],
}

fields!(ImpedanceCommand {
    stamp: stamp,
    damping_nms_per_rad: f64,
    stiffness_nm_per_rad: f64,
    intent_rad: f64,
    intent_rate_rad_per_s: f64,
    intent_accel_rad_per_s2: f64,
    gamma: [f64; 0 1],
    kkt_norm: f64,
    solve_ns: u64,
    iterations: u32,
    policy: u8,
    fallback: u8,
    scheme: u8,
    reserved: skip,
    weights: [f64; 0 1 2],
});

/// The sharing scheme an [`ImpedanceCommand`] was computed under (seed §2.4, §3.2.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum SchemeCode {
    /// No scheme: a fixed-impedance policy.
    None = 0,
    /// Assistive.
    Assistive = 1,
    /// Active-Safety.
    ActiveSafety = 2,
    /// Adaptive (the weights follow the grip level).
    Adaptive = 3,
    /// Chapter 4's higher level: the weights are the automation's path weights
    /// `[w_AR, w_AL, w_Aθ]` (seed Eq. 4.9), re-weighted online by the adaptation policy.
    Conventions = 4,
}

impl SchemeCode {
    /// From a code; `None` if unknown.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::None,
            1 => Self::Assistive,
            2 => Self::ActiveSafety,
            3 => Self::Adaptive,
            4 => Self::Conventions,
            _ => return None,
        })
    }

    /// A short name for logs and CSV files.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Assistive => "assistive",
            Self::ActiveSafety => "active-safety",
            Self::Adaptive => "adaptive",
            Self::Conventions => "conventions",
        }
    }
}

/// Which policy produced an [`ImpedanceCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum PolicyCode {
    /// Fixed Z_A from config (the seed's non-adaptive baseline).
    Fixed = 0,
    /// Nominal NMPC (C/GMRES).
    Nmpc = 1,
    /// NMPC with the polynomial-chaos surrogate.
    NmpcPc = 2,
    /// Chapter 4's automation: the mode's Z_A, θ_A from the open-loop Nash game.
    Conventions = 3,
}

/// Why the modulator fell back to its safe impedance (0: it did not).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FallbackCode {
    /// Not in fallback.
    None = 0,
    /// ‖F‖ diverged.
    Diverged = 1,
    /// A value was not finite.
    NonFinite = 2,
    /// Its input (rig state) is stale.
    StaleInput = 3,
    /// The policy rejected its input (a non-finite measurement or parameter).
    InvalidInput = 4,
    /// The NMPC's (re)initial solve did not converge.
    InitFailed = 5,
    /// The NMPC's divergence monitor: too many updates of its window with ‖F‖ above the
    /// solver's tolerance, or a solution off its bound parameterisation's branch
    /// (`nmpc.monitor_*`, docs/nmpc.md).
    Struggling = 6,
    /// The policy's output lay outside `automation.min_*/max_*` (never applied).
    OutOfBounds = 7,
}

impl PolicyCode {
    /// From a code; `None` if unknown.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::Fixed,
            1 => Self::Nmpc,
            2 => Self::NmpcPc,
            3 => Self::Conventions,
            _ => return None,
        })
    }
}

impl FallbackCode {
    /// From a code; `None` if unknown.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::None,
            1 => Self::Diverged,
            2 => Self::NonFinite,
            3 => Self::StaleInput,
            4 => Self::InvalidInput,
            5 => Self::InitFailed,
            6 => Self::Struggling,
            7 => Self::OutOfBounds,
            _ => return None,
        })
    }

    /// A short name for logs and CSV files.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Diverged => "diverged",
            Self::NonFinite => "non-finite",
            Self::StaleInput => "stale-input",
            Self::InvalidInput => "invalid-input",
            Self::InitFailed => "init-failed",
            Self::Struggling => "struggling",
            Self::OutOfBounds => "out-of-bounds",
        }
    }
}

impl ImpedanceCommand {
    /// Checks gains are finite and non-negative, the intent finite and the codes known.
    pub fn validate(&self) -> Result<(), InvalidMessage> {
        const M: &str = "ImpedanceCommand";
        in_range(M, "damping_nms_per_rad", self.damping_nms_per_rad, 0.0, 1e4)?;
        in_range(
            M,
            "stiffness_nm_per_rad",
            self.stiffness_nm_per_rad,
            0.0,
            1e5,
        )?;
        in_range(M, "intent_rad", self.intent_rad, -100.0, 100.0)?;
        finite(M, "intent_rate_rad_per_s", self.intent_rate_rad_per_s)?;
        finite(M, "intent_accel_rad_per_s2", self.intent_accel_rad_per_s2)?;
        PolicyCode::from_code(self.policy).ok_or(InvalidMessage::UnknownCode {
            message: M,
            field: "policy",
            code: self.policy,
        })?;
        FallbackCode::from_code(self.fallback).ok_or(InvalidMessage::UnknownCode {
            message: M,
            field: "fallback",
            code: self.fallback,
        })?;
        SchemeCode::from_code(self.scheme).ok_or(InvalidMessage::UnknownCode {
            message: M,
            field: "scheme",
            code: self.scheme,
        })?;

        Ok(())
    }
}

/// `plant` → `modulator`, supervisor, recorder: the rig's state after one 1 kHz cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_contract::RigState")]
pub struct RigState {
    /// Sequence number (= loop cycle) and the cycle's time.
    pub stamp: Stamp,
    /// θ_S (estimated from the encoder).
    pub column_angle_rad: f64,
    /// θ̇_S (estimated).
    pub column_rate_rad_per_s: f64,
    /// θ̈_S (estimated).
    pub column_accel_rad_per_s2: f64,
    /// τ_T (measured).
    pub sensor_torque_nm: f64,
    /// Normalised grip G_f,n (seed Eq. 3.3), clamped to [0, 1].
    pub grip_normalised: f64,
    /// Ẑ_H: estimated B_H from the grip level (§3.2.3).
    pub driver_damping_nms_per_rad: f64,
    /// Ẑ_H: estimated K_H.
    pub driver_stiffness_nm_per_rad: f64,
    /// Z_A in force this cycle: B_A.
    pub automation_damping_nms_per_rad: f64,
    /// Z_A in force this cycle: K_A.
    pub automation_stiffness_nm_per_rad: f64,
    /// θ_A in force this cycle (extrapolated from the last command).
    pub automation_intent_rad: f64,
    /// θ̇_A in force this cycle.
    pub automation_intent_rate_rad_per_s: f64,
    /// τ_A the impedance law asked for, at the column.
    pub automation_torque_nm: f64,
    /// Duty requested from the motor driver.
    pub duty: f64,
    /// Vehicle: lateral velocity v_y (bicycle model, Eq. 4.4).
    pub vehicle_lateral_velocity_m_per_s: f64,
    /// Vehicle: yaw rate r.
    pub vehicle_yaw_rate_rad_per_s: f64,
    /// Vehicle: lateral position y.
    pub vehicle_lateral_position_m: f64,
    /// Vehicle: yaw angle ψ.
    pub vehicle_yaw_rad: f64,
    /// Vehicle: distance travelled along the road.
    pub vehicle_distance_m: f64,
    /// Index of the grip level (0 = low .. 4 = high).
    pub grip_level: u8,
    /// The sensor sample this cycle used was stale (or missing).
    pub sensors_stale: bool,
    /// The impedance command in force is stale (older than its bound); Z_A is the fallback.
    pub impedance_stale: bool,
    /// The motor status is stale.
    pub motor_stale: bool,
    /// Padding, zero.
    pub reserved: [u8; 4],
    /// Sequence number of the sensor sample used.
    pub sensor_seq: u64,
    /// Sequence number of the impedance command used.
    pub impedance_seq: u64,
}

fields!(RigState {
    stamp: stamp,
    column_angle_rad: f64,
    column_rate_rad_per_s: f64,
    column_accel_rad_per_s2: f64,
    sensor_torque_nm: f64,
    grip_normalised: f64,
    driver_damping_nms_per_rad: f64,
    driver_stiffness_nm_per_rad: f64,
    automation_damping_nms_per_rad: f64,
    automation_stiffness_nm_per_rad: f64,
    automation_intent_rad: f64,
    automation_intent_rate_rad_per_s: f64,
    automation_torque_nm: f64,
    duty: f64,
    vehicle_lateral_velocity_m_per_s: f64,
    vehicle_yaw_rate_rad_per_s: f64,
    vehicle_lateral_position_m: f64,
    vehicle_yaw_rad: f64,
    vehicle_distance_m: f64,
    grip_level: u8,
    sensors_stale: bool,
    impedance_stale: bool,
    motor_stale: bool,
    reserved: skip,
    sensor_seq: u64,
    impedance_seq: u64,
});

/// A side of the road at an obstacle, as carried in [`WorldState`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum SideCode {
    /// No obstacle ahead.
    None = 0,
    /// Pass on the left.
    Left = 1,
    /// Pass on the right.
    Right = 2,
}

impl SideCode {
    /// From a code; `None` if unknown.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::None,
            1 => Self::Left,
            2 => Self::Right,
            _ => return None,
        })
    }
}

/// The grip asked of the driver at an obstacle (Table 3.2), as carried in [`WorldState`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum GripRequestCode {
    /// No obstacle ahead.
    None = 0,
    /// A low grip.
    Low = 1,
    /// A high grip.
    High = 2,
}

impl GripRequestCode {
    /// From a code; `None` if unknown.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::None,
            1 => Self::Low,
            2 => Self::High,
            _ => return None,
        })
    }
}

/// `plant` → `modulator`, `rig-emu` (a simulated participant's view), recorder, display:
/// the chapter-3 world after one 1 kHz cycle (seed §3.2; only in a study run, whose
/// scenario has a `[study]` section). Positions in the course's frame (m, x east, y north,
/// headings counterclockwise from +x); lateral offsets left positive.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_contract::WorldState")]
pub struct WorldState {
    /// Sequence number (= loop cycle, as [`RigState`]'s) and the cycle's time.
    pub stamp: Stamp,
    /// The vehicle's centre of gravity: x.
    pub vehicle_x_m: f64,
    /// The centre of gravity: y.
    pub vehicle_y_m: f64,
    /// The vehicle's heading ψ.
    pub vehicle_heading_rad: f64,
    /// The rear axle (what pure pursuit steers from): x.
    pub rear_axle_x_m: f64,
    /// The rear axle: y.
    pub rear_axle_y_m: f64,
    /// The rear axle's centreline station (the course position), m.
    pub station_m: f64,
    /// The centre of gravity's lateral offset from the centreline, m, left positive.
    pub lateral_offset_m: f64,
    /// δ: the road-wheel angle the vehicle steered with this cycle (θ_S / steering ratio).
    pub road_wheel_angle_rad: f64,
    /// θ_A: the automation's pure pursuit on its reference path, column angle.
    pub automation_intent_rad: f64,
    /// θ̂_H: the same law on the driver's instructed path (§3.2.3), column angle.
    pub driver_intent_estimate_rad: f64,
    /// The next obstacle's centre station, m (0 when there is none).
    pub next_obstacle_station_m: f64,
    /// Along-road distance from the rear axle to the next obstacle's centre, m (0: none).
    pub next_obstacle_distance_m: f64,
    /// The next obstacle's index along the road (0 = first); meaningful when
    /// `has_next_obstacle`.
    pub next_obstacle_index: u32,
    /// An obstacle lies ahead.
    pub has_next_obstacle: bool,
    /// It is perceptible yet (within `course.visibility_m`).
    pub next_obstacle_visible: bool,
    /// The automation's side there ([`SideCode`]).
    pub automation_side: u8,
    /// The side asked of the driver ([`SideCode`]).
    pub driver_side: u8,
    /// The grip asked of the driver ([`GripRequestCode`]).
    pub grip_request: u8,
    /// Same intent (the two sides agree).
    pub cooperative: bool,
    /// The vehicle has passed the course's end.
    pub finished: bool,
    /// Padding, zero.
    pub reserved: [u8; 5],
}

fields!(WorldState {
    stamp: stamp,
    vehicle_x_m: f64,
    vehicle_y_m: f64,
    vehicle_heading_rad: f64,
    rear_axle_x_m: f64,
    rear_axle_y_m: f64,
    station_m: f64,
    lateral_offset_m: f64,
    road_wheel_angle_rad: f64,
    automation_intent_rad: f64,
    driver_intent_estimate_rad: f64,
    next_obstacle_station_m: f64,
    next_obstacle_distance_m: f64,
    next_obstacle_index: u32,
    has_next_obstacle: bool,
    next_obstacle_visible: bool,
    automation_side: u8,
    driver_side: u8,
    grip_request: u8,
    cooperative: bool,
    finished: bool,
    reserved: skip,
});

impl WorldState {
    /// Checks that every value is finite and every code known.
    pub fn validate(&self) -> Result<(), InvalidMessage> {
        const M: &str = "WorldState";
        for (field, v) in [
            ("vehicle_x_m", self.vehicle_x_m),
            ("vehicle_y_m", self.vehicle_y_m),
            ("vehicle_heading_rad", self.vehicle_heading_rad),
            ("rear_axle_x_m", self.rear_axle_x_m),
            ("rear_axle_y_m", self.rear_axle_y_m),
            ("station_m", self.station_m),
            ("lateral_offset_m", self.lateral_offset_m),
            ("road_wheel_angle_rad", self.road_wheel_angle_rad),
            ("next_obstacle_station_m", self.next_obstacle_station_m),
            ("next_obstacle_distance_m", self.next_obstacle_distance_m),
        ] {
            finite(M, field, v)?;
        }
        in_range(
            M,
            "automation_intent_rad",
            self.automation_intent_rad,
            -100.0,
            100.0,
        )?;
        in_range(
            M,
            "driver_intent_estimate_rad",
            self.driver_intent_estimate_rad,
            -100.0,
            100.0,
        )?;
        for (field, code) in [
            ("automation_side", self.automation_side),
            ("driver_side", self.driver_side),
        ] {
            SideCode::from_code(code).ok_or(InvalidMessage::UnknownCode {
                message: M,
                field,
                code,
            })?;
        }
        GripRequestCode::from_code(self.grip_request).ok_or(InvalidMessage::UnknownCode {
            message: M,
            field: "grip_request",
            code: self.grip_request,
        })?;
        Ok(())
    }
}

/// Log2 histogram buckets of a timing quantity: bucket k counts values in [2^k, 2^(k+1)) µs,
/// bucket 0 also counts values below 1 µs.
pub const HISTOGRAM_BUCKETS: usize = 24;

/// `plant` → supervisor: the 1 kHz loop's timing since its start.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("rig_contract::LoopTiming")]
pub struct LoopTiming {
    /// Sequence number and time.
    pub stamp: Stamp,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles skipped after stalls (missed-tick policy: skip and count).
    pub skipped: u64,
    /// Cycles whose compute time exceeded the period.
    pub overruns: u64,
    /// Largest wake lateness, ns.
    pub max_lateness_ns: u64,
    /// Largest compute time, ns.
    pub max_compute_ns: u64,
    /// Wake lateness histogram (see [`HISTOGRAM_BUCKETS`]).
    pub lateness_us_log2: [u64; HISTOGRAM_BUCKETS],
    /// Compute time histogram.
    pub compute_us_log2: [u64; HISTOGRAM_BUCKETS],
}

fields!(LoopTiming {
    stamp: stamp,
    cycles: u64,
    skipped: u64,
    overruns: u64,
    max_lateness_ns: u64,
    max_compute_ns: u64,
    lateness_us_log2: [u64; 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23],
    compute_us_log2: [u64; 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23],
});

impl LoopTiming {
    /// Adds one value (ns) to a log2-µs histogram.
    pub fn record(hist: &mut [u64; HISTOGRAM_BUCKETS], ns: u64) {
        let us = ns / 1_000;
        let k = if us == 0 {
            0
        } else {
            (63 - us.leading_zeros()) as usize
        };
        hist[k.min(HISTOGRAM_BUCKETS - 1)] += 1;
    }

    /// The value below which a fraction `q` of the histogram lies (upper bucket edge, µs).
    pub fn quantile_us(hist: &[u64; HISTOGRAM_BUCKETS], q: f64) -> u64 {
        let total: u64 = hist.iter().sum();
        if total == 0 {
            return 0;
        }
        let target = (q.clamp(0.0, 1.0) * total as f64).ceil() as u64;
        let mut acc = 0;
        for (k, n) in hist.iter().enumerate() {
            acc += n;
            if acc >= target {
                return 1u64 << (k + 1);
            }
        }
        1u64 << HISTOGRAM_BUCKETS
    }
}

/// Lock-step clock: the supervisor (or an in-process runner) tells every service to run one
/// step at simulated time `t_ns`; services answer with [`StepDone`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("rig_contract::StepRequest")]
pub struct StepRequest {
    /// Sequence number (= step index) and the simulated time of the step.
    pub stamp: Stamp,
    /// Which phase of the step runs now (services run in a fixed order inside one step, so a
    /// step is deterministic: see `docs/architecture.md`).
    pub phase: u8,
    /// Set on the last request of a run: services finish and exit.
    pub last: bool,
    /// Padding, zero.
    pub reserved: [u8; 6],
}

fields!(StepRequest {
    stamp: stamp,
    phase: u8,
    last: bool,
    reserved: skip,
});

/// A service's answer to a [`StepRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("rig_contract::StepDone")]
pub struct StepDone {
    /// Sequence number of the answering service's messages, and the step's time.
    pub stamp: Stamp,
    /// The step index answered.
    pub step: u64,
    /// The phase answered.
    pub phase: u8,
    /// The answering service ([`ServiceId`] code), so a barrier can name who answered.
    pub service: u8,
    /// Padding, zero.
    pub reserved: [u8; 6],
}

fields!(StepDone {
    stamp: stamp,
    step: u64,
    phase: u8,
    service: u8,
    reserved: skip,
});

/// Every service's heartbeat and counters, for `rig status`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("rig_contract::ServiceStatus")]
pub struct ServiceStatus {
    /// Sequence number and time.
    pub stamp: Stamp,
    /// Which service ([`ServiceId`] code).
    pub service: u8,
    /// Its state ([`ServiceStateCode`]).
    pub state: u8,
    /// Padding, zero.
    pub reserved: [u8; 6],
    /// Main-loop iterations.
    pub iterations: u64,
    /// Messages published.
    pub published: u64,
    /// Inputs rejected (invalid or stale).
    pub rejected: u64,
    /// Process id.
    pub pid: u64,
}

fields!(ServiceStatus {
    stamp: stamp,
    service: u8,
    state: u8,
    reserved: skip,
    iterations: u64,
    published: u64,
    rejected: u64,
    pid: u64,
});

/// Lifecycle state of a service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum ServiceStateCode {
    /// Starting up.
    Starting = 0,
    /// Running normally.
    Running = 1,
    /// Running with a degraded input (stale or invalid).
    Degraded = 2,
    /// Shutting down (safe state driven).
    Stopping = 3,
}

impl ServiceStateCode {
    /// Every state.
    pub const ALL: [ServiceStateCode; 4] = [
        ServiceStateCode::Starting,
        ServiceStateCode::Running,
        ServiceStateCode::Degraded,
        ServiceStateCode::Stopping,
    ];

    /// From a code; `None` if unknown.
    pub fn from_code(c: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|s| *s as u8 == c)
    }

    /// In words, for the status block.
    pub fn name(self) -> &'static str {
        match self {
            ServiceStateCode::Starting => "starting",
            ServiceStateCode::Running => "running",
            ServiceStateCode::Degraded => "degraded",
            ServiceStateCode::Stopping => "stopping",
        }
    }
}

// ---------------------------------------------------------------- the supervisor's topics

/// Bytes of [`RigInfo::config_toml`]: the resolved configuration as TOML. The largest
/// shipped preset serialises to 4677 bytes (`rig_info_holds_every_shipped_configuration_...`
/// in rig-supervisor, which also checks every shipped scenario); 16 KiB leaves room for a
/// lab's own settings (a longer `[rig] name`, more sections).
pub const RIG_INFO_CONFIG_BYTES: usize = 16 * 1024;
/// Bytes of each short text field of [`RigInfo`] (names, origins, the bus's description).
pub const RIG_INFO_TEXT_BYTES: usize = 256;
/// [`RigInfo::format`] of this contract: a reader that finds another refuses the message.
pub const RIG_INFO_FORMAT: u32 = 1;

/// Why a [`RigInfo`] cannot be built or read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum RigInfoError {
    /// A text does not fit its fixed-size field.
    #[error("RigInfo.{field}: {len} bytes do not fit the field's {max} bytes")]
    TooLong {
        /// The field.
        field: &'static str,
        /// The text's length.
        len: usize,
        /// The field's size.
        max: usize,
    },
    /// A text contains a NUL byte (the fields are NUL-padded).
    #[error("RigInfo.{field}: the text contains a NUL byte")]
    Nul {
        /// The field.
        field: &'static str,
    },
    /// A field read back is not UTF-8.
    #[error("RigInfo.{field} is not UTF-8 (byte {at})")]
    NotUtf8 {
        /// The field.
        field: &'static str,
        /// Where the first invalid byte is.
        at: usize,
    },
    /// The message is of another format.
    #[error("RigInfo format {found}, this reader reads format {RIG_INFO_FORMAT}")]
    Format {
        /// The format found.
        found: u32,
    },
    /// The clock code is unknown.
    #[error("RigInfo.clock = {found} is no clock code (0 lock-step, 1 real-time)")]
    Clock {
        /// The code found.
        found: u8,
    },
}

fn put_text(field: &'static str, dst: &mut [u8], text: &str) -> Result<(), RigInfoError> {
    if text.len() > dst.len() {
        return Err(RigInfoError::TooLong {
            field,
            len: text.len(),
            max: dst.len(),
        });
    }
    if text.as_bytes().contains(&0) {
        return Err(RigInfoError::Nul { field });
    }
    dst.fill(0);
    dst[..text.len()].copy_from_slice(text.as_bytes());
    Ok(())
}

fn get_text<'a>(field: &'static str, src: &'a [u8]) -> Result<&'a str, RigInfoError> {
    let end = src.iter().position(|b| *b == 0).unwrap_or(src.len());
    std::str::from_utf8(&src[..end]).map_err(|e| RigInfoError::NotUtf8 {
        field,
        at: e.valid_up_to(),
    })
}

/// `rig up` → every command that talks to the rig (`rig estop`, `rig inject`, `rig reset`,
/// `rig status`): what the running rig runs on. Published once by `rig up` before any
/// service starts, kept (history 1) until the run ends. The whole resolved configuration
/// (its `[bus]` section included) travels as TOML in a fixed-size, NUL-padded array; the
/// texts are NUL-padded UTF-8.
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("rig_contract::RigInfo")]
pub struct RigInfo {
    /// Sequence number and the time `rig up` published it (CLOCK_MONOTONIC).
    pub stamp: Stamp,
    /// [`RIG_INFO_FORMAT`].
    pub format: u32,
    /// The clock: [`RigInfo::CLOCK_LOCK_STEP`] or [`RigInfo::CLOCK_REAL_TIME`].
    pub clock: u8,
    /// `--hardware`: the real nodes, no emulator.
    pub hardware: bool,
    /// Padding, zero.
    pub reserved: [u8; 2],
    /// The supervisor's process id.
    pub supervisor_pid: u64,
    /// The scenario's name.
    pub scenario_name: [u8; RIG_INFO_TEXT_BYTES],
    /// Where the scenario came from: `shipped` or the file given to `--scenario`.
    pub scenario_origin: [u8; RIG_INFO_TEXT_BYTES],
    /// Where the configuration came from: `scenario` (its preset) or the `--config` file.
    pub config_origin: [u8; RIG_INFO_TEXT_BYTES],
    /// The bus in words (`virtual bus vbus1 on domain d`, `SocketCAN vcan0`).
    pub bus: [u8; RIG_INFO_TEXT_BYTES],
    /// The resolved configuration as TOML (`RigConfig::to_toml_string`).
    pub config_toml: [u8; RIG_INFO_CONFIG_BYTES],
}

impl Default for RigInfo {
    fn default() -> Self {
        Self {
            stamp: Stamp::default(),
            format: RIG_INFO_FORMAT,
            clock: 0,
            hardware: false,
            reserved: [0; 2],
            supervisor_pid: 0,
            scenario_name: [0; RIG_INFO_TEXT_BYTES],
            scenario_origin: [0; RIG_INFO_TEXT_BYTES],
            config_origin: [0; RIG_INFO_TEXT_BYTES],
            bus: [0; RIG_INFO_TEXT_BYTES],
            config_toml: [0; RIG_INFO_CONFIG_BYTES],
        }
    }
}

impl std::fmt::Debug for RigInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigInfo")
            .field("stamp", &self.stamp)
            .field("format", &self.format)
            .field("clock", &self.clock)
            .field("hardware", &self.hardware)
            .field("supervisor_pid", &self.supervisor_pid)
            .field(
                "scenario_name",
                &get_text("scenario_name", &self.scenario_name),
            )
            .field("bus", &get_text("bus", &self.bus))
            .finish_non_exhaustive()
    }
}

/// The texts of a [`RigInfo`], read back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RigInfoText<'a> {
    /// [`RigInfo::scenario_name`].
    pub scenario_name: &'a str,
    /// [`RigInfo::scenario_origin`].
    pub scenario_origin: &'a str,
    /// [`RigInfo::config_origin`].
    pub config_origin: &'a str,
    /// [`RigInfo::bus`].
    pub bus: &'a str,
    /// [`RigInfo::config_toml`].
    pub config_toml: &'a str,
}

impl RigInfo {
    /// [`RigInfo::clock`] of a lock-step run.
    pub const CLOCK_LOCK_STEP: u8 = 0;
    /// [`RigInfo::clock`] of a real-time run.
    pub const CLOCK_REAL_TIME: u8 = 1;

    /// Fills the text fields; an error names the field that does not fit.
    pub fn set_texts(&mut self, t: &RigInfoText<'_>) -> Result<(), RigInfoError> {
        put_text("scenario_name", &mut self.scenario_name, t.scenario_name)?;
        put_text(
            "scenario_origin",
            &mut self.scenario_origin,
            t.scenario_origin,
        )?;
        put_text("config_origin", &mut self.config_origin, t.config_origin)?;
        put_text("bus", &mut self.bus, t.bus)?;
        put_text("config_toml", &mut self.config_toml, t.config_toml)
    }

    /// The text fields, checked (format, clock code, UTF-8).
    pub fn texts(&self) -> Result<RigInfoText<'_>, RigInfoError> {
        if self.format != RIG_INFO_FORMAT {
            return Err(RigInfoError::Format { found: self.format });
        }
        if self.clock > Self::CLOCK_REAL_TIME {
            return Err(RigInfoError::Clock { found: self.clock });
        }
        Ok(RigInfoText {
            scenario_name: get_text("scenario_name", &self.scenario_name)?,
            scenario_origin: get_text("scenario_origin", &self.scenario_origin)?,
            config_origin: get_text("config_origin", &self.config_origin)?,
            bus: get_text("bus", &self.bus)?,
            config_toml: get_text("config_toml", &self.config_toml)?,
        })
    }
}

/// What the supervisor knows of the safe-state latch ([`SupervisorBoard::latch`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum LatchCode {
    /// No [`SafetyState`] from the motor driver yet: unknown.
    NoSafetyState = 0,
    /// The motor driver's newest [`SafetyState`] says clear.
    Clear = 1,
    /// The motor driver's newest [`SafetyState`] says latched.
    Latched = 2,
    /// The newest [`SafetyState`] is too old to stand for now: unknown.
    Stale = 3,
    /// The motor driver died: unknown.
    DriverDead = 4,
    /// The motor driver hung: unknown.
    DriverHung = 5,
}

impl LatchCode {
    /// Every code.
    pub const ALL: [LatchCode; 6] = [
        LatchCode::NoSafetyState,
        LatchCode::Clear,
        LatchCode::Latched,
        LatchCode::Stale,
        LatchCode::DriverDead,
        LatchCode::DriverHung,
    ];
    /// From a code.
    pub fn from_code(c: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|x| *x as u8 == c)
    }
}

/// A service's health as the supervisor sees it ([`SupervisorBoard::services`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum HealthCode {
    /// Not part of this run.
    NotInRun = 0,
    /// Heartbeats arrive.
    Alive = 1,
    /// Started, no heartbeat yet.
    NoHeartbeat = 2,
    /// Its heartbeat is older than the status's silence bound (not yet taken as hung).
    Silent = 3,
    /// Hung (heartbeat silent, main loop stuck, no lock-step answer).
    Hung = 4,
    /// Exited.
    Dead = 5,
}

impl HealthCode {
    /// Every code.
    pub const ALL: [HealthCode; 6] = [
        HealthCode::NotInRun,
        HealthCode::Alive,
        HealthCode::NoHeartbeat,
        HealthCode::Silent,
        HealthCode::Hung,
        HealthCode::Dead,
    ];
    /// From a code.
    pub fn from_code(c: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|x| *x as u8 == c)
    }
    /// In words.
    pub fn name(self) -> &'static str {
        match self {
            HealthCode::NotInRun => "not in this run",
            HealthCode::Alive => "alive",
            HealthCode::NoHeartbeat => "no heartbeat",
            HealthCode::Silent => "silent",
            HealthCode::Hung => "hung",
            HealthCode::Dead => "dead",
        }
    }
}

/// The most active faults a [`SupervisorBoard`] lists.
pub const BOARD_MAX_FAULTS: usize = 32;
/// Entries of [`SupervisorBoard::services`], indexed by `ServiceId` code.
pub const BOARD_SERVICES: usize = 8;

/// `rig up` → `rig status`, remote monitors: the supervisor's fault board. The faults
/// active now (kept by the supervisor from every fault message since the start of the
/// run, never aged out), the latch as the supervisor knows it, every service's health.
/// Republished on every change and at least every `host.supervisor.poll_period_s`; the
/// topic keeps the last one (history 1).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_contract::SupervisorBoard")]
pub struct SupervisorBoard {
    /// Sequence number and time (the run's clock: simulated in lock-step).
    pub stamp: Stamp,
    /// [`LatchCode`].
    pub latch: u8,
    /// The latch's cause (`FaultCode`) when latched (the last known when unknown), else 0.
    pub latch_cause_code: u8,
    /// The cause's source (`ServiceId` code), else 0.
    pub latch_cause_source: u8,
    /// The last known latch before it became unknown: 1 latched, 0 clear or never known.
    pub last_known_latched: bool,
    /// Padding, zero.
    pub reserved: [u8; 4],
    /// [`HealthCode`] per `ServiceId` code.
    pub services: [u8; BOARD_SERVICES],
    /// When the latch was set (the motor driver's clock), 0 when clear or unknown.
    pub latched_since_ns: u64,
    /// Times the latch was set in this run (the motor driver's count).
    pub latch_count: u64,
    /// Faults active now (may be more than the [`BOARD_MAX_FAULTS`] listed).
    pub active_total: u64,
    /// Entries of `active` in use.
    pub active_len: u64,
    /// Fault messages the supervisor has seen in this run.
    pub faults_seen: u64,
    /// The active faults (their onset messages), by (source, code).
    pub active: [crate::safety::Fault; BOARD_MAX_FAULTS],
}

impl SupervisorBoard {
    /// The latch code, if known.
    pub fn latch_code(&self) -> Option<LatchCode> {
        LatchCode::from_code(self.latch)
    }
    /// The health of `service`.
    pub fn health(&self, service: ServiceId) -> Option<HealthCode> {
        self.services
            .get(service as usize)
            .and_then(|c| HealthCode::from_code(*c))
    }
    /// The active faults listed.
    pub fn active_faults(&self) -> &[crate::safety::Fault] {
        let n = usize::try_from(self.active_len)
            .unwrap_or(BOARD_MAX_FAULTS)
            .min(BOARD_MAX_FAULTS);
        &self.active[..n]
    }
}

#[cfg(test)]
mod supervisor_topic_tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn texts<'a>(toml: &'a str, name: &'a str) -> RigInfoText<'a> {
        RigInfoText {
            scenario_name: name,
            scenario_origin: "shipped",
            config_origin: "scenario",
            bus: "virtual bus vbus1 on domain d",
            config_toml: toml,
        }
    }

    #[test]
    fn rig_info_texts_round_trip_and_too_long_or_nul_texts_are_refused_by_field() {
        let mut i = RigInfo::default();
        i.set_texts(&texts("[bus]\nname = \"vbus1\"\n", "four-modes"))
            .unwrap();
        let t = i.texts().unwrap();
        assert_eq!(t.scenario_name, "four-modes");
        assert_eq!(t.config_toml, "[bus]\nname = \"vbus1\"\n");
        assert_eq!(t.bus, "virtual bus vbus1 on domain d");
        // A shorter text overwrites a longer one completely.
        i.set_texts(&texts("x", "u")).unwrap();
        assert_eq!(i.texts().unwrap().scenario_name, "u");
        assert_eq!(i.texts().unwrap().config_toml, "x");
        let long = "a".repeat(RIG_INFO_TEXT_BYTES + 1);
        assert_eq!(
            i.set_texts(&texts("x", &long)).unwrap_err(),
            RigInfoError::TooLong {
                field: "scenario_name",
                len: RIG_INFO_TEXT_BYTES + 1,
                max: RIG_INFO_TEXT_BYTES
            }
        );
        let full = "b".repeat(RIG_INFO_CONFIG_BYTES);
        i.set_texts(&texts(&full, "u")).unwrap();
        assert_eq!(i.texts().unwrap().config_toml.len(), RIG_INFO_CONFIG_BYTES);
        assert_eq!(
            i.set_texts(&texts("a\0b", "u")).unwrap_err(),
            RigInfoError::Nul {
                field: "config_toml"
            }
        );
    }

    #[test]
    fn a_rig_info_of_another_format_or_with_bad_bytes_is_refused() {
        let i = RigInfo {
            format: 7,
            ..RigInfo::default()
        };
        assert_eq!(i.texts().unwrap_err(), RigInfoError::Format { found: 7 });
        let mut i = RigInfo {
            clock: 9,
            ..RigInfo::default()
        };
        assert_eq!(i.texts().unwrap_err(), RigInfoError::Clock { found: 9 });
        i.clock = RigInfo::CLOCK_REAL_TIME;
        i.bus[0] = b'o';
        i.bus[1] = 0xff;
        assert_eq!(
            i.texts().unwrap_err(),
            RigInfoError::NotUtf8 {
                field: "bus",
                at: 1
            }
        );
    }

    #[test]
    fn board_codes_round_trip_and_the_active_list_is_bounded() {
        for c in LatchCode::ALL {
            assert_eq!(LatchCode::from_code(c as u8), Some(c));
        }
        for c in HealthCode::ALL {
            assert_eq!(HealthCode::from_code(c as u8), Some(c));
        }
        for (i, c) in ServiceStateCode::ALL.into_iter().enumerate() {
            assert_eq!(c as usize, i);
            assert_eq!(ServiceStateCode::from_code(c as u8), Some(c));
        }
        assert_eq!(ServiceStateCode::from_code(4), None);
        assert_eq!(LatchCode::from_code(200), None);
        let b = SupervisorBoard {
            active_len: u64::MAX,
            ..SupervisorBoard::default()
        };
        assert_eq!(b.active_faults().len(), BOARD_MAX_FAULTS);
        assert_eq!(
            SupervisorBoard::default().health(ServiceId::MotorDriver),
            Some(HealthCode::NotInRun)
        );
    }
}
