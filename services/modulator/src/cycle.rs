//! The modulator's cycle ([`rig_core::Cycle`]): the rig states, the policy's step when due,
//! its fallback fault and its command. The `modulator` process drives it on iceoryx2 (the
//! newest state in real time, every state in lock-step); the in-process rig (`rig_runner`) on
//! the rig state of the same step.

use rig_contract::safety::FaultTracker;
use rig_contract::{Fault, ImpedanceCommand, RigState, ServiceId, WorldState};
use rig_core::Cycle;

use crate::Modulator;

/// The modulator with the tracker of its fallback fault, as one cycle.
#[derive(Debug)]
pub struct ModulatorCycle {
    /// The policy.
    pub modulator: Modulator,
    /// The `modulator-fallback` fault's edges.
    pub tracker: FaultTracker,
}

impl ModulatorCycle {
    /// The cycle of `modulator`.
    pub fn new(modulator: Modulator) -> Self {
        Self {
            modulator,
            tracker: FaultTracker::new(ServiceId::Modulator),
        }
    }
}

/// What the modulator reads and publishes in one cycle.
pub trait ModulatorPorts {
    /// What a port may fail with.
    type Error;
    /// The rig states received since the last cycle.
    fn states(&mut self, f: impl FnMut(&RigState)) -> Result<(), Self::Error>;
    /// A study run's world states received since the last cycle (a chapter-2 run has none).
    fn worlds(&mut self, f: impl FnMut(&WorldState)) -> Result<(), Self::Error>;
    /// Publishes the fallback fault's edge (before the command it belongs to).
    fn fault(&mut self, f: Fault) -> Result<(), Self::Error>;
    /// Publishes the cycle's impedance command.
    fn command(&mut self, c: ImpedanceCommand) -> Result<(), Self::Error>;
}

impl<P: ModulatorPorts> Cycle<P> for ModulatorCycle {
    type Error = P::Error;

    /// Every world state and rig state received at `t_ns`, the policy's step (a command when one is due),
    /// the fallback fault's edge, then the command.
    fn cycle(&mut self, t_ns: u64, ports: &mut P) -> Result<(), P::Error> {
        let m = &mut self.modulator;
        ports.worlds(|w| m.on_world_state(w, t_ns))?;
        let m = &mut self.modulator;
        ports.states(|s| m.on_rig_state(s, t_ns))?;
        if let Some(c) = self.modulator.step(t_ns) {
            if let Some(f) = crate::fallback_fault(&mut self.tracker, &c, t_ns) {
                ports.fault(f)?;
            }
            ports.command(c)?;
        }
        Ok(())
    }
}
