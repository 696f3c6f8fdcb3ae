//! The emulated hardware's cycle ([`rig_core::Cycle`]), lock-step phase 0: the frames the
//! host sent since the last cycle, then one 1 ms tick of the physics and the nodes, whose
//! frames go on the bus. The `rig-emu` process drives it on a CAN bus; the in-process rig
//! (`rig_runner`) on the host's frames of the previous step.

use rig_can::CanFrame;
use rig_core::Cycle;

use crate::Hardware;

/// What the emulated hardware reads and sends in one cycle.
pub trait HardwarePorts {
    /// What a port may fail with.
    type Error;
    /// Every frame received since the last cycle.
    fn frames(&mut self, f: impl FnMut(&CanFrame)) -> Result<(), Self::Error>;
    /// Takes one frame of the cycle (in the order the nodes send them).
    fn emit(&mut self, f: CanFrame);
    /// Sends the frames taken this cycle.
    fn flush(&mut self) -> Result<(), Self::Error>;
}

impl<P: HardwarePorts> Cycle<P> for Hardware {
    type Error = P::Error;

    /// The host's frames, then one tick (at the hardware's own time, which a lock-step
    /// caller checks against `t_ns` first: [`Hardware::time_ns`]), then its frames.
    fn cycle(&mut self, _t_ns: u64, ports: &mut P) -> Result<(), P::Error> {
        ports.frames(|f| self.receive(f))?;
        self.tick(&mut |f| ports.emit(f));
        ports.flush()
    }
}

impl Hardware {
    /// The last cycle of a run: the host's frames, then the motor node powers down (bridge
    /// off) and the nodes send once more.
    pub fn power_down_cycle<P: HardwarePorts>(&mut self, ports: &mut P) -> Result<(), P::Error> {
        ports.frames(|f| self.receive(f))?;
        self.power_down(&mut |f| ports.emit(f));
        ports.flush()
    }
}
