//! The `motor-driver` process: [`MotorDriver`] between the [`MOTOR_REQUEST`] topic, the CAN
//! bus and the [`MOTOR_STATUS`] topic.
//!
//! * Real time: a 1 kHz absolute-deadline [`Ticker`] (`host.motor_driver.command_period_s`,
//!   skip-and-count after stalls); each cycle takes every fault, bus frame, operator command
//!   and request that arrived (in this order), sends the cycle's frames
//!   ([`crate::MotorDriverOutput::frames`]: EStop_Host while latched, every 10 ms; the
//!   MotorCommand; Heartbeat_Host every 100 ms) and publishes the status and, when due, the
//!   [`SafetyState`].
//! * Lock-step, phase 3: this step's request and this step's frames, then the same frames
//!   (stamped with the step's time) and messages.
//! * Operator commands (`rig reset`, `rig estop`, topic `rig/safety/command`): read each
//!   cycle before the requests and frames, acted on and answered on the fault topic with
//!   the command's token ([`MotorDriver::answer_safety_command`]) in the same cycle.
//! * SIGINT/SIGTERM: the safe state first: [`SAFE_STATE_FRAMES`] Disabled frames with duty 0
//!   (the motor node's bridge goes off), then exit.

use crate::MotorDriver;
use rig_can::AnyBus;
use rig_contract::MotorStatus;
use rig_contract::ipc::{Reader, Writer};
use rig_contract::{
    MOTOR_REQUEST, MOTOR_STATUS, MotorCommandRequest, MotorModeCode, SAFETY_STATE, SafetyState,
    ServiceId, Stamp,
};
use rig_core::Ticker;
use rig_service::{LockstepEvent, ServiceCli, ServiceError, Shell, drain_bus, secs, send_frame};

/// The lock-step phase of the motor driver ([`rig_core::PHASES`]).
pub const PHASE: u8 = rig_core::phase::phase_number(rig_core::ServiceId::MotorDriver);

/// Disabled frames sent on the way out (one per command period in real time).
pub const SAFE_STATE_FRAMES: usize = 3;

/// The `motor-driver` binary.
pub fn main() -> std::process::ExitCode {
    rig_service::main(|cli: ServiceCli| run(Shell::from_args(ServiceId::MotorDriver, &cli.common)?))
}

struct Io {
    bus: AnyBus,
    requests: Reader<MotorCommandRequest>,
    status: Writer<MotorStatus>,
    safety_state: Writer<SafetyState>,
    faults_in: Reader<rig_contract::Fault>,
    commands: Reader<rig_contract::SafetyCommand>,
    faults_out: Writer<rig_contract::Fault>,
}

impl Io {
    /// One command cycle at `now_ns`: faults, frames, operator commands, requests, one
    /// frame out, the status and the faults (with the commands' answers).
    fn cycle(
        &mut self,
        shell: &Shell,
        driver: &mut MotorDriver,
        now_ns: u64,
    ) -> Result<(), ServiceError> {
        self.faults_in
            .drain(|f| driver.on_fault(&f))
            .map_err(|e| shell.ipc_error(e))?;
        // The frames before the commands: a reset read in the same cycle as an e-stop frame
        // (after a stall, the backlog of one) sees it as just heard and is refused.
        drain_bus(shell, &mut self.bus, |f| driver.on_frame(f))?;
        // Each command is answered (its token in the answer) on the fault topic at the end
        // of this cycle.
        self.commands
            .drain(|c| driver.answer_safety_command(&c, now_ns))
            .map_err(|e| shell.ipc_error(e))?;
        let mut rejected = 0;
        self.requests
            .drain(|r| {
                if driver.on_request(&r, now_ns).is_err() {
                    rejected += 1;
                }
            })
            .map_err(|e| shell.ipc_error(e))?;
        shell.stats().rejected(rejected);
        self.send(shell, driver, now_ns)
    }

    fn send(
        &mut self,
        shell: &Shell,
        driver: &mut MotorDriver,
        now_ns: u64,
    ) -> Result<(), ServiceError> {
        let out = driver.step(now_ns);
        // The same frames in the same order as the in-process rig (rig_runner).
        for frame in out.frames() {
            send_frame(shell, &mut self.bus, frame)?;
        }
        self.status
            .publish(out.status)
            .map_err(|e| shell.ipc_error(e))?;
        shell.stats().published(1);
        if let Some(state) = out.safety_state {
            self.safety_state
                .publish(state)
                .map_err(|e| shell.ipc_error(e))?;
            shell.stats().published(1);
        }
        rig_service::publish_drained(shell, &mut self.faults_out, |sink| {
            driver.drain_faults(sink)
        })
    }

    /// Commands the bridge off: a Disabled request, then a frame.
    fn safe_frame(
        &mut self,
        shell: &Shell,
        driver: &mut MotorDriver,
        now_ns: u64,
    ) -> Result<(), ServiceError> {
        let off = MotorCommandRequest {
            stamp: Stamp {
                seq: 0,
                t_ns: now_ns,
            },
            duty: 0.0,
            column_torque_nm: 0.0,
            mode: MotorModeCode::Disabled as u8,
            reserved: [0; 7],
        };
        let _ = driver.on_request(&off, now_ns);
        self.send(shell, driver, now_ns)
    }
}

/// Runs the service until SIGINT/SIGTERM (real time) or the end of the lock-step run.
pub fn run(shell: Shell) -> Result<(), ServiceError> {
    let mut driver = MotorDriver::new(shell.config());
    let mut io = Io {
        bus: shell.open_bus()?,
        requests: shell.reader(MOTOR_REQUEST)?,
        status: shell.writer(MOTOR_STATUS)?,
        safety_state: shell.writer(SAFETY_STATE)?,
        faults_in: shell.reader(rig_contract::FAULT)?,
        commands: shell.reader(rig_contract::SAFETY_COMMAND)?,
        faults_out: shell.writer(rig_contract::FAULT)?,
    };
    if shell.lockstep() {
        shell.run_lockstep(PHASE, |ev| match ev {
            LockstepEvent::Step { t_ns, .. } => io.cycle(&shell, &mut driver, t_ns),
            LockstepEvent::Finish { t_ns } | LockstepEvent::Stop { t_ns } => {
                io.safe_frame(&shell, &mut driver, t_ns)
            }
        })?;
    } else {
        let mut ticker = Ticker::new(secs(shell.config().host.motor_driver.command_period_s));
        shell.running();
        while !shell.stopping() {
            ticker.wait();
            io.cycle(&shell, &mut driver, shell.now_ns())?;
            shell.stats().iteration();
        }
        shell.stopping_state();
        for _ in 0..SAFE_STATE_FRAMES {
            ticker.wait();
            io.safe_frame(&shell, &mut driver, shell.now_ns())?;
        }
    }
    let c = driver.counters();
    println!(
        "motor-driver: stopped; {} commands sent, {} requests accepted, {} rejected; motor commanded off (Disabled, duty 0)",
        c.commands_sent, c.requests_accepted, c.requests_rejected
    );
    shell.finish();
    Ok(())
}
