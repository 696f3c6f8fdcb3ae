//! The whole rig in one process, in lock-step.
//!
//! One step of the rig is five phases, always in this order, at simulated time `t_k = k·P`
//! (P = `host.plant.period_s`, the 1 kHz loop):
//!
//! | phase | service | reads | writes |
//! |---|---|---|---|
//! | 0 | emulated hardware | CAN frames sent in earlier steps | sensor and motor-state frames stamped `t_k` |
//! | 1 | `sensors` | this step's frames | [`SensorSample`] |
//! | 2 | `plant` | this step's sample, the newest impedance command and motor status | [`MotorCommandRequest`], [`RigState`] |
//! | 3 | `motor-driver` | this step's request and frames | EStop_Host (while latched), MotorCommand, Heartbeat_Host (when due) frames, [`MotorStatus`], [`SafetyState`] (when due) |
//! | 4 | `modulator` | this step's rig state | [`ImpedanceCommand`] when due |
//!
//! The multi-process lock-step run (the `rig` supervisor with its processes) runs exactly
//! these phases, one process each, through the virtual bus and iceoryx2 with a barrier after
//! every phase; so both produce the same [`RigState`] stream for the same scenario and seed.
//! Sequence numbers are set here as the IPC writers set them (0, 1, 2, ... per topic).

use rig_can::CanFrame;
use rig_config::{ConfigError, RigConfig, Scenario};
use rig_contract::safety::FaultTracker;
use rig_contract::{
    Fault, ImpedanceCommand, MotorCommandRequest, MotorStatus, RigState, SafetyCommand,
    SafetyState, SensorSample, ServiceId,
};
use rig_emu::{DriverScenario, EmuError, Hardware, Truth};
use rig_modulator::{Modulator, ModulatorError};
use rig_motor_driver::MotorDriver;
use rig_plant::PlantLoop;
use rig_sensors::Sensors;
use rig_sensors::safety::SensorsSafety;

/// A hook on the frames the emulated hardware sent in one step (phase 0), before the
/// sensors and the motor driver read them: drop, change or add frames (fault injection).
/// Arguments: the step index and the frames.
pub type FrameTap = Box<dyn FnMut(u64, &mut Vec<CanFrame>) + Send>;

/// Why a run could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario's configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The emulated hardware could not be built.
    #[error(transparent)]
    Emu(#[from] EmuError),
    /// The 1 kHz loop could not be built.
    #[error("plant: {0}")]
    Plant(String),
    /// The modulator could not be built.
    #[error(transparent)]
    Modulator(#[from] ModulatorError),
}

/// Everything one step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    /// The sensor sample of this step.
    pub sample: SensorSample,
    /// The 1 kHz loop's output.
    pub state: RigState,
    /// The loop's motor request.
    pub request: MotorCommandRequest,
    /// The motor driver's status.
    pub motor: MotorStatus,
    /// The modulator's command, when one was due this step.
    pub impedance: Option<ImpedanceCommand>,
    /// The emulated hardware's true state after this step.
    pub truth: Truth,
}

#[derive(Debug, Default, Clone, Copy)]
struct Seqs {
    sample: u64,
    request: u64,
    motor: u64,
    state: u64,
    impedance: u64,
    safety_state: u64,
}

fn next(seq: &mut u64) -> u64 {
    let s = *seq;
    *seq += 1;
    s
}

/// The rig in one process.
pub struct InProcessRig {
    cfg: RigConfig,
    hw: Hardware,
    sensors: Sensors,
    plant: PlantLoop,
    motor_driver: MotorDriver,
    modulator: Modulator,
    step_ns: u64,
    step: u64,
    steps_total: u64,
    to_emulator: Vec<CanFrame>,
    frames: Vec<CanFrame>,
    pending_impedance: Option<ImpedanceCommand>,
    pending_motor: Option<MotorStatus>,
    seqs: Seqs,
    sensors_safety: SensorsSafety,
    modulator_faults: FaultTracker,
    /// Faults published in earlier phases, not yet read by the motor driver.
    fault_queue: Vec<Fault>,
    /// Every fault published so far (with the step it was published in).
    fault_log: Vec<(u64, Fault)>,
    pending_commands: Vec<SafetyCommand>,
    /// Every SafetyState the motor driver published (with its step).
    safety_states: Vec<(u64, SafetyState)>,
    tap: Option<FrameTap>,
    /// The hook on the host's own frames (phase 3's MotorCommand), see
    /// [`InProcessRig::set_command_tap`].
    command_tap: Option<FrameTap>,
    /// Frames injected since the last step: the sensors and the motor driver read them
    /// with the step's frames.
    injected: Vec<CanFrame>,
}

impl std::fmt::Debug for InProcessRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InProcessRig")
            .field("step", &self.step)
            .field("steps_total", &self.steps_total)
            .field("faults", &self.fault_log.len())
            .finish_non_exhaustive()
    }
}

impl InProcessRig {
    /// Builds the rig of a scenario: its preset with overrides, its driver and automation.
    pub fn new(scenario: &Scenario) -> Result<Self, RunError> {
        let cfg = scenario.rig_config(&scenario.name)?;
        Self::with_config(cfg, scenario)
    }

    /// Builds the rig of a scenario with an explicit configuration (e.g. a changed policy).
    pub fn with_config(cfg: RigConfig, scenario: &Scenario) -> Result<Self, RunError> {
        let hw = Hardware::new(&cfg, &DriverScenario::from_scenario(scenario))?;
        let plant = PlantLoop::new(&cfg).map_err(|e| RunError::Plant(e.to_string()))?;
        let mut modulator = Modulator::for_scenario(&cfg, scenario)?;
        modulator.set_start_ns(0);
        let step_ns = hw.cycle_ns();
        let steps_total = (scenario.duration_s * 1e9 / step_ns as f64).round() as u64;
        let cfg_for_safety = cfg.clone();
        Ok(Self {
            sensors: Sensors::new(&cfg),
            motor_driver: MotorDriver::new(&cfg),
            plant,
            modulator,
            hw,
            cfg,
            step_ns,
            step: 0,
            steps_total,
            to_emulator: Vec::with_capacity(8),
            frames: Vec::with_capacity(16),
            pending_impedance: None,
            pending_motor: None,
            seqs: Seqs::default(),
            sensors_safety: SensorsSafety::new(&cfg_for_safety),
            modulator_faults: FaultTracker::new(ServiceId::Modulator),
            fault_queue: Vec::with_capacity(16),
            fault_log: Vec::new(),
            pending_commands: Vec::new(),
            safety_states: Vec::new(),
            tap: None,
            command_tap: None,
            injected: Vec::new(),
        })
    }

    /// The run's configuration.
    pub fn config(&self) -> &RigConfig {
        &self.cfg
    }

    /// Steps in the scenario's duration.
    pub fn steps_total(&self) -> u64 {
        self.steps_total
    }

    /// Simulated time of the next step, ns.
    pub fn time_ns(&self) -> u64 {
        self.step * self.step_ns
    }

    /// The emulated hardware (its truth, the motor node's latches).
    pub fn hardware(&self) -> &Hardware {
        &self.hw
    }

    /// Installs a hook on the emulated hardware's frames (fault injection, see [`FrameTap`]).
    pub fn set_frame_tap(&mut self, tap: FrameTap) {
        self.tap = Some(tap);
    }

    /// Installs a hook on the frames the host sends (phase 3's MotorCommand), before the
    /// emulated hardware reads them in the next step's phase 0: drop, change or add frames
    /// (fault injection), or record what goes to the motor node (see [`FrameTap`]).
    pub fn set_command_tap(&mut self, tap: FrameTap) {
        self.command_tap = Some(tap);
    }

    /// Puts a frame on the bus as if another node sent it just before the next step: the
    /// emulated hardware gets it in that step's phase 0, the sensors and the motor driver
    /// with that step's frames (e.g. an e-stop frame of another node).
    pub fn inject_frame(&mut self, frame: CanFrame) {
        self.to_emulator.push(frame);
        self.injected.push(frame);
    }

    /// An operator's safety command (`rig reset`, `rig estop`): the motor driver reads it
    /// in the next step's phase 3.
    pub fn safety_command(&mut self, c: SafetyCommand) {
        self.pending_commands.push(c);
    }

    /// Every fault published so far, with the step it was published in.
    pub fn faults(&self) -> &[(u64, Fault)] {
        &self.fault_log
    }

    /// Every [`SafetyState`] the motor driver published so far (on a change and every
    /// `host.motor_driver.safety_state_period_s`), with the step it was published in: what
    /// the multi-process rig publishes on `rig/motor/safety`.
    pub fn safety_states(&self) -> &[(u64, SafetyState)] {
        &self.safety_states
    }

    /// The motor driver (its safe-state latch, counters).
    pub fn motor_driver(&self) -> &MotorDriver {
        &self.motor_driver
    }

    /// The 1 kHz loop (e.g. to feed it timing in a test: `check_timing`).
    pub fn plant_mut(&mut self) -> &mut PlantLoop {
        &mut self.plant
    }

    /// Runs one step (all five phases).
    pub fn step(&mut self) -> StepRecord {
        let t = self.time_ns();
        // Phase 0: emulated hardware.
        for f in self.to_emulator.drain(..) {
            self.hw.receive(&f);
        }
        self.frames.clear();
        let frames = &mut self.frames;
        self.hw.tick(&mut |f| frames.push(f.with_timestamp(t)));
        self.frames.append(&mut self.injected);
        if let Some(tap) = self.tap.as_mut() {
            tap(self.step, &mut self.frames);
        }
        // Phase 1: sensors.
        for f in &self.frames {
            self.sensors.on_frame(f);
            self.sensors_safety.on_frame(f);
        }
        let mut sample = self.sensors.sample(t);
        sample.stamp.seq = next(&mut self.seqs.sample);
        self.sensors_safety.check(&sample);
        let carried = std::mem::take(&mut self.fault_queue);
        let mut faults = Vec::new();
        self.sensors_safety.drain(|f| faults.push(f));
        // Phase 2: plant. Rejected inputs are counted by the loop and never used.
        let _ = self.plant.on_sensor_sample(&sample, t);
        if let Some(c) = self.pending_impedance.take() {
            let _ = self.plant.on_impedance(&c, t);
        }
        if let Some(m) = self.pending_motor.take() {
            self.plant.on_motor_status(&m, t);
        }
        let out = self.plant.step(t);
        self.plant.drain_faults(|f| faults.push(f));
        let mut request = out.request;
        request.stamp.seq = next(&mut self.seqs.request);
        let mut state = out.state;
        state.stamp.seq = next(&mut self.seqs.state);
        // Phase 3: motor driver: the faults of phases 1-2 of this step and of phase 4 of
        // the previous one, the operator's commands, then the request and the frames.
        for f in carried.iter().chain(faults.iter()) {
            self.motor_driver.on_fault(f);
        }
        // As the process does: the frames before the commands (a reset read together with
        // an e-stop frame is refused), each command answered, then the request.
        for f in &self.frames {
            self.motor_driver.on_frame(f);
        }
        for c in std::mem::take(&mut self.pending_commands) {
            self.motor_driver.answer_safety_command(&c, t);
        }
        let _ = self.motor_driver.on_request(&request, t);
        let md = self.motor_driver.step(t);
        self.motor_driver.drain_faults(|f| faults.push(f));
        let before_modulator = faults.len();
        // The driver's frames in the order the process sends them (EStop_Host, MotorCommand,
        // Heartbeat_Host), so the emulator reads the same sequence in both runs.
        match self.command_tap.as_mut() {
            Some(tap) => {
                let mut sent: Vec<CanFrame> = md.frames().map(|f| f.with_timestamp(t)).collect();
                tap(self.step, &mut sent);
                self.to_emulator.append(&mut sent);
            }
            None => self
                .to_emulator
                .extend(md.frames().map(|f| f.with_timestamp(t))),
        }
        if let Some(mut s) = md.safety_state {
            s.stamp.seq = next(&mut self.seqs.safety_state);
            self.safety_states.push((self.step, s));
        }
        let mut motor = md.status;
        motor.stamp.seq = next(&mut self.seqs.motor);
        self.pending_motor = Some(motor);
        // Phase 4: modulator.
        self.modulator.on_rig_state(&state, t);
        let impedance = self.modulator.step(t).map(|mut c| {
            c.stamp.seq = next(&mut self.seqs.impedance);
            c
        });
        if let Some(c) = &impedance
            && let Some(f) = rig_modulator::fallback_fault(&mut self.modulator_faults, c, t)
        {
            faults.push(f);
        }
        // Everything published this step goes to the log; the motor driver has read all
        // but the modulator's, which it reads next step (as in the multi-process run).
        for (i, f) in faults.into_iter().enumerate() {
            self.fault_log.push((self.step, f));
            if i >= before_modulator {
                self.fault_queue.push(f);
            }
        }
        self.pending_impedance = impedance;
        self.step += 1;
        StepRecord {
            sample,
            state,
            request,
            motor,
            impedance,
            truth: *self.hw.truth(),
        }
    }

    /// Runs the scenario to its end, handing every step to `sink`.
    pub fn run(&mut self, mut sink: impl FnMut(&StepRecord)) -> u64 {
        while self.step < self.steps_total {
            let r = self.step();
            sink(&r);
        }
        self.step
    }
}
