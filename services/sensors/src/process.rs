//! The `sensors` process: [`Sensors`] between the CAN bus and the [`SENSOR_SAMPLE`] topic.
//!
//! * Real time: wakes on every bus frame (`recv_timeout`, no polling), publishes one sample
//!   per SteeringState frame, and one on a receive timeout of `host.sensors.steering_stale_after_s`
//!   (so the loop sees the staleness).
//! * Lock-step, phase 1: takes every frame the emulator put on the bus in phase 0 of this step
//!   and publishes the sample at the step's time.
//!
//! The sensors have no actuator: on SIGINT/SIGTERM they just stop.

use crate::Sensors;
use rig_can::{BusError, BusErrorKind, CanBus};
use rig_contract::{SENSOR_SAMPLE, ServiceId};
use rig_protocol::SteeringState;
use rig_service::{LockstepEvent, ServiceCli, ServiceError, Shell, drain_bus, secs};

/// The lock-step phase of the sensors (`rig_runner::PHASES`).
pub const PHASE: u8 = 1;

/// The `sensors` binary.
pub fn main() -> std::process::ExitCode {
    rig_service::main(|cli: ServiceCli| run(Shell::from_args(ServiceId::Sensors, &cli.common)?))
}

/// Checks the sample just published and publishes the faults it raised or ended.
fn publish_faults(
    shell: &Shell,
    safety: &mut crate::safety::SensorsSafety,
    faults: &mut rig_contract::ipc::Writer<rig_contract::Fault>,
    sample: &rig_contract::SensorSample,
) -> Result<(), ServiceError> {
    safety.check(sample);
    rig_service::publish_drained(shell, faults, |sink| safety.drain(sink))
}

/// Runs the service until SIGINT/SIGTERM (real time) or the end of the lock-step run.
pub fn run(shell: Shell) -> Result<(), ServiceError> {
    let mut sensors = Sensors::new(shell.config());
    let mut bus = shell.open_bus()?;
    let mut writer = shell.writer(SENSOR_SAMPLE)?;
    let mut faults = shell.writer(rig_contract::FAULT)?;
    let mut safety = crate::safety::SensorsSafety::new(shell.config());
    let steering_id = u32::from(SteeringState::SPEC.id);
    if shell.lockstep() {
        shell.run_lockstep(PHASE, |ev| match ev {
            LockstepEvent::Step { t_ns, .. } => {
                drain_bus(&shell, &mut bus, |f| {
                    sensors.on_frame(f);
                    safety.on_frame(f);
                })?;
                let sample = sensors.sample(t_ns);
                writer.publish(sample).map_err(|e| shell.ipc_error(e))?;
                shell.stats().published(1);
                publish_faults(&shell, &mut safety, &mut faults, &sample)
            }
            LockstepEvent::Finish { .. } | LockstepEvent::Stop { .. } => Ok(()),
        })?;
    } else {
        let timeout = secs(shell.config().host.sensors.steering_stale_after_s);
        shell.running();
        while !shell.stopping() {
            let frame = match bus.recv_timeout(timeout) {
                Ok(f) => f,
                Err(e) if e.kind() == BusErrorKind::Disconnected => {
                    return Err(shell.bus_error(&bus, &e));
                }
                Err(e) => {
                    tracing::debug!("sensors: receive failed: {e}");
                    None
                }
            };
            shell.stats().iteration();
            let publish = match &frame {
                Some(f) => {
                    sensors.on_frame(f);
                    safety.on_frame(f);
                    !f.is_extended() && f.raw_id() == steering_id
                }
                None => true,
            };
            if publish {
                let sample = sensors.sample(shell.now_ns());
                writer.publish(sample).map_err(|e| shell.ipc_error(e))?;
                shell.stats().published(1);
                publish_faults(&shell, &mut safety, &mut faults, &sample)?;
            }
        }
        shell.stopping_state();
    }
    let c = sensors.counts();
    println!(
        "sensors: stopped; SteeringState ok {} lost {} corrupt {}, GripForce ok {} lost {} corrupt {}",
        c.steering.ok, c.steering.lost, c.steering.corrupt, c.grip.ok, c.grip.lost, c.grip.corrupt
    );
    shell.finish();
    Ok(())
}
