//! The in-process ports: each service's [`rig_core::Cycle`] driven on the outputs of the
//! phases before it in the same step (and of the previous step), numbered as the IPC writers
//! number their messages (0, 1, 2, ... per topic). No port can fail.

use std::convert::Infallible;

use rig_can::CanFrame;
use rig_contract::{
    Fault, ImpedanceCommand, MotorCommandRequest, MotorStatus, RigState, SafetyCommand,
    SafetyState, SensorSample, WorldState,
};
use rig_emu::HardwarePorts;
use rig_modulator::cycle::ModulatorPorts;
use rig_motor_driver::{MotorDriverOutput, MotorDriverPorts};
use rig_plant::PlantPorts;
use rig_sensors::cycle::SensorsPorts;

use crate::FrameTap;

/// The next number of a topic's writer.
pub(crate) fn next(seq: &mut u64) -> u64 {
    let s = *seq;
    *seq += 1;
    s
}

/// Phase 0: the host's frames of the previous step in, the hardware's frames out, stamped
/// with the step's time.
pub(crate) struct EmulatorPorts<'a> {
    pub to_emulator: &'a mut Vec<CanFrame>,
    pub frames: &'a mut Vec<CanFrame>,
    pub t_ns: u64,
}

impl HardwarePorts for EmulatorPorts<'_> {
    type Error = Infallible;
    fn frames(&mut self, mut f: impl FnMut(&CanFrame)) -> Result<(), Infallible> {
        for frame in self.to_emulator.drain(..) {
            f(&frame);
        }
        Ok(())
    }
    fn emit(&mut self, f: CanFrame) {
        self.frames.push(f.with_timestamp(self.t_ns));
    }
    fn flush(&mut self) -> Result<(), Infallible> {
        Ok(())
    }
}

/// Phase 1: this step's frames in, the sample out.
pub(crate) struct SensorsStepPorts<'a> {
    pub frames: &'a [CanFrame],
    pub seq: &'a mut u64,
    pub sample: &'a mut SensorSample,
}

impl SensorsPorts for SensorsStepPorts<'_> {
    type Error = Infallible;
    fn frames(&mut self, mut f: impl FnMut(&CanFrame)) -> Result<(), Infallible> {
        self.frames.iter().for_each(&mut f);
        Ok(())
    }
    fn sample(&mut self, mut s: SensorSample) -> Result<SensorSample, Infallible> {
        s.stamp.seq = next(self.seq);
        *self.sample = s;
        Ok(s)
    }
}

/// Phase 2: this step's sample, the impedance command and the motor status of the previous
/// step in; the request and the state out.
pub(crate) struct PlantStepPorts<'a> {
    pub sample: &'a SensorSample,
    pub impedance: Option<ImpedanceCommand>,
    pub motor: Option<MotorStatus>,
    pub request_seq: &'a mut u64,
    pub state_seq: &'a mut u64,
    pub request: &'a mut MotorCommandRequest,
    pub state: &'a mut RigState,
    pub world_seq: &'a mut u64,
    pub world: &'a mut Option<WorldState>,
}

impl PlantPorts for PlantStepPorts<'_> {
    type Error = Infallible;
    fn samples(&mut self, mut f: impl FnMut(&SensorSample)) -> Result<(), Infallible> {
        f(self.sample);
        Ok(())
    }
    fn impedance(&mut self, mut f: impl FnMut(&ImpedanceCommand)) -> Result<(), Infallible> {
        if let Some(c) = &self.impedance {
            f(c);
        }
        Ok(())
    }
    fn motor(&mut self, mut f: impl FnMut(&MotorStatus)) -> Result<(), Infallible> {
        if let Some(m) = &self.motor {
            f(m);
        }
        Ok(())
    }
    fn request(&mut self, mut r: MotorCommandRequest) -> Result<(), Infallible> {
        r.stamp.seq = next(self.request_seq);
        *self.request = r;
        Ok(())
    }
    fn state(&mut self, mut s: RigState) -> Result<(), Infallible> {
        s.stamp.seq = next(self.state_seq);
        *self.state = s;
        Ok(())
    }
    fn world(&mut self, mut w: WorldState) -> Result<(), Infallible> {
        w.stamp.seq = next(self.world_seq);
        *self.world = Some(w);
        Ok(())
    }
}

/// Phase 3: the faults of phase 4 of the previous step and of phases 1-2 of this one, this
/// step's frames, the operator's commands and the request in; the frames (through the
/// command tap) to the emulator, the status and the safety state out.
pub(crate) struct MotorDriverStepPorts<'a> {
    pub carried: &'a [Fault],
    pub faults: &'a [Fault],
    pub frames: &'a [CanFrame],
    pub commands: Vec<SafetyCommand>,
    pub request: &'a MotorCommandRequest,
    pub t_ns: u64,
    pub step: u64,
    pub command_tap: &'a mut Option<FrameTap>,
    pub to_emulator: &'a mut Vec<CanFrame>,
    pub motor_seq: &'a mut u64,
    pub motor: &'a mut MotorStatus,
    pub safety_state_seq: &'a mut u64,
    pub safety_states: &'a mut Vec<(u64, SafetyState)>,
}

impl MotorDriverPorts for MotorDriverStepPorts<'_> {
    type Error = Infallible;
    fn faults(&mut self, mut f: impl FnMut(&Fault)) -> Result<(), Infallible> {
        self.carried
            .iter()
            .chain(self.faults.iter())
            .for_each(&mut f);
        Ok(())
    }
    fn frames(&mut self, mut f: impl FnMut(&CanFrame)) -> Result<(), Infallible> {
        self.frames.iter().for_each(&mut f);
        Ok(())
    }
    fn commands(&mut self, mut f: impl FnMut(&SafetyCommand)) -> Result<(), Infallible> {
        std::mem::take(&mut self.commands).iter().for_each(&mut f);
        Ok(())
    }
    fn requests(&mut self, mut f: impl FnMut(&MotorCommandRequest)) -> Result<(), Infallible> {
        f(self.request);
        Ok(())
    }
    /// The driver's frames in the order the process sends them (EStop_Host, MotorCommand,
    /// Heartbeat_Host), so the emulator reads the same sequence in both runs.
    fn send(&mut self, out: &MotorDriverOutput) -> Result<(), Infallible> {
        let t = self.t_ns;
        match self.command_tap.as_mut() {
            Some(tap) => {
                let mut sent: Vec<CanFrame> = out.frames().map(|f| f.with_timestamp(t)).collect();
                tap(self.step, &mut sent);
                self.to_emulator.append(&mut sent);
            }
            None => self
                .to_emulator
                .extend(out.frames().map(|f| f.with_timestamp(t))),
        }
        Ok(())
    }
    fn status(&mut self, mut s: MotorStatus) -> Result<(), Infallible> {
        s.stamp.seq = next(self.motor_seq);
        *self.motor = s;
        Ok(())
    }
    fn safety_state(&mut self, mut s: SafetyState) -> Result<(), Infallible> {
        s.stamp.seq = next(self.safety_state_seq);
        self.safety_states.push((self.step, s));
        Ok(())
    }
}

/// Phase 4: this step's rig state in; the fallback fault and the command out.
pub(crate) struct ModulatorStepPorts<'a> {
    pub state: &'a RigState,
    pub world: Option<&'a WorldState>,
    pub faults: &'a mut Vec<Fault>,
    pub seq: &'a mut u64,
    pub impedance: &'a mut Option<ImpedanceCommand>,
}

impl ModulatorPorts for ModulatorStepPorts<'_> {
    type Error = Infallible;
    fn states(&mut self, mut f: impl FnMut(&RigState)) -> Result<(), Infallible> {
        f(self.state);
        Ok(())
    }
    fn worlds(&mut self, mut f: impl FnMut(&WorldState)) -> Result<(), Infallible> {
        if let Some(w) = self.world {
            f(w);
        }
        Ok(())
    }
    fn fault(&mut self, f: Fault) -> Result<(), Infallible> {
        self.faults.push(f);
        Ok(())
    }
    fn command(&mut self, mut c: ImpedanceCommand) -> Result<(), Infallible> {
        c.stamp.seq = next(self.seq);
        *self.impedance = Some(c);
        Ok(())
    }
}
