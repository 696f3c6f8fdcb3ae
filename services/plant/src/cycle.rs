//! The plant's cycle ([`rig_core::Cycle`]): what the 1 kHz loop reads and publishes in one
//! cycle, in order. The `plant` process drives it on iceoryx2 (newest inputs in real time,
//! every input in lock-step); `rig-runner`'s in-process rig on the outputs of phase 1 and of
//! the previous step.

use rig_contract::{
    ImpedanceCommand, MotorCommandRequest, MotorStatus, RigState, SensorSample, WorldState,
};
use rig_core::Cycle;

use crate::PlantLoop;

/// What the plant reads and publishes in one cycle.
pub trait PlantPorts {
    /// What a port may fail with.
    type Error;
    /// Hands every sensor sample received since the last cycle to `f`, oldest first.
    fn samples(&mut self, f: impl FnMut(&SensorSample)) -> Result<(), Self::Error>;
    /// Every impedance command received since the last cycle.
    fn impedance(&mut self, f: impl FnMut(&ImpedanceCommand)) -> Result<(), Self::Error>;
    /// Every motor status received since the last cycle.
    fn motor(&mut self, f: impl FnMut(&MotorStatus)) -> Result<(), Self::Error>;
    /// Publishes the cycle's motor request.
    fn request(&mut self, r: MotorCommandRequest) -> Result<(), Self::Error>;
    /// Publishes the cycle's rig state.
    fn state(&mut self, s: RigState) -> Result<(), Self::Error>;
    /// Publishes a study run's world after the cycle.
    fn world(&mut self, w: WorldState) -> Result<(), Self::Error>;
}

impl<P: PlantPorts> Cycle<P> for PlantLoop {
    type Error = P::Error;

    /// Every input received at `t_ns` (the sample, the impedance commands, the motor status;
    /// rejected inputs are counted by the loop and never used), the step, then the request
    /// and the state, then (a study run) the world. The loop's faults and timing are drained by the caller afterwards.
    fn cycle(&mut self, t_ns: u64, ports: &mut P) -> Result<(), P::Error> {
        ports.samples(|s| {
            let _ = self.on_sensor_sample(s, t_ns);
        })?;
        ports.impedance(|c| {
            let _ = self.on_impedance(c, t_ns);
        })?;
        ports.motor(|m| self.on_motor_status(m, t_ns))?;
        let out = self.step(t_ns);
        ports.request(out.request)?;
        ports.state(out.state)?;
        match out.world {
            Some(w) => ports.world(w),
            None => Ok(()),
        }
    }
}
