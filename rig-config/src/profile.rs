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
///
/// Read by hand (its `Deserialize`) so that a mistyped value names its key: serde's
/// internally tagged enums report only the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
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

const KINDS: &[&str] = &["eq2-24", "constant", "step", "piecewise-linear", "sequence"];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Eq2_24Raw {
    delay_s: f64,
    transition_s: f64,
    hold_s: f64,
    amplitude_rad: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConstantRaw {
    angle_rad: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StepRaw {
    at_s: f64,
    before_rad: f64,
    after_rad: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PiecewiseLinearRaw {
    points: Vec<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SequenceRaw {
    segments: Vec<IntentSegment>,
}

impl<'de> Deserialize<'de> for IntentProfile {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut t = toml::Table::deserialize(d)?;
        let kind = match t.remove("kind") {
            Some(toml::Value::String(k)) => k,
            Some(other) => {
                return Err(D::Error::custom(format!(
                    "key `kind` = {other}: expected one of {KINDS:?}"
                )));
            }
            None => return Err(D::Error::missing_field("kind")),
        };
        fn raw<T: serde::de::DeserializeOwned, E: Error>(
            kind: &str,
            t: toml::Table,
        ) -> Result<T, E> {
            T::deserialize(toml::Value::Table(t)).map_err(|e: toml::de::Error| {
                E::custom(format!(
                    "intent kind = {kind:?}: {}",
                    e.to_string().trim_end().replace('\n', " ")
                ))
            })
        }
        Ok(match kind.as_str() {
            "eq2-24" => {
                let r: Eq2_24Raw = raw(&kind, t)?;
                IntentProfile::Eq2_24 {
                    delay_s: r.delay_s,
                    transition_s: r.transition_s,
                    hold_s: r.hold_s,
                    amplitude_rad: r.amplitude_rad,
                }
            }
            "constant" => {
                let r: ConstantRaw = raw(&kind, t)?;
                IntentProfile::Constant {
                    angle_rad: r.angle_rad,
                }
            }
            "step" => {
                let r: StepRaw = raw(&kind, t)?;
                IntentProfile::Step {
                    at_s: r.at_s,
                    before_rad: r.before_rad,
                    after_rad: r.after_rad,
                }
            }
            "piecewise-linear" => {
                let r: PiecewiseLinearRaw = raw(&kind, t)?;
                IntentProfile::PiecewiseLinear { points: r.points }
            }
            "sequence" => {
                let r: SequenceRaw = raw(&kind, t)?;
                IntentProfile::Sequence {
                    segments: r.segments,
                }
            }
            other => return Err(D::Error::unknown_variant(other, KINDS)),
        })
    }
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
        use crate::{ANGLE_SOURCE, MAX_RUN_S, RUN_TIME_SOURCE, WHEEL_ANGLE_MAX_RAD as A};
        match self {
            IntentProfile::Eq2_24 {
                delay_s,
                transition_s,
                hold_s,
                amplitude_rad,
            } => {
                c.range("delay_s", *delay_s, 0.0, MAX_RUN_S, RUN_TIME_SOURCE);
                c.range(
                    "transition_s",
                    *transition_s,
                    1e-3,
                    MAX_RUN_S,
                    "§2.4: 5 s; at least one 1 kHz cycle, at most a run",
                );
                c.range("hold_s", *hold_s, 0.0, MAX_RUN_S, RUN_TIME_SOURCE);
                c.range("amplitude_rad", *amplitude_rad, -A, A, ANGLE_SOURCE);
            }
            IntentProfile::Constant { angle_rad } => {
                c.range("angle_rad", *angle_rad, -A, A, ANGLE_SOURCE)
            }
            IntentProfile::Step {
                at_s,
                before_rad,
                after_rad,
            } => {
                c.range("at_s", *at_s, 0.0, MAX_RUN_S, RUN_TIME_SOURCE);
                c.range("before_rad", *before_rad, -A, A, ANGLE_SOURCE);
                c.range("after_rad", *after_rad, -A, A, ANGLE_SOURCE);
            }
            IntentProfile::PiecewiseLinear { points } => {
                let ok = !points.is_empty()
                    && points
                        .iter()
                        .all(|p| (0.0..=MAX_RUN_S).contains(&p[0]) && (-A..=A).contains(&p[1]))
                    && points.windows(2).all(|w| w[1][0] > w[0][0]);
                let bad = points
                    .iter()
                    .position(|p| !((0.0..=MAX_RUN_S).contains(&p[0]) && (-A..=A).contains(&p[1])));
                let value = match bad {
                    Some(i) => format!(
                        "point {i} = [{}, {}]",
                        crate::fmt_num(points[i][0]),
                        crate::fmt_num(points[i][1])
                    ),
                    None => format!("{} point(s)", points.len()),
                };
                c.rule(
                    ok,
                    "points",
                    value,
                    &format!(
                        "at least one [t_s, angle_rad] point, t_s in [0, {}] strictly ascending, angle_rad in [-{A}, {A}]",
                        crate::fmt_num(MAX_RUN_S)
                    ),
                    "a run and two turns of the wheel each way",
                );
            }
            IntentProfile::Sequence { segments } => {
                c.rule(
                    !segments.is_empty(),
                    "segments",
                    0,
                    "at least one segment",
                    "a sequence of profiles",
                );
                let mut prev = f64::NEG_INFINITY;
                for (i, seg) in segments.iter().enumerate() {
                    c.section(&format!("segments[{i}]"), |c| {
                        c.range("start_s", seg.start_s, 0.0, MAX_RUN_S, RUN_TIME_SOURCE);
                        c.require(
                            seg.start_s > prev,
                            "start_s",
                            crate::fmt_num(seg.start_s),
                            "ascending",
                        );
                        c.section("profile", |c| seg.profile.validate(c));
                    });
                    prev = seg.start_s;
                }
            }
        }
    }
}
