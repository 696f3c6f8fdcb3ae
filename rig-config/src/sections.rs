//! The sections of [`crate::RigConfig`]. Units are in the field names (SI throughout:
//! rad, s, N·m, kg·m², A, V, Ω, H). Where a value is not in the seed (motor electrics,
//! sensor noise), the preset says where it came from.

use crate::validate::fmt_num;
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
        c.rule(
            !self.name.is_empty(),
            "name",
            &self.name,
            "a non-empty string",
            "names the run in headers and logs",
        );
        c.rule(
            is_identifier(&self.domain, MAX_DOMAIN_LEN),
            "domain",
            &self.domain,
            DOMAIN_RULE,
            "every shared-memory file of the rig carries it",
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

/// Largest damping any impedance key accepts (Z_A, Z_H, grip levels, the column's load).
pub const DAMPING_MAX_NMS_PER_RAD: f64 = 100.0;
/// Largest stiffness any impedance key accepts.
pub const STIFFNESS_MAX_NM_PER_RAD: f64 = 1000.0;
/// Why the impedance keys are bounded there.
pub const IMPEDANCE_SOURCE: &str = "Tables 2.1 and 4.1: 0.1-3; the TAT200 measures ±50 N·m (Table 3.1), which 100 N·m·s/rad reaches at 0.5 rad/s and 1000 N·m/rad at 0.05 rad";
/// Longest run (and so the latest time any scenario key may name), one day.
pub const MAX_RUN_S: f64 = 86_400.0;
/// Why times are bounded by a run.
pub const RUN_TIME_SOURCE: &str = "at most one run: a day (86 400 s)";
/// Largest wheel angle any key accepts: two turns each way.
pub const WHEEL_ANGLE_MAX_RAD: f64 = 12.6;
/// Why angles are bounded there.
pub const ANGLE_SOURCE: &str = "§2.4: 1 rad; within two turns of the wheel each way (12.6 rad)";
/// Largest grip force any key accepts.
pub const GRIP_FORCE_MAX_N: f64 = 500.0;
const GRIP_SOURCE: &str =
    "a hand's grip on a wheel rim stays below 500 N; the TAL220 reads 98 N (Table 3.1)";
/// Memory coefficients α of Eq. 2.3 are negative, with a time constant from 1 ms to 1000 s.
pub const ALPHA_MIN_PER_S: f64 = 1e-3;
/// See [`ALPHA_MIN_PER_S`].
pub const ALPHA_MAX_PER_S: f64 = 1e3;
const ALPHA_SOURCE: &str =
    "Table 2.1: -1 /s; stable (< 0) with a time constant from 1 ms (the loop) to 1000 s";
/// Activation coefficients β of Eq. 2.3, either sign.
pub const BETA_MAX: f64 = 1e3;
const BETA_SOURCE: &str = "Tables 2.1 and 4.1: 0.1 and 1";

/// The memory and activation coefficients of an impedance's dynamics (seed Eq. 2.3), the
/// driver's and the automation's alike: `alpha_*` stable (< 0), `beta_*` of either sign.
fn impedance_dynamics(c: &mut Checker, alpha: [f64; 2], beta: [f64; 2]) {
    for (key, a) in ["alpha_damping_per_s", "alpha_stiffness_per_s"]
        .into_iter()
        .zip(alpha)
    {
        c.range(key, a, -ALPHA_MAX_PER_S, -ALPHA_MIN_PER_S, ALPHA_SOURCE);
    }
    for (key, b) in ["beta_damping", "beta_stiffness"].into_iter().zip(beta) {
        c.range(key, b, -BETA_MAX, BETA_MAX, BETA_SOURCE);
    }
}

/// Which CAN bus the rig's processes attach to. Read by hand (see its `Deserialize`) so
/// that a mistyped value names its key: serde's internally tagged enums report only the
/// section.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "backend", rename_all = "kebab-case")]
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

const BACKENDS: &[&str] = &["virtual", "socketcan", "socketcand"];

impl<'de> Deserialize<'de> for BusSection {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut t = toml::Table::deserialize(d)?;
        let backend = match t.remove("backend") {
            Some(toml::Value::String(b)) => b,
            Some(other) => {
                return Err(D::Error::custom(format!(
                    "key `bus.backend` = {other}: expected one of {BACKENDS:?}"
                )));
            }
            None => return Err(D::Error::missing_field("backend")),
        };
        let mut field = |key: &'static str| -> Result<toml::Value, D::Error> {
            t.remove(key).ok_or_else(|| D::Error::missing_field(key))
        };
        fn typed<T: serde::de::DeserializeOwned, E: Error>(
            key: &str,
            v: toml::Value,
        ) -> Result<T, E> {
            let shown = v.to_string();
            T::deserialize(v).map_err(|e: toml::de::Error| {
                E::custom(format!(
                    "key `bus.{key}` = {shown}: {}",
                    e.message().trim_end()
                ))
            })
        }
        let bus = match backend.as_str() {
            "virtual" => BusSection::Virtual {
                name: typed("name", field("name")?)?,
                reader_queue_frames: typed("reader_queue_frames", field("reader_queue_frames")?)?,
            },
            "socketcan" => BusSection::Socketcan {
                interface: typed("interface", field("interface")?)?,
            },
            "socketcand" => BusSection::Socketcand {
                host: typed("host", field("host")?)?,
                port: typed("port", field("port")?)?,
                bus: typed("bus", field("bus")?)?,
            },
            other => return Err(D::Error::unknown_variant(other, BACKENDS)),
        };
        if let Some(k) = t.keys().next() {
            return Err(D::Error::custom(format!(
                "unknown key `bus.{k}` for backend = {backend:?}"
            )));
        }
        Ok(bus)
    }
}

impl Validate for BusSection {
    fn validate(&self, c: &mut Checker) {
        match self {
            BusSection::Virtual {
                name,
                reader_queue_frames,
            } => {
                c.rule(
                    is_identifier(name, 32),
                    "name",
                    name,
                    "1-32 characters of [a-z0-9_-]",
                    "like a network interface name: vbus0",
                );
                c.int_range(
                    "reader_queue_frames",
                    *reader_queue_frames,
                    16,
                    1 << 20,
                    "16 frames is 16 ms of the 1 kHz frames; 2^20 frames of 64 B is 64 MiB of shared memory per reader",
                );
            }
            BusSection::Socketcan { interface } => {
                c.rule(
                    !interface.is_empty() && interface.len() < 16,
                    "interface",
                    interface,
                    "a network interface name of 1-15 characters",
                    "Linux's IFNAMSIZ is 16 bytes with the NUL",
                );
            }
            BusSection::Socketcand { host, port, bus } => {
                c.rule(
                    !host.is_empty(),
                    "host",
                    host,
                    "a host name or address",
                    "the socketcand server",
                );
                c.rule(*port != 0, "port", port, "1-65535", "a TCP port");
                c.rule(
                    !bus.is_empty() && bus.len() < 16,
                    "bus",
                    bus,
                    "a bus name of 1-15 characters",
                    "the server's interface name (IFNAMSIZ)",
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
        c.range(
            "wheel_inertia_kg_m2",
            self.wheel_inertia_kg_m2,
            1e-4,
            1.0,
            "Table 2.1: 0.01; a hand wheel with its hub is 0.01-0.1 kg·m²",
        );
        c.range(
            "column_inertia_kg_m2",
            self.column_inertia_kg_m2,
            1e-5,
            1.0,
            "Table 2.1: 0.01; a steering column with its pulley is 1e-4-0.1 kg·m²",
        );
        c.range(
            "motor_inertia_kg_m2",
            self.motor_inertia_kg_m2,
            1e-6,
            0.1,
            "Table 2.1: 1e-3; rotors of 0.1-1 kW DC motors are 1e-5-1e-2 kg·m²",
        );
        c.range(
            "torque_sensor_stiffness_nm_per_rad",
            self.torque_sensor_stiffness_nm_per_rad,
            1.0,
            1e5,
            "Table 2.1: 1000; torsion-bar torque sensors are 1e2-1e4 N·m/rad",
        );
        c.range(
            "torque_sensor_damping_nms_per_rad",
            self.torque_sensor_damping_nms_per_rad,
            0.0,
            10.0,
            "not in the seed (0); a torsion bar's structural damping is far below its critical 2·sqrt(K_T·J) ≈ 6 N·m·s/rad",
        );
        c.range(
            "column_damping_nms_per_rad",
            self.column_damping_nms_per_rad,
            0.0,
            DAMPING_MAX_NMS_PER_RAD,
            IMPEDANCE_SOURCE,
        );
        c.range(
            "column_stiffness_nm_per_rad",
            self.column_stiffness_nm_per_rad,
            0.0,
            STIFFNESS_MAX_NM_PER_RAD,
            IMPEDANCE_SOURCE,
        );
        c.range(
            "belt_ratio",
            self.belt_ratio,
            0.1,
            20.0,
            "Table 2.1: 1; the rig's 72:15 belt is 4.8 (Table 3.1)",
        );
        c.range(
            "wheel_angle_limit_rad",
            self.wheel_angle_limit_rad,
            0.5,
            WHEEL_ANGLE_MAX_RAD,
            "±450° = 7.85 rad is a typical lock to lock; at most two turns each way",
        );
        c.range(
            "end_stop_stiffness_nm_per_rad",
            self.end_stop_stiffness_nm_per_rad,
            0.0,
            1e5,
            "not in the seed; a rubber-buffered stop is 5000 (50 N·m at 10 mrad); 0 disables the stops",
        );
        c.range(
            "end_stop_damping_nms_per_rad",
            self.end_stop_damping_nms_per_rad,
            0.0,
            1e3,
            "not in the seed; 5 gives ζ ≈ 0.3 against J_SW + J_H",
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
        c.range(
            "resistance_ohm",
            self.resistance_ohm,
            1e-3,
            100.0,
            "AmpFlow A28-150 (Table 3.1): about 0.07 Ω; small DC motors up to tens of Ω",
        );
        c.range(
            "inductance_h",
            self.inductance_h,
            1e-6,
            0.1,
            "DC motors of this class: 1e-5-1e-3 H",
        );
        c.range(
            "torque_constant_nm_per_a",
            self.torque_constant_nm_per_a,
            1e-3,
            10.0,
            "A28-150: about 0.04 N·m/A; k_I = k_b in SI units",
        );
        c.range(
            "back_emf_v_s_per_rad",
            self.back_emf_v_s_per_rad,
            1e-3,
            10.0,
            "A28-150: about 0.04 V·s/rad; k_b = k_I in SI units",
        );
        c.range(
            "viscous_friction_nms_per_rad",
            self.viscous_friction_nms_per_rad,
            0.0,
            0.1,
            "a motor's bearings and brushes: 1e-5-1e-3 N·m·s/rad",
        );
        c.range(
            "supply_voltage_v",
            self.supply_voltage_v,
            1.0,
            60.0,
            "Table 3.1: 24 V; the rig's bridges are safety extra-low voltage (≤ 60 V DC)",
        );
        c.range(
            "pwm_frequency_hz",
            self.pwm_frequency_hz,
            100.0,
            100_000.0,
            "§3.2.2: 3 kHz; H-bridges switch at 1-100 kHz",
        );
        c.range(
            "current_limit_a",
            self.current_limit_a,
            0.1,
            200.0,
            "the BTN7960 board: 15 A (Table 3.1); the ideal-actuator presets: 100 A",
        );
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
        c.range(
            "arm_inertia_kg_m2",
            self.arm_inertia_kg_m2,
            1e-4,
            1.0,
            "Table 2.1: 1e-3; a forearm's inertia about the wheel's axis is below 0.5 kg·m²",
        );
        c.range(
            "mean_damping_nms_per_rad",
            self.mean_damping_nms_per_rad,
            0.0,
            DAMPING_MAX_NMS_PER_RAD,
            IMPEDANCE_SOURCE,
        );
        c.range(
            "mean_stiffness_nm_per_rad",
            self.mean_stiffness_nm_per_rad,
            0.0,
            STIFFNESS_MAX_NM_PER_RAD,
            IMPEDANCE_SOURCE,
        );
        c.range(
            "damping_sigma_nms_per_rad",
            self.damping_sigma_nms_per_rad,
            0.0,
            DAMPING_MAX_NMS_PER_RAD / 10.0,
            "§2.4: at most 0.05; a tenth of the damping range",
        );
        c.range(
            "stiffness_sigma_nm_per_rad",
            self.stiffness_sigma_nm_per_rad,
            0.0,
            STIFFNESS_MAX_NM_PER_RAD / 10.0,
            "§2.4: at most 0.1; a tenth of the stiffness range",
        );
        impedance_dynamics(
            c,
            [self.alpha_damping_per_s, self.alpha_stiffness_per_s],
            [self.beta_damping, self.beta_stiffness],
        );
        c.range(
            "damping_noise_per_sqrt_s",
            self.damping_noise_per_sqrt_s,
            0.0,
            10.0,
            "not in the seed (0.01); noise beyond 10/√s swamps the damping range in a second",
        );
        c.range(
            "stiffness_noise_per_sqrt_s",
            self.stiffness_noise_per_sqrt_s,
            0.0,
            100.0,
            "not in the seed (0.02); noise beyond 100/√s swamps the stiffness range in a second",
        );
        c.range(
            "grip_force_at_zero_stiffness_n",
            self.grip_force_at_zero_stiffness_n,
            0.0,
            GRIP_FORCE_MAX_N,
            GRIP_SOURCE,
        );
        c.range(
            "grip_force_per_stiffness_n_rad_per_nm",
            self.grip_force_per_stiffness_n_rad_per_nm,
            0.0,
            GRIP_FORCE_MAX_N,
            "the emulator's grip-impedance relation (40): a grip force per N·m/rad, at most the largest grip",
        );
        c.range(
            "intent_delay_s",
            self.intent_delay_s,
            0.0,
            MAX_RUN_S,
            RUN_TIME_SOURCE,
        );
        c.range(
            "intent_transition_s",
            self.intent_transition_s,
            1e-3,
            MAX_RUN_S,
            "§2.4: 5 s; at least one 1 kHz cycle, at most a run",
        );
        c.range(
            "intent_hold_s",
            self.intent_hold_s,
            0.0,
            MAX_RUN_S,
            RUN_TIME_SOURCE,
        );
        c.range(
            "intent_amplitude_rad",
            self.intent_amplitude_rad,
            -WHEEL_ANGLE_MAX_RAD,
            WHEEL_ANGLE_MAX_RAD,
            ANGLE_SOURCE,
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
    /// Lowest B_A any policy may command (seed Eq. 2.9: `B_A ≥ 0`, passivity: a negative
    /// damping feeds energy into the wheel). The NMPC's B_A stays in
    /// `[min_damping_nms_per_rad, max_damping_nms_per_rad]` by construction, and the plant
    /// raises `impedance-range` (safe state) for a command outside it.
    pub min_damping_nms_per_rad: f64,
    /// Highest B_A any policy may command (the motor's torque, see
    /// `realisable_rate_error_rad_per_s`).
    pub max_damping_nms_per_rad: f64,
    /// Lowest K_A (seed Eq. 2.9: `K_A ≥ 0`; a negative stiffness pushes the wheel away from θ_A).
    pub min_stiffness_nm_per_rad: f64,
    /// Highest K_A (the motor's torque over the rig's working angle range, see
    /// `realisable_angle_error_rad`).
    pub max_stiffness_nm_per_rad: f64,
    /// The largest `|θ_A − θ_S|` at which the impedance law's torque must still be realisable:
    /// `max_stiffness · this + max_damping · realisable_rate_error_rad_per_s` must not exceed
    /// the column torque at `host.safety.current_limit_a` (`belt_ratio · torque_constant ·
    /// current limit`), so that the highest Z_A the policy may command does not itself trip
    /// the safe state inside the working range.
    pub realisable_angle_error_rad: f64,
    /// The largest `|θ̇_A − θ̇_S|` of the same rule.
    pub realisable_rate_error_rad_per_s: f64,
}

impl Automation {
    /// `[B_A, K_A]` lower bounds.
    pub fn impedance_min(&self) -> [f64; 2] {
        [self.min_damping_nms_per_rad, self.min_stiffness_nm_per_rad]
    }

    /// `[B_A, K_A]` upper bounds.
    pub fn impedance_max(&self) -> [f64; 2] {
        [self.max_damping_nms_per_rad, self.max_stiffness_nm_per_rad]
    }

    /// `true` if `[B_A, K_A]` lies within the bounds (NaN never does).
    pub fn impedance_in_bounds(&self, z: [f64; 2]) -> bool {
        impedance_within(z, self.impedance_min(), self.impedance_max())
    }
}

/// `true` if `[B_A, K_A]` lies within `[lo, hi]` per gain (NaN never does): the one test of
/// Z_A's bounds the modulator, the sweep and the configuration share.
pub fn impedance_within(z: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> bool {
    (0..2).all(|i| z[i] >= lo[i] && z[i] <= hi[i])
}

impl Validate for Automation {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "initial_damping_nms_per_rad",
            self.initial_damping_nms_per_rad,
            0.0,
            DAMPING_MAX_NMS_PER_RAD,
            IMPEDANCE_SOURCE,
        );
        c.range(
            "initial_stiffness_nm_per_rad",
            self.initial_stiffness_nm_per_rad,
            0.0,
            STIFFNESS_MAX_NM_PER_RAD,
            IMPEDANCE_SOURCE,
        );
        impedance_dynamics(
            c,
            [self.alpha_damping_per_s, self.alpha_stiffness_per_s],
            [self.beta_damping, self.beta_stiffness],
        );
        c.range(
            "voltage_feedback_inertia",
            self.voltage_feedback_inertia,
            0.0,
            1.0,
            "Eq. 3.6: J_A = 1e-6 V·s²/rad, a small acceleration gain",
        );
        const LOWER: &str = "Eq. 2.9: Z_A ≥ 0 (passivity); a positive floor keeps some impedance";
        const UPPER: &str = "the motor's torque over the working range (realisable_*), below the keys' common ceiling";
        c.range(
            "min_damping_nms_per_rad",
            self.min_damping_nms_per_rad,
            0.0,
            DAMPING_MAX_NMS_PER_RAD,
            LOWER,
        );
        c.range(
            "max_damping_nms_per_rad",
            self.max_damping_nms_per_rad,
            1e-3,
            DAMPING_MAX_NMS_PER_RAD,
            UPPER,
        );
        c.range(
            "min_stiffness_nm_per_rad",
            self.min_stiffness_nm_per_rad,
            0.0,
            STIFFNESS_MAX_NM_PER_RAD,
            LOWER,
        );
        c.range(
            "max_stiffness_nm_per_rad",
            self.max_stiffness_nm_per_rad,
            1e-3,
            STIFFNESS_MAX_NM_PER_RAD,
            UPPER,
        );
        c.range(
            "realisable_angle_error_rad",
            self.realisable_angle_error_rad,
            1e-3,
            2.0 * WHEEL_ANGLE_MAX_RAD,
            "§2.4: intents of ±1 rad, θ_A = −0.9 θ_H; at most the whole range of two turns each way",
        );
        c.range(
            "realisable_rate_error_rad_per_s",
            self.realisable_rate_error_rad_per_s,
            0.0,
            100.0,
            "§2.4: Eq. 2.24 turns at < 1 rad/s; a driver's fast turn is ~10 rad/s",
        );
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
            "US Digital HB6M (Table 3.1): 4096; optical encoders up to 2^20",
        );
        c.int_range(
            "encoder_edges_per_pulse",
            self.encoder_edges_per_pulse,
            1,
            4,
            "quadrature decoding counts at most 4 edges per pulse",
        );
        c.range(
            "torque_range_nm",
            self.torque_range_nm,
            0.1,
            1000.0,
            "TAT200 (Table 3.1): ±50 N·m; steering torque sensors 5-200 N·m",
        );
        c.range(
            "torque_resolution_nm",
            self.torque_resolution_nm,
            1e-6,
            1.0,
            "not in the seed: a 16-bit conversion of ±50 N·m is 0.0015 N·m",
        );
        c.range(
            "torque_noise_nm",
            self.torque_noise_nm,
            0.0,
            1.0,
            "not in the seed (0.005); 1 N·m of noise is 2 % of the TAT200's range",
        );
        c.range(
            "grip_capacity_n",
            self.grip_capacity_n,
            1.0,
            GRIP_FORCE_MAX_N * 10.0,
            "TAL220 (Table 3.1): 10 kg = 98 N; load cells for hand grips up to 5 kN",
        );
        c.int_range(
            "grip_adc_bits",
            self.grip_adc_bits,
            8,
            24,
            "HX711 (Table 3.1): 24 bits",
        );
        c.range(
            "grip_rate_hz",
            self.grip_rate_hz,
            1.0,
            1000.0,
            "HX711: 10 or 80 Hz; at most the 1 kHz loop",
        );
        c.range(
            "grip_noise_n",
            self.grip_noise_n,
            0.0,
            100.0,
            "not in the seed (0.05)",
        );
        c.require(
            self.torque_resolution_nm < self.torque_range_nm,
            "torque_resolution_nm",
            fmt_num(self.torque_resolution_nm),
            "below torque_range_nm (one LSB of the reading)",
        );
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
        c.range(
            "fast_cycle_s",
            self.fast_cycle_s,
            1e-4,
            0.1,
            "docs/can-protocol.md: 1 ms; a CAN bus carries the rig's frames at 10 kHz at most",
        );
        c.range(
            "heartbeat_cycle_s",
            self.heartbeat_cycle_s,
            0.01,
            10.0,
            "docs/can-protocol.md: 100 ms",
        );
        c.int_range(
            "motor_watchdog_cycles",
            self.motor_watchdog_cycles,
            1,
            1000,
            "5 cycles (5 ms); at most 1 s of the 1 kHz command without the output zeroed",
        );
        c.range(
            "motor_duty_limit",
            self.motor_duty_limit,
            0.0,
            1.0,
            "a PWM duty is a fraction",
        );
        c.range(
            "motor_duty_rate_limit_per_s",
            self.motor_duty_rate_limit_per_s,
            1e-3,
            1e4,
            "200 /s; see the cross-key rule against fast_cycle_s",
        );
        c.require(
            self.motor_duty_rate_limit_per_s * self.fast_cycle_s <= 1.0,
            "motor_duty_rate_limit_per_s",
            fmt_num(self.motor_duty_rate_limit_per_s),
            &format!(
                "at most 1 / nodes.fast_cycle_s = {} per s (a slew limit that lets the duty swing full scale within one cycle limits nothing)",
                fmt_num(1.0 / self.fast_cycle_s)
            ),
        );
        c.int_range(
            "emulator_substeps",
            self.emulator_substeps,
            1,
            1000,
            "20 (a 50 µs physics step in a 1 ms cycle)",
        );
        c.int_range(
            "host_heartbeat_missed_max",
            self.host_heartbeat_missed_max,
            1,
            100,
            "3 periods (300 ms) before the motor node declares the host lost",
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

impl Vehicle {
    /// Every parameter with its dotted key (all must be finite and > 0 for the model).
    pub fn parameters(&self) -> [(&'static str, f64); 8] {
        [
            ("vehicle.mass_kg", self.mass_kg),
            ("vehicle.yaw_inertia_kg_m2", self.yaw_inertia_kg_m2),
            ("vehicle.cg_to_front_axle_m", self.cg_to_front_axle_m),
            ("vehicle.cg_to_rear_axle_m", self.cg_to_rear_axle_m),
            ("vehicle.steering_ratio", self.steering_ratio),
            (
                "vehicle.front_cornering_stiffness_n_per_rad",
                self.front_cornering_stiffness_n_per_rad,
            ),
            (
                "vehicle.rear_cornering_stiffness_n_per_rad",
                self.rear_cornering_stiffness_n_per_rad,
            ),
            ("vehicle.speed_m_per_s", self.speed_m_per_s),
        ]
    }

    /// The first parameter that is not finite and > 0, if any.
    pub fn first_non_positive(&self) -> Option<(&'static str, f64)> {
        self.parameters()
            .into_iter()
            .find(|(_, v)| !(v.is_finite() && *v > 0.0))
    }

    /// A_V and B_V of the linear bicycle model, seed Eq. 4.4-4.6 with row 2's signs
    /// corrected (rig-plant's `vehicle` module docs give the derivation), for the state
    /// `[v_y, r, y, ψ]` and the column angle θ_S as input (B_V already divides by r_sw).
    /// The one definition the plant's vehicle and chapter 4's coupled model share.
    pub fn lateral_matrices(&self) -> ([[f64; 4]; 4], [f64; 4]) {
        let (m, iz, lf, lr) = (
            self.mass_kg,
            self.yaw_inertia_kg_m2,
            self.cg_to_front_axle_m,
            self.cg_to_rear_axle_m,
        );
        let (cf, cr, vx, rsw) = (
            self.front_cornering_stiffness_n_per_rad,
            self.rear_cornering_stiffness_n_per_rad,
            self.speed_m_per_s,
            self.steering_ratio,
        );
        let a = [
            [
                -(cf + cr) / (m * vx),
                (-lf * cf + lr * cr) / (m * vx) - vx,
                0.0,
                0.0,
            ],
            [
                (-lf * cf + lr * cr) / (iz * vx),
                -(lf * lf * cf + lr * lr * cr) / (iz * vx),
                0.0,
                0.0,
            ],
            [1.0, 0.0, 0.0, vx],
            [0.0, 1.0, 0.0, 0.0],
        ];
        let b = [cf / (m * rsw), lf * cf / (iz * rsw), 0.0, 0.0];
        (a, b)
    }
}

impl Validate for Vehicle {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "mass_kg",
            self.mass_kg,
            100.0,
            50_000.0,
            "Table 4.1: 1385 kg; from a light quadricycle to a loaded truck",
        );
        c.range(
            "yaw_inertia_kg_m2",
            self.yaw_inertia_kg_m2,
            10.0,
            500_000.0,
            "Table 4.1: 2065 kg·m²",
        );
        c.range(
            "cg_to_front_axle_m",
            self.cg_to_front_axle_m,
            0.1,
            10.0,
            "Table 4.1: 1.114 m",
        );
        c.range(
            "cg_to_rear_axle_m",
            self.cg_to_rear_axle_m,
            0.1,
            10.0,
            "Table 4.1: 1.436 m",
        );
        c.range(
            "steering_ratio",
            self.steering_ratio,
            1.0,
            100.0,
            "Table 4.1: 15; cars are 10-20",
        );
        c.range(
            "front_cornering_stiffness_n_per_rad",
            self.front_cornering_stiffness_n_per_rad,
            1e3,
            1e7,
            "Table 4.1: 85 000 N/rad",
        );
        c.range(
            "rear_cornering_stiffness_n_per_rad",
            self.rear_cornering_stiffness_n_per_rad,
            1e3,
            1e7,
            "Table 4.1: 123 000 N/rad",
        );
        c.range(
            "speed_m_per_s",
            self.speed_m_per_s,
            0.5,
            60.0,
            "Table 4.1: 20 m/s; §3.2.1: 13 m/s; the linear bicycle model is for steady speeds up to ~200 km/h",
        );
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
        c.range(
            "calibration_min_n",
            self.calibration_min_n,
            0.0,
            GRIP_FORCE_MAX_N,
            GRIP_SOURCE,
        );
        c.range(
            "calibration_max_n",
            self.calibration_max_n,
            0.0,
            GRIP_FORCE_MAX_N,
            GRIP_SOURCE,
        );
        c.require(
            self.calibration_max_n > self.calibration_min_n,
            "calibration_max_n",
            fmt_num(self.calibration_max_n),
            "above calibration_min_n (Eq. 3.3 divides by their difference)",
        );
        c.rule(
            !self.levels.is_empty(),
            "levels",
            self.levels.len(),
            "at least one level",
            "§3.2.3 has five",
        );
        let mut prev = 0.0;
        for (i, l) in self.levels.iter().enumerate() {
            c.section(&format!("levels[{i}]"), |c| {
                c.rule(
                    !l.name.is_empty(),
                    "name",
                    &l.name,
                    "a non-empty string",
                    "names the level in the report",
                );
                c.range(
                    "upper",
                    l.upper,
                    0.0,
                    1.0,
                    "a normalised grip G_f,n (Eq. 3.3)",
                );
                c.require(
                    l.upper > prev,
                    "upper",
                    fmt_num(l.upper),
                    &format!("above the previous level's {} (ascending)", fmt_num(prev)),
                );
                c.range(
                    "damping_nms_per_rad",
                    l.damping_nms_per_rad,
                    0.0,
                    DAMPING_MAX_NMS_PER_RAD,
                    IMPEDANCE_SOURCE,
                );
                c.range(
                    "stiffness_nm_per_rad",
                    l.stiffness_nm_per_rad,
                    0.0,
                    STIFFNESS_MAX_NM_PER_RAD,
                    IMPEDANCE_SOURCE,
                );
            });
            prev = l.upper;
        }
        if let Some(last) = self.levels.last() {
            c.require(
                last.upper == 1.0,
                "levels",
                fmt_num(last.upper),
                "the last level's upper bound = 1",
            );
        }
    }
}
