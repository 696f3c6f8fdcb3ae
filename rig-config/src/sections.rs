//! The sections of [`crate::RigConfig`]. Units are in the field names (SI throughout:
//! rad, s, N·m, kg·m², A, V, Ω, H). Where a value is not in the seed (motor electrics,
//! sensor noise), the preset says where it came from.

use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// Where the rig lives on the host.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigSection {
    /// Human-readable name of this rig or run.
    pub name: String,
    /// iceoryx2 domain: every shared-memory file and service of this rig carries this prefix,
    /// so two rigs (or two tests) on one host never see each other. `[a-z0-9_-]`, 1 to
    /// [`MAX_DOMAIN_LEN`] chars.
    pub domain: String,
}

impl Validate for RigSection {
    fn validate(&self, c: &mut Checker) {
        c.require(
            !self.name.is_empty(),
            "name",
            &self.name,
            "a non-empty string",
        );
        c.require(
            is_identifier(&self.domain, MAX_DOMAIN_LEN),
            "domain",
            &self.domain,
            DOMAIN_RULE,
        );
    }
}

/// Longest domain name. iceoryx2 0.10 puts each event listener's unix socket at
/// `/tmp/iceoryx2/rig.<domain>/rig.<domain>.<id>.event`, the id a u128 of up to 39 decimal
/// digits: 69 + 2·len bytes, and a socket path holds at most 107 (`sun_path` is 108 bytes with
/// its NUL). So len ≤ 19; 16 leaves a margin. A longer domain fails deep inside iceoryx2 with
/// `ResourceCreationFailed`, hence this rule.
pub const MAX_DOMAIN_LEN: usize = 16;

/// The domain rule, as error messages state it.
pub const DOMAIN_RULE: &str = "1-16 characters of [a-z0-9_-] (iceoryx2's socket paths limit it)";

/// `true` if `s` is 1..=max characters of `[a-z0-9_-]`.
pub fn is_identifier(s: &str, max: usize) -> bool {
    !s.is_empty()
        && s.len() <= max
        && s.bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

/// Which CAN bus the rig's processes attach to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case", deny_unknown_fields)]
pub enum BusSection {
    /// The shared-memory virtual bus (iceoryx2), named within the rig's domain.
    Virtual {
        /// Bus name, `[a-z0-9_-]`, 1-32 chars (like an interface name: `vbus0`).
        name: String,
        /// Frames a slow reader may fall behind before it loses the oldest (counted).
        reader_queue_frames: u64,
    },
    /// The kernel's SocketCAN on an interface (can0 on the rig, vcan0 in tests).
    Socketcan {
        /// Interface name, e.g. `can0`.
        interface: String,
    },
    /// A socketcand server on another host (TCP).
    Socketcand {
        /// Host name or address of the server.
        host: String,
        /// TCP port of the server (socketcand's default is 29536).
        port: u16,
        /// The server's bus to open, e.g. `can0`.
        bus: String,
    },
}

impl Validate for BusSection {
    fn validate(&self, c: &mut Checker) {
        match self {
            BusSection::Virtual {
                name,
                reader_queue_frames,
            } => {
                c.require(
                    is_identifier(name, 32),
                    "name",
                    name,
                    "1-32 characters of [a-z0-9_-]",
                );
                c.int_range("reader_queue_frames", *reader_queue_frames, 16, 1 << 20);
            }
            BusSection::Socketcan { interface } => {
                c.require(
                    !interface.is_empty() && interface.len() < 16,
                    "interface",
                    interface,
                    "a network interface name of 1-15 characters",
                );
            }
            BusSection::Socketcand { host, port, bus } => {
                c.require(!host.is_empty(), "host", host, "a host name or address");
                c.require(*port != 0, "port", port, "1-65535");
                c.require(
                    !bus.is_empty() && bus.len() < 16,
                    "bus",
                    bus,
                    "a bus name of 1-15 characters",
                );
            }
        }
    }
}

/// Wheel, torque sensor, steering column and belt: seed Eq. 2.1-2.2c, Table 2.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mechanics {
    /// J_SW: steering-wheel inertia.
    pub wheel_inertia_kg_m2: f64,
    /// J_S: steering-column inertia.
    pub column_inertia_kg_m2: f64,
    /// J_M: motor rotor inertia (on the motor side of the belt).
    pub motor_inertia_kg_m2: f64,
    /// K_T: torsional stiffness of the differential torque sensor between wheel and column.
    pub torque_sensor_stiffness_nm_per_rad: f64,
    /// Structural damping across the torque sensor. Not in the seed (it has none); 0 keeps
    /// the seed's model.
    pub torque_sensor_damping_nms_per_rad: f64,
    /// b_S: viscous friction of the column to ground (seed §3.2.3's load model).
    pub column_damping_nms_per_rad: f64,
    /// k_S: column centring stiffness to ground (seed §3.2.3's load model; 0 = none).
    pub column_stiffness_nm_per_rad: f64,
    /// r_S / r_M: belt ratio, column angle per motor angle inverse (θ_M = (r_S/r_M) θ_S).
    /// Table 2.1 uses 1; the real rig's 72:15 belt gives 4.8.
    pub belt_ratio: f64,
    /// Mechanical end stops of the wheel, ± this angle.
    pub wheel_angle_limit_rad: f64,
    /// Stiffness of the wheel's end stops (a one-sided spring engaged beyond
    /// ±`wheel_angle_limit_rad`). Not in the seed. 0 disables the stops.
    pub end_stop_stiffness_nm_per_rad: f64,
    /// Damping of the wheel's end stops while engaged (the stop only pushes, never pulls).
    /// Not in the seed.
    pub end_stop_damping_nms_per_rad: f64,
}

impl Validate for Mechanics {
    fn validate(&self, c: &mut Checker) {
        c.positive("wheel_inertia_kg_m2", self.wheel_inertia_kg_m2);
        c.positive("column_inertia_kg_m2", self.column_inertia_kg_m2);
        c.positive("motor_inertia_kg_m2", self.motor_inertia_kg_m2);
        c.range(
            "torque_sensor_stiffness_nm_per_rad",
            self.torque_sensor_stiffness_nm_per_rad,
            1e-3,
            1e7,
        );
        c.non_negative(
            "torque_sensor_damping_nms_per_rad",
            self.torque_sensor_damping_nms_per_rad,
        );
        c.non_negative(
            "column_damping_nms_per_rad",
            self.column_damping_nms_per_rad,
        );
        c.non_negative(
            "column_stiffness_nm_per_rad",
            self.column_stiffness_nm_per_rad,
        );
        c.range("belt_ratio", self.belt_ratio, 0.01, 100.0);
        c.range(
            "wheel_angle_limit_rad",
            self.wheel_angle_limit_rad,
            0.1,
            50.0,
        );
        c.range(
            "end_stop_stiffness_nm_per_rad",
            self.end_stop_stiffness_nm_per_rad,
            0.0,
            1e7,
        );
        c.range(
            "end_stop_damping_nms_per_rad",
            self.end_stop_damping_nms_per_rad,
            0.0,
            1e5,
        );
    }
}

/// The DC motor and its H-bridge driver: seed Eq. 3.4-3.5 and Table 3.1 (AmpFlow A28-150,
/// BTN7960 bridge at 3 kHz). The seed gives no electrical values; presets take them from the
/// parts' data sheets and say so.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Motor {
    /// R: armature resistance.
    pub resistance_ohm: f64,
    /// L: armature inductance.
    pub inductance_h: f64,
    /// k_I: torque constant.
    pub torque_constant_nm_per_a: f64,
    /// k_b: back-EMF constant.
    pub back_emf_v_s_per_rad: f64,
    /// b_M: motor viscous friction.
    pub viscous_friction_nms_per_rad: f64,
    /// Bridge supply voltage (duty 1.0 applies this voltage).
    pub supply_voltage_v: f64,
    /// PWM switching frequency of the bridge.
    pub pwm_frequency_hz: f64,
    /// Current at which the bridge limits (BTN7960: 15 A per channel in Table 3.1's part).
    pub current_limit_a: f64,
}

impl Validate for Motor {
    fn validate(&self, c: &mut Checker) {
        c.positive("resistance_ohm", self.resistance_ohm);
        c.positive("inductance_h", self.inductance_h);
        c.positive("torque_constant_nm_per_a", self.torque_constant_nm_per_a);
        c.positive("back_emf_v_s_per_rad", self.back_emf_v_s_per_rad);
        c.non_negative(
            "viscous_friction_nms_per_rad",
            self.viscous_friction_nms_per_rad,
        );
        c.range("supply_voltage_v", self.supply_voltage_v, 1.0, 60.0);
        c.range("pwm_frequency_hz", self.pwm_frequency_hz, 100.0, 100_000.0);
        c.range("current_limit_a", self.current_limit_a, 0.1, 200.0);
    }
}

/// The simulated driver: arm impedance (seed Eq. 2.2a), its dynamics (Eq. 2.3a) and the
/// relation between arm impedance and grip force.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Driver {
    /// J_H: arm inertia.
    pub arm_inertia_kg_m2: f64,
    /// Mean B_H (Z̄_H's first entry).
    pub mean_damping_nms_per_rad: f64,
    /// Mean K_H (Z̄_H's second entry).
    pub mean_stiffness_nm_per_rad: f64,
    /// σ of B_H across Monte-Carlo draws (seed: at most 0.05).
    pub damping_sigma_nms_per_rad: f64,
    /// σ of K_H across Monte-Carlo draws (seed: at most 0.1).
    pub stiffness_sigma_nm_per_rad: f64,
    /// α_bH: memory coefficient of B_H (< 0).
    pub alpha_damping_per_s: f64,
    /// α_kH: memory coefficient of K_H (< 0).
    pub alpha_stiffness_per_s: f64,
    /// β_bH: activation coefficient of B_H.
    pub beta_damping: f64,
    /// β_kH: activation coefficient of K_H.
    pub beta_stiffness: f64,
    /// Intensity of the white noise ϱ on B_H (per √s).
    pub damping_noise_per_sqrt_s: f64,
    /// Intensity of the white noise ϱ on K_H (per √s).
    pub stiffness_noise_per_sqrt_s: f64,
    /// Grip force the emulated driver exerts at zero arm stiffness.
    pub grip_force_at_zero_stiffness_n: f64,
    /// Grip force added per N·m/rad of arm stiffness (grip-impedance relation of the emulator).
    pub grip_force_per_stiffness_n_rad_per_nm: f64,
    /// T_1 of seed Eq. 2.24: time before the intent starts to move (§2.4: 1 s).
    pub intent_delay_s: f64,
    /// T_2 of seed Eq. 2.24: duration of each half-cosine transition (§2.4: 5 s).
    pub intent_transition_s: f64,
    /// T_3 of seed Eq. 2.24: time the intent holds its amplitude (§2.4: 2 s).
    pub intent_hold_s: f64,
    /// W of seed Eq. 2.24: amplitude of the intent (§2.4: 1 rad); its sign is the direction.
    pub intent_amplitude_rad: f64,
}

impl Validate for Driver {
    fn validate(&self, c: &mut Checker) {
        c.positive("arm_inertia_kg_m2", self.arm_inertia_kg_m2);
        c.non_negative("mean_damping_nms_per_rad", self.mean_damping_nms_per_rad);
        c.non_negative("mean_stiffness_nm_per_rad", self.mean_stiffness_nm_per_rad);
        c.non_negative("damping_sigma_nms_per_rad", self.damping_sigma_nms_per_rad);
        c.non_negative(
            "stiffness_sigma_nm_per_rad",
            self.stiffness_sigma_nm_per_rad,
        );
        c.negative("alpha_damping_per_s", self.alpha_damping_per_s);
        c.negative("alpha_stiffness_per_s", self.alpha_stiffness_per_s);
        c.finite("beta_damping", self.beta_damping);
        c.finite("beta_stiffness", self.beta_stiffness);
        c.non_negative("damping_noise_per_sqrt_s", self.damping_noise_per_sqrt_s);
        c.non_negative(
            "stiffness_noise_per_sqrt_s",
            self.stiffness_noise_per_sqrt_s,
        );
        c.non_negative(
            "grip_force_at_zero_stiffness_n",
            self.grip_force_at_zero_stiffness_n,
        );
        c.non_negative(
            "grip_force_per_stiffness_n_rad_per_nm",
            self.grip_force_per_stiffness_n_rad_per_nm,
        );
        c.range("intent_delay_s", self.intent_delay_s, 0.0, 1e6);
        c.range("intent_transition_s", self.intent_transition_s, 1e-3, 1e6);
        c.range("intent_hold_s", self.intent_hold_s, 0.0, 1e6);
        c.range(
            "intent_amplitude_rad",
            self.intent_amplitude_rad,
            -50.0,
            50.0,
        );
    }
}

/// The automation's low-level impedance and its dynamics: seed Eq. 2.2b, 2.3b, Table 2.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Automation {
    /// Initial (and non-adaptive baseline) B_A.
    pub initial_damping_nms_per_rad: f64,
    /// Initial (and non-adaptive baseline) K_A.
    pub initial_stiffness_nm_per_rad: f64,
    /// α_bA: memory coefficient of B_A (< 0).
    pub alpha_damping_per_s: f64,
    /// α_kA: memory coefficient of K_A (< 0).
    pub alpha_stiffness_per_s: f64,
    /// β_bA: activation coefficient of B_A.
    pub beta_damping: f64,
    /// β_kA: activation coefficient of K_A.
    pub beta_stiffness: f64,
    /// J_A of seed Eq. 3.6: the small acceleration gain of the voltage state feedback.
    pub voltage_feedback_inertia: f64,
}

impl Validate for Automation {
    fn validate(&self, c: &mut Checker) {
        c.non_negative(
            "initial_damping_nms_per_rad",
            self.initial_damping_nms_per_rad,
        );
        c.non_negative(
            "initial_stiffness_nm_per_rad",
            self.initial_stiffness_nm_per_rad,
        );
        c.negative("alpha_damping_per_s", self.alpha_damping_per_s);
        c.negative("alpha_stiffness_per_s", self.alpha_stiffness_per_s);
        c.finite("beta_damping", self.beta_damping);
        c.finite("beta_stiffness", self.beta_stiffness);
        c.non_negative("voltage_feedback_inertia", self.voltage_feedback_inertia);
    }
}

/// Sensors of the steering and grip nodes: seed Table 3.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// Encoder pulses per revolution (US Digital HB6M: 4096).
    pub encoder_pulses_per_rev: u64,
    /// Edges counted per pulse (quadrature: 4).
    pub encoder_edges_per_pulse: u64,
    /// Full-scale range of the torque sensor, ± this torque (TAT200: 50 N·m).
    pub torque_range_nm: f64,
    /// Resolution of the torque reading (one LSB).
    pub torque_resolution_nm: f64,
    /// Standard deviation of the torque sensor's noise.
    pub torque_noise_nm: f64,
    /// Capacity of the grip load cell (TAL220: 10 kg).
    pub grip_capacity_n: f64,
    /// Resolution of the ADC (HX711: 24 bits).
    pub grip_adc_bits: u64,
    /// Output data rate of the HX711 (10 or 80 Hz; the rig uses 80).
    pub grip_rate_hz: f64,
    /// Standard deviation of the grip reading's noise.
    pub grip_noise_n: f64,
}

impl Validate for Sensors {
    fn validate(&self, c: &mut Checker) {
        c.int_range(
            "encoder_pulses_per_rev",
            self.encoder_pulses_per_rev,
            1,
            1 << 20,
        );
        c.int_range(
            "encoder_edges_per_pulse",
            self.encoder_edges_per_pulse,
            1,
            4,
        );
        c.range("torque_range_nm", self.torque_range_nm, 0.1, 1000.0);
        c.positive("torque_resolution_nm", self.torque_resolution_nm);
        c.non_negative("torque_noise_nm", self.torque_noise_nm);
        c.positive("grip_capacity_n", self.grip_capacity_n);
        c.int_range("grip_adc_bits", self.grip_adc_bits, 8, 24);
        c.range("grip_rate_hz", self.grip_rate_hz, 1.0, 1000.0);
        c.non_negative("grip_noise_n", self.grip_noise_n);
    }
}

/// Firmware behaviour of the CAN nodes: cycle times and watchdogs (docs/can-protocol.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Nodes {
    /// Cycle of the 1 kHz frames (motor command, steering state, motor state).
    pub fast_cycle_s: f64,
    /// Heartbeat cycle of every node.
    pub heartbeat_cycle_s: f64,
    /// The motor node zeroes its output after this many consecutive cycles without a valid
    /// motor command.
    pub motor_watchdog_cycles: u64,
    /// The motor node's own duty limit, |duty| <= this (independent of the host's limit).
    pub motor_duty_limit: f64,
    /// The motor node's own duty slew limit, per second.
    pub motor_duty_rate_limit_per_s: f64,
    /// Physics sub-steps per fast cycle in the emulator.
    pub emulator_substeps: u64,
    /// The motor node declares the host lost after this many heartbeat periods
    /// (`heartbeat_cycle_s`) without a `Heartbeat_Host` in Operational: it leaves
    /// Operational, turns the bridge off and latches `WatchdogTripped` (docs/can-protocol.md).
    pub host_heartbeat_missed_max: u64,
}

impl Validate for Nodes {
    fn validate(&self, c: &mut Checker) {
        c.range("fast_cycle_s", self.fast_cycle_s, 1e-4, 0.1);
        c.range("heartbeat_cycle_s", self.heartbeat_cycle_s, 0.01, 10.0);
        c.int_range("motor_watchdog_cycles", self.motor_watchdog_cycles, 1, 1000);
        c.range("motor_duty_limit", self.motor_duty_limit, 0.0, 1.0);
        c.positive(
            "motor_duty_rate_limit_per_s",
            self.motor_duty_rate_limit_per_s,
        );
        c.int_range("emulator_substeps", self.emulator_substeps, 1, 1000);
        c.int_range(
            "host_heartbeat_missed_max",
            self.host_heartbeat_missed_max,
            1,
            100,
        );
    }
}

/// Vehicle: linear bicycle model, seed Eq. 4.4-4.6 and Table 4.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    /// m: total mass.
    pub mass_kg: f64,
    /// I_z: yaw moment of inertia.
    pub yaw_inertia_kg_m2: f64,
    /// l_f: CG to front axle.
    pub cg_to_front_axle_m: f64,
    /// l_r: CG to rear axle.
    pub cg_to_rear_axle_m: f64,
    /// r_sw: steering ratio (wheel angle per road-wheel angle).
    pub steering_ratio: f64,
    /// C_αf: front cornering stiffness.
    pub front_cornering_stiffness_n_per_rad: f64,
    /// C_αr: rear cornering stiffness.
    pub rear_cornering_stiffness_n_per_rad: f64,
    /// v_x: constant longitudinal speed (Table 4.1: 20 m/s; chapter 3's study: 13 m/s).
    pub speed_m_per_s: f64,
}

impl Validate for Vehicle {
    fn validate(&self, c: &mut Checker) {
        c.positive("mass_kg", self.mass_kg);
        c.positive("yaw_inertia_kg_m2", self.yaw_inertia_kg_m2);
        c.positive("cg_to_front_axle_m", self.cg_to_front_axle_m);
        c.positive("cg_to_rear_axle_m", self.cg_to_rear_axle_m);
        c.range("steering_ratio", self.steering_ratio, 1.0, 100.0);
        c.positive(
            "front_cornering_stiffness_n_per_rad",
            self.front_cornering_stiffness_n_per_rad,
        );
        c.positive(
            "rear_cornering_stiffness_n_per_rad",
            self.rear_cornering_stiffness_n_per_rad,
        );
        c.range("speed_m_per_s", self.speed_m_per_s, 0.5, 60.0);
    }
}

/// One grip level of seed §3.2.3: normalised grip up to `upper` maps to this impedance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripLevel {
    /// Name of the level (low, medium-low, ...).
    pub name: String,
    /// Upper bound of normalised grip G_f,n for this level (the last level ends at 1).
    pub upper: f64,
    /// Estimated B_H at this level.
    pub damping_nms_per_rad: f64,
    /// Estimated K_H at this level.
    pub stiffness_nm_per_rad: f64,
}

/// Grip-force normalisation (seed Eq. 3.3) and the five impedance levels of §3.2.3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grip {
    /// G_f,min of the participant's calibration.
    pub calibration_min_n: f64,
    /// G_f,max of the participant's calibration.
    pub calibration_max_n: f64,
    /// Levels in ascending order of `upper`; the last has `upper = 1`.
    pub levels: Vec<GripLevel>,
}

impl Validate for Grip {
    fn validate(&self, c: &mut Checker) {
        c.non_negative("calibration_min_n", self.calibration_min_n);
        c.require(
            self.calibration_max_n.is_finite() && self.calibration_max_n > self.calibration_min_n,
            "calibration_max_n",
            self.calibration_max_n,
            "finite and > calibration_min_n",
        );
        c.require(
            !self.levels.is_empty(),
            "levels",
            self.levels.len(),
            "at least one level",
        );
        let mut prev = 0.0;
        for (i, l) in self.levels.iter().enumerate() {
            c.section(&format!("levels[{i}]"), |c| {
                c.require(
                    l.upper.is_finite() && l.upper > prev && l.upper <= 1.0,
                    "upper",
                    l.upper,
                    &format!("in ({prev}, 1], ascending"),
                );
                c.non_negative("damping_nms_per_rad", l.damping_nms_per_rad);
                c.non_negative("stiffness_nm_per_rad", l.stiffness_nm_per_rad);
            });
            prev = l.upper;
        }
        if let Some(last) = self.levels.last() {
            c.require(
                last.upper == 1.0,
                "levels",
                last.upper,
                "the last level's upper bound = 1",
            );
        }
    }
}
