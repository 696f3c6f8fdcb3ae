//! Grip-force normalisation and its impedance levels: seed Eq. 3.3 and §3.2.3.
//!
//! ```text
//! G_f,n = (G_f,meas − G_f,min) / (G_f,max − G_f,min)        (Eq. 3.3), clamped to [0, 1]
//! ```
//!
//! The seed quantises G_f,n into five ranges whose printed bounds overlap at the boundaries
//! (low: 0 ≤ G ≤ 0.2, medium-low: 0.2 ≤ G ≤ 0.4, ...). **Decision:** a level covers
//! `(upper of the previous level, upper]`, i.e. an exact boundary value belongs to the
//! **lower** level (G = 0.2 is "low", G = 0.4 is "medium-low", G = 1 is "high", G = 0 is
//! "low"). This is what the configuration's `GripLevel::upper` documents ("normalised grip
//! up to `upper` maps to this impedance") and it is the conservative choice: at a boundary
//! the driver's impedance is estimated at the smaller of the two values.
//!
//! A grip below the calibration minimum normalises to 0 (lowest level), one above the
//! maximum to 1 (highest level). A NaN force (never accepted by the loop, which validates its
//! inputs) normalises to 0.

use crate::PlantLoopError;
use rig_config::Grip;

/// One level: normalised grip up to `upper` maps to Ẑ_H = (damping, stiffness).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripLevelGains {
    /// Upper bound of G_f,n (inclusive).
    pub upper: f64,
    /// Estimated B_H.
    pub damping_nms_per_rad: f64,
    /// Estimated K_H.
    pub stiffness_nm_per_rad: f64,
}

/// The grip estimate of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripEstimate {
    /// G_f,n of Eq. 3.3, clamped to [0, 1].
    pub normalised: f64,
    /// Index of the level (0 = the lowest).
    pub level: u8,
    /// Ẑ_H: estimated B_H of that level.
    pub damping_nms_per_rad: f64,
    /// Ẑ_H: estimated K_H of that level.
    pub stiffness_nm_per_rad: f64,
}

/// Eq. 3.3 with one participant's calibration, and the level table (§3.2.3).
///
/// The levels are copied at construction; [`GripMap::estimate`] does not allocate.
#[derive(Debug, Clone, PartialEq)]
pub struct GripMap {
    min_n: f64,
    span_n: f64,
    levels: Vec<GripLevelGains>,
}

impl GripMap {
    /// From the `[grip]` section. Checks what it relies on (the configuration's own
    /// validation checks the same): finite calibration with max > min, 1..=255 levels with
    /// ascending `upper` in (0, 1] and the last equal to 1, non-negative finite gains.
    pub fn from_config(g: &Grip) -> Result<Self, PlantLoopError> {
        let span = g.calibration_max_n - g.calibration_min_n;
        if !g.calibration_min_n.is_finite() {
            return Err(PlantLoopError::invalid(
                "grip.calibration_min_n",
                g.calibration_min_n,
                "finite",
            ));
        }
        if !(span.is_finite() && span > 0.0) {
            return Err(PlantLoopError::invalid(
                "grip.calibration_max_n",
                g.calibration_max_n,
                "finite and > calibration_min_n",
            ));
        }
        if g.levels.is_empty() || g.levels.len() > usize::from(u8::MAX) {
            return Err(PlantLoopError::invalid(
                "grip.levels",
                g.levels.len() as f64,
                "1 to 255 levels",
            ));
        }
        let mut prev = 0.0;
        let mut levels = Vec::with_capacity(g.levels.len());
        for l in &g.levels {
            if !(l.upper.is_finite() && l.upper > prev && l.upper <= 1.0) {
                return Err(PlantLoopError::invalid(
                    "grip.levels.upper",
                    l.upper,
                    "ascending, in (0, 1]",
                ));
            }
            for (name, v) in [
                ("grip.levels.damping_nms_per_rad", l.damping_nms_per_rad),
                ("grip.levels.stiffness_nm_per_rad", l.stiffness_nm_per_rad),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(PlantLoopError::invalid(name, v, "finite and >= 0"));
                }
            }
            levels.push(GripLevelGains {
                upper: l.upper,
                damping_nms_per_rad: l.damping_nms_per_rad,
                stiffness_nm_per_rad: l.stiffness_nm_per_rad,
            });
            prev = l.upper;
        }
        if prev != 1.0 {
            return Err(PlantLoopError::invalid(
                "grip.levels.upper",
                prev,
                "the last level's upper bound = 1",
            ));
        }
        Ok(Self {
            min_n: g.calibration_min_n,
            span_n: span,
            levels,
        })
    }

    /// The levels, lowest first.
    pub fn levels(&self) -> &[GripLevelGains] {
        &self.levels
    }

    /// G_f,n of Eq. 3.3, clamped to [0, 1] (NaN → 0, +∞ → 1, −∞ → 0).
    pub fn normalise(&self, force_n: f64) -> f64 {
        let g = (force_n - self.min_n) / self.span_n;
        if g.is_nan() { 0.0 } else { g.clamp(0.0, 1.0) }
    }

    /// Index of the level of a normalised grip: the first level with `g ≤ upper` (an exact
    /// boundary belongs to the lower level); values above 1 (or NaN) give the last level,
    /// values below 0 the first.
    pub fn level_of(&self, g_normalised: f64) -> usize {
        self.levels
            .iter()
            .position(|l| g_normalised <= l.upper)
            .unwrap_or(self.levels.len() - 1)
    }

    /// The estimate before any grip reading: G_f,n = 0, the lowest level.
    pub fn lowest(&self) -> GripEstimate {
        let l = self.levels[0];
        GripEstimate {
            normalised: 0.0,
            level: 0,
            damping_nms_per_rad: l.damping_nms_per_rad,
            stiffness_nm_per_rad: l.stiffness_nm_per_rad,
        }
    }

    /// Normalises a measured grip force and maps it to its level's Ẑ_H.
    pub fn estimate(&self, force_n: f64) -> GripEstimate {
        let g = self.normalise(force_n);
        let k = self.level_of(g);
        let l = self.levels[k];
        GripEstimate {
            normalised: g,
            level: u8::try_from(k).unwrap_or(u8::MAX),
            damping_nms_per_rad: l.damping_nms_per_rad,
            stiffness_nm_per_rad: l.stiffness_nm_per_rad,
        }
    }
}
