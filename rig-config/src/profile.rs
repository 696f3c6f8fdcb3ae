//! Time profiles of intents: θ_H(t) of the driver (seed Eq. 2.24 and scenario-defined
//! profiles) and θ_A(t) of the automation. Deserialisable from scenario files.

use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The driver's intent θ_H and its time derivative at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Intent {
    /// θ_H.
    pub angle_rad: f64,
    /// θ̇_H (analytic).
    pub rate_rad_per_s: f64,
}

/// A driver intent curve θ_H(t). Deserialisable from scenario files, tagged by `kind`:
///
/// ```toml
/// intent = { kind = "eq2-24", delay_s = 1.0, transition_s = 5.0, hold_s = 2.0, amplitude_rad = 1.0 }
/// intent = { kind = "constant", angle_rad = 0.5 }
/// intent = { kind = "step", at_s = 1.0, before_rad = 0.0, after_rad = 0.5 }
/// intent = { kind = "piecewise-linear", points = [[0.0, 0.0], [1.0, 0.5], [3.0, 0.5]] }
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum IntentProfile {
    /// Seed Eq. 2.24: 0 until T_1, a half-cosine rise to W over T_2, hold W for T_3, a
    /// half-cosine return to 0 over T_2, then 0. A negative W turns the other way.
    #[serde(rename = "eq2-24")]
    Eq2_24 {
        /// T_1.
        delay_s: f64,
        /// T_2.
        transition_s: f64,
        /// T_3.
        hold_s: f64,
        /// W (signed).
        amplitude_rad: f64,
    },
    /// A fixed intent.
    Constant {
        /// θ_H.
        angle_rad: f64,
    },
    /// `before_rad` for t < `at_s`, `after_rad` from `at_s` on (rate 0: the impulse of the
    /// derivative at the step is not represented).
    Step {
        /// Time of the step.
        at_s: f64,
        /// θ_H before.
        before_rad: f64,
        /// θ_H after.
        after_rad: f64,
    },
    /// Linear interpolation through `[t_s, θ_rad]` points (strictly ascending in t), held at
    /// the first / last value outside them.
    PiecewiseLinear {
        /// `[t_s, θ_H_rad]` pairs.
        points: Vec<[f64; 2]>,
    },
    /// Profiles one after another: from each segment's `start_s` on (until the next one
    /// starts) its profile is evaluated at `t − start_s`; before the first segment, 0.
    Sequence {
        /// Segments, ascending in `start_s`.
        segments: Vec<IntentSegment>,
    },
}

/// One segment of [`IntentProfile::Sequence`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntentSegment {
    /// When this segment starts.
    pub start_s: f64,
    /// Its profile, on a clock that starts at 0 at `start_s`.
    pub profile: IntentProfile,
}

impl IntentProfile {
    /// The seed's §2.4 curve with T_1, T_2, T_3 and W from the driver section
    /// (`intent_delay_s`, `intent_transition_s`, `intent_hold_s`, `intent_amplitude_rad`).
    pub fn from_config(cfg: &crate::Driver) -> Self {
        IntentProfile::Eq2_24 {
            delay_s: cfg.intent_delay_s,
            transition_s: cfg.intent_transition_s,
            hold_s: cfg.intent_hold_s,
            amplitude_rad: cfg.intent_amplitude_rad,
        }
    }

    /// Checks the profile's parameters; `origin` names the source in the error.
    pub fn check(&self, origin: &str) -> Result<(), crate::ConfigError> {
        let mut c = Checker::new();
        self.validate(&mut c);
        c.finish(origin)
    }

    /// The same profile with every angle multiplied by `k` (e.g. an automation intent
    /// θ_A = 0.9 θ_H, or −0.9 θ_H for the uncooperative mode of §2.4).
    pub fn scaled(&self, k: f64) -> Self {
        match self {
            IntentProfile::Eq2_24 {
                delay_s,
                transition_s,
                hold_s,
                amplitude_rad,
            } => IntentProfile::Eq2_24 {
                delay_s: *delay_s,
                transition_s: *transition_s,
                hold_s: *hold_s,
                amplitude_rad: k * amplitude_rad,
            },
            IntentProfile::Constant { angle_rad } => IntentProfile::Constant {
                angle_rad: k * angle_rad,
            },
            IntentProfile::Step {
                at_s,
                before_rad,
                after_rad,
            } => IntentProfile::Step {
                at_s: *at_s,
                before_rad: k * before_rad,
                after_rad: k * after_rad,
            },
            IntentProfile::PiecewiseLinear { points } => IntentProfile::PiecewiseLinear {
                points: points.iter().map(|p| [p[0], k * p[1]]).collect(),
            },
            IntentProfile::Sequence { segments } => IntentProfile::Sequence {
                segments: segments
                    .iter()
                    .map(|s| IntentSegment {
                        start_s: s.start_s,
                        profile: s.profile.scaled(k),
                    })
                    .collect(),
            },
        }
    }

    /// θ_H(t) and θ̇_H(t). Pure; no allocation. A non-finite `t_s` gives 0.
    pub fn at(&self, t_s: f64) -> Intent {
        if !t_s.is_finite() {
            return Intent::default();
        }
        match self {
            IntentProfile::Eq2_24 {
                delay_s,
                transition_s,
                hold_s,
                amplitude_rad,
            } => eq_2_24(t_s, *delay_s, *transition_s, *hold_s, *amplitude_rad),
            IntentProfile::Constant { angle_rad } => Intent {
                angle_rad: *angle_rad,
                rate_rad_per_s: 0.0,
            },
            IntentProfile::Step {
                at_s,
                before_rad,
                after_rad,
            } => Intent {
                angle_rad: if t_s < *at_s { *before_rad } else { *after_rad },
                rate_rad_per_s: 0.0,
            },
            IntentProfile::PiecewiseLinear { points } => piecewise(points, t_s),
            IntentProfile::Sequence { segments } => segments
                .iter()
                .rev()
                .find(|s| s.start_s <= t_s)
                .map(|s| s.profile.at(t_s - s.start_s))
                .unwrap_or_default(),
        }
    }
}

/// Seed Eq. 2.24 with T_1 = `t1`, T_2 = `t2`, T_3 = `t3`, W = `w`:
/// θ_H = W/2·cos(π t/T_2 − π T_{1,2}/T_2) + W/2 on (T_1, T_{1,2}), W on (T_{1,2}, T_{1,2,3}),
/// W/2·cos(π t/T_2 − π T_{1,2,3}/T_2) + W/2 on (T_{1,2,3}, T_{1,2,3} + T_2), 0 elsewhere.
fn eq_2_24(t: f64, t1: f64, t2: f64, t3: f64, w: f64) -> Intent {
    let t12 = t1 + t2;
    let t123 = t12 + t3;
    let half_cos = |t0: f64| {
        let phase = PI / t2 * t - t0 / t2 * PI;
        Intent {
            angle_rad: 0.5 * w * phase.cos() + 0.5 * w,
            rate_rad_per_s: -0.5 * w * PI / t2 * phase.sin(),
        }
    };
    if t <= t1 || t >= t123 + t2 {
        Intent::default()
    } else if t < t12 {
        half_cos(t12)
    } else if t <= t123 {
        Intent {
            angle_rad: w,
            rate_rad_per_s: 0.0,
        }
    } else {
        half_cos(t123)
    }
}

fn piecewise(points: &[[f64; 2]], t: f64) -> Intent {
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return Intent::default();
    };
    if t <= first[0] {
        return Intent {
            angle_rad: first[1],
            rate_rad_per_s: 0.0,
        };
    }
    if t >= last[0] {
        return Intent {
            angle_rad: last[1],
            rate_rad_per_s: 0.0,
        };
    }
    // First index whose time is > t; points are ascending, so 1 <= idx < len here.
    let idx = points.partition_point(|p| p[0] <= t);
    match (points.get(idx.wrapping_sub(1)), points.get(idx)) {
        (Some(a), Some(b)) => {
            let slope = (b[1] - a[1]) / (b[0] - a[0]);
            Intent {
                angle_rad: a[1] + slope * (t - a[0]),
                rate_rad_per_s: slope,
            }
        }
        _ => Intent::default(),
    }
}

impl Validate for IntentProfile {
    fn validate(&self, c: &mut Checker) {
        match self {
            IntentProfile::Eq2_24 {
                delay_s,
                transition_s,
                hold_s,
                amplitude_rad,
            } => {
                c.non_negative("delay_s", *delay_s);
                c.positive("transition_s", *transition_s);
                c.non_negative("hold_s", *hold_s);
                c.finite("amplitude_rad", *amplitude_rad);
            }
            IntentProfile::Constant { angle_rad } => c.finite("angle_rad", *angle_rad),
            IntentProfile::Step {
                at_s,
                before_rad,
                after_rad,
            } => {
                c.finite("at_s", *at_s);
                c.finite("before_rad", *before_rad);
                c.finite("after_rad", *after_rad);
            }
            IntentProfile::PiecewiseLinear { points } => {
                let ok = !points.is_empty()
                    && points.iter().all(|p| p[0].is_finite() && p[1].is_finite())
                    && points.windows(2).all(|w| w[1][0] > w[0][0]);
                c.require(
                    ok,
                    "points",
                    format!("{} point(s)", points.len()),
                    "at least one finite [t_s, angle_rad] point, strictly ascending in t_s",
                );
            }
            IntentProfile::Sequence { segments } => {
                c.require(!segments.is_empty(), "segments", 0, "at least one segment");
                let mut prev = f64::NEG_INFINITY;
                for (i, seg) in segments.iter().enumerate() {
                    c.section(&format!("segments[{i}]"), |c| {
                        c.require(
                            seg.start_s.is_finite() && seg.start_s > prev,
                            "start_s",
                            seg.start_s,
                            "finite and ascending",
                        );
                        c.section("profile", |c| seg.profile.validate(c));
                    });
                    prev = seg.start_s;
                }
            }
        }
    }
}
