//! Chapter 4's emulated driver (a scenario's `driver.higher_level = "nash"`,
//! docs/conventions.md §11): the seed's model of a driver (§4.4), who plays the driver's half
//! of the open-loop Nash game every `conventions.sample_time_s` (rig-conventions'
//! [`OnlineAgent`]) and steers with the resulting θ_H through the chapter-2 driver's arm
//! impedance.
//!
//! What it knows: the wheel and the column exactly (the emulator's physics), the vehicle,
//! the distance travelled and the automation's intent in force from the newest rig state
//! (the previous step's in lock-step, as a study run's participant sees the previous step's
//! world), the automation's path weights from its newest impedance command (scheme
//! `conventions`: the full-information game of §4.4, in which the driver's game uses the
//! automation's weights as adapted, as rig-conventions' offline encounter does), and its own
//! θ_H. Between updates θ_H follows the held move: θ_H(t) = θ_H,k + u_H (t − t_k).

use rig_config::{DriverHigherLevel, Intent, RigConfig, Scenario};
use rig_contract::{ImpedanceCommand, RigState, SchemeCode};
use rig_conventions::model::{AUTOMATION_INTENT, COLUMN, LATERAL, NX, WHEEL, YAW};
use rig_conventions::{Agent, OnlineAgent, OnlineError, Weights};
use rig_emu::Hardware;

/// The emulated Nash driver (module docs).
#[derive(Debug)]
pub struct NashDriver {
    agent: OnlineAgent,
    period_ns: u64,
    next_due_ns: Option<u64>,
    /// The held move: its start, θ_H there and u_H.
    held: (u64, f64, f64),
    rig: Option<RigState>,
    updates: u64,
    failures: u64,
}

impl NashDriver {
    /// The driver of `scenario` if its driver plays the game (`None`: the profile drives).
    pub fn for_scenario(cfg: &RigConfig, scenario: &Scenario) -> Result<Option<Self>, OnlineError> {
        if scenario.driver.higher_level != DriverHigherLevel::Nash {
            return Ok(None);
        }
        Ok(Some(Self {
            agent: OnlineAgent::new(cfg, Agent::Human)?,
            period_ns: rig_core::secs_to_ns(cfg.conventions.sample_time_s).max(1),
            next_due_ns: None,
            held: (0, 0.0, 0.0),
            rig: None,
            updates: 0,
            failures: 0,
        }))
    }

    /// The newest rig state (one with a non-finite value it uses is ignored: the last good
    /// one stays).
    pub fn on_rig_state(&mut self, s: &RigState) {
        let used = [
            s.vehicle_lateral_velocity_m_per_s,
            s.vehicle_yaw_rate_rad_per_s,
            s.vehicle_lateral_position_m,
            s.vehicle_yaw_rad,
            s.vehicle_distance_m,
            s.automation_intent_rad,
        ];
        if used.iter().all(|v| v.is_finite()) {
            self.rig = Some(*s);
        }
    }

    /// The newest impedance command: a `conventions` command's weights `[w_AR, w_AL, w_Aθ]`
    /// become the automation's weights in the driver's game (others, and weights out of
    /// [0, 1] or non-finite, are ignored).
    pub fn on_command(&mut self, c: &ImpedanceCommand) {
        let [right, left, effort] = c.weights;
        let ok = c.scheme == SchemeCode::Conventions as u8
            && [right, left].iter().all(|w| (0.0..=1.0).contains(w))
            && effort.is_finite()
            && effort >= 0.0;
        if ok {
            self.agent.set_other_weights(Weights {
                right,
                left,
                effort,
            });
        }
    }

    /// The automation's weights the driver's game assumes.
    pub fn automation_weights(&self) -> Weights {
        self.agent.other_weights()
    }

    /// Updates so far, and those whose Nash solve failed (θ_H held there).
    pub fn counts(&self) -> (u64, u64) {
        (self.updates, self.failures)
    }

    /// Before the hardware's next tick: the game when an update is due, then θ_H, θ̇_H of
    /// the held move at the tick's time into the hardware.
    pub fn drive(&mut self, hw: &mut Hardware) {
        let t_ns = hw.time_ns();
        let due = *self.next_due_ns.get_or_insert(t_ns);
        if t_ns >= due {
            // Skip, never burst: the next update one period after this one.
            self.next_due_ns = Some(due + ((t_ns - due) / self.period_ns + 1) * self.period_ns);
            let p = hw.truth().plant.state;
            let mut x = [0.0; NX];
            x[WHEEL] = p.wheel_angle_rad;
            x[WHEEL + 1] = p.wheel_rate_rad_per_s;
            x[COLUMN] = p.column_angle_rad;
            x[COLUMN + 1] = p.column_rate_rad_per_s;
            let mut station = 0.0;
            if let Some(r) = &self.rig {
                x[4] = r.vehicle_lateral_velocity_m_per_s;
                x[5] = r.vehicle_yaw_rate_rad_per_s;
                x[LATERAL] = r.vehicle_lateral_position_m;
                x[YAW] = r.vehicle_yaw_rad;
                x[AUTOMATION_INTENT] = self.agent.model_intent(r.automation_intent_rad);
                station = r.vehicle_distance_m;
            }
            match self.agent.update(x, station) {
                Ok(d) => self.held = (t_ns, d.intent_rad, d.rate_rad_per_s),
                Err(e) => {
                    if self.failures == 0 {
                        tracing::warn!("rig-emu: the Nash driver's update failed ({e}); θ_H held");
                    }
                    self.failures += 1;
                    let (t0, th, u) = self.held;
                    self.held = (t_ns, th + u * (t_ns - t0) as f64 * 1e-9, 0.0);
                }
            }
            self.updates += 1;
        }
        let (t0, th, u) = self.held;
        hw.set_intent_override(Some(Intent {
            angle_rad: th + u * t_ns.saturating_sub(t0) as f64 * 1e-9,
            rate_rad_per_s: u,
        }));
    }
}
