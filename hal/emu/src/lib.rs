//! Emulated steering hardware.
//!
//! * [`physics`]: the plant — wheel, torque sensor, column, belt, DC motor and H-bridge
//!   (seed Eq. 2.1-2.2c, 3.4-3.5), integrated with sub-stepped RK4.
//! * [`driver`]: the simulated driver — intent (Eq. 2.24), arm impedance dynamics
//!   (Eq. 2.3a), Monte-Carlo draw of Z̄_H, grip force.
//! * [`participant`]: the simulated participants of chapter 3's study — pursuit towards
//!   their own instructed side, reaction delay, neuromuscular lag, noise, Z_H and grip
//!   force per grip level, drawn from a population file (docs/participants.md).
//! * [`sensors`]: encoder quantisation, torque-sensor noise/resolution/saturation, HX711
//!   grip channel.
//! * [`nodes`]: the steering, grip and motor nodes' firmware behaviour, frame for frame.
//! * [`hardware`]: all of it as one step function per 1 ms cycle ([`Hardware`]).
//! * [`rng`]: seeded, dependency-free random numbers for bit-exact replay.
//!
//! Everything here is deterministic: simulated time and dt are inputs, there is no wall
//! clock, and nothing allocates per step.

pub mod cycle;
pub mod driver;
pub mod hardware;
pub mod nodes;
pub mod participant;
pub mod physics;
pub mod rng;
pub mod sensors;

pub use cycle::HardwarePorts;
pub use driver::{DriverSample, Impedance, Intent, IntentProfile, SimDriver};
pub use hardware::{DriverScenario, EmuError, Hardware, Truth};
pub use nodes::{BridgeOutput, GripNode, MotorNode, MotorNodeCounters, SteeringNode};
pub use participant::{
    Distribution, Participant, ParticipantError, ParticipantOptions, ParticipantParams,
    ParticipantSample, Population, PopulationError, RunSetup, StudyParticipantError, WorldView,
};
pub use physics::{
    BridgeCommand, EnergyLedger, EnergyTerms, Plant, PlantInputs, PlantOutputs, PlantParams,
    PlantState,
};
pub use rng::Rng;
pub use sensors::{Encoder, GripAdc, GripSample, TorqueReading, TorqueSensor};
