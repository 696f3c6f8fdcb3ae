//! The motor driver's cycle ([`rig_core::Cycle`]): what it reads and publishes in one command
//! cycle, in order. The `motor-driver` process drives it on iceoryx2 and the bus; the
//! in-process rig (`rig_runner`) on the faults, frames and request of the same step.

use rig_can::CanFrame;
use rig_contract::{
    Fault, MotorCommandRequest, MotorModeCode, MotorStatus, SafetyCommand, SafetyState, Stamp,
};
use rig_core::Cycle;

use crate::{MotorDriver, MotorDriverOutput};

/// What the motor driver reads and publishes in one cycle.
pub trait MotorDriverPorts {
    /// What a port may fail with.
    type Error;
    /// Every fault published since the last cycle (the driver's latch reads them).
    fn faults(&mut self, f: impl FnMut(&Fault)) -> Result<(), Self::Error>;
    /// Every CAN frame received since the last cycle.
    fn frames(&mut self, f: impl FnMut(&CanFrame)) -> Result<(), Self::Error>;
    /// Every operator command (`rig reset`, `rig estop`) since the last cycle.
    fn commands(&mut self, f: impl FnMut(&SafetyCommand)) -> Result<(), Self::Error>;
    /// Every motor request since the last cycle.
    fn requests(&mut self, f: impl FnMut(&MotorCommandRequest)) -> Result<(), Self::Error>;
    /// How many of this cycle's requests were rejected (for the heartbeat).
    fn rejected_requests(&mut self, _n: u64) {}
    /// The cycle's frames, in the order they go on the bus (EStop_Host while latched,
    /// MotorCommand, Heartbeat_Host when due).
    fn send(&mut self, frames: &MotorDriverOutput) -> Result<(), Self::Error>;
    /// The cycle's motor status.
    fn status(&mut self, s: MotorStatus) -> Result<(), Self::Error>;
    /// The safety state, when due (on a change and every `safety_state_period_s`).
    fn safety_state(&mut self, s: SafetyState) -> Result<(), Self::Error>;
}

impl<P: MotorDriverPorts> Cycle<P> for MotorDriver {
    type Error = P::Error;

    /// Faults, then frames, then the operator's commands (each answered; a reset read in the
    /// same cycle as an e-stop frame sees it as just heard and is refused), then the
    /// requests; the step; its frames, the status and the safety state. The driver's faults
    /// (and the commands' answers) are drained by the caller afterwards.
    fn cycle(&mut self, t_ns: u64, ports: &mut P) -> Result<(), P::Error> {
        ports.faults(|f| self.on_fault(f))?;
        ports.frames(|f| self.on_frame(f))?;
        ports.commands(|c| self.answer_safety_command(c, t_ns))?;
        let mut rejected = 0;
        ports.requests(|r| {
            if self.on_request(r, t_ns).is_err() {
                rejected += 1;
            }
        })?;
        ports.rejected_requests(rejected);
        self.publish_step(t_ns, ports)
    }
}

impl MotorDriver {
    /// The safe state's cycle: a Disabled request (duty 0), then the step and its outputs
    /// (the lock-step run's last step, a stop, the real-time stop's frames).
    pub fn safe_cycle<P: MotorDriverPorts>(
        &mut self,
        t_ns: u64,
        ports: &mut P,
    ) -> Result<(), P::Error> {
        let off = MotorCommandRequest {
            stamp: Stamp { seq: 0, t_ns },
            duty: 0.0,
            column_torque_nm: 0.0,
            mode: MotorModeCode::Disabled as u8,
            reserved: [0; 7],
        };
        let _ = self.on_request(&off, t_ns);
        self.publish_step(t_ns, ports)
    }

    fn publish_step<P: MotorDriverPorts>(
        &mut self,
        t_ns: u64,
        ports: &mut P,
    ) -> Result<(), P::Error> {
        let out = self.step(t_ns);
        ports.send(&out)?;
        ports.status(out.status)?;
        if let Some(s) = out.safety_state {
            ports.safety_state(s)?;
        }
        Ok(())
    }
}
