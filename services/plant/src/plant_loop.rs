//! [`PlantLoop`]: the 1 kHz cycle (see the crate docs for the order of a cycle and the
//! decisions).

use crate::PlantLoopError;
use crate::estimator::RateEstimator;
use crate::grip::{GripEstimate, GripMap};
use crate::impedance::{
    ImpedanceInForce, MotorModel, clamp_duty, impedance_torque_nm, voltage_eq36_v,
};
use crate::safety::PlantSafety;
use crate::vehicle::Bicycle;
use crate::world::StudyWorld;
use rig_config::RigConfig;
use rig_config::host::ImpedanceOutput;
use rig_contract::messages::{
    ImpedanceCommand, InvalidMessage, LoopTiming, MotorCommandRequest, MotorModeCode, MotorStatus,
    RigState, SensorSample, Stamp, WorldState,
};

/// Bit of `SensorSample::steering_status_bits` that says the encoder is faulty. A sample
/// with it set is treated like a stale one (θ_S cannot be trusted: zero torque).
pub const ENCODER_FAULT_BIT: u8 = 1 << 0;

/// Messages rejected by the `on_*` inputs (invalid: non-finite, out of range, unknown code).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RejectCounts {
    /// Rejected [`SensorSample`]s.
    pub sensor_samples: u64,
    /// Rejected [`ImpedanceCommand`]s.
    pub impedance_commands: u64,
    /// Rejected [`MotorStatus`]es.
    pub motor_statuses: u64,
}

impl RejectCounts {
    /// All rejected messages (for `ServiceStatus::rejected`).
    pub fn total(&self) -> u64 {
        self.sensor_samples + self.impedance_commands + self.motor_statuses
    }
}

/// What one cycle produces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantOutput {
    /// For the motor driver. `stamp.t_ns` = the cycle's time, `stamp.seq` = 0 (the IPC
    /// writer numbers its messages).
    pub request: MotorCommandRequest,
    /// For the modulator, supervisor and recorder. `stamp.t_ns` = the cycle's time,
    /// `stamp.seq` = the cycle index (0 for the first [`PlantLoop::step`]), as the contract
    /// documents ("Sequence number (= loop cycle)"); a publisher may overwrite it.
    pub state: RigState,
    /// Something non-finite arose this cycle (an extrapolated θ_A overflowing, say): the
    /// loop commanded zero (mode Disabled) and counted it
    /// ([`PlantLoop::non_finite_cycles`]). [`RigState`] has no field for it; every one of
    /// its values is finite regardless (a non-finite one is reported as 0).
    pub non_finite: bool,
    /// A study run's world after this cycle (`stamp` as `state`'s); `None` in a chapter-2
    /// run.
    pub world: Option<WorldState>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Received<T> {
    msg: T,
    rx_ns: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Params {
    period_ns: u64,
    output: ImpedanceOutput,
    impedance_stale_ns: u64,
    impedance_extrapolation_max_s: f64,
    sensors_stale_ns: u64,
    motor_stale_ns: u64,
    fallback_damping_nms_per_rad: f64,
    fallback_stiffness_nm_per_rad: f64,
    voltage_feedback_inertia: f64,
    timing_publish_every_cycles: u64,
    /// `automation.min_*`: `[B_A, K_A]`.
    impedance_min: [f64; 2],
    /// `automation.max_*`.
    impedance_max: [f64; 2],
}

/// Which of `[B_A, K_A]` lies outside `[min, max]` (NaN always does): `(bits, the first
/// such gain, the bound it crossed)`, bit 0 damping, bit 1 stiffness; `None` when both are in.
pub fn impedance_violation(z: [f64; 2], min: [f64; 2], max: [f64; 2]) -> Option<(u64, f64, f64)> {
    let mut bits = 0;
    let mut first = None;
    for i in 0..2 {
        if !(z[i] >= min[i] && z[i] <= max[i]) {
            bits |= 1 << i;
            let bound = if z[i] < min[i] { min[i] } else { max[i] };
            first.get_or_insert((z[i], bound));
        }
    }
    first.map(|(v, b)| (bits, v, b))
}

/// The plant service's step function (see the crate docs).
///
/// Pure: its only notion of time is the `now_ns` its caller passes; it reads no clock, does
/// no IPC and allocates nothing after [`PlantLoop::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlantLoop {
    p: Params,
    motor: MotorModel,
    grip_map: GripMap,
    estimator: RateEstimator,
    vehicle: Bicycle,
    sensor: Option<Received<SensorSample>>,
    impedance: Option<Received<ImpedanceCommand>>,
    motor_status: Option<Received<MotorStatus>>,
    grip: GripEstimate,
    last_step_ns: Option<u64>,
    vehicle_theta_s_rad: f64,
    cycles: u64,
    rejected: RejectCounts,
    non_finite_cycles: u64,
    current_limited_cycles: u64,
    timing: LoopTiming,
    sensors_were_usable: bool,
    impedance_was_fresh: bool,
    safety: PlantSafety,
    world: Option<StudyWorld>,
}

fn positive(name: &'static str, value: f64) -> Result<f64, PlantLoopError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(PlantLoopError::invalid(name, value, "finite and > 0"))
    }
}

fn non_negative(name: &'static str, value: f64) -> Result<f64, PlantLoopError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(PlantLoopError::invalid(name, value, "finite and >= 0"))
    }
}

/// Seconds → ns for a duration in (0, 1e6] s.
fn duration_ns(name: &'static str, s: f64) -> Result<u64, PlantLoopError> {
    if s.is_finite() && s > 0.0 && s <= 1e6 {
        Ok(rig_core::secs_to_ns(s).max(1))
    } else {
        Err(PlantLoopError::invalid(name, s, "in (0, 1e6] s"))
    }
}

/// Age of something received at `rx_ns`, at `now_ns` (0 if received "after" now).
fn age_ns(now_ns: u64, rx_ns: u64) -> u64 {
    now_ns.saturating_sub(rx_ns)
}

/// `x` if finite, else 0 (and `flag` set).
fn fin(x: f64, flag: &mut bool) -> f64 {
    if x.is_finite() {
        x
    } else {
        *flag = true;
        0.0
    }
}

fn validate_motor_status(m: &MotorStatus) -> Result<(), InvalidMessage> {
    const M: &str = "MotorStatus";
    for (field, value) in [
        ("applied_duty", m.applied_duty),
        ("current_a", m.current_a),
        ("bus_voltage_v", m.bus_voltage_v),
        ("commanded_duty", m.commanded_duty),
    ] {
        if !value.is_finite() {
            return Err(InvalidMessage::NotFinite {
                message: M,
                field,
                value,
            });
        }
    }
    if MotorModeCode::from_code(m.node_mode).is_none() {
        return Err(InvalidMessage::UnknownCode {
            message: M,
            field: "node_mode",
            code: m.node_mode,
        });
    }
    Ok(())
}

impl PlantLoop {
    /// Builds the loop from a configuration: `host.plant`, `mechanics.belt_ratio`, `motor`,
    /// `automation.voltage_feedback_inertia`, `vehicle`, `grip`, and
    /// `host.motor_driver.motor_state_stale_after_s` (the staleness bound of the motor
    /// status). Everything it relies on is checked here too (finite, positive where it
    /// divides), so a hand-built, unvalidated [`RigConfig`] cannot make it divide by zero.
    pub fn new(cfg: &RigConfig) -> Result<Self, PlantLoopError> {
        let hp = &cfg.host.plant;
        let impedance_stale_ns = duration_ns(
            "host.plant.impedance_stale_after_s",
            hp.impedance_stale_after_s,
        )?;
        let p = Params {
            period_ns: duration_ns("host.plant.period_s", hp.period_s)?,
            output: hp.impedance_output,
            impedance_stale_ns,
            impedance_extrapolation_max_s: hp.impedance_stale_after_s,
            sensors_stale_ns: duration_ns(
                "host.plant.sensors_stale_after_s",
                hp.sensors_stale_after_s,
            )?,
            motor_stale_ns: duration_ns(
                "host.motor_driver.motor_state_stale_after_s",
                cfg.host.motor_driver.motor_state_stale_after_s,
            )?,
            fallback_damping_nms_per_rad: non_negative(
                "host.plant.fallback_damping_nms_per_rad",
                hp.fallback_damping_nms_per_rad,
            )?,
            fallback_stiffness_nm_per_rad: non_negative(
                "host.plant.fallback_stiffness_nm_per_rad",
                hp.fallback_stiffness_nm_per_rad,
            )?,
            voltage_feedback_inertia: non_negative(
                "automation.voltage_feedback_inertia",
                cfg.automation.voltage_feedback_inertia,
            )?,
            impedance_min: cfg.automation.impedance_min(),
            impedance_max: cfg.automation.impedance_max(),
            timing_publish_every_cycles: if hp.timing_publish_every_cycles >= 1 {
                hp.timing_publish_every_cycles
            } else {
                return Err(PlantLoopError::invalid(
                    "host.plant.timing_publish_every_cycles",
                    hp.timing_publish_every_cycles as f64,
                    ">= 1",
                ));
            },
        };
        let cutoff_hz = positive("host.plant.rate_filter_cutoff_hz", hp.rate_filter_cutoff_hz)?;
        let m = &cfg.motor;
        let motor = MotorModel {
            belt_ratio: positive("mechanics.belt_ratio", cfg.mechanics.belt_ratio)?,
            resistance_ohm: positive("motor.resistance_ohm", m.resistance_ohm)?,
            torque_constant_nm_per_a: positive(
                "motor.torque_constant_nm_per_a",
                m.torque_constant_nm_per_a,
            )?,
            back_emf_v_s_per_rad: positive("motor.back_emf_v_s_per_rad", m.back_emf_v_s_per_rad)?,
            supply_voltage_v: positive("motor.supply_voltage_v", m.supply_voltage_v)?,
            command_current_limit_a: positive(
                "host.plant.command_current_limit_a",
                hp.command_current_limit_a,
            )?,
        };
        let grip_map = GripMap::from_config(&cfg.grip)?;
        let safety = PlantSafety::new(cfg, p.period_ns);
        let grip = grip_map.lowest();
        Ok(Self {
            p,
            motor,
            grip_map,
            estimator: RateEstimator::new(cutoff_hz),
            vehicle: Bicycle::from_config(&cfg.vehicle)?,
            sensor: None,
            impedance: None,
            motor_status: None,
            grip,
            last_step_ns: None,
            vehicle_theta_s_rad: 0.0,
            cycles: 0,
            rejected: RejectCounts::default(),
            non_finite_cycles: 0,
            current_limited_cycles: 0,
            timing: LoopTiming::default(),
            sensors_were_usable: false,
            impedance_was_fresh: false,
            safety,
            world: None,
        })
    }

    /// Makes this a study run's loop: `world` steps after the vehicle every cycle, with the
    /// cycle's θ_S (seed §3.2.3), and [`PlantOutput::world`] carries it.
    pub fn set_world(&mut self, world: StudyWorld) {
        self.world = Some(world);
    }

    /// The study run's world (`None` in a chapter-2 run).
    pub fn world(&self) -> Option<&StudyWorld> {
        self.world.as_ref()
    }

    /// A [`SensorSample`] arrived at `now_ns`. Invalid samples (non-finite or out-of-range
    /// values, [`SensorSample::validate`]) are counted and dropped; a valid one replaces the
    /// previous one, and its staleness is measured from `now_ns`.
    pub fn on_sensor_sample(
        &mut self,
        s: &SensorSample,
        now_ns: u64,
    ) -> Result<(), InvalidMessage> {
        if let Err(e) = s.validate() {
            self.rejected.sensor_samples += 1;
            tracing::debug!(error = %e, "plant: sensor sample rejected");
            return Err(e);
        }
        self.sensor = Some(Received {
            msg: *s,
            rx_ns: now_ns,
        });
        Ok(())
    }

    /// An [`ImpedanceCommand`] arrived at `now_ns`. Invalid commands
    /// ([`ImpedanceCommand::validate`]: negative or non-finite gains, non-finite intent) are
    /// counted and dropped; a valid one replaces the previous one, and its staleness is
    /// measured from `now_ns`.
    pub fn on_impedance(
        &mut self,
        c: &ImpedanceCommand,
        now_ns: u64,
    ) -> Result<(), InvalidMessage> {
        if let Err(e) = c.validate() {
            self.rejected.impedance_commands += 1;
            tracing::debug!(error = %e, "plant: impedance command rejected");
            return Err(e);
        }
        self.impedance = Some(Received {
            msg: *c,
            rx_ns: now_ns,
        });
        Ok(())
    }

    /// A [`MotorStatus`] arrived at `now_ns`. One with a non-finite value or an unknown
    /// `node_mode` is counted and dropped. The loop uses it only for
    /// [`RigState::motor_stale`] (stale when missing, older than
    /// `host.motor_driver.motor_state_stale_after_s`, or flagged `motor_state_stale`).
    pub fn on_motor_status(&mut self, m: &MotorStatus, now_ns: u64) {
        if let Err(e) = validate_motor_status(m) {
            self.rejected.motor_statuses += 1;
            tracing::debug!(error = %e, "plant: motor status rejected");
            return;
        }
        self.motor_status = Some(Received {
            msg: *m,
            rx_ns: now_ns,
        });
    }

    /// Runs one cycle at `now_ns` (see the crate docs for what happens, in order).
    pub fn step(&mut self, now_ns: u64) -> PlantOutput {
        let dt_s = match self.last_step_ns {
            Some(prev) if now_ns > prev => (now_ns - prev) as f64 * 1e-9,
            _ => 0.0,
        };
        self.last_step_ns = Some(now_ns);
        let mut non_finite = false;
        let mut current_limited = false;

        // (1) Estimator.
        let sensor = self.sensor;
        let sensors_usable = sensor.is_some_and(|r| {
            age_ns(now_ns, r.rx_ns) <= self.p.sensors_stale_ns
                && !r.msg.steering_stale
                && r.msg.steering_status_bits & ENCODER_FAULT_BIT == 0
        });
        let (theta_s, tau_t, sensor_seq) = match sensor {
            Some(r) => (
                r.msg.column_angle_rad,
                r.msg.sensor_torque_nm,
                r.msg.stamp.seq,
            ),
            None => (0.0, 0.0, 0),
        };
        if sensors_usable {
            self.estimator.update(theta_s, dt_s);
        } else {
            self.estimator.reset();
        }
        if let Some(r) = sensor
            && !r.msg.grip_stale
        {
            self.grip = self.grip_map.estimate(r.msg.grip_force_n);
        }
        let rate = self.estimator.rate_rad_per_s();
        let accel = self.estimator.accel_rad_per_s2();

        // (2) Impedance in force.
        let fresh = self
            .impedance
            .filter(|r| age_ns(now_ns, r.rx_ns) <= self.p.impedance_stale_ns)
            .map(|r| r.msg);
        let impedance_seq = self.impedance.map_or(0, |r| r.msg.stamp.seq);
        // The plant's own check of the modulator's bounds: a command outside them is not
        // applied (the loop yields as without one) and raises `impedance-range`.
        let out_of_bounds = fresh.and_then(|c| {
            impedance_violation(
                [c.damping_nms_per_rad, c.stiffness_nm_per_rad],
                self.p.impedance_min,
                self.p.impedance_max,
            )
        });
        let fresh = fresh.filter(|_| out_of_bounds.is_none());
        let z = match fresh {
            Some(c) => {
                let ahead_s = (now_ns.saturating_sub(c.stamp.t_ns) as f64 * 1e-9)
                    .min(self.p.impedance_extrapolation_max_s);
                ImpedanceInForce {
                    damping_nms_per_rad: c.damping_nms_per_rad,
                    stiffness_nm_per_rad: c.stiffness_nm_per_rad,
                    intent_rad: c.intent_rad + c.intent_rate_rad_per_s * ahead_s,
                    intent_rate_rad_per_s: c.intent_rate_rad_per_s,
                    intent_accel_rad_per_s2: c.intent_accel_rad_per_s2,
                }
            }
            None => ImpedanceInForce {
                damping_nms_per_rad: self.p.fallback_damping_nms_per_rad,
                stiffness_nm_per_rad: self.p.fallback_stiffness_nm_per_rad,
                intent_rad: theta_s,
                intent_rate_rad_per_s: 0.0,
                intent_accel_rad_per_s2: 0.0,
            },
        };

        // (3)-(4) Impedance law and duty.
        let (mode, duty, tau_a) = if sensors_usable {
            let tau = impedance_torque_nm(&z, theta_s, rate);
            let (raw, limited) = match self.p.output {
                ImpedanceOutput::Torque => self.motor.torque_mode_duty_unclamped(tau, rate),
                ImpedanceOutput::VoltageEq36 => self.motor.current_limited_duty(
                    voltage_eq36_v(&z, self.p.voltage_feedback_inertia, theta_s, rate, accel)
                        / self.motor.supply_voltage_v,
                    rate,
                ),
            };
            current_limited = limited;
            match clamp_duty(raw) {
                Some(d) if tau.is_finite() => (MotorModeCode::Duty, d, tau),
                _ => {
                    non_finite = true;
                    (MotorModeCode::Disabled, 0.0, 0.0)
                }
            }
        } else {
            (MotorModeCode::Disabled, 0.0, 0.0)
        };

        // (5) Vehicle.
        self.vehicle.step(dt_s, self.vehicle_theta_s_rad, theta_s);
        self.vehicle_theta_s_rad = theta_s;
        let v = self.vehicle.state();
        // (5b) The study's world: the kinematic vehicle on the course with θ_S held over
        // the cycle, then θ_A, θ̂_H and the next obstacle.
        let world = self.world.as_mut().map(|w| {
            let sample = w.step(dt_s, theta_s);
            let delta = if theta_s.is_finite() {
                theta_s / w.steering_ratio()
            } else {
                0.0
            };
            sample.to_message(self.cycles, now_ns, delta)
        });

        let motor_stale = self.motor_status.is_none_or(|r| {
            age_ns(now_ns, r.rx_ns) > self.p.motor_stale_ns || r.msg.motor_state_stale
        });
        let impedance_stale = fresh.is_none();

        // (6) Outputs.
        let nf = &mut non_finite;
        let state = RigState {
            stamp: Stamp {
                seq: self.cycles,
                t_ns: now_ns,
            },
            column_angle_rad: fin(theta_s, nf),
            column_rate_rad_per_s: fin(rate, nf),
            column_accel_rad_per_s2: fin(accel, nf),
            sensor_torque_nm: fin(tau_t, nf),
            grip_normalised: fin(self.grip.normalised, nf),
            driver_damping_nms_per_rad: fin(self.grip.damping_nms_per_rad, nf),
            driver_stiffness_nm_per_rad: fin(self.grip.stiffness_nm_per_rad, nf),
            automation_damping_nms_per_rad: fin(z.damping_nms_per_rad, nf),
            automation_stiffness_nm_per_rad: fin(z.stiffness_nm_per_rad, nf),
            automation_intent_rad: fin(z.intent_rad, nf),
            automation_intent_rate_rad_per_s: fin(z.intent_rate_rad_per_s, nf),
            automation_torque_nm: tau_a,
            duty,
            vehicle_lateral_velocity_m_per_s: fin(v.lateral_velocity_m_per_s, nf),
            vehicle_yaw_rate_rad_per_s: fin(v.yaw_rate_rad_per_s, nf),
            vehicle_lateral_position_m: fin(v.lateral_position_m, nf),
            vehicle_yaw_rad: fin(v.yaw_rad, nf),
            vehicle_distance_m: fin(v.distance_m, nf),
            grip_level: self.grip.level,
            sensors_stale: !sensors_usable,
            impedance_stale,
            motor_stale,
            reserved: [0; 4],
            sensor_seq,
            impedance_seq,
        };
        let request = MotorCommandRequest {
            stamp: Stamp {
                seq: 0,
                t_ns: now_ns,
            },
            duty,
            column_torque_nm: tau_a,
            mode: mode as u8,
            reserved: [0; 7],
        };

        if non_finite {
            self.non_finite_cycles += 1;
        }
        if current_limited && mode == MotorModeCode::Duty {
            if self.current_limited_cycles == 0 {
                tracing::info!(
                    cycle = self.cycles,
                    limit_a = self.motor.command_current_limit_a,
                    "plant: the impedance law's current saturated at host.plant.command_current_limit_a (counted from now on)"
                );
            }
            self.current_limited_cycles += 1;
        }
        if sensors_usable != self.sensors_were_usable {
            self.sensors_were_usable = sensors_usable;
            if sensors_usable {
                tracing::info!(
                    cycle = self.cycles,
                    "plant: sensors fresh, impedance law active"
                );
            } else {
                tracing::warn!(
                    cycle = self.cycles,
                    "plant: sensors stale or missing, zero torque"
                );
            }
        }
        let impedance_fresh = !impedance_stale;
        if impedance_fresh != self.impedance_was_fresh {
            self.impedance_was_fresh = impedance_fresh;
            if impedance_stale {
                tracing::warn!(
                    cycle = self.cycles,
                    "plant: impedance command stale or missing, fallback Z_A"
                );
            } else {
                tracing::info!(cycle = self.cycles, "plant: impedance command fresh");
            }
        }
        self.safety.check_state(&state);
        self.safety.check_impedance(now_ns, out_of_bounds);
        self.cycles += 1;
        PlantOutput {
            request,
            state,
            non_finite,
            world,
        }
    }

    /// Books one cycle's timing, as measured by the shell: wake-up lateness against the
    /// absolute deadline, compute time of the cycle, and the number of ticks `skipped`
    /// before it (missed-tick policy: skip and count). A compute time above `period_s`
    /// counts as an overrun.
    pub fn record_timing(&mut self, lateness_ns: u64, compute_ns: u64, skipped: u64) {
        let t = &mut self.timing;
        t.skipped = t.skipped.saturating_add(skipped);
        if compute_ns > self.p.period_ns {
            t.overruns += 1;
        }
        t.max_lateness_ns = t.max_lateness_ns.max(lateness_ns);
        t.max_compute_ns = t.max_compute_ns.max(compute_ns);
        LoopTiming::record(&mut t.lateness_us_log2, lateness_ns);
        LoopTiming::record(&mut t.compute_us_log2, compute_ns);
    }

    /// Real time only (lock-step runs are immune): checks one cycle's timing for repeated
    /// overruns and stalls (`host.safety`), at the cycle's time `t_ns`.
    pub fn check_timing(&mut self, t_ns: u64, lateness_ns: u64, compute_ns: u64, skipped: u64) {
        self.safety
            .check_timing(t_ns, lateness_ns, compute_ns, skipped);
    }

    /// Hands every fault the loop detected since the last call to `sink` (to publish on
    /// `rig/safety/fault`).
    pub fn drain_faults(&mut self, sink: impl FnMut(rig_contract::Fault)) {
        self.safety.drain(sink);
    }

    /// The loop's timing since construction: `cycles` = steps run, the rest as booked by
    /// [`PlantLoop::record_timing`]; `stamp.t_ns` = the last step's time, `stamp.seq` = 0
    /// (the IPC writer numbers its messages).
    pub fn timing(&self) -> LoopTiming {
        let mut t = self.timing;
        t.stamp = Stamp {
            seq: 0,
            t_ns: self.last_step_ns.unwrap_or(0),
        };
        t.cycles = self.cycles;
        t
    }

    /// `true` right after every `host.plant.timing_publish_every_cycles`-th step: the shell
    /// publishes [`PlantLoop::timing`] then.
    pub fn timing_publish_due(&self) -> bool {
        self.cycles > 0
            && self
                .cycles
                .is_multiple_of(self.p.timing_publish_every_cycles)
    }

    /// The loop period, ns (`host.plant.period_s`), for the shell's timer.
    pub fn period_ns(&self) -> u64 {
        self.p.period_ns
    }

    /// Steps run.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Rejected input messages.
    pub fn rejected(&self) -> RejectCounts {
        self.rejected
    }

    /// Cycles in which something non-finite arose (zero was commanded).
    pub fn non_finite_cycles(&self) -> u64 {
        self.non_finite_cycles
    }

    /// Cycles in which the law's current saturated at `host.plant.command_current_limit_a`
    /// (docs in `impedance.rs`).
    pub fn current_limited_cycles(&self) -> u64 {
        self.current_limited_cycles
    }

    /// The grip normalisation and levels in use.
    pub fn grip_map(&self) -> &GripMap {
        &self.grip_map
    }

    /// The column-rate estimator.
    pub fn estimator(&self) -> &RateEstimator {
        &self.estimator
    }

    /// The vehicle model.
    pub fn vehicle(&self) -> &Bicycle {
        &self.vehicle
    }

    /// Puts the vehicle back at the start (straight, centred, distance 0), e.g. between runs.
    pub fn reset_vehicle(&mut self) {
        self.vehicle.reset();
    }
}
