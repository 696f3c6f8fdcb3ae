//! The modulator's step function: at its own period it publishes the automation's impedance
//! gains Z_A = [B_A, K_A] and its intent θ_A (with θ̇_A, θ̈_A) for the 1 kHz loop.
//!
//! The policy decides Z_A. [`ModulatorPolicy::Fixed`] is the seed's non-adaptive baseline
//! (Z_A fixed at `automation.initial_*`, e.g. equal to the driver's mean impedance, §2.4);
//! [`ModulatorPolicy::Nmpc`] is rig-nmpc's C/GMRES modulator ([`nmpc::NmpcPolicy`]), with its
//! health (‖F‖, GMRES iterations, solve time, fallback and why) in every command. θ_A comes
//! from the scenario's automation intent profile (the automation's higher level, §2.2),
//! evaluated on the run's clock.
//!
//! No IPC, no clock, no allocation per step: the process shell feeds [`Modulator::on_rig_state`]
//! and calls [`Modulator::step`] every cycle of its own timer (or every lock-step step).

pub mod conventions;
pub mod cycle;
pub mod nmpc;
/// The process shell (the service binary).
pub mod process;

use rig_config::host::ModulatorPolicy;
use rig_config::{IntentProfile, RigConfig, Scenario};
use rig_contract::{
    FallbackCode, ImpedanceCommand, PolicyCode, RigState, SchemeCode, Stamp, WorldState,
};

/// Why the modulator could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ModulatorError {
    /// The configured policy needs more than an intent profile (use
    /// [`Modulator::for_scenario`]).
    #[error("host.modulator.policy = {0:?} needs the scenario (Modulator::for_scenario)")]
    PolicyUnavailable(ModulatorPolicy),
    /// The NMPC's prediction step differs from the modulator's period.
    #[error(
        "host.modulator.period_s = {period_s} must equal nmpc.sample_time_s = {sample_time_s} \
         with the NMPC policy (the prediction model steps by the update period)"
    )]
    PeriodMismatch {
        /// `host.modulator.period_s`.
        period_s: f64,
        /// `nmpc.sample_time_s`.
        sample_time_s: f64,
    },
    /// rig-nmpc rejected its configuration.
    #[error("the NMPC policy: {0}")]
    Nmpc(#[from] rig_nmpc::NmpcError),
    /// The automation's intent profile is invalid.
    #[error(transparent)]
    Intent(#[from] rig_config::ConfigError),
    /// The chapter-4 policy could not be built (its model, its policy file).
    #[error("the conventions policy: {0}")]
    Conventions(#[from] rig_conventions::OnlineError),
    /// A study run's driver has no intent profile for the NMPC's `scenario` driver model.
    #[error(
        "host.modulator.driver_model = \"scenario\" needs the driver's intent profile, which a \
         study run ([study]) has none of: use \"measured\" (θ̂_H from the world's second pursuit)"
    )]
    StudyDriverModel,
}

/// What a policy decides at one update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PolicyOutput {
    /// B_A.
    pub damping_nms_per_rad: f64,
    /// K_A.
    pub stiffness_nm_per_rad: f64,
    /// Γ_A.
    pub gamma: [f64; 2],
    /// ‖F‖ (0 for a fixed policy, −1 when not evaluated).
    pub kkt_norm: f64,
    /// GMRES iterations.
    pub iterations: u32,
    /// `Some` when the output is the policy's own fallback impedance, and why.
    pub fallback: Option<FallbackCode>,
}

/// An impedance policy: given the rig's state and the automation's intent, decide Z_A.
pub trait Policy {
    /// One update at `t_s` (run time), `dt_s` after the previous one.
    fn update(&mut self, t_s: f64, dt_s: f64, state: &RigState, intent_rad: f64) -> PolicyOutput;
    /// Which policy this is.
    fn code(&self) -> PolicyCode;
    /// The modulator published its fallback `z_a` instead of this policy's output (stale
    /// input, non-finite output): the impedance in force is now `z_a`.
    fn on_fallback(&mut self, _z_a: [f64; 2]) {}
    /// A study run's world before this update (θ_A, θ̂_H, the next obstacle): called before
    /// every [`Policy::update`] of a study run.
    fn on_world(&mut self, _world: &WorldState) {}
    /// The sharing scheme and `[w_1, w_2, w_3]` of the last update (none for a policy
    /// without weights).
    fn scheme(&self) -> (SchemeCode, [f64; 3]) {
        (SchemeCode::None, [0.0; 3])
    }
    /// The policy's own θ_A and θ̇_A (a policy that is its own higher level, chapter 4's):
    /// published instead of the intent source's, also in fallback. `None`: the intent
    /// source's (the scenario's profile, the world's pursuit).
    fn own_intent(&self) -> Option<rig_config::Intent> {
        None
    }
}

/// Where θ_A comes from.
#[derive(Debug, Clone)]
enum IntentSource {
    /// The scenario's profile, on the run's clock (chapter 2).
    Profile(IntentProfile),
    /// The world's pure pursuit ([`WorldState::automation_intent_rad`], a study run):
    /// the newest world state and its receive time, and θ_A, θ̇_A at the last update.
    World {
        last: Option<(WorldState, u64)>,
        prev: Option<(f64, f64, f64)>,
    },
}

/// The seed's non-adaptive baseline: Z_A never changes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixedImpedance {
    /// B_A.
    pub damping_nms_per_rad: f64,
    /// K_A.
    pub stiffness_nm_per_rad: f64,
}

impl Policy for FixedImpedance {
    fn update(&mut self, _t: f64, _dt: f64, _s: &RigState, _i: f64) -> PolicyOutput {
        PolicyOutput {
            damping_nms_per_rad: self.damping_nms_per_rad,
            stiffness_nm_per_rad: self.stiffness_nm_per_rad,
            ..PolicyOutput::default()
        }
    }
    fn code(&self) -> PolicyCode {
        PolicyCode::Fixed
    }
}

/// The modulator.
pub struct Modulator {
    policy: Box<dyn Policy + Send>,
    intent: IntentSource,
    period_ns: u64,
    stale_ns: u64,
    fallback: FixedImpedance,
    start_ns: Option<u64>,
    next_due_ns: u64,
    last_update_ns: Option<u64>,
    state: Option<(RigState, u64)>,
    rejected: u64,
    measure_solve_time: bool,
    /// `automation.min_*`, `automation.max_*`: `[B_A, K_A]`.
    bounds: ([f64; 2], [f64; 2]),
}

impl std::fmt::Debug for Modulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Modulator")
            .field("policy", &self.policy.code())
            .field("period_ns", &self.period_ns)
            .finish_non_exhaustive()
    }
}

/// A configured period or bound in ns, at least 1 (the one conversion, [`rig_core::secs_to_ns`]).
fn secs_to_ns(s: f64) -> u64 {
    rig_core::secs_to_ns(s).max(1)
}

impl Modulator {
    /// The modulator of the configured policy for a scenario: the automation's intent
    /// profile, and for the NMPC the scheme schedule and (with `driver_model = "scenario"`)
    /// the driver's intent and impedance schedule.
    pub fn for_scenario(cfg: &RigConfig, scenario: &Scenario) -> Result<Self, ModulatorError> {
        let intent = scenario.automation.intent.clone();
        let mut m = match cfg.host.modulator.policy {
            ModulatorPolicy::Fixed => Self::new(cfg, intent)?,
            ModulatorPolicy::Conventions => {
                let p = conventions::ConventionsPolicy::new(cfg)?;
                tracing::info!(
                    mode = p.agent().mode().name(),
                    adapts = p.agent().adapts(),
                    "modulator: chapter 4's conventions policy"
                );
                Self::with_policy(cfg, intent, Box::new(p))
            }
            ModulatorPolicy::Nmpc => {
                intent.check("automation intent")?;
                let p = nmpc::NmpcPolicy::new(cfg, scenario)?;
                tracing::info!(
                    policy = ?p.code(),
                    scheme = ?p.scheme_at(0.0),
                    "modulator: NMPC policy"
                );
                Self::with_policy(cfg, intent, Box::new(p))
            }
        };
        if scenario.study.is_some() {
            m.intent = IntentSource::World {
                last: None,
                prev: None,
            };
        }
        Ok(m)
    }

    /// θ_A comes from the world (a study run): [`Modulator::on_world_state`].
    pub fn follows_world(&self) -> bool {
        matches!(self.intent, IntentSource::World { .. })
    }

    /// The latest world state (a study run), received at `now_ns`. An invalid one is
    /// rejected (counted); a modulator of a chapter-2 run ignores world states.
    pub fn on_world_state(&mut self, w: &WorldState, now_ns: u64) {
        if let IntentSource::World { last, .. } = &mut self.intent {
            if w.validate().is_ok() {
                *last = Some((*w, now_ns));
            } else {
                self.rejected += 1;
            }
        }
    }

    /// The modulator of a policy that needs nothing but the automation's intent profile
    /// (the fixed baseline); other policies need [`Modulator::for_scenario`].
    pub fn new(cfg: &RigConfig, intent: IntentProfile) -> Result<Self, ModulatorError> {
        intent.check("automation intent")?;
        let fixed = FixedImpedance {
            damping_nms_per_rad: cfg.automation.initial_damping_nms_per_rad,
            stiffness_nm_per_rad: cfg.automation.initial_stiffness_nm_per_rad,
        };
        let policy: Box<dyn Policy + Send> = match cfg.host.modulator.policy {
            ModulatorPolicy::Fixed => Box::new(fixed),
            other => return Err(ModulatorError::PolicyUnavailable(other)),
        };
        Ok(Self::with_policy(cfg, intent, policy))
    }

    /// The modulator with a given policy (the NMPC, a test policy).
    pub fn with_policy(
        cfg: &RigConfig,
        intent: IntentProfile,
        policy: Box<dyn Policy + Send>,
    ) -> Self {
        let m = &cfg.host.modulator;
        Self {
            policy,
            intent: IntentSource::Profile(intent),
            period_ns: secs_to_ns(m.period_s),
            stale_ns: secs_to_ns(m.rig_state_stale_after_s),
            fallback: FixedImpedance {
                damping_nms_per_rad: cfg.host.plant.fallback_damping_nms_per_rad,
                stiffness_nm_per_rad: cfg.host.plant.fallback_stiffness_nm_per_rad,
            },
            start_ns: None,
            next_due_ns: 0,
            last_update_ns: None,
            state: None,
            rejected: 0,
            measure_solve_time: true,
            bounds: (
                cfg.automation.impedance_min(),
                cfg.automation.impedance_max(),
            ),
        }
    }

    /// Whether [`ImpedanceCommand::solve_ns`] carries the policy's measured wall-clock solve
    /// time (default) or 0. The time is the one field of a lock-step run that is not
    /// reproducible; switch it off where bit-identical commands are compared.
    pub fn set_measure_solve_time(&mut self, on: bool) {
        self.measure_solve_time = on;
    }

    /// Sets the run's time origin (the scenario's t = 0); by default the first step's time.
    pub fn set_start_ns(&mut self, t0_ns: u64) {
        self.start_ns = Some(t0_ns);
        self.next_due_ns = t0_ns;
    }

    /// The latest rig state, received at `now_ns`. Non-finite states are rejected (counted).
    pub fn on_rig_state(&mut self, s: &RigState, now_ns: u64) {
        let finite = [
            s.column_angle_rad,
            s.column_rate_rad_per_s,
            s.sensor_torque_nm,
            s.driver_damping_nms_per_rad,
            s.driver_stiffness_nm_per_rad,
        ]
        .iter()
        .all(|v| v.is_finite());
        if finite {
            self.state = Some((*s, now_ns));
        } else {
            self.rejected += 1;
        }
    }

    /// Rig states rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Called every cycle of the shell's timer; returns the command to publish when an update
    /// is due (every `host.modulator.period_s`).
    pub fn step(&mut self, now_ns: u64) -> Option<ImpedanceCommand> {
        let start = *self.start_ns.get_or_insert_with(|| {
            self.next_due_ns = now_ns;
            now_ns
        });
        if now_ns < self.next_due_ns {
            return None;
        }
        // Next due time on the period grid (skip, never burst, after a stall).
        let behind = (now_ns - self.next_due_ns) / self.period_ns;
        self.next_due_ns += (behind + 1) * self.period_ns;
        let t_s = (now_ns - start) as f64 * 1e-9;
        let dt_s = self
            .last_update_ns
            .map_or(self.period_ns as f64 * 1e-9, |l| (now_ns - l) as f64 * 1e-9);
        self.last_update_ns = Some(now_ns);

        let stale_ns = self.stale_ns;
        let (intent, accel, world) = match &mut self.intent {
            IntentSource::Profile(p) => {
                // θ̈_A by a central difference of the profile (profiles give θ and θ̇
                // analytically).
                let h = 1e-3;
                let accel = (p.at(t_s + h).rate_rad_per_s
                    - p.at((t_s - h).max(0.0)).rate_rad_per_s)
                    / (t_s + h - (t_s - h).max(0.0));
                (p.at(t_s), accel, None)
            }
            IntentSource::World { last, prev } => {
                let fresh = last.filter(|(_, rx)| now_ns.saturating_sub(*rx) <= stale_ns);
                // θ_A of the newest world state (held when none is fresh); θ̇_A and θ̈_A by
                // backward differences over the update period.
                let angle = last.map_or(0.0, |(w, _)| w.automation_intent_rad);
                let (rate, accel) = match *prev {
                    Some((tp, ap, rp)) if t_s > tp => {
                        let r = (angle - ap) / (t_s - tp);
                        (r, (r - rp) / (t_s - tp))
                    }
                    _ => (0.0, 0.0),
                };
                *prev = Some((t_s, angle, rate));
                (
                    rig_config::Intent {
                        angle_rad: angle,
                        rate_rad_per_s: rate,
                    },
                    accel,
                    Some(fresh.map(|(w, _)| w)),
                )
            }
        };
        let code = self.policy.code();
        // A study run's policy needs a fresh world as much as a fresh state.
        let world_missing = matches!(world, Some(None)) && code != PolicyCode::Fixed;
        let fresh = self
            .state
            .filter(|(_, rx)| now_ns.saturating_sub(*rx) <= self.stale_ns)
            .filter(|_| !world_missing);
        if let Some(Some(w)) = &world {
            self.policy.on_world(w);
        }
        let mut solve_ns = 0u64;
        let (out, fallback) = match fresh {
            Some((state, _)) => {
                let started = (self.measure_solve_time && code != PolicyCode::Fixed)
                    .then(std::time::Instant::now);
                let o = self.policy.update(t_s, dt_s, &state, intent.angle_rad);
                if let Some(s) = started {
                    solve_ns = u64::try_from(s.elapsed().as_nanos()).unwrap_or(u64::MAX);
                }
                let ok = [
                    o.damping_nms_per_rad,
                    o.stiffness_nm_per_rad,
                    o.kkt_norm,
                    o.gamma[0],
                    o.gamma[1],
                ]
                .iter()
                .all(|v| v.is_finite());
                match (ok, o.fallback) {
                    (true, None) => (o, FallbackCode::None),
                    // The policy's own fallback (e.g. the NMPC's configured impedance).
                    (true, Some(why)) => (o, why),
                    (false, _) => {
                        let f = self.fallback_output();
                        self.policy
                            .on_fallback([f.damping_nms_per_rad, f.stiffness_nm_per_rad]);
                        (f, FallbackCode::NonFinite)
                    }
                }
            }
            // A fixed policy needs no state; any other falls back without a fresh one.
            None if code == PolicyCode::Fixed => {
                let o = self
                    .policy
                    .update(t_s, dt_s, &RigState::default(), intent.angle_rad);
                (o, FallbackCode::None)
            }
            None => {
                let f = self.fallback_output();
                self.policy
                    .on_fallback([f.damping_nms_per_rad, f.stiffness_nm_per_rad]);
                (f, FallbackCode::StaleInput)
            }
        };
        // Never publish a gain outside the automation's bounds (the plant would refuse it
        // and raise `impedance-range`): the fallback instead, and the policy is told.
        let (lo, hi) = self.bounds;
        let inside = |o: &PolicyOutput| {
            rig_config::impedance_within([o.damping_nms_per_rad, o.stiffness_nm_per_rad], lo, hi)
        };
        let (out, fallback) = if inside(&out) {
            (out, fallback)
        } else {
            tracing::warn!(
                t_s,
                damping = out.damping_nms_per_rad,
                stiffness = out.stiffness_nm_per_rad,
                "modulator: the policy's Z_A is outside automation.min_*/max_*: fallback"
            );
            let f = self.fallback_output();
            self.policy
                .on_fallback([f.damping_nms_per_rad, f.stiffness_nm_per_rad]);
            (f, FallbackCode::OutOfBounds)
        };
        if fallback != FallbackCode::None {
            tracing::debug!(t_s, reason = fallback.name(), "modulator fallback");
        }
        let (scheme, weights) = self.policy.scheme();
        let (intent, accel) = match self.policy.own_intent() {
            Some(own) => (own, 0.0),
            None => (intent, accel),
        };
        Some(ImpedanceCommand {
            stamp: Stamp {
                seq: 0,
                t_ns: now_ns,
            },
            damping_nms_per_rad: out.damping_nms_per_rad,
            stiffness_nm_per_rad: out.stiffness_nm_per_rad,
            intent_rad: intent.angle_rad,
            intent_rate_rad_per_s: intent.rate_rad_per_s,
            intent_accel_rad_per_s2: if accel.is_finite() { accel } else { 0.0 },
            gamma: out.gamma,
            kkt_norm: out.kkt_norm,
            solve_ns,
            iterations: out.iterations,
            policy: code as u8,
            fallback: fallback as u8,
            scheme: scheme as u8,
            reserved: [0; 1],
            weights,
        })
    }

    fn fallback_output(&self) -> PolicyOutput {
        PolicyOutput {
            damping_nms_per_rad: self.fallback.damping_nms_per_rad,
            stiffness_nm_per_rad: self.fallback.stiffness_nm_per_rad,
            ..PolicyOutput::default()
        }
    }
}

/// The modulator's fault: [`rig_contract::FaultCode::ModulatorFallback`] (a warning: the
/// plant runs on the fallback impedance, a degraded mode) while a command carries a
/// fallback code, edge-triggered; detail = the `FallbackCode`, value = ‖F‖.
pub fn fallback_fault(
    tracker: &mut rig_contract::safety::FaultTracker,
    c: &ImpedanceCommand,
    t_ns: u64,
) -> Option<rig_contract::Fault> {
    tracker.update(
        rig_contract::FaultCode::ModulatorFallback,
        c.fallback != FallbackCode::None as u8,
        t_ns,
        u64::from(c.fallback),
        c.kkt_norm,
        0.0,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> RigConfig {
        RigConfig::preset("seed-ch2-assistive").unwrap()
    }

    #[test]
    fn fixed_policy_publishes_the_configured_gains_at_its_period() {
        let c = cfg();
        let intent = IntentProfile::Constant { angle_rad: -0.3 };
        let mut m = Modulator::new(&c, intent).unwrap();
        let mut out = Vec::new();
        for k in 0..100u64 {
            if let Some(cmd) = m.step(1_000_000_000 + k * 1_000_000) {
                out.push(cmd);
            }
        }
        // 100 ms at a 10 ms period: 10 updates, at 0, 10, ..., 90 ms.
        assert_eq!(out.len(), 10);
        assert_eq!(out[1].stamp.t_ns - out[0].stamp.t_ns, 10_000_000);
        for cmd in &out {
            assert_eq!(
                cmd.damping_nms_per_rad,
                c.automation.initial_damping_nms_per_rad
            );
            assert_eq!(
                cmd.stiffness_nm_per_rad,
                c.automation.initial_stiffness_nm_per_rad
            );
            assert_eq!(cmd.intent_rad, -0.3);
            assert_eq!(cmd.policy, PolicyCode::Fixed as u8);
            assert_eq!(cmd.fallback, FallbackCode::None as u8);
            cmd.validate().unwrap();
        }
    }

    #[test]
    fn intent_follows_the_profile_on_the_runs_clock() {
        let c = cfg();
        let p = IntentProfile::Eq2_24 {
            delay_s: 1.0,
            transition_s: 5.0,
            hold_s: 2.0,
            amplitude_rad: -0.9,
        };
        let mut m = Modulator::new(&c, p.clone()).unwrap();
        m.set_start_ns(5_000_000_000);
        for k in 0..1500u64 {
            let t = 5_000_000_000 + k * 10_000_000;
            let cmd = m.step(t).unwrap();
            let want = p.at(k as f64 * 0.01);
            assert!((cmd.intent_rad - want.angle_rad).abs() < 1e-12);
            assert!((cmd.intent_rate_rad_per_s - want.rate_rad_per_s).abs() < 1e-12);
        }
    }

    #[test]
    fn after_a_stall_it_skips_to_the_grid_instead_of_bursting() {
        let mut m = Modulator::new(&cfg(), IntentProfile::Constant { angle_rad: 0.0 }).unwrap();
        assert!(m.step(0).is_some());
        assert!(m.step(55_000_000).is_some(), "late: one update");
        assert!(m.step(56_000_000).is_none(), "no burst of the missed ones");
        assert!(m.step(60_000_000).is_some(), "back on the 10 ms grid");
    }

    struct Broken;
    impl Policy for Broken {
        fn update(&mut self, _: f64, _: f64, _: &RigState, _: f64) -> PolicyOutput {
            PolicyOutput {
                damping_nms_per_rad: f64::NAN,
                ..PolicyOutput::default()
            }
        }
        fn code(&self) -> PolicyCode {
            PolicyCode::Nmpc
        }
    }

    #[test]
    fn a_policy_without_fresh_state_or_with_non_finite_output_falls_back_and_says_so() {
        let c = cfg();
        let mut m = Modulator::with_policy(
            &c,
            IntentProfile::Constant { angle_rad: 0.1 },
            Box::new(Broken),
        );
        let stale = m.step(0).unwrap();
        assert_eq!(stale.fallback, FallbackCode::StaleInput as u8);
        assert_eq!(
            stale.stiffness_nm_per_rad,
            c.host.plant.fallback_stiffness_nm_per_rad
        );
        m.on_rig_state(&RigState::default(), 5_000_000);
        let nan = m.step(10_000_000).unwrap();
        assert_eq!(nan.fallback, FallbackCode::NonFinite as u8);
        nan.validate().unwrap();
        let bad = RigState {
            column_angle_rad: f64::INFINITY,
            ..RigState::default()
        };
        m.on_rig_state(&bad, 11_000_000);
        assert_eq!(m.rejected(), 1);
    }
}
