//! The `sensors` process: [`Sensors`] between the CAN bus and the [`SENSOR_SAMPLE`] topic.
//!
//! * Real time ([`RealTimeLoop`]): wakes on every bus frame (`recv_timeout`, no polling) and
//!   publishes one sample per SteeringState frame. Without one it publishes a (stale) sample
//!   by a deadline on its own clock, whatever other frames keep waking it (MotorState,
//!   MotorCommand, grip, heartbeats: 1 kHz and more): `host.sensors.steering_stale_after_s`
//!   after the last sample, or earlier when a stream timeout falls due
//!   ([`SensorsSafety::timeout_due_ns`]). Every published sample is checked
//!   ([`SensorsSafety::check`]), so `steering-timeout` is raised in the cycle it is due.
//! * Lock-step, phase 1: takes every frame the emulator put on the bus in phase 0 of this step
//!   and publishes the sample at the step's time.
//!
//! The sensors have no actuator: on SIGINT/SIGTERM they just stop.

use crate::cycle::{SensorsCycle, SensorsPorts};
use crate::safety::SensorsSafety;
use crate::{SensorCounts, Sensors};
use rig_can::{BusError, BusErrorKind, CanBus, CanFrame, FrameKind};
use rig_config::RigConfig;
use rig_contract::{Fault, SENSOR_SAMPLE, SensorSample, ServiceId};
use rig_core::Cycle;
use rig_protocol::SteeringState;
use rig_service::{LockstepEvent, ServiceCli, ServiceError, Shell, drain_bus};
use std::time::Duration;

/// The lock-step phase of the sensors ([`rig_core::PHASES`]).
pub const PHASE: u8 = rig_core::phase::phase_number(rig_core::ServiceId::Sensors);

/// The `sensors` binary.
pub fn main() -> std::process::ExitCode {
    rig_service::main(|cli: ServiceCli| run(Shell::from_args(ServiceId::Sensors, &cli.common)?))
}

/// The real-time loop's decisions, apart from the bus, the clock and IPC (the shell feeds it
/// every wake-up and publishes what it returns): when a sample is published, and its check.
///
/// * A SteeringState data frame (standard id 0x183, whatever its E2E verdict) publishes the
///   sample at once: one sample per frame, as the plant expects (it measures the samples'
///   staleness from their receipt, `host.plant.sensors_stale_after_s`, so a fresh-looking
///   sample published without a new frame would keep it applying torque on old data).
/// * Any other wake-up (another frame, an error frame, the wait running out) publishes only
///   when the deadline has passed: `host.sensors.steering_stale_after_s` + 1 ns after the
///   last published sample (so the sample says `steering_stale`), or the instant the next
///   stream timeout falls due ([`SensorsSafety::timeout_due_ns`]) if that is earlier.
///   Other frames therefore never hold a sample or a check back: with SteeringState frames
///   missing the samples come every `steering_stale_after_s`, and `steering-timeout` is
///   raised at the first wake-up past `steering_timeout_s` after the last usable frame.
/// * Every published sample goes through [`SensorsSafety::check`]; the faults wait in
///   [`RealTimeLoop::drain_faults`].
#[derive(Debug, Clone)]
pub struct RealTimeLoop {
    sensors: Sensors,
    safety: SensorsSafety,
    steering_id: u32,
    stale_after_ns: u64,
    deadline_ns: u64,
}

impl RealTimeLoop {
    /// The loop of `cfg`, started at `now_ns` (the first deadline is one staleness bound
    /// after it).
    pub fn new(cfg: &RigConfig, now_ns: u64) -> Self {
        let stale_after_ns = rig_core::secs_to_ns(cfg.host.sensors.steering_stale_after_s);
        Self {
            sensors: Sensors::new(cfg),
            safety: SensorsSafety::new(cfg),
            steering_id: u32::from(SteeringState::SPEC.id),
            stale_after_ns,
            deadline_ns: now_ns.saturating_add(stale_after_ns).saturating_add(1),
        }
    }

    /// The instant by which the loop publishes and checks a sample even without a
    /// SteeringState frame.
    pub fn deadline_ns(&self) -> u64 {
        self.deadline_ns
    }

    /// How long the loop may wait for a frame at `now_ns`: until the deadline (zero when it
    /// has passed).
    pub fn wait(&self, now_ns: u64) -> Duration {
        Duration::from_nanos(self.deadline_ns.saturating_sub(now_ns))
    }

    /// One wake-up at `now_ns` with the frame it brought (`None`: the wait ran out, or a
    /// receive failed). Returns the sample to publish, if one is due (see [`RealTimeLoop`]);
    /// it has been checked, its faults are in [`RealTimeLoop::drain_faults`].
    pub fn on_wake(&mut self, frame: Option<&CanFrame>, now_ns: u64) -> Option<SensorSample> {
        let steering = frame.is_some_and(|f| {
            f.kind() == FrameKind::Data && !f.is_extended() && f.raw_id() == self.steering_id
        });
        if let Some(f) = frame {
            self.sensors.on_frame(f);
            self.safety.on_frame(f);
        }
        if !steering && now_ns < self.deadline_ns {
            return None;
        }
        let sample = self.sensors.sample(now_ns);
        self.safety.check(&sample);
        let next = now_ns.saturating_add(self.stale_after_ns).saturating_add(1);
        self.deadline_ns = match self.safety.timeout_due_ns() {
            Some(due) => next.min(due.max(now_ns.saturating_add(1))),
            None => next,
        };
        Some(sample)
    }

    /// Hands every fault since the last call to `sink`.
    pub fn drain_faults(&mut self, sink: impl FnMut(Fault)) {
        self.safety.drain(sink);
    }

    /// The sensors' state.
    pub fn sensors(&self) -> &Sensors {
        &self.sensors
    }
}

/// The sensors' ports on the bus and iceoryx2 (lock-step).
struct IpcPorts<'a> {
    shell: &'a Shell,
    bus: &'a mut rig_can::AnyBus,
    writer: &'a mut rig_contract::ipc::Writer<SensorSample>,
}

impl SensorsPorts for IpcPorts<'_> {
    type Error = ServiceError;
    fn frames(&mut self, f: impl FnMut(&rig_can::CanFrame)) -> Result<(), ServiceError> {
        drain_bus(self.shell, self.bus, f).map(|_| ())
    }
    fn sample(&mut self, s: SensorSample) -> Result<SensorSample, ServiceError> {
        self.writer
            .publish(s)
            .map_err(|e| self.shell.ipc_error(e))?;
        self.shell.stats().published(1);
        Ok(s)
    }
}

/// Runs the service until SIGINT/SIGTERM (real time) or the end of the lock-step run.
pub fn run(shell: Shell) -> Result<(), ServiceError> {
    let mut bus = shell.open_bus()?;
    let mut writer = shell.writer(SENSOR_SAMPLE)?;
    let mut faults = shell.writer(rig_contract::FAULT)?;
    let c: SensorCounts = if shell.lockstep() {
        let mut node = SensorsCycle {
            sensors: Sensors::new(shell.config()),
            safety: SensorsSafety::new(shell.config()),
        };
        shell.run_lockstep(PHASE, |ev| match ev {
            LockstepEvent::Step { t_ns, .. } => {
                let mut ports = IpcPorts {
                    shell: &shell,
                    bus: &mut bus,
                    writer: &mut writer,
                };
                node.cycle(t_ns, &mut ports)?;
                rig_service::publish_drained(&shell, &mut faults, |sink| node.safety.drain(sink))
            }
            LockstepEvent::Finish { .. } | LockstepEvent::Stop { .. } => Ok(()),
        })?;
        node.sensors.counts()
    } else {
        let mut rt = RealTimeLoop::new(shell.config(), shell.now_ns());
        shell.running();
        while !shell.stopping() {
            let frame = match bus.recv_timeout(rt.wait(shell.now_ns())) {
                Ok(f) => f,
                Err(e) if e.kind() == BusErrorKind::Disconnected => {
                    return Err(shell.bus_error(&bus, e));
                }
                Err(e) => {
                    tracing::debug!("sensors: receive failed: {e}");
                    None
                }
            };
            shell.stats().iteration();
            if let Some(sample) = rt.on_wake(frame.as_ref(), shell.now_ns()) {
                writer.publish(sample).map_err(|e| shell.ipc_error(e))?;
                shell.stats().published(1);
                rig_service::publish_drained(&shell, &mut faults, |sink| rt.drain_faults(sink))?;
            }
        }
        shell.stopping_state();
        rt.sensors().counts()
    };
    println!(
        "sensors: stopped; SteeringState ok {} lost {} corrupt {}, GripForce ok {} lost {} corrupt {}",
        c.steering.ok, c.steering.lost, c.steering.corrupt, c.grip.ok, c.grip.lost, c.grip.corrupt
    );
    shell.finish();
    Ok(())
}
