//! The emulated rig hardware as one step function: the plant, the simulated driver and the
//! three CAN nodes, advanced one fast cycle (1 ms) at a time on simulated time.
//!
//! The same [`Hardware`] runs behind the virtual bus in real time (the `rig-emu` binary), in
//! lock-step runs where a shared simulated clock drives it, and inside one process for
//! studies: there is no second implementation of the hardware's behaviour.

use crate::driver::{DriverError, DriverSample, IntentProfile, SimDriver};
use crate::nodes::{BridgeOutput, GripNode, MotorNode, MotorNodeCounters, SteeringNode};
use crate::participant::{Participant, ParticipantSample, StudyParticipantError, WorldView};
use crate::physics::{BridgeCommand, Plant, PlantError, PlantInputs, PlantOutputs, PlantState};
use crate::rng::Rng;
use rig_can::CanFrame;
use rig_config::RigConfig;
use rig_core::secs_to_ns;
use rig_protocol::RawFrame;

/// Why the emulated hardware could not be built.
#[derive(Debug, thiserror::Error)]
pub enum EmuError {
    /// A plant parameter is invalid.
    #[error("emulated plant: {0}")]
    Plant(#[from] PlantError),
    /// A driver parameter or intent profile is invalid.
    #[error("simulated driver: {0}")]
    Driver(#[from] DriverError),
    /// The fast cycle is not a whole, positive number of nanoseconds.
    #[error("nodes.fast_cycle_s = {0} gives no usable cycle")]
    Cycle(f64),
    /// A study run's simulated participant could not be set up.
    #[error("simulated participant: {0}")]
    Participant(Box<StudyParticipantError>),
}

impl From<StudyParticipantError> for EmuError {
    fn from(e: StudyParticipantError) -> Self {
        Self::Participant(Box::new(e))
    }
}

/// What the emulated driver does during a run (the scenario's share of the hardware).
#[derive(Debug, Clone, PartialEq)]
pub struct DriverScenario {
    /// θ_H(t).
    pub intent: IntentProfile,
    /// Seed of every random stream (driver impedance draw and noise, sensor noise).
    pub seed: u64,
    /// τ_V: road torque on the column (the seed's §2.4 uses 0).
    pub road_torque_nm: f64,
    /// From each step's time on, the driver's arm impedance moves (through its dynamics,
    /// Eq. 2.3a) towards this mean; empty: the configured mean for the whole run.
    pub impedance: Vec<rig_config::ImpedanceStep>,
}

impl DriverScenario {
    /// The driver's part of a scenario file.
    pub fn from_scenario(s: &rig_config::Scenario) -> Self {
        Self {
            intent: s.driver.intent.clone(),
            seed: s.seed,
            road_torque_nm: 0.0,
            impedance: s.driver.impedance.clone(),
        }
    }
}

impl DriverScenario {
    /// The seed's §2.4 intent curve (Eq. 2.24, from the driver section), seed 0, no road torque.
    pub fn seed_default(cfg: &RigConfig) -> Self {
        Self {
            intent: IntentProfile::from_config(&cfg.driver),
            seed: 0,
            road_torque_nm: 0.0,
            impedance: Vec::new(),
        }
    }
}

/// The true state of the emulated hardware after a cycle (what no sensor could tell).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Simulated time at the end of the last cycle.
    pub t_ns: u64,
    /// The plant after the last cycle.
    pub plant: PlantOutputs,
    /// What the driver did during the last cycle.
    pub driver: DriverSample,
    /// What the motor node's bridge did during the last cycle.
    pub bridge: BridgeOutput,
    /// A study run's simulated participant during the last cycle (its `driver_sample()` is
    /// `driver`); `None` with the chapter-2 driver.
    pub participant: Option<ParticipantSample>,
}

/// Random stream ids: one per consumer, so adding a consumer never shifts another's numbers.
mod stream {
    pub const DRIVER: u16 = 1;
    pub const STEERING: u16 = 2;
    pub const GRIP: u16 = 3;
}

/// The emulated steering, grip and motor nodes with their physics.
#[derive(Debug, Clone)]
pub struct Hardware {
    cycle_ns: u64,
    plant: Plant,
    driver: SimDriver,
    steering: SteeringNode,
    grip: GripNode,
    motor: MotorNode,
    road_torque_nm: f64,
    impedance: Vec<rig_config::ImpedanceStep>,
    next_impedance: usize,
    t_ns: u64,
    truth: Truth,
    /// A study run's simulated participant, who replaces the chapter-2 driver.
    participant: Option<Participant>,
    /// What the participant sees (the world state the host published last).
    view: WorldView,
    /// θ_H and θ̇_H decided outside the emulator (chapter 4's Nash driver in the `rig-emu`
    /// process), in place of the chapter-2 driver's profile; Z_H stays the driver's.
    intent_override: Option<rig_config::Intent>,
}

impl Hardware {
    /// Builds the hardware from the rig's configuration and a driver scenario.
    pub fn new(cfg: &RigConfig, scenario: &DriverScenario) -> Result<Self, EmuError> {
        let cycle_ns = secs_to_ns(cfg.nodes.fast_cycle_s);
        if cycle_ns == 0 {
            return Err(EmuError::Cycle(cfg.nodes.fast_cycle_s));
        }
        let plant = Plant::from_config(cfg)?;
        let rng = Rng::stream(scenario.seed, stream::DRIVER);
        let driver = match scenario.impedance.first() {
            // The first segment's mean replaces the configured one (still drawn with σ).
            Some(z) if z.at_s <= 0.0 => {
                let mut d = cfg.driver.clone();
                d.mean_damping_nms_per_rad = z.damping_nms_per_rad;
                d.mean_stiffness_nm_per_rad = z.stiffness_nm_per_rad;
                SimDriver::new(&d, scenario.intent.clone(), rng)?
            }
            _ => SimDriver::new(&cfg.driver, scenario.intent.clone(), rng)?,
        };
        let plant_out = PlantOutputs {
            state: plant.state(),
            energy: plant.energy(),
            ..PlantOutputs::default()
        };
        let truth = Truth {
            t_ns: 0,
            plant: plant_out,
            driver: driver.sample(0.0),
            bridge: BridgeOutput::Off,
            participant: None,
        };
        Ok(Self {
            cycle_ns,
            plant,
            driver,
            steering: SteeringNode::new(cfg, Rng::stream(scenario.seed, stream::STEERING)),
            grip: GripNode::new(cfg, Rng::stream(scenario.seed, stream::GRIP)),
            motor: MotorNode::new(cfg),
            road_torque_nm: if scenario.road_torque_nm.is_finite() {
                scenario.road_torque_nm
            } else {
                0.0
            },
            next_impedance: usize::from(scenario.impedance.first().is_some_and(|z| z.at_s <= 0.0)),
            impedance: scenario.impedance.clone(),
            t_ns: 0,
            truth,
            participant: None,
            view: WorldView::default(),
            intent_override: None,
        })
    }

    /// The hardware of a scenario: [`Hardware::new`] with `driver`, and for a study run
    /// (`[study]`) its simulated participant in the driver's place
    /// ([`Participant::for_scenario`]).
    pub fn for_scenario(
        cfg: &RigConfig,
        scenario: &rig_config::Scenario,
        driver: &DriverScenario,
    ) -> Result<Self, EmuError> {
        let mut hw = Self::new(cfg, driver)?;
        if let Some(p) = Participant::for_scenario(cfg, scenario)? {
            hw.set_participant(p);
        }
        Ok(hw)
    }

    /// Puts a simulated participant in the driver's place (before the first tick): from
    /// then on θ_H, Z_H and the grip force are the participant's, steering by
    /// [`Hardware::set_view`]'s views.
    pub fn set_participant(&mut self, p: Participant) {
        // The grip node's first sample: the participant's initial grip, settled.
        let initial = crate::participant::ParticipantOptions::default().initial_grip;
        self.truth.driver.grip_force_n = p.params().grip_force_n(initial);
        self.participant = Some(p);
    }

    /// The simulated participant (`None`: the chapter-2 driver drives).
    pub fn participant(&self) -> Option<&Participant> {
        self.participant.as_ref()
    }

    /// What the participant sees from the next tick on (the newest world state the host
    /// published; in lock-step, the previous step's).
    pub fn set_view(&mut self, view: WorldView) {
        self.view = view;
    }

    /// The driver's θ_H, θ̇_H from the next tick on, decided by a higher level outside the
    /// emulator (chapter 4's Nash driver); `None`: the scenario's profile again. A study
    /// run's participant ignores it.
    pub fn set_intent_override(&mut self, intent: Option<rig_config::Intent>) {
        self.intent_override = intent;
    }

    /// Hands a frame from the bus to the nodes (only the motor node listens). Frames with
    /// extended ids, remote and error frames are ignored, as the real nodes' filters do.
    pub fn receive(&mut self, frame: &CanFrame) {
        if frame.is_extended() || frame.kind() != rig_can::FrameKind::Data {
            return;
        }
        let id = frame.raw_id() as u16;
        self.motor.receive(self.t_ns, id, frame.data());
    }

    /// Runs one fast cycle starting at [`Hardware::time_ns`]: the sensors sample the plant
    /// and the nodes emit their frames (stamped with the cycle's start), the motor node
    /// decides its bridge output, and the plant and driver advance by one cycle.
    pub fn tick(&mut self, out: &mut impl FnMut(CanFrame)) {
        let t = self.t_ns;
        let last = self.truth.plant;
        let mut emit = |raw: RawFrame| {
            if let Some(f) = CanFrame::standard(raw.raw_id(), raw.payload()) {
                out(f.with_timestamp(t));
            }
        };
        self.steering.tick(
            t,
            last.state.column_angle_rad,
            last.sensor_torque_nm,
            &mut emit,
        );
        let grip_force_n = match &self.participant {
            // The participant's grip during the last cycle.
            Some(_) => self.truth.driver.grip_force_n,
            None => self.driver.grip_force_n(),
        };
        self.grip.tick(t, grip_force_n, &mut emit);
        let bridge = self
            .motor
            .tick(t, last.state.current_a, last.current_limited, &mut emit);

        let dt_s = self.cycle_ns as f64 * 1e-9;
        let t_s = t as f64 * 1e-9;
        while let Some(z) = self.impedance.get(self.next_impedance) {
            if z.at_s > t_s {
                break;
            }
            self.driver.set_target(crate::Impedance {
                damping_nms_per_rad: z.damping_nms_per_rad,
                stiffness_nm_per_rad: z.stiffness_nm_per_rad,
            });
            self.next_impedance += 1;
        }
        let (sample, participant) = match &mut self.participant {
            Some(p) => {
                let s = p.step(t_s, dt_s, &self.view);
                (s.driver_sample(), Some(s))
            }
            None => {
                let mut d = self.driver.step(t_s, dt_s);
                if let Some(i) = self.intent_override {
                    d.intent = i;
                }
                (d, None)
            }
        };
        let mut inputs = PlantInputs {
            bridge: match bridge {
                BridgeOutput::Off => BridgeCommand::Coast,
                BridgeOutput::Brake => BridgeCommand::Duty(0.0),
                BridgeOutput::Duty(d) => BridgeCommand::Duty(d),
            },
            road_torque_nm: self.road_torque_nm,
            ..PlantInputs::default()
        };
        sample.apply_to(&mut inputs);
        let plant = self.plant.step(dt_s, &inputs);
        self.t_ns = t + self.cycle_ns;
        self.truth = Truth {
            t_ns: self.t_ns,
            plant,
            driver: sample,
            bridge,
            participant,
        };
    }

    /// Shuts the emulated hardware down safely: the motor node's output goes to zero and
    /// stays there; one more cycle emits the final MotorState (duty 0, mode Disabled).
    pub fn power_down(&mut self, out: &mut impl FnMut(CanFrame)) {
        self.motor.power_down();
        self.tick(out);
    }

    /// Simulated time of the next cycle's start, ns.
    pub fn time_ns(&self) -> u64 {
        self.t_ns
    }

    /// Length of one fast cycle, ns.
    pub fn cycle_ns(&self) -> u64 {
        self.cycle_ns
    }

    /// The true state after the last cycle.
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// The motor node (its latches and counters).
    pub fn motor_node(&self) -> &MotorNode {
        &self.motor
    }

    /// The motor node's counters.
    pub fn motor_counters(&self) -> MotorNodeCounters {
        self.motor.counters()
    }

    /// Encoder counts per revolution of the steering node.
    pub fn encoder_counts_per_rev(&self) -> u64 {
        self.steering.counts_per_rev()
    }

    /// Puts the wheel and the column at rest at `angle_rad` (no torsion, no current), as the
    /// rig standing there before a run; a non-finite angle puts them at 0. Meant for before
    /// the first [`Hardware::tick`] (a robustness sweep's tiny perturbations of the initial
    /// state); the energy ledger restarts.
    pub fn set_start_angle(&mut self, angle_rad: f64) {
        self.plant.set_state(PlantState {
            wheel_angle_rad: angle_rad,
            column_angle_rad: angle_rad,
            ..PlantState::default()
        });
        self.truth.plant.state = self.plant.state();
        self.truth.plant.energy = self.plant.energy();
    }

    /// The simulated driver.
    pub fn driver(&self) -> &SimDriver {
        &self.driver
    }

    /// The simulated driver, to change its impedance command during a run.
    pub fn driver_mut(&mut self) -> &mut SimDriver {
        &mut self.driver
    }
}
