//! The `plant` process: [`PlantLoop`], the rig's 1 kHz loop, between the [`SENSOR_SAMPLE`],
//! [`IMPEDANCE`] and [`MOTOR_STATUS`] topics and the [`MOTOR_REQUEST`], [`RIG_STATE`] and
//! [`LOOP_TIMING`] topics.
//!
//! * Real time: an absolute-deadline [`Ticker`] at `host.plant.period_s` (skip-and-count
//!   after stalls). Each cycle takes the newest sample, impedance command and motor status
//!   (received at the cycle's time), steps, publishes the request and the state, and books
//!   wake-up lateness, compute time and skipped ticks in the loop's timing, which it
//!   publishes every `host.plant.timing_publish_every_cycles` cycles.
//! * Lock-step, phase 2: the sample of this step, the impedance command and motor status of
//!   earlier steps, all received at the step's time; then the step: the loop's
//!   [`Cycle`] (`crate::cycle`), which the in-process rig (`rig_runner`) drives too.
//! * SIGINT/SIGTERM: the safe state first: a zero request (mode Disabled, duty 0), then exit.

use crate::{PlantLoop, PlantPorts};
use rig_contract::ipc::{Reader, Writer};
use rig_contract::{
    IMPEDANCE, ImpedanceCommand, LOOP_TIMING, LoopTiming, MOTOR_REQUEST, MOTOR_STATUS,
    MotorCommandRequest, MotorModeCode, MotorStatus, RIG_STATE, RigState, SENSOR_SAMPLE,
    SensorSample, ServiceId, Stamp, WORLD_STATE, WorldState,
};
use rig_core::{Cycle, Ticker};
use rig_service::{LockstepEvent, ServiceCli, ServiceError, Shell, read_inputs, timed};
use std::time::Duration;

/// The lock-step phase of the plant ([`rig_core::PHASES`]).
pub const PHASE: u8 = rig_core::phase::phase_number(rig_core::ServiceId::Plant);

/// The `plant` binary.
pub fn main() -> std::process::ExitCode {
    rig_service::main(|cli: ServiceCli| run(Shell::from_args(ServiceId::Plant, &cli.common)?))
}

struct Io {
    samples: Reader<SensorSample>,
    impedance: Reader<ImpedanceCommand>,
    motor: Reader<MotorStatus>,
    requests: Writer<MotorCommandRequest>,
    states: Writer<RigState>,
    timing: Writer<LoopTiming>,
    faults: Writer<rig_contract::Fault>,
    /// A study run's world (`None` in a chapter-2 run).
    worlds: Option<Writer<WorldState>>,
}

/// The plant's ports on iceoryx2: every message received since the last cycle (lock-step),
/// or only the newest of each (`newest`, real time).
struct IpcPorts<'a> {
    shell: &'a Shell,
    io: &'a mut Io,
    newest: bool,
}

impl PlantPorts for IpcPorts<'_> {
    type Error = ServiceError;
    fn samples(&mut self, f: impl FnMut(&SensorSample)) -> Result<(), ServiceError> {
        read_inputs(self.shell, &mut self.io.samples, self.newest, f)
    }
    fn impedance(&mut self, f: impl FnMut(&ImpedanceCommand)) -> Result<(), ServiceError> {
        read_inputs(self.shell, &mut self.io.impedance, self.newest, f)
    }
    fn motor(&mut self, f: impl FnMut(&MotorStatus)) -> Result<(), ServiceError> {
        read_inputs(self.shell, &mut self.io.motor, self.newest, f)
    }
    fn request(&mut self, r: MotorCommandRequest) -> Result<(), ServiceError> {
        self.io
            .requests
            .publish(r)
            .map(|_| ())
            .map_err(|e| self.shell.ipc_error(e))
    }
    fn state(&mut self, s: RigState) -> Result<(), ServiceError> {
        self.io
            .states
            .publish(s)
            .map_err(|e| self.shell.ipc_error(e))?;
        self.shell.stats().published(2);
        Ok(())
    }
    fn world(&mut self, w: WorldState) -> Result<(), ServiceError> {
        if let Some(writer) = &mut self.io.worlds {
            writer.publish(w).map_err(|e| self.shell.ipc_error(e))?;
            self.shell.stats().published(1);
        }
        Ok(())
    }
}

impl Io {
    /// One cycle of the loop at `now_ns` ([`Cycle`]), then the heartbeat's reject count.
    fn cycle(
        &mut self,
        shell: &Shell,
        plant: &mut PlantLoop,
        now_ns: u64,
        newest: bool,
    ) -> Result<(), ServiceError> {
        let mut ports = IpcPorts {
            shell,
            io: self,
            newest,
        };
        plant.cycle(now_ns, &mut ports)?;
        shell.stats().set_rejected(plant.rejected().total());
        Ok(())
    }

    /// Publishes the faults the loop raised or ended this cycle.
    fn publish_faults(&mut self, shell: &Shell, plant: &mut PlantLoop) -> Result<(), ServiceError> {
        rig_service::publish_drained(shell, &mut self.faults, |sink| plant.drain_faults(sink))
    }

    fn publish_timing(&mut self, shell: &Shell, plant: &PlantLoop) -> Result<(), ServiceError> {
        if plant.timing_publish_due() {
            self.timing
                .publish(plant.timing())
                .map_err(|e| shell.ipc_error(e))?;
            shell.stats().published(1);
        }
        Ok(())
    }

    /// The safe state: a zero request.
    fn zero_request(&mut self, shell: &Shell, now_ns: u64) -> Result<(), ServiceError> {
        let zero = MotorCommandRequest {
            stamp: Stamp {
                seq: 0,
                t_ns: now_ns,
            },
            duty: 0.0,
            column_torque_nm: 0.0,
            mode: MotorModeCode::Disabled as u8,
            reserved: [0; 7],
        };
        self.requests
            .publish(zero)
            .map_err(|e| shell.ipc_error(e))?;
        Ok(())
    }
}

/// Runs the service until SIGINT/SIGTERM (real time) or the end of the lock-step run.
pub fn run(shell: Shell) -> Result<(), ServiceError> {
    let mut plant = PlantLoop::new(shell.config()).map_err(|e| ServiceError::Build {
        service: shell.name(),
        what: "the 1 kHz loop",
        source: rig_core::cause(e),
    })?;
    let world =
        crate::world::StudyWorld::for_scenario(shell.config(), shell.scenario()).map_err(|e| {
            ServiceError::Build {
                service: shell.name(),
                what: "the study's world",
                source: rig_core::cause(e),
            }
        })?;
    let study = world.is_some();
    if let Some(w) = world {
        plant.set_world(w);
    }
    let mut io = Io {
        samples: shell.reader(SENSOR_SAMPLE)?,
        impedance: shell.reader(IMPEDANCE)?,
        motor: shell.reader(MOTOR_STATUS)?,
        requests: shell.writer(MOTOR_REQUEST)?,
        states: shell.writer(RIG_STATE)?,
        timing: shell.writer(LOOP_TIMING)?,
        faults: shell.writer(rig_contract::FAULT)?,
        worlds: if study {
            Some(shell.writer(WORLD_STATE)?)
        } else {
            None
        },
    };
    if shell.lockstep() {
        shell.run_lockstep(PHASE, |ev| match ev {
            LockstepEvent::Step { t_ns, .. } => {
                let (r, compute_ns) = timed(|| io.cycle(&shell, &mut plant, t_ns, false));
                r?;
                // Simulated time is never late; the compute time is the host's.
                plant.record_timing(0, compute_ns, 0);
                // Lock-step is immune to the host's timing: no overrun/stall checks.
                io.publish_faults(&shell, &mut plant)?;
                io.publish_timing(&shell, &plant)
            }
            LockstepEvent::Finish { t_ns } | LockstepEvent::Stop { t_ns } => {
                io.zero_request(&shell, t_ns)
            }
        })?;
    } else {
        let mut ticker = Ticker::new(Duration::from_nanos(plant.period_ns()));
        shell.running();
        while !shell.stopping() {
            let tick = ticker.wait();
            let now = shell.now_ns();
            let (r, compute_ns) = timed(|| io.cycle(&shell, &mut plant, now, true));
            r?;
            plant.record_timing(tick.lateness_ns, compute_ns, tick.skipped);
            plant.check_timing(now, tick.lateness_ns, compute_ns, tick.skipped);
            io.publish_faults(&shell, &mut plant)?;
            io.publish_timing(&shell, &plant)?;
            shell.stats().iteration();
        }
        shell.stopping_state();
        io.zero_request(&shell, shell.now_ns())?;
    }
    let t = plant.timing();
    println!(
        "plant: stopped after {} cycles ({} skipped, {} overruns, max lateness {} µs, max compute {} µs); zero request published",
        t.cycles,
        t.skipped,
        t.overruns,
        t.max_lateness_ns / 1000,
        t.max_compute_ns / 1000
    );
    shell.finish();
    Ok(())
}
