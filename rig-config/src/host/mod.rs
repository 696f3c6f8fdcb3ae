//! Parameters of the rig's host processes (not in the seed: the rig's own engineering
//! choices, each named and validated). One file per service.

mod modulator;
mod motor_driver;
mod plant;
mod recorder;
mod safety;
mod sensors;
mod supervisor;

pub use modulator::*;
pub use motor_driver::*;
pub use plant::*;
pub use recorder::*;
pub use safety::*;
pub use sensors::*;
pub use supervisor::*;

use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// The `[host]` section: one table per service.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Host {
    /// `[host.sensors]`.
    pub sensors: SensorsService,
    /// `[host.motor_driver]`.
    pub motor_driver: MotorDriverService,
    /// `[host.plant]`.
    pub plant: PlantService,
    /// `[host.modulator]`.
    pub modulator: ModulatorService,
    /// `[host.supervisor]`.
    pub supervisor: SupervisorService,
    /// `[host.safety]`.
    pub safety: SafetyService,
    /// `[host.recorder]` (optional: defaults).
    #[serde(default)]
    pub recorder: RecorderService,
}

impl Validate for Host {
    fn validate(&self, c: &mut Checker) {
        c.section("sensors", |c| self.sensors.validate(c));
        c.section("motor_driver", |c| self.motor_driver.validate(c));
        c.section("plant", |c| self.plant.validate(c));
        c.section("modulator", |c| self.modulator.validate(c));
        c.section("supervisor", |c| {
            self.supervisor.validate(c);
            // The slowest topic the supervisor watches is the modulator's.
            if self.supervisor.topic_deadline_s <= 2.0 * self.modulator.period_s {
                c.fail(
                    "topic_deadline_s",
                    self.supervisor.topic_deadline_s,
                    format!(
                        "above 2 × host.modulator.period_s = {} s (the impedance command is published once a period)",
                        2.0 * self.modulator.period_s
                    ),
                );
            }
        });
        c.section("safety", |c| self.safety.validate(c));
        c.section("recorder", |c| self.recorder.validate(c));
    }
}
