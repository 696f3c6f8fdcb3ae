//! Chapter 4's convention formation (seed §4.2-4.4, Table 4.1): the lower-level interaction
//! modes, both agents' higher-level problems (Eq. 4.9), the open-loop Nash iteration
//! (Eq. 4.10-4.13), the interaction classification of §4.3.1, the obstacle scenario of
//! Fig. 4.2 and the convention map's grid (Fig. 4.4). Derivations: docs/conventions.md.

use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// `[conventions]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConventionsSection {
    /// b_H: the driver's arm damping, the base of every mode (Table 4.1).
    pub driver_damping_nms_per_rad: f64,
    /// k_H: the driver's arm stiffness (Table 4.1).
    pub driver_stiffness_nm_per_rad: f64,
    /// z_A / z_H in the assistive mode (§4.4: z_A = 0.1 z_H).
    pub assistive_impedance_ratio: f64,
    /// z_A / z_H in the neutral mode (§4.4: z_A = z_H).
    pub neutral_impedance_ratio: f64,
    /// z_A / z_H in the active-safety mode (§4.4: z_A = 10 z_H).
    pub active_safety_impedance_ratio: f64,
    /// T_s: the higher level's step and the closed loop's (Table 4.1: 2 ms).
    pub sample_time_s: f64,
    /// The higher level's prediction step (not in seed). Table 4.1's N_P,HL = 100 steps of
    /// T_s would be a 0.2 s horizon, 4 m at 20 m/s: too short to see the obstacle's paths
    /// leave the centreline, and the effort feature then keeps both agents from steering
    /// (docs/conventions.md §3). The horizon is N_P,HL of these steps.
    pub prediction_step_s: f64,
    /// N_P,HL: prediction horizon in prediction steps (Table 4.1: 100).
    pub horizon_steps: u32,
    /// N_C,HL: control horizon, the number of free input moves over the horizon; each is
    /// held for `horizon_steps / control_horizon_steps` steps (Table 4.1: 20).
    pub control_horizon_steps: u32,
    /// w_Hθ = w_Aθ: weight of the effort feature ‖θ‖² (§4.4: 1), per rad².
    pub effort_weight_per_rad2: f64,
    /// Penalty on the squared intent rate θ̇ of each agent's moves, per (rad/s)²·step. Not in
    /// the seed: without it ∂²J/∂u² can vanish and the KKT system is singular (the trap of
    /// Eq. 2.7, docs/conventions.md §3).
    pub rate_penalty_per_rad2_s2: f64,
    /// I_max,out: Newton iterations of one best-response solve (Table 4.1: 5).
    pub max_newton_iterations: u32,
    /// I_max,in: GMRES iterations per Newton step (Table 4.1: 10).
    pub gmres_iterations: u32,
    /// δ: the KKT-norm a best-response solve stops at (Table 4.1: 0.01).
    pub kkt_tolerance: f64,
    /// The Nash iteration stops when neither agent's planned intent rate moves by more than
    /// this (max norm over the horizon) in one round (not in seed).
    pub nash_tolerance_rad_per_s: f64,
    /// Rounds of alternating best responses at most per Nash solve (not in seed).
    pub nash_max_iterations: u32,
    /// ε_undecided of §4.3.1 (not in seed).
    pub epsilon_undecided: f64,
    /// ε_comp of §4.3.1 (not in seed).
    pub epsilon_competitive: f64,
    /// ε_coop of §4.3.1 (not in seed).
    pub epsilon_cooperative: f64,
    /// Station of the obstacle from the run's start (not in seed; Fig. 4.2 has one obstacle
    /// on the centreline).
    pub obstacle_station_m: f64,
    /// Diameter of the obstacle (not in seed for chapter 4; chapter 3's 2 m, §3.2.2).
    pub obstacle_diameter_m: f64,
    /// The vehicle's width, for hits (not in seed; a sedan like Table 4.1's 1385 kg car).
    pub vehicle_width_m: f64,
    /// The paths r_R and r_L leave the centreline this far before the obstacle (not in seed).
    pub path_before_m: f64,
    /// ... and join it again this far after it (not in seed).
    pub path_after_m: f64,
    /// ... passing the obstacle at this lateral offset, right (−) or left (+) (not in seed).
    pub path_offset_m: f64,
    /// A run ends this far past the obstacle (not in seed).
    pub run_after_obstacle_m: f64,
    /// Grid points per axis of the convention map over w_HR, w_AR ∈ [0, 1] (Fig. 4.4).
    pub map_points: u32,
    /// The automation's intent adaptation (§4.3.3): `[conventions.adaptation]`.
    pub adaptation: AdaptationSection,
    /// The higher level inside the rig (`host.modulator.policy = "conventions"`):
    /// `[conventions.online]`.
    pub online: OnlineSection,
}

/// `[conventions.online]`: chapter 4's higher level inside the rig's processes. The
/// modulator (`host.modulator.policy = "conventions"`) plays the automation's half of the
/// Nash game every `sample_time_s` on the rig's measured state and publishes its intent and
/// the mode's impedance; a scenario's `driver.higher_level = "nash"` makes the emulated
/// driver play the driver's half (docs/conventions.md §11).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnlineSection {
    /// The lower-level mode: Z_A = ratio · z_H (`[conventions].driver_*`).
    pub mode: InteractionMode,
    /// The driver's w_HR: the automation's model of the driver, and the emulated Nash
    /// driver's own weight (Fig. 4.9: 0.2).
    pub driver_right_weight: f64,
    /// The automation's w_AR at the start (Fig. 4.9: 0.8).
    pub automation_right_weight: f64,
    /// The intent-adaptation policy (§4.3.3) that re-weights w_A online: "" none (w_A held),
    /// `"fig4-9"` the shipped policy, or a path to a `rig conventions train` policy file
    /// (`.safetensors`, with its `.toml` sidecar; relative to the current directory).
    pub policy: String,
    /// τ_obs of the automation's observer of θ_H (not in seed: §4.4 gives both agents the
    /// full state): θ̂_H follows the game's predicted u_H and is pulled towards the
    /// quasi-static measurement θ_SW + τ_T / k_H with this time constant (s).
    pub intent_observer_time_constant_s: f64,
}

impl Default for OnlineSection {
    fn default() -> Self {
        Self {
            mode: InteractionMode::Neutral,
            driver_right_weight: 0.2,
            automation_right_weight: 0.8,
            policy: String::new(),
            intent_observer_time_constant_s: 0.1,
        }
    }
}

impl Validate for OnlineSection {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "driver_right_weight",
            self.driver_right_weight,
            0.0,
            1.0,
            "w_HR of §4.3.1",
        );
        c.range(
            "automation_right_weight",
            self.automation_right_weight,
            0.0,
            1.0,
            "w_AR of §4.3.1",
        );
        c.range(
            "intent_observer_time_constant_s",
            self.intent_observer_time_constant_s,
            1e-4,
            100.0,
            "0.1 s; at least one T_s in effect (the gain T_s/τ is capped at 1)",
        );
    }
}

/// `[conventions.adaptation]`: the environment the DDPG agent of §4.3.3 learns in, and the
/// case of Fig. 4.9.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptationSection {
    /// The lower-level mode (Fig. 4.9: equal impedances, neutral).
    pub mode: InteractionMode,
    /// The drivers' w_HR an episode draws from (not in seed; Fig. 4.9's driver has 0.2, its
    /// mirror 0.8).
    pub driver_right_weights: Vec<f64>,
    /// s in `r = s · Eq. 4.21` (not in seed: Eq. 4.21 reaches 10⁵ in a conflict).
    pub reward_scale: f64,
    /// Training episodes of `rig conventions train` (not in seed).
    pub training_episodes: u32,
    /// The training's seed.
    pub training_seed: u64,
    /// K encounters stepped at once by `rig conventions train` (not in seed; 1: Algorithm 3
    /// exactly; the shipped policy: 2; K > 1 uses K cores, one result per seed and K).
    pub parallel_episodes: u32,
    /// Fig. 4.9's driver: w_HR (w_HL = 1 − w_HR): [0.2, 0.8].
    pub figure_driver_right: f64,
    /// Fig. 4.9's automation before adaptation: w_AR: [0.8, 0.2].
    pub figure_automation_right: f64,
    /// The DDPG agent (Table 4.1): `[conventions.adaptation.ddpg]`.
    pub ddpg: crate::DdpgConfig,
}

impl Default for AdaptationSection {
    fn default() -> Self {
        Self {
            mode: InteractionMode::Neutral,
            driver_right_weights: vec![0.2, 0.8],
            reward_scale: 1e-4,
            training_episodes: 300,
            training_seed: 1,
            parallel_episodes: 2,
            figure_driver_right: 0.2,
            figure_automation_right: 0.8,
            ddpg: crate::DdpgConfig::default(),
        }
    }
}

impl Validate for AdaptationSection {
    fn validate(&self, c: &mut Checker) {
        c.int_range(
            "driver_right_weights.len",
            self.driver_right_weights.len() as u64,
            1,
            100,
            "the drivers an episode draws from",
        );
        for (i, w) in self.driver_right_weights.iter().enumerate() {
            c.range(
                &format!("driver_right_weights[{i}]"),
                *w,
                0.0,
                1.0,
                "w_HR of §4.3.1",
            );
        }
        c.range(
            "reward_scale",
            self.reward_scale,
            1e-12,
            1.0,
            "brings Eq. 4.21's 10²-10⁵ to a network's range",
        );
        c.int_range(
            "training_episodes",
            self.training_episodes.into(),
            1,
            100_000,
            "episodes of one encounter each",
        );
        c.int_range(
            "training_seed",
            self.training_seed,
            0,
            i64::MAX as u64,
            "any seed TOML can hold",
        );
        c.int_range(
            "parallel_episodes",
            self.parallel_episodes.into(),
            1,
            64,
            "1: Algorithm 3 as the seed has it; K > 1: K encounters at once (the shipped policy: 2)",
        );
        c.range(
            "figure_driver_right",
            self.figure_driver_right,
            0.0,
            1.0,
            "Fig. 4.9: 0.2",
        );
        c.range(
            "figure_automation_right",
            self.figure_automation_right,
            0.0,
            1.0,
            "Fig. 4.9: 0.8",
        );
        c.section("ddpg", |c| self.ddpg.validate(c));
    }
}

impl Default for ConventionsSection {
    fn default() -> Self {
        Self {
            driver_damping_nms_per_rad: 0.5,
            driver_stiffness_nm_per_rad: 3.0,
            assistive_impedance_ratio: 0.1,
            neutral_impedance_ratio: 1.0,
            active_safety_impedance_ratio: 10.0,
            sample_time_s: 0.002,
            prediction_step_s: 0.02,
            horizon_steps: 100,
            control_horizon_steps: 20,
            effort_weight_per_rad2: 1.0,
            rate_penalty_per_rad2_s2: 1e-4,
            max_newton_iterations: 5,
            gmres_iterations: 10,
            kkt_tolerance: 0.01,
            nash_tolerance_rad_per_s: 1e-3,
            nash_max_iterations: 50,
            epsilon_undecided: 0.2,
            epsilon_competitive: 0.2,
            epsilon_cooperative: 0.2,
            obstacle_station_m: 90.0,
            obstacle_diameter_m: 2.0,
            vehicle_width_m: 1.8,
            path_before_m: 40.0,
            path_after_m: 30.0,
            path_offset_m: 3.5,
            run_after_obstacle_m: 30.0,
            map_points: 11,
            adaptation: AdaptationSection::default(),
            online: OnlineSection::default(),
        }
    }
}

/// The lower-level interaction mode of §4.4 (Fig. 4.4's columns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InteractionMode {
    /// z_A = 0.1 z_H: the driver mostly in control.
    Assistive,
    /// z_A = z_H.
    Neutral,
    /// z_A = 10 z_H: the automation mostly in control.
    ActiveSafety,
}

impl InteractionMode {
    /// All three, in Fig. 4.4's column order.
    pub const ALL: [InteractionMode; 3] = [Self::Assistive, Self::Neutral, Self::ActiveSafety];

    /// Its kebab-case name (as in files and on the command line).
    pub fn name(self) -> &'static str {
        match self {
            Self::Assistive => "assistive",
            Self::Neutral => "neutral",
            Self::ActiveSafety => "active-safety",
        }
    }

    /// From its name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }
}

impl ConventionsSection {
    /// z_A / z_H of `mode`.
    pub fn impedance_ratio(&self, mode: InteractionMode) -> f64 {
        match mode {
            InteractionMode::Assistive => self.assistive_impedance_ratio,
            InteractionMode::Neutral => self.neutral_impedance_ratio,
            InteractionMode::ActiveSafety => self.active_safety_impedance_ratio,
        }
    }

    /// Prediction steps each input move is held: N_P / N_C.
    pub fn steps_per_move(&self) -> u32 {
        self.horizon_steps / self.control_horizon_steps.max(1)
    }

    /// Closest distance between the vehicle's centre line and the obstacle's centre that
    /// is not a hit: the obstacle's radius plus the vehicle's half-width.
    pub fn clearance_m(&self) -> f64 {
        0.5 * (self.obstacle_diameter_m + self.vehicle_width_m)
    }
}

impl Validate for ConventionsSection {
    fn validate(&self, c: &mut Checker) {
        const Z: &str = "Table 4.1: b_H 0.2-0.5 N·m·s/rad, k_H 0.5-3 N·m/rad; a human arm";
        c.range(
            "driver_damping_nms_per_rad",
            self.driver_damping_nms_per_rad,
            0.01,
            50.0,
            Z,
        );
        c.range(
            "driver_stiffness_nm_per_rad",
            self.driver_stiffness_nm_per_rad,
            0.01,
            200.0,
            Z,
        );
        const R: &str = "§4.4: 0.1, 1, 10";
        c.range(
            "assistive_impedance_ratio",
            self.assistive_impedance_ratio,
            1e-3,
            1e3,
            R,
        );
        c.range(
            "neutral_impedance_ratio",
            self.neutral_impedance_ratio,
            1e-3,
            1e3,
            R,
        );
        c.range(
            "active_safety_impedance_ratio",
            self.active_safety_impedance_ratio,
            1e-3,
            1e3,
            R,
        );
        c.range(
            "sample_time_s",
            self.sample_time_s,
            1e-4,
            0.1,
            "Table 4.1: 2 ms",
        );
        c.range(
            "prediction_step_s",
            self.prediction_step_s,
            1e-4,
            1.0,
            "a step the exact ZOH map holds; horizon = horizon_steps · this",
        );
        c.int_range(
            "horizon_steps",
            self.horizon_steps.into(),
            1,
            10_000,
            "Table 4.1: 100",
        );
        c.int_range(
            "control_horizon_steps",
            self.control_horizon_steps.into(),
            1,
            200,
            "Table 4.1: 20",
        );
        c.require(
            self.control_horizon_steps > 0
                && self
                    .horizon_steps
                    .is_multiple_of(self.control_horizon_steps.max(1)),
            "control_horizon_steps",
            self.control_horizon_steps,
            "a divisor of horizon_steps (each move is held for the same number of steps)",
        );
        c.range(
            "effort_weight_per_rad2",
            self.effort_weight_per_rad2,
            1e-6,
            1e3,
            "§4.4: w_θ = 1",
        );
        c.range(
            "rate_penalty_per_rad2_s2",
            self.rate_penalty_per_rad2_s2,
            1e-9,
            1.0,
            "> 0 keeps the KKT system regular; small against the path and effort weights",
        );
        c.int_range(
            "max_newton_iterations",
            self.max_newton_iterations.into(),
            1,
            100,
            "Table 4.1: I_max,out = 5",
        );
        c.int_range(
            "gmres_iterations",
            self.gmres_iterations.into(),
            1,
            1000,
            "Table 4.1: I_max,in = 10",
        );
        c.range(
            "kkt_tolerance",
            self.kkt_tolerance,
            1e-12,
            10.0,
            "Table 4.1: δ = 0.01",
        );
        c.range(
            "nash_tolerance_rad_per_s",
            self.nash_tolerance_rad_per_s,
            1e-12,
            1.0,
            "a fraction of the intent rates a driver produces (~1 rad/s)",
        );
        c.int_range(
            "nash_max_iterations",
            self.nash_max_iterations.into(),
            1,
            10_000,
            "alternating best responses per solve",
        );
        const E: &str = "§4.3.1's ε on weights in [0, 1]";
        c.range("epsilon_undecided", self.epsilon_undecided, 0.0, 1.0, E);
        c.range("epsilon_competitive", self.epsilon_competitive, 0.0, 1.0, E);
        c.range("epsilon_cooperative", self.epsilon_cooperative, 0.0, 1.0, E);
        c.range(
            "obstacle_station_m",
            self.obstacle_station_m,
            1.0,
            10_000.0,
            "ahead of the start, within a course",
        );
        c.range(
            "obstacle_diameter_m",
            self.obstacle_diameter_m,
            0.0,
            20.0,
            "§3.2.2: 2 m",
        );
        c.range(
            "vehicle_width_m",
            self.vehicle_width_m,
            0.5,
            5.0,
            "a road vehicle",
        );
        c.range(
            "path_before_m",
            self.path_before_m,
            1.0,
            1000.0,
            "a manoeuvre's length",
        );
        c.range(
            "path_after_m",
            self.path_after_m,
            1.0,
            1000.0,
            "a manoeuvre's length",
        );
        c.range(
            "path_offset_m",
            self.path_offset_m,
            0.1,
            20.0,
            "around the obstacle, on the road",
        );
        c.require(
            self.path_offset_m * self.path_offset_m <= self.path_before_m * self.path_after_m,
            "path_offset_m",
            self.path_offset_m,
            "offset² ≤ path_before_m · path_after_m (an arc that leaves and rejoins the centreline, docs/world.md §2)",
        );
        c.require(
            self.path_before_m < self.obstacle_station_m,
            "path_before_m",
            self.path_before_m,
            "below obstacle_station_m (the paths leave the centreline after the run's start)",
        );
        c.require(
            self.path_offset_m > self.clearance_m(),
            "path_offset_m",
            self.path_offset_m,
            "above the clearance (obstacle_diameter_m + vehicle_width_m)/2: a path that clears the obstacle",
        );
        c.range(
            "run_after_obstacle_m",
            self.run_after_obstacle_m,
            0.0,
            1000.0,
            "past the obstacle",
        );
        c.int_range(
            "map_points",
            self.map_points.into(),
            2,
            201,
            "Fig. 4.4's grid over [0, 1]",
        );
        c.section("adaptation", |c| self.adaptation.validate(c));
        c.section("online", |c| self.online.validate(c));
    }
}
