//! Typed, validated configuration of the steering rig.
//!
//! Every parameter that the seed (the dissertation) names lives here as a named field with
//! its SI unit in the name, never as a constant in code. A configuration is TOML read through
//! serde; unknown keys are rejected, and every value is range-checked by [`Validate`]. An error
//! names the file, the key, the value and what is allowed.
//!
//! The seed's parameter tables ship as presets ([`presets`]). A config file may start from a
//! preset and override single keys:
//!
//! ```toml
//! preset = "seed-ch2-assistive"
//! [mechanics]
//! torque_sensor_stiffness_nm_per_rad = 800.0
//! ```
//!
//! The rig's CAN protocol is written once, as a DBC file, in `dbc/rig.dbc` ([`RIG_DBC`]).

pub mod calibration;
mod conventions;
pub mod ddpg;
mod error;
pub mod faults;
pub mod host;
mod nmpc;
pub mod populations;
pub mod presets;
mod profile;
pub mod reference;
mod scenario;
mod sections;
mod validate;
mod world;

pub use calibration::{CalibrationError, CalibrationMethod, CalibrationStore, GripCalibration};
pub use conventions::{AdaptationSection, ConventionsSection, InteractionMode, OnlineSection};
pub use ddpg::DdpgConfig;
pub use error::{ConfigError, Issue};
pub use host::Host;
pub use nmpc::*;
pub use profile::{Intent, IntentProfile, IntentSegment};
pub use scenario::*;
pub use sections::*;
pub use validate::{Checked, Checker, Validate, fmt_num};
pub use world::*;

use host::ModulatorPolicy;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The rig's CAN protocol as a DBC file (ids, layouts, scale factors, cycle times, units).
pub const RIG_DBC: &str = include_str!("../dbc/rig.dbc");

/// The whole configuration of one rig (or one simulated run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// Where the rig lives on the host: its iceoryx2 domain.
    pub rig: RigSection,
    /// Which CAN bus the rig's processes use.
    pub bus: BusSection,
    /// Wheel, torque sensor, column and belt (seed Eq. 2.1-2.2c, Table 2.1).
    pub mechanics: Mechanics,
    /// The DC motor and its H-bridge (seed Eq. 3.4-3.5, Table 3.1).
    pub motor: Motor,
    /// The simulated driver of the emulator (seed Eq. 2.2a, 2.3a, 2.24).
    pub driver: Driver,
    /// The automation's impedance dynamics (seed Eq. 2.3b, Table 2.1).
    pub automation: Automation,
    /// Sensor resolution, noise and update rates (seed Table 3.1).
    pub sensors: Sensors,
    /// Behaviour of the CAN nodes' firmware: cycle times and watchdogs.
    pub nodes: Nodes,
    /// The vehicle (bicycle model, seed Eq. 4.4-4.6, Table 4.1).
    pub vehicle: Vehicle,
    /// Grip-force normalisation and its impedance levels (seed Eq. 3.3, §3.2.3).
    pub grip: Grip,
    /// The NMPC impedance modulator (seed §2.3, Table 2.1 / 4.1).
    pub nmpc: Nmpc,
    /// The chapter-3 course: road, turns, obstacles (seed §3.2.2, Fig. 3.3).
    pub course: CourseSection,
    /// The automation's higher level: pure pursuit and the arcs around obstacles (seed §3.2.3).
    pub pursuit: PursuitSection,
    /// The protocol of seed Table 3.2 (§3.2.4): what each run's obstacles ask of the driver.
    pub protocol: ProtocolSection,
    /// The per-obstacle metrics of seed §3.2.5 (Fig. 3.4).
    pub metrics: MetricsSection,
    /// Chapter 4's convention formation: interaction modes, higher-level problems, Nash
    /// iteration, classification, obstacle scenario, map grid (seed §4.2-4.4, Table 4.1).
    pub conventions: ConventionsSection,
    /// The host processes: staleness bounds, limits, loop periods (the rig's own choices).
    pub host: Host,
}

impl RigConfig {
    /// A configuration recorded by an earlier build (a recording's header): the recorded
    /// keys over the base preset ([`presets::DEFAULT`]), so a key this build added and the
    /// recording lacks takes the preset's value instead of failing the whole read. Every
    /// recorded key still counts, and a recorded value out of range is still refused.
    pub fn from_recorded_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: origin.to_string(),
            message: e.to_string(),
        })?;
        table
            .entry("preset")
            .or_insert_with(|| toml::Value::String(presets::DEFAULT.into()));
        let text = toml::to_string(&table).map_err(|e| ConfigError::Serialize(e.to_string()))?;
        Self::from_toml_str(&text, origin)
    }

    /// Parses a configuration from TOML text. `origin` names the text in errors (a file path,
    /// or `preset:NAME`). A top-level `preset = "NAME"` key starts from that preset and lets
    /// the text override any key of it.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let mut table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Parse {
                    file: origin.to_string(),
                    message: e.to_string(),
                })?;
        let merged = match table.remove("preset") {
            None => table,
            Some(toml::Value::String(name)) => {
                let base =
                    presets::preset_table(&name).ok_or_else(|| ConfigError::UnknownPreset {
                        file: origin.to_string(),
                        name: name.clone(),
                        known: presets::names().join(", "),
                    })??;
                let mut base = base;
                merge(&mut base, table);
                base
            }
            Some(other) => {
                return Err(ConfigError::Invalid {
                    file: origin.to_string(),
                    issues: vec![Issue {
                        key: "preset".into(),
                        value: other.to_string(),
                        allowed: format!("a preset name: one of {}", presets::names().join(", ")),
                    }],
                });
            }
        };
        let cfg: RigConfig = RigConfig::deserialize(merged).map_err(|e| ConfigError::Parse {
            file: origin.to_string(),
            message: e.to_string(),
        })?;
        cfg.check(origin)?;
        Ok(cfg)
    }

    /// Reads and parses a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: origin.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// One of the shipped presets, by name (see [`presets::names`]).
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        let text = presets::preset_text(name).ok_or_else(|| ConfigError::UnknownPreset {
            file: format!("preset:{name}"),
            name: name.to_string(),
            known: presets::names().join(", "),
        })?;
        Self::from_toml_str(text, &format!("preset:{name}"))
    }

    /// Validates every section; `origin` names the source in the error.
    pub fn check(&self, origin: &str) -> Result<(), ConfigError> {
        let mut c = Checker::new();
        self.validate(&mut c);
        c.finish(origin)
    }

    /// Serialises the configuration back to TOML (for run headers and `rig config show`).
    pub fn to_toml_string(&self) -> Result<String, ConfigError> {
        toml::to_string(self).map_err(|e| ConfigError::Serialize(e.to_string()))
    }
}

impl Validate for RigConfig {
    fn validate(&self, c: &mut Checker) {
        c.section("rig", |c| self.rig.validate(c));
        c.section("bus", |c| self.bus.validate(c));
        c.section("mechanics", |c| self.mechanics.validate(c));
        c.section("motor", |c| self.motor.validate(c));
        c.section("driver", |c| self.driver.validate(c));
        c.section("automation", |c| self.automation.validate(c));
        c.section("sensors", |c| self.sensors.validate(c));
        c.section("nodes", |c| self.nodes.validate(c));
        c.section("vehicle", |c| self.vehicle.validate(c));
        c.section("grip", |c| self.grip.validate(c));
        c.section("nmpc", |c| self.nmpc.validate(c));
        c.section("course", |c| self.course.validate(c));
        c.section("pursuit", |c| self.pursuit.validate(c));
        c.section("protocol", |c| self.protocol.validate(c));
        c.section("metrics", |c| self.metrics.validate(c));
        c.section("conventions", |c| self.conventions.validate(c));
        c.section("host", |c| {
            self.host.validate(c);
            c.section("safety", |c| self.check_safety_bounds(c));
            c.section("plant", |c| self.check_plant_period(c));
        });
        self.check_cross_keys(c);
    }
}

impl RigConfig {
    /// The plant's loop and a lock-step step are one period: lock-step steps the rig once
    /// per cycle of the nodes' fast frames (`nodes.fast_cycle_s`, SteeringState and
    /// MotorState), the plant steps once per step, and the recording's step, the loop's
    /// timing and its stale bounds count `host.plant.period_s`. A configuration where the two
    /// differ would make them disagree, so it is refused.
    fn check_plant_period(&self, c: &mut Checker) {
        let (p, f) = (self.host.plant.period_s, self.nodes.fast_cycle_s);
        if (p - f).abs() > 1e-12 * p.abs().max(f.abs()) {
            c.fail(
                "period_s",
                p,
                format!(
                    "equal to nodes.fast_cycle_s = {f} (a lock-step step is one cycle of the nodes' fast frames, and the plant's loop runs once per step)"
                ),
            );
        }
    }

    /// Rules between keys of different sections: a limit on the host is never looser than
    /// the node's own, every period is a whole number of the cycle it runs on, and a stale
    /// bound is at least one period of what it watches.
    fn check_cross_keys(&self, c: &mut Checker) {
        let (h, n) = (&self.host, &self.nodes);
        let plant_period = h.plant.period_s;
        let at_least = |c: &mut Checker, key: &str, v: f64, min: f64, what: &str| {
            c.require(
                v >= min * (1.0 - 1e-9),
                key,
                fmt_num(v),
                &format!("at least {what} = {} s", fmt_num(min)),
            );
        };
        c.section("host", |c| {
            c.section("motor_driver", |c| {
                let d = &h.motor_driver;
                c.require(
                    d.duty_limit <= n.motor_duty_limit,
                    "duty_limit",
                    fmt_num(d.duty_limit),
                    &format!(
                        "at most nodes.motor_duty_limit = {} (the host's limit is never looser than the motor node's)",
                        fmt_num(n.motor_duty_limit)
                    ),
                );
                c.require(
                    d.duty_rate_limit_per_s <= n.motor_duty_rate_limit_per_s,
                    "duty_rate_limit_per_s",
                    fmt_num(d.duty_rate_limit_per_s),
                    &format!(
                        "at most nodes.motor_duty_rate_limit_per_s = {} (the host's limit is never looser than the motor node's)",
                        fmt_num(n.motor_duty_rate_limit_per_s)
                    ),
                );
                c.multiple_of(
                    "command_period_s",
                    d.command_period_s,
                    n.fast_cycle_s,
                    "nodes.fast_cycle_s",
                );
                c.multiple_of(
                    "safety_state_period_s",
                    d.safety_state_period_s,
                    plant_period,
                    "host.plant.period_s",
                );
                at_least(
                    c,
                    "request_stale_after_s",
                    d.request_stale_after_s,
                    plant_period,
                    "one period of host.plant.period_s",
                );
                at_least(
                    c,
                    "motor_state_stale_after_s",
                    d.motor_state_stale_after_s,
                    n.fast_cycle_s,
                    "one MotorState period, nodes.fast_cycle_s",
                );
            });
            c.section("modulator", |c| {
                let m = &h.modulator;
                c.multiple_of("period_s", m.period_s, plant_period, "host.plant.period_s");
                if m.policy == ModulatorPolicy::Nmpc {
                    c.require(
                        (m.period_s - self.nmpc.sample_time_s).abs() <= 1e-9 * m.period_s,
                        "period_s",
                        fmt_num(m.period_s),
                        &format!(
                            "equal to nmpc.sample_time_s = {} with policy = \"nmpc\" (the prediction step is the update period)",
                            fmt_num(self.nmpc.sample_time_s)
                        ),
                    );
                }
                if m.policy == ModulatorPolicy::Conventions {
                    let cv = &self.conventions;
                    c.require(
                        (m.period_s - cv.sample_time_s).abs() <= 1e-9 * m.period_s,
                        "period_s",
                        fmt_num(m.period_s),
                        &format!(
                            "equal to conventions.sample_time_s = {} with policy = \"conventions\" (the Nash game is re-solved every T_s)",
                            fmt_num(cv.sample_time_s)
                        ),
                    );
                    // Column side: K_A = n² k_A (docs/conventions.md §11).
                    let r = cv.impedance_ratio(cv.online.mode)
                        * self.mechanics.belt_ratio
                        * self.mechanics.belt_ratio;
                    let z = [
                        r * cv.driver_damping_nms_per_rad,
                        r * cv.driver_stiffness_nm_per_rad,
                    ];
                    c.require(
                        impedance_within(
                            z,
                            self.automation.impedance_min(),
                            self.automation.impedance_max(),
                        ),
                        "policy",
                        "conventions",
                        &format!(
                            "a mode whose Z_A = [{}, {}] (conventions.online.mode = {}) lies within automation.min_*/max_*",
                            fmt_num(z[0]),
                            fmt_num(z[1]),
                            cv.online.mode.name()
                        ),
                    );
                }
                at_least(
                    c,
                    "rig_state_stale_after_s",
                    m.rig_state_stale_after_s,
                    plant_period,
                    "one period of host.plant.period_s",
                );
            });
            c.section("plant", |c| {
                let p = &h.plant;
                at_least(
                    c,
                    "impedance_stale_after_s",
                    p.impedance_stale_after_s,
                    h.modulator.period_s,
                    "one modulator period, host.modulator.period_s",
                );
                at_least(
                    c,
                    "sensors_stale_after_s",
                    p.sensors_stale_after_s,
                    n.fast_cycle_s,
                    "one SteeringState period, nodes.fast_cycle_s",
                );
            });
            c.section("sensors", |c| {
                let s = &h.sensors;
                at_least(
                    c,
                    "steering_stale_after_s",
                    s.steering_stale_after_s,
                    n.fast_cycle_s,
                    "one SteeringState period, nodes.fast_cycle_s",
                );
                at_least(
                    c,
                    "grip_stale_after_s",
                    s.grip_stale_after_s,
                    1.0 / self.sensors.grip_rate_hz,
                    "one grip period, 1 / sensors.grip_rate_hz",
                );
            });
            c.section("safety", |c| {
                let s = &h.safety;
                at_least(
                    c,
                    "steering_timeout_s",
                    s.steering_timeout_s,
                    h.sensors.steering_stale_after_s,
                    "host.sensors.steering_stale_after_s",
                );
                at_least(
                    c,
                    "motor_state_timeout_s",
                    s.motor_state_timeout_s,
                    h.motor_driver.motor_state_stale_after_s,
                    "host.motor_driver.motor_state_stale_after_s",
                );
                at_least(
                    c,
                    "grip_timeout_s",
                    s.grip_timeout_s,
                    h.sensors.grip_stale_after_s,
                    "host.sensors.grip_stale_after_s",
                );
            });
        });
        c.section("driver", |c| {
            c.require(
                self.driver.intent_amplitude_rad.abs() <= self.mechanics.wheel_angle_limit_rad,
                "intent_amplitude_rad",
                fmt_num(self.driver.intent_amplitude_rad),
                &format!(
                    "within ±mechanics.wheel_angle_limit_rad = {} (the wheel cannot follow an intent beyond its stops)",
                    fmt_num(self.mechanics.wheel_angle_limit_rad)
                ),
            );
        });
        self.check_impedance_bounds(c);
        self.check_world(c);
        self.check_adaptive(c);
        c.section("nodes", |c| {
            c.multiple_of(
                "heartbeat_cycle_s",
                n.heartbeat_cycle_s,
                n.fast_cycle_s,
                "nodes.fast_cycle_s",
            );
        });
    }

    /// The automation's impedance bounds: ordered, realisable by the motor over the working
    /// range, and holding every Z_A a policy starts from or falls back to.
    fn check_impedance_bounds(&self, c: &mut Checker) {
        let a = &self.automation;
        let (lo, hi) = (a.impedance_min(), a.impedance_max());
        let torque = self.mechanics.belt_ratio
            * self.motor.torque_constant_nm_per_a
            * self.host.plant.command_current_limit_a;
        c.section("automation", |c| {
            for (i, (min_key, max_key)) in [
                ("min_damping_nms_per_rad", "max_damping_nms_per_rad"),
                ("min_stiffness_nm_per_rad", "max_stiffness_nm_per_rad"),
            ]
            .into_iter()
            .enumerate()
            {
                c.require(
                    lo[i] < hi[i],
                    min_key,
                    fmt_num(lo[i]),
                    &format!("below automation.{max_key} = {}", fmt_num(hi[i])),
                );
            }
            let need = a.max_stiffness_nm_per_rad * a.realisable_angle_error_rad
                + a.max_damping_nms_per_rad * a.realisable_rate_error_rad_per_s;
            c.require(
                need <= torque * (1.0 + 1e-9),
                "max_stiffness_nm_per_rad",
                fmt_num(a.max_stiffness_nm_per_rad),
                &format!(
                    "such that max_stiffness · realisable_angle_error_rad + max_damping · realisable_rate_error_rad_per_s = {} N·m stays within the column torque at host.plant.command_current_limit_a, belt_ratio · torque_constant · current = {} N·m (the highest impedance is not saturated inside the working range)",
                    fmt_num(need),
                    fmt_num(torque)
                ),
            );
            for (i, key, v) in [
                (0, "initial_damping_nms_per_rad", a.initial_damping_nms_per_rad),
                (1, "initial_stiffness_nm_per_rad", a.initial_stiffness_nm_per_rad),
            ] {
                c.require(
                    v >= lo[i] && v <= hi[i],
                    key,
                    fmt_num(v),
                    &Self::bounds_text(lo, hi),
                );
            }
            if self.nmpc.variant == NmpcVariant::Pc {
                let backoff = self.nmpc.cantelli_kappa() * self.nmpc.chance_epsilon;
                for (i, key) in ["min_damping_nms_per_rad", "min_stiffness_nm_per_rad"]
                    .into_iter()
                    .enumerate()
                {
                    c.require(
                        lo[i] + backoff < hi[i],
                        key,
                        fmt_num(lo[i]),
                        &format!(
                            "with nmpc.variant = \"pc\", min + the Cantelli back-off κε = {} below the max = {} (the PC lower bound is min + κε)",
                            fmt_num(backoff),
                            fmt_num(hi[i])
                        ),
                    );
                }
            }
        });
        c.section("host", |c| {
            c.section("plant", |c| {
                let p = &self.host.plant;
                for (i, key, v) in [
                    (
                        0,
                        "fallback_damping_nms_per_rad",
                        p.fallback_damping_nms_per_rad,
                    ),
                    (
                        1,
                        "fallback_stiffness_nm_per_rad",
                        p.fallback_stiffness_nm_per_rad,
                    ),
                ] {
                    c.require(
                        v >= lo[i] && v <= hi[i],
                        key,
                        fmt_num(v),
                        &format!(
                            "{} (the modulator publishes it when its input is stale)",
                            Self::bounds_text(lo, hi)
                        ),
                    );
                }
            });
        });
        c.section("nmpc", |c| {
            for (i, key, v) in [
                (
                    0,
                    "fallback_damping_nms_per_rad",
                    self.nmpc.fallback_damping_nms_per_rad,
                ),
                (
                    1,
                    "fallback_stiffness_nm_per_rad",
                    self.nmpc.fallback_stiffness_nm_per_rad,
                ),
            ] {
                c.require(
                    v >= lo[i] && v <= hi[i],
                    key,
                    fmt_num(v),
                    &Self::bounds_text(lo, hi),
                );
            }
        });
    }

    /// The adaptive scheme has one set of weights per grip level.
    fn check_adaptive(&self, c: &mut Checker) {
        let (n, g) = (
            self.nmpc.schemes.adaptive.levels.len(),
            self.grip.levels.len(),
        );
        if n != g {
            c.section("nmpc", |c| {
                c.fail(
                    "schemes.adaptive.levels",
                    n,
                    format!("one set of weights per grip level: grip.levels has {g}"),
                );
            });
        }
    }

    /// The course, the pursuit's arcs and the protocol agree: an arc clears its obstacle by
    /// the footprint's half-width plus the margin and stays on the road and shoulder band,
    /// two arcs never overlap and fit between the course's ends, and the protocol has one
    /// entry per obstacle.
    fn check_world(&self, c: &mut Checker) {
        let (co, p) = (&self.course, &self.pursuit);
        c.section("pursuit", |c| {
            if let Some((key, value, why)) =
                p.arc_issue(co.obstacle_diameter_m, co.band_half_width_m())
            {
                c.fail(key, value, why);
            }
            let need = p.required_clearance_m(co.obstacle_diameter_m);
            c.require(
                p.avoid_offset_m >= need,
                "avoid_offset_m",
                fmt_num(p.avoid_offset_m),
                &format!(
                    "at least course.obstacle_diameter_m = {} / 2 + footprint_width_m / 2 + clearance_margin_m = {} m (the arc itself must clear the obstacle)",
                    fmt_num(co.obstacle_diameter_m),
                    fmt_num(need)
                ),
            );
            let band = co.band_half_width_m();
            c.require(
                p.avoid_offset_m + 0.5 * p.footprint_width_m <= band,
                "avoid_offset_m",
                fmt_num(p.avoid_offset_m),
                &format!(
                    "such that avoid_offset_m + footprint_width_m / 2 stays within course.road_width_m = {} / 2 + course.shoulder_width_m = {} (the vehicle stays on the road and shoulders)",
                    fmt_num(co.road_width_m),
                    fmt_num(co.shoulder_width_m)
                ),
            );
            c.require(
                p.avoid_start_before_m + p.avoid_end_after_m <= co.obstacle_spacing_min_m,
                "avoid_start_before_m",
                fmt_num(p.avoid_start_before_m),
                &format!(
                    "such that avoid_start_before_m + avoid_end_after_m = {} m is at most course.obstacle_spacing_min_m = {} (two arcs never overlap)",
                    fmt_num(p.avoid_start_before_m + p.avoid_end_after_m),
                    fmt_num(co.obstacle_spacing_min_m)
                ),
            );
            c.require(
                p.avoid_start_before_m <= co.start_free_m,
                "avoid_start_before_m",
                fmt_num(p.avoid_start_before_m),
                &format!(
                    "at most course.start_free_m = {} (the first arc starts on the course)",
                    fmt_num(co.start_free_m)
                ),
            );
            c.require(
                p.avoid_end_after_m <= co.end_free_m,
                "avoid_end_after_m",
                fmt_num(p.avoid_end_after_m),
                &format!(
                    "at most course.end_free_m = {} (the last arc ends on the course)",
                    fmt_num(co.end_free_m)
                ),
            );
        });
        c.section("protocol", |c| {
            let total = self.protocol.total();
            c.require(
                total == co.obstacle_count,
                "cells",
                total,
                &format!(
                    "counts adding up to course.obstacle_count = {} (one protocol entry per obstacle)",
                    co.obstacle_count
                ),
            );
        });
    }

    fn bounds_text(lo: [f64; 2], hi: [f64; 2]) -> String {
        format!(
            "[B_A, K_A] within automation.min_*/max_* = [{}, {}] × [{}, {}] N·m·s/rad, N·m/rad",
            fmt_num(lo[0]),
            fmt_num(hi[0]),
            fmt_num(lo[1]),
            fmt_num(hi[1])
        )
    }

    /// Safety thresholds that no run could ever cross are refused: a detector that cannot
    /// fire is a hazard nobody sees.
    fn check_safety_bounds(&self, c: &mut Checker) {
        let s = &self.host.safety;
        if s.sensor_torque_limit_nm >= self.sensors.torque_range_nm {
            c.fail(
                "sensor_torque_limit_nm",
                s.sensor_torque_limit_nm,
                format!(
                    "below sensors.torque_range_nm = {} (the sensor saturates there, so the torque range could never be seen crossed)",
                    self.sensors.torque_range_nm
                ),
            );
        }
        if self.host.plant.command_current_limit_a >= s.current_limit_a {
            c.fail(
                "current_limit_a",
                s.current_limit_a,
                format!(
                    "above host.plant.command_current_limit_a = {} (the impedance law's current saturates there; a limit at or below it would turn a saturated torque into an over-current fault)",
                    self.host.plant.command_current_limit_a
                ),
            );
        }
        if s.current_limit_a >= self.motor.current_limit_a {
            c.fail(
                "current_limit_a",
                s.current_limit_a,
                format!(
                    "below motor.current_limit_a = {} (the motor node's chopper holds the current there, so the current range could never be seen crossed)",
                    self.motor.current_limit_a
                ),
            );
        }
        let window = (s.e2e_window_s / self.host.plant.period_s).round();
        if s.e2e_max_errors_per_window as f64 >= window {
            c.fail(
                "e2e_max_errors_per_window",
                s.e2e_max_errors_per_window,
                format!(
                    "below the {window} frames in e2e_window_s / host.plant.period_s (a burst would need more errors than the window has frames)"
                ),
            );
        }
    }
}

/// Deep-merges `over` into `base`: tables merge key by key, any other value replaces. A
/// table that names a `backend` (an enum variant) replaces the base's table whole, so that
/// switching the bus backend does not inherit the other backend's keys.
pub(crate) fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o))
                if b.get("backend") == o.get("backend") || !o.contains_key("backend") =>
            {
                merge(b, o)
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}
