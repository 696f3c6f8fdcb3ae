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
//! The phases are [`rig_core::PHASES`] (the recorder's aside), and each is the service's
//! [`Cycle`], the same code its process runs: here on in-memory ports (`ports.rs`), there on
//! iceoryx2 and the bus. The multi-process lock-step run (the `rig` supervisor with its
//! processes) runs exactly these phases, one process each, through the virtual bus and
//! iceoryx2 with a barrier after every phase; so both produce the same [`RigState`] stream for
//! the same scenario and seed. Sequence numbers are set here as the IPC writers set them
//! (0, 1, 2, ... per topic).

use rig_can::CanFrame;
use rig_config::{ConfigError, RigConfig, Scenario};
use rig_contract::{
    Fault, ImpedanceCommand, MotorCommandRequest, MotorStatus, RigState, SafetyCommand,
    SafetyState, SensorSample, ServiceId, WorldState,
};
use rig_core::Cycle;
use rig_emu::{DriverScenario, EmuError, Hardware, Truth};
use rig_modulator::cycle::ModulatorCycle;
use rig_modulator::{Modulator, ModulatorError};
use rig_motor_driver::MotorDriver;
use rig_plant::PlantLoop;
use rig_sensors::Sensors;
use rig_sensors::cycle::SensorsCycle;
use rig_sensors::safety::SensorsSafety;

mod ports;
use ports::{
    EmulatorPorts, ModulatorStepPorts, MotorDriverStepPorts, PlantStepPorts, SensorsStepPorts,
};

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
    /// A study run's world could not be built.
    #[error("plant: {0}")]
    World(Box<rig_plant::world::StudyWorldError>),
    /// Chapter 4's Nash driver could not be built.
    #[error("the Nash driver: {0}")]
    NashDriver(#[from] rig_conventions::OnlineError),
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
    /// A study run's world after this step's plant cycle (`None` in a chapter-2 run).
    pub world: Option<WorldState>,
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
    world: u64,
}

/// The rig in one process.
pub struct InProcessRig {
    cfg: RigConfig,
    hw: Hardware,
    sensors: SensorsCycle,
    plant: PlantLoop,
    motor_driver: MotorDriver,
    modulator: ModulatorCycle,
    step_ns: u64,
    step: u64,
    steps_total: u64,
    to_emulator: Vec<CanFrame>,
    frames: Vec<CanFrame>,
    pending_impedance: Option<ImpedanceCommand>,
    pending_motor: Option<MotorStatus>,
    /// The world state of the previous step: what the participant sees in phase 0.
    pending_world: Option<WorldState>,
    /// Chapter 4's Nash driver (a scenario's `driver.higher_level = "nash"`).
    nash: Option<rig_emulator::NashDriver>,
    /// The rig state of the previous step: what the Nash driver sees in phase 0.
    pending_state: Option<RigState>,
    seqs: Seqs,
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
    pub fn with_config(mut cfg: RigConfig, scenario: &Scenario) -> Result<Self, RunError> {
        scenario.apply_study(&mut cfg)?;
        let hw = Hardware::for_scenario(&cfg, scenario, &DriverScenario::from_scenario(scenario))?;
        let mut plant = PlantLoop::new(&cfg).map_err(|e| RunError::Plant(e.to_string()))?;
        if let Some(w) = rig_plant::world::StudyWorld::for_scenario(&cfg, scenario)
            .map_err(|e| RunError::World(Box::new(e)))?
        {
            plant.set_world(w);
        }
        let mut modulator = Modulator::for_scenario(&cfg, scenario)?;
        modulator.set_start_ns(0);
        let nash = rig_emulator::NashDriver::for_scenario(&cfg, scenario)?;
        let step_ns = hw.cycle_ns();
        let steps_total = (scenario.duration_s * 1e9 / step_ns as f64).round() as u64;
        let cfg_for_safety = cfg.clone();
        Ok(Self {
            sensors: SensorsCycle {
                sensors: Sensors::new(&cfg),
                safety: SensorsSafety::new(&cfg_for_safety),
            },
            motor_driver: MotorDriver::new(&cfg),
            plant,
            modulator: ModulatorCycle::new(modulator),
            hw,
            cfg,
            step_ns,
            step: 0,
            steps_total,
            to_emulator: Vec::with_capacity(8),
            frames: Vec::with_capacity(16),
            pending_impedance: None,
            pending_motor: None,
            pending_world: None,
            nash,
            pending_state: None,
            seqs: Seqs::default(),
            fault_queue: Vec::with_capacity(16),
            fault_log: Vec::new(),
            pending_commands: Vec::new(),
            safety_states: Vec::new(),
            tap: None,
            command_tap: None,
            injected: Vec::new(),
        })
    }

    /// Starts the emulated wheel and column at rest at `angle_rad` instead of 0
    /// ([`Hardware::set_start_angle`]); call it before the first [`InProcessRig::step`].
    pub fn set_start_angle(&mut self, angle_rad: f64) {
        self.hw.set_start_angle(angle_rad);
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

    /// Runs one step: every service's [`Cycle`] in the order of [`rig_core::PHASES`] (the
    /// recorder's phase aside), each on the outputs of the phases before it.
    pub fn step(&mut self) -> StepRecord {
        let t = self.time_ns();
        let step = self.step;
        let mut sample = SensorSample::default();
        let mut request = MotorCommandRequest::default();
        let mut state = RigState::default();
        let mut motor = MotorStatus::default();
        let mut impedance = None;
        let mut world = None;
        // The faults the motor driver has not read yet: the modulator's of the previous step.
        let carried = std::mem::take(&mut self.fault_queue);
        let mut faults = Vec::new();
        let mut before_modulator = 0;
        for service in rig_core::phase::in_process() {
            match service {
                ServiceId::Emulator => {
                    // The participant sees the previous step's world (as the process does).
                    if let Some(w) = &self.pending_world {
                        self.hw.set_view(rig_emulator::world_view(w));
                    }
                    // The Nash driver sees the previous step's rig state (as the process does).
                    if let Some(d) = &mut self.nash {
                        if let Some(s) = &self.pending_state {
                            d.on_rig_state(s);
                        }
                        if let Some(c) = &self.pending_impedance
                            && c.validate().is_ok()
                        {
                            d.on_command(c);
                        }
                        d.drive(&mut self.hw);
                    }
                    self.frames.clear();
                    let mut ports = EmulatorPorts {
                        to_emulator: &mut self.to_emulator,
                        frames: &mut self.frames,
                        t_ns: t,
                    };
                    let Ok(()) = self.hw.cycle(t, &mut ports);
                    self.frames.append(&mut self.injected);
                    if let Some(tap) = self.tap.as_mut() {
                        tap(step, &mut self.frames);
                    }
                }
                ServiceId::Sensors => {
                    let mut ports = SensorsStepPorts {
                        frames: &self.frames,
                        seq: &mut self.seqs.sample,
                        sample: &mut sample,
                    };
                    let Ok(()) = self.sensors.cycle(t, &mut ports);
                    self.sensors.safety.drain(|f| faults.push(f));
                }
                ServiceId::Plant => {
                    // Rejected inputs are counted by the loop and never used.
                    let mut ports = PlantStepPorts {
                        sample: &sample,
                        impedance: self.pending_impedance.take(),
                        motor: self.pending_motor.take(),
                        request_seq: &mut self.seqs.request,
                        state_seq: &mut self.seqs.state,
                        request: &mut request,
                        state: &mut state,
                        world_seq: &mut self.seqs.world,
                        world: &mut world,
                    };
                    let Ok(()) = self.plant.cycle(t, &mut ports);
                    self.plant.drain_faults(|f| faults.push(f));
                }
                ServiceId::MotorDriver => {
                    let mut ports = MotorDriverStepPorts {
                        carried: &carried,
                        faults: &faults,
                        frames: &self.frames,
                        commands: std::mem::take(&mut self.pending_commands),
                        request: &request,
                        t_ns: t,
                        step,
                        command_tap: &mut self.command_tap,
                        to_emulator: &mut self.to_emulator,
                        motor_seq: &mut self.seqs.motor,
                        motor: &mut motor,
                        safety_state_seq: &mut self.seqs.safety_state,
                        safety_states: &mut self.safety_states,
                    };
                    let Ok(()) = self.motor_driver.cycle(t, &mut ports);
                    self.motor_driver.drain_faults(|f| faults.push(f));
                    before_modulator = faults.len();
                    self.pending_motor = Some(motor);
                }
                ServiceId::Modulator => {
                    let mut ports = ModulatorStepPorts {
                        state: &state,
                        world: world.as_ref(),
                        faults: &mut faults,
                        seq: &mut self.seqs.impedance,
                        impedance: &mut impedance,
                    };
                    let Ok(()) = self.modulator.cycle(t, &mut ports);
                }
                // The supervisor and the recorder compute in no in-process phase.
                ServiceId::Supervisor | ServiceId::Recorder => {}
            }
        }
        // Everything published this step goes to the log; the motor driver has read all
        // but the modulator's, which it reads next step (as in the multi-process run).
        for (i, f) in faults.into_iter().enumerate() {
            self.fault_log.push((step, f));
            if i >= before_modulator {
                self.fault_queue.push(f);
            }
        }
        self.pending_impedance = impedance;
        self.pending_world = world;
        self.pending_state = Some(state);
        self.step += 1;
        StepRecord {
            sample,
            state,
            request,
            motor,
            impedance,
            world,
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
