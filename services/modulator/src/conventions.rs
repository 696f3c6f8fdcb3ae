//! The chapter-4 automation as a modulator policy (`host.modulator.policy = "conventions"`,
//! docs/conventions.md §11): every update it plays its half of the open-loop Nash game
//! (rig-conventions' [`OnlineAgent`]) on the rig's measured state, publishes its intent θ_A
//! (column side, with its rate for the plant's extrapolation) and the interaction mode's
//! impedance Z_A, and — with `conventions.online.policy` — lets the adaptation policy
//! re-weight its path weights every M_sub updates. The weights `[w_AR, w_AL, w_Aθ]` go out
//! in every command (scheme `conventions`), the Nash residual as ‖F‖, the rounds as
//! iterations.
//!
//! A Nash solve that fails (or a non-finite measurement) is the policy's fallback: the
//! modulator's fallback impedance, θ_A held where it was.

use crate::{Policy, PolicyOutput};
use rig_config::{Intent, RigConfig};
use rig_contract::{FallbackCode, PolicyCode, RigState, SchemeCode};
use rig_conventions::online::{IntentObserver, Measured, automation_view};
use rig_conventions::{Agent, OnlineAgent, OnlineError};

/// The chapter-4 automation (module docs).
#[derive(Debug)]
pub struct ConventionsPolicy {
    agent: OnlineAgent,
    /// θ_A (column side) and θ̇_A published last.
    intent: Intent,
    /// The mode's Z_A at the column.
    z_a: [f64; 2],
    /// The modulator's fallback impedance (`host.plant.fallback_*`).
    fallback: [f64; 2],
    /// The last decision's weights (for [`Policy::scheme`]).
    weights: [f64; 3],
    /// Updates whose Nash solve failed.
    failures: u64,
    /// The observer of θ_H.
    observer: IntentObserver,
}

impl ConventionsPolicy {
    /// From a validated configuration: `[conventions]`, `[conventions.online]` (the policy
    /// file loaded and checked now: a bad one is an error at start, never mid-run).
    pub fn new(cfg: &RigConfig) -> Result<Self, OnlineError> {
        let agent = OnlineAgent::configured(cfg, Agent::Automation)?;
        let z_a = agent.column_impedance();
        let w = agent.weights();
        Ok(Self {
            agent,
            intent: Intent {
                angle_rad: 0.0,
                rate_rad_per_s: 0.0,
            },
            z_a,
            fallback: [
                cfg.host.plant.fallback_damping_nms_per_rad,
                cfg.host.plant.fallback_stiffness_nm_per_rad,
            ],
            weights: [w.right, w.left, w.effort],
            failures: 0,
            observer: IntentObserver::new(cfg),
        })
    }

    /// The online agent.
    pub fn agent(&self) -> &OnlineAgent {
        &self.agent
    }

    /// Updates whose Nash solve failed.
    pub fn failures(&self) -> u64 {
        self.failures
    }

    /// The policy's intent in force (column side).
    pub fn intent(&self) -> Intent {
        self.intent
    }
}

/// The rig state as the higher level's measurement.
pub fn measured(s: &RigState) -> Measured {
    Measured {
        column_angle_rad: s.column_angle_rad,
        column_rate_rad_per_s: s.column_rate_rad_per_s,
        column_accel_rad_per_s2: s.column_accel_rad_per_s2,
        sensor_torque_nm: s.sensor_torque_nm,
        lateral_velocity_m_per_s: s.vehicle_lateral_velocity_m_per_s,
        yaw_rate_rad_per_s: s.vehicle_yaw_rate_rad_per_s,
        lateral_position_m: s.vehicle_lateral_position_m,
        yaw_rad: s.vehicle_yaw_rad,
        station_m: s.vehicle_distance_m,
    }
}

impl Policy for ConventionsPolicy {
    fn update(&mut self, _t_s: f64, _dt_s: f64, state: &RigState, _intent: f64) -> PolicyOutput {
        let m = measured(state);
        // θ_A held where the last move brought it (the agent's integrator), rate 0.
        let held = |this: &mut Self, why| {
            this.failures += 1;
            this.intent = Intent {
                angle_rad: this.agent.column_intent(this.agent.intent_rad()),
                rate_rad_per_s: 0.0,
            };
            PolicyOutput {
                damping_nms_per_rad: this.fallback[0],
                stiffness_nm_per_rad: this.fallback[1],
                fallback: Some(why),
                kkt_norm: -1.0,
                ..PolicyOutput::default()
            }
        };
        if !m.all_finite() {
            return held(self, FallbackCode::InvalidInput);
        }
        let model = self.agent.model();
        let theta_h = self
            .observer
            .update(model, &m, self.agent.predicted_other_rate());
        let x = automation_view(model, &m, theta_h);
        match self.agent.update(x, m.station_m) {
            Ok(d) => {
                self.intent = Intent {
                    angle_rad: self.agent.column_intent(d.intent_rad),
                    rate_rad_per_s: self.agent.column_intent(d.rate_rad_per_s),
                };
                self.weights = [d.weights.right, d.weights.left, d.weights.effort];
                PolicyOutput {
                    damping_nms_per_rad: self.z_a[0],
                    stiffness_nm_per_rad: self.z_a[1],
                    gamma: [0.0; 2],
                    kkt_norm: d.report.residual,
                    iterations: d.report.iterations,
                    fallback: None,
                }
            }
            Err(e) => {
                tracing::warn!("modulator: the conventions policy's update failed: {e}");
                held(self, FallbackCode::InitFailed)
            }
        }
    }

    fn code(&self) -> PolicyCode {
        PolicyCode::Conventions
    }

    /// The modulator published its fallback (stale rig state, a value out of bounds): θ_A
    /// held where the last move brought it, rate 0, until the next update.
    fn on_fallback(&mut self, _z_a: [f64; 2]) {
        self.intent = Intent {
            angle_rad: self.agent.column_intent(self.agent.intent_rad()),
            rate_rad_per_s: 0.0,
        };
    }

    fn scheme(&self) -> (SchemeCode, [f64; 3]) {
        (SchemeCode::Conventions, self.weights)
    }

    fn own_intent(&self) -> Option<Intent> {
        Some(self.intent)
    }
}
