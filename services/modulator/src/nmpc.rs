//! The NMPC policy: rig-nmpc's [`rig_nmpc::Modulator`] (seed §2.3, C/GMRES) behind the
//! [`Policy`] trait.
//!
//! Per update (every `host.modulator.period_s`, which must equal the prediction step
//! `nmpc.sample_time_s`):
//!
//! 1. the scheme in force (the scenario's scheme schedule; `nmpc.scheme` when it has none)
//!    selects the weights; a change of scheme re-runs the initial solve;
//! 2. the driver model (`host.modulator.driver_model`) sets θ_H over the horizon and Z̄_H, σ;
//!    θ_A over the horizon is the automation's intent profile (its higher level's plan);
//! 3. the measurement is the rig state: θ_S, θ̇_S, θ_SW = θ_S + τ_T/K_T (Eq. 2.2c), θ̇_SW ≈ θ̇_S,
//!    and the Z_A this policy published last (what the loop applies);
//! 4. rig-nmpc's never-failing update gives Γ_A and Z_A after one step, or its fallback
//!    impedance (`nmpc.fallback_*`) with a reason, reported as a [`FallbackCode`].

use crate::{ModulatorError, Policy, PolicyOutput};
use rig_config::host::DriverModelSource;
use rig_config::{
    ImpedanceStep, IntentProfile, NmpcVariant, RigConfig, Scenario, Scheme, Schemes, SharingScheme,
};
use rig_contract::{FallbackCode, PolicyCode, RigState, SchemeCode, WorldState};
use rig_nmpc::{FallbackReason, Measurement, ModulatorOutput};

/// The scheme schedule's entry type.
fn sharing(s: Scheme) -> SharingScheme {
    match s {
        Scheme::Assistive => SharingScheme::Assistive,
        Scheme::ActiveSafety => SharingScheme::ActiveSafety,
        Scheme::Adaptive => SharingScheme::Adaptive,
    }
}

/// How rig-nmpc's fallback reason is published.
pub fn fallback_code(r: FallbackReason) -> FallbackCode {
    match r {
        FallbackReason::InvalidMeasurement => FallbackCode::InvalidInput,
        FallbackReason::InitFailed => FallbackCode::InitFailed,
        FallbackReason::NonFinite => FallbackCode::NonFinite,
        FallbackReason::Diverging => FallbackCode::Diverged,
        FallbackReason::Struggling => FallbackCode::Struggling,
    }
}

/// The driver model of the `scenario` source: θ_H(t) and the schedule of Z̄_H.
#[derive(Debug, Clone)]
struct ScenarioDriver {
    intent: IntentProfile,
    schedule: Vec<ImpedanceStep>,
    /// Z̄_H as the policy tracks it (noise-free Eq. 2.3a towards the segment's mean).
    mean: [f64; 2],
    last_t: Option<f64>,
}

/// The NMPC impedance policy.
#[derive(Debug, Clone)]
pub struct NmpcPolicy {
    nmpc: rig_nmpc::Modulator,
    code: PolicyCode,
    schemes: Schemes,
    schedule: Vec<(f64, SharingScheme)>,
    default_scheme: SharingScheme,
    scheme: Option<SharingScheme>,
    /// `[w_1, w_2, w_3]` in force (the adaptive scheme moves them smoothly).
    weights: [f64; 3],
    /// When the adaptive weights last moved.
    weights_t: Option<f64>,
    automation_intent: IntentProfile,
    driver: Option<ScenarioDriver>,
    sigma: [f64; 2],
    alpha_h: [f64; 2],
    beta_h: [f64; 2],
    min_stiffness: f64,
    sensor_stiffness: f64,
    z_a: [f64; 2],
    last: Option<ModulatorOutput>,
    /// A study run's (θ_A, θ̂_H) from the world before this update.
    world: Option<(f64, f64)>,
}

impl NmpcPolicy {
    /// The policy of `cfg` for a scenario (its driver part is used only with
    /// `host.modulator.driver_model = "scenario"`).
    pub fn new(cfg: &RigConfig, scenario: &Scenario) -> Result<Self, ModulatorError> {
        let m = &cfg.host.modulator;
        let ts = cfg.nmpc.sample_time_s;
        if (m.period_s - ts).abs() > 1e-9 * ts.max(m.period_s) {
            return Err(ModulatorError::PeriodMismatch {
                period_s: m.period_s,
                sample_time_s: ts,
            });
        }
        let nmpc = rig_nmpc::Modulator::from_config(cfg)?;
        let d = &cfg.driver;
        let driver = match m.driver_model {
            DriverModelSource::Measured => None,
            DriverModelSource::Scenario if scenario.study.is_some() => {
                return Err(ModulatorError::StudyDriverModel);
            }
            DriverModelSource::Scenario => {
                scenario.driver.intent.check("driver intent")?;
                let first = scenario.driver.impedance.first().filter(|z| z.at_s <= 0.0);
                let mean = first.map_or(
                    [d.mean_damping_nms_per_rad, d.mean_stiffness_nm_per_rad],
                    |z| [z.damping_nms_per_rad, z.stiffness_nm_per_rad],
                );
                Some(ScenarioDriver {
                    intent: scenario.driver.intent.clone(),
                    schedule: scenario.driver.impedance.clone(),
                    mean,
                    last_t: None,
                })
            }
        };
        scenario.automation.intent.check("automation intent")?;
        Ok(Self {
            nmpc,
            code: match cfg.nmpc.variant {
                NmpcVariant::Nominal => PolicyCode::Nmpc,
                NmpcVariant::Pc => PolicyCode::NmpcPc,
            },
            schemes: cfg.nmpc.schemes.clone(),
            schedule: scenario
                .automation
                .schemes
                .iter()
                .map(|s| (s.at_s, sharing(s.scheme)))
                .collect(),
            default_scheme: cfg.nmpc.scheme,
            scheme: None,
            weights: [0.0; 3],
            weights_t: None,
            automation_intent: scenario.automation.intent.clone(),
            driver,
            sigma: [d.damping_sigma_nms_per_rad, d.stiffness_sigma_nm_per_rad],
            alpha_h: [d.alpha_damping_per_s, d.alpha_stiffness_per_s],
            beta_h: [d.beta_damping, d.beta_stiffness],
            min_stiffness: m.intent_estimate_min_stiffness_nm_per_rad,
            sensor_stiffness: cfg.mechanics.torque_sensor_stiffness_nm_per_rad,
            z_a: [
                cfg.automation.initial_damping_nms_per_rad,
                cfg.automation.initial_stiffness_nm_per_rad,
            ],
            last: None,
            world: None,
        })
    }

    /// `[w_1, w_2, w_3]` in force: the scheme's, or the adaptive scheme's on their way to
    /// the grip level's (seed §3.2.4.3).
    pub fn weights_in_force(&self) -> [f64; 3] {
        self.weights
    }

    /// The scheme in force at `t_s`.
    pub fn scheme_at(&self, t_s: f64) -> SharingScheme {
        self.schedule
            .iter()
            .rev()
            .find(|(at, _)| *at <= t_s)
            .map_or(self.default_scheme, |(_, s)| *s)
    }

    /// rig-nmpc's output of the last update (`None` before the first).
    pub fn last_output(&self) -> Option<&ModulatorOutput> {
        self.last.as_ref()
    }

    /// The modulator's counts since construction (fallbacks, restarts, troubled updates).
    pub fn counters(&self) -> rig_nmpc::ModulatorCounters {
        self.nmpc.counters()
    }

    /// The rig-nmpc modulator (for inspection and tests).
    pub fn inner(&self) -> &rig_nmpc::Modulator {
        &self.nmpc
    }

    /// Sets the parameters of this update; `Err` names what was rejected.
    fn set_parameters(&mut self, t: f64, s: &RigState) -> Result<(), rig_nmpc::NmpcError> {
        let scheme = self.scheme_at(t);
        let switch_tau = self.schemes.switch_time_constant_s;
        if self.scheme != Some(scheme) {
            let w = self.schemes.weights(scheme);
            match self.scheme {
                // The first update, or a step (seed Fig. 2.9): the scheme's weights at once,
                // and the solver re-initialises on them.
                None => {
                    self.nmpc.set_weights(w)?;
                    self.weights = [w.track_driver, w.track_automation, w.differential_torque];
                    self.weights_t = Some(t);
                }
                Some(_) if switch_tau <= 0.0 => {
                    self.nmpc.set_weights(w)?;
                    self.weights = [w.track_driver, w.track_automation, w.differential_torque];
                    self.weights_t = Some(t);
                    tracing::info!(
                        t_s = t,
                        ?scheme,
                        "scheme change: weights switched, re-initialising"
                    );
                    self.nmpc.reset();
                }
                // A smooth switch: the weights move first order below, no restart.
                Some(_) => tracing::info!(
                    t_s = t,
                    ?scheme,
                    tau_s = switch_tau,
                    "scheme change: weights moving to the new scheme's"
                ),
            }
            self.scheme = Some(scheme);
        }
        // First order towards the weights in force: the adaptive scheme's grip level's
        // (seed §3.2.4.3; `transition_time_constant_s`), or after a smooth switch the
        // scheme's (`switch_time_constant_s`). No step for the solver to follow, so no
        // restart.
        let (target, tau) = match scheme {
            SharingScheme::Adaptive => (
                self.schemes.adaptive_weights(usize::from(s.grip_level)),
                self.schemes.adaptive.transition_time_constant_s,
            ),
            other => (self.schemes.weights(other), switch_tau),
        };
        let target = [
            target.track_driver,
            target.track_automation,
            target.differential_torque,
        ];
        let h = self.weights_t.map_or(0.0, |l| (t - l).max(0.0));
        self.weights_t = Some(t);
        if tau > 0.0 && h > 0.0 && self.weights != target {
            let share = 1.0 - (-h / tau).exp();
            for (w, g) in self.weights.iter_mut().zip(target) {
                *w += (g - *w) * share;
            }
            self.nmpc.set_weights(&rig_config::SchemeWeights {
                track_driver: self.weights[0],
                track_automation: self.weights[1],
                differential_torque: self.weights[2],
            })?;
        }
        let theta_a = &self.automation_intent;
        // A study run: θ_A is the automation's pursuit now, held over the horizon (its
        // higher level plans no further), and θ̂_H the world's second pursuit (§3.2.3).
        let world = self.world;
        let theta_a_at = |tau: f64| world.map_or_else(|| theta_a.at(tau).angle_rad, |w| w.0);
        match &mut self.driver {
            Some(d) => {
                let target = d
                    .schedule
                    .iter()
                    .rev()
                    .find(|z| z.at_s <= t)
                    .map_or(d.mean, |z| [z.damping_nms_per_rad, z.stiffness_nm_per_rad]);
                let h = d.last_t.map_or(0.0, |l| (t - l).max(0.0));
                d.last_t = Some(t);
                let mut gamma = [0.0; 2];
                let mut commanded = true;
                for j in 0..2 {
                    let a = self.alpha_h[j];
                    d.mean[j] = target[j] + (d.mean[j] - target[j]) * (a * h).exp();
                    if self.beta_h[j] != 0.0 {
                        gamma[j] = -a * target[j] / self.beta_h[j];
                    } else {
                        commanded = false;
                    }
                }
                let gamma_h = commanded.then_some(gamma);
                self.nmpc
                    .set_driver_impedance(t, d.mean, self.sigma, gamma_h)?;
                let theta_h = &d.intent;
                self.nmpc
                    .set_intents_with(t, |tau| [theta_h.at(tau).angle_rad, theta_a_at(tau), 0.0])
            }
            None => {
                let z_h = [s.driver_damping_nms_per_rad, s.driver_stiffness_nm_per_rad];
                let k_hat = z_h[1].max(self.min_stiffness);
                let theta_h = match world {
                    Some((_, h)) => h,
                    None => self.wheel_angle(s) + s.sensor_torque_nm / k_hat,
                };
                self.nmpc.set_driver_impedance(t, z_h, self.sigma, None)?;
                self.nmpc
                    .set_intents_with(t, |tau| [theta_h, theta_a_at(tau), 0.0])
            }
        }
    }

    fn wheel_angle(&self, s: &RigState) -> f64 {
        if self.sensor_stiffness > 0.0 {
            s.column_angle_rad + s.sensor_torque_nm / self.sensor_stiffness
        } else {
            s.column_angle_rad
        }
    }
}

impl Policy for NmpcPolicy {
    fn update(&mut self, t_s: f64, _dt_s: f64, state: &RigState, _intent_rad: f64) -> PolicyOutput {
        if let Err(e) = self.set_parameters(t_s, state) {
            tracing::warn!(t_s, error = %e, "NMPC parameters rejected: fallback");
            self.nmpc.reset();
            return PolicyOutput {
                damping_nms_per_rad: self.z_a[0],
                stiffness_nm_per_rad: self.z_a[1],
                fallback: Some(FallbackCode::InvalidInput),
                kkt_norm: -1.0,
                ..PolicyOutput::default()
            };
        }
        let m = Measurement {
            wheel_angle_rad: self.wheel_angle(state),
            wheel_rate_rad_per_s: state.column_rate_rad_per_s,
            column_angle_rad: state.column_angle_rad,
            column_rate_rad_per_s: state.column_rate_rad_per_s,
            z_a: self.z_a,
        };
        let out = self.nmpc.update(t_s, &m);
        self.last = Some(out);
        let fallback = out.status.fallback.map(fallback_code);
        if let Some(f) = fallback {
            tracing::warn!(
                t_s,
                reason = f.name(),
                kkt = out.status.kkt_norm,
                "NMPC fallback"
            );
        }
        if out.z_a_next.iter().all(|v| v.is_finite()) {
            self.z_a = out.z_a_next;
        }
        PolicyOutput {
            damping_nms_per_rad: out.z_a_next[0],
            stiffness_nm_per_rad: out.z_a_next[1],
            gamma: out.gamma_a,
            kkt_norm: if out.status.kkt_norm.is_finite() {
                out.status.kkt_norm
            } else {
                -1.0
            },
            iterations: u32::try_from(out.status.gmres_iterations).unwrap_or(u32::MAX),
            fallback,
        }
    }

    fn code(&self) -> PolicyCode {
        self.code
    }

    fn on_fallback(&mut self, z_a: [f64; 2]) {
        self.z_a = z_a;
        self.nmpc.reset();
    }

    fn on_world(&mut self, w: &WorldState) {
        self.world = Some((w.automation_intent_rad, w.driver_intent_estimate_rad));
    }

    fn scheme(&self) -> (SchemeCode, [f64; 3]) {
        let code = match self.scheme {
            None => SchemeCode::None,
            Some(SharingScheme::Assistive) => SchemeCode::Assistive,
            Some(SharingScheme::ActiveSafety) => SchemeCode::ActiveSafety,
            Some(SharingScheme::Adaptive) => SchemeCode::Adaptive,
        };
        (code, self.weights)
    }
}
