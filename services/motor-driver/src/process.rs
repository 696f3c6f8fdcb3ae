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
//! * Every cycle is the driver's [`Cycle`] (`crate::cycle`), which the in-process rig drives
//!   too.
//! * Operator commands (`rig reset`, `rig estop`, topic `rig/safety/command`): read each
//!   cycle after the frames and before the requests, acted on and answered on the fault topic with
//!   the command's token ([`MotorDriver::answer_safety_command`]) in the same cycle.
//! * SIGINT/SIGTERM: the safe state first: [`SAFE_STATE_FRAMES`] Disabled frames with duty 0
//!   (the motor node's bridge goes off), then exit.

use crate::{MotorDriver, MotorDriverOutput, MotorDriverPorts};
use rig_can::{AnyBus, CanFrame};
use rig_contract::ipc::{Reader, Writer};
use rig_contract::{
    Fault, MOTOR_REQUEST, MOTOR_STATUS, MotorCommandRequest, MotorStatus, SAFETY_STATE,
    SafetyCommand, SafetyState, ServiceId,
};
use rig_core::{Cycle, Ticker};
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

/// The driver's ports on iceoryx2 and the bus.
struct IpcPorts<'a> {
    shell: &'a Shell,
    io: &'a mut Io,
}

impl MotorDriverPorts for IpcPorts<'_> {
    type Error = ServiceError;
    fn faults(&mut self, mut f: impl FnMut(&Fault)) -> Result<(), ServiceError> {
        self.io
            .faults_in
            .drain(|m| f(&m))
            .map(|_| ())
            .map_err(|e| self.shell.ipc_error(e))
    }
    fn frames(&mut self, f: impl FnMut(&CanFrame)) -> Result<(), ServiceError> {
        drain_bus(self.shell, &mut self.io.bus, f).map(|_| ())
    }
    fn commands(&mut self, mut f: impl FnMut(&SafetyCommand)) -> Result<(), ServiceError> {
        self.io
            .commands
            .drain(|c| f(&c))
            .map(|_| ())
            .map_err(|e| self.shell.ipc_error(e))
    }
    fn requests(&mut self, mut f: impl FnMut(&MotorCommandRequest)) -> Result<(), ServiceError> {
        self.io
            .requests
            .drain(|r| f(&r))
            .map(|_| ())
            .map_err(|e| self.shell.ipc_error(e))
    }
    fn rejected_requests(&mut self, n: u64) {
        self.shell.stats().rejected(n);
    }
    fn send(&mut self, out: &MotorDriverOutput) -> Result<(), ServiceError> {
        for frame in out.frames() {
            send_frame(self.shell, &mut self.io.bus, frame)?;
        }
        Ok(())
    }
    fn status(&mut self, s: MotorStatus) -> Result<(), ServiceError> {
        self.io
            .status
            .publish(s)
            .map_err(|e| self.shell.ipc_error(e))?;
        self.shell.stats().published(1);
        Ok(())
    }
    fn safety_state(&mut self, s: SafetyState) -> Result<(), ServiceError> {
        self.io
            .safety_state
            .publish(s)
            .map_err(|e| self.shell.ipc_error(e))?;
        self.shell.stats().published(1);
        Ok(())
    }
}

impl Io {
    /// One command cycle at `now_ns` ([`Cycle`]: faults, frames, operator commands,
    /// requests, the frames out, the status), then the driver's faults (with the commands'
    /// answers).
    fn cycle(
        &mut self,
        shell: &Shell,
        driver: &mut MotorDriver,
        now_ns: u64,
    ) -> Result<(), ServiceError> {
        driver.cycle(now_ns, &mut IpcPorts { shell, io: self })?;
        self.publish_faults(shell, driver)
    }

    /// The safe state's cycle ([`MotorDriver::safe_cycle`]): a Disabled request, then a frame.
    fn safe_frame(
        &mut self,
        shell: &Shell,
        driver: &mut MotorDriver,
        now_ns: u64,
    ) -> Result<(), ServiceError> {
        driver.safe_cycle(now_ns, &mut IpcPorts { shell, io: self })?;
        self.publish_faults(shell, driver)
    }

    fn publish_faults(
        &mut self,
        shell: &Shell,
        driver: &mut MotorDriver,
    ) -> Result<(), ServiceError> {
        rig_service::publish_drained(shell, &mut self.faults_out, |sink| {
            driver.drain_faults(sink)
        })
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
