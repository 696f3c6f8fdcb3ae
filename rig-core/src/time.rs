//! Time in the rig: nanoseconds as `u64` on the wire and in every stamp, seconds as `f64` in
//! configuration. [`Nanos::from_secs`] is the one conversion from seconds; every service
//! converts through it (or [`secs_to_ns`]), so a period or a timeout means the same number of
//! nanoseconds in each process.

/// A time or a duration in nanoseconds: a stamp on a [`crate::Clock`] or a span between two.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Nanos(pub u64);

impl Nanos {
    /// Zero.
    pub const ZERO: Nanos = Nanos(0);

    /// Seconds to nanoseconds, rounded to the nearest: negative and non-finite seconds give 0,
    /// more than `u64::MAX` ns saturates (about 584 years).
    pub fn from_secs(s: f64) -> Nanos {
        if s.is_finite() && s > 0.0 {
            // `as` saturates for values beyond u64::MAX.
            Nanos((s * 1e9).round() as u64)
        } else {
            Nanos(0)
        }
    }

    /// In seconds (`ns × 1e-9`).
    pub fn secs(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// The nanoseconds.
    pub fn get(self) -> u64 {
        self.0
    }
}

impl From<u64> for Nanos {
    fn from(ns: u64) -> Self {
        Nanos(ns)
    }
}

impl From<Nanos> for u64 {
    fn from(n: Nanos) -> Self {
        n.0
    }
}

/// [`Nanos::from_secs`] as a `u64`.
pub fn secs_to_ns(s: f64) -> u64 {
    Nanos::from_secs(s).0
}

/// [`Nanos::secs`] of a `u64`.
pub fn ns_to_secs(ns: u64) -> f64 {
    Nanos(ns).secs()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_round_to_the_nearest_ns_and_bad_values_give_zero_or_saturate() {
        assert_eq!(secs_to_ns(0.001), 1_000_000);
        assert_eq!(secs_to_ns(1.0e-9 * 2.4), 2);
        assert_eq!(secs_to_ns(1.0e-9 * 2.6), 3);
        assert_eq!(secs_to_ns(1.5), 1_500_000_000);
        for bad in [0.0, -0.0, -1.0, f64::NAN, f64::NEG_INFINITY, f64::INFINITY] {
            assert_eq!(secs_to_ns(bad), 0, "{bad}");
        }
        assert_eq!(secs_to_ns(1e300), u64::MAX);
        assert_eq!(ns_to_secs(1_500_000_000), 1.5);
        assert_eq!(Nanos::from_secs(0.25).secs(), 0.25);
        assert_eq!(u64::from(Nanos::from(7)), 7);
    }

    #[test]
    fn the_conversion_is_the_one_the_services_used_before_it() {
        // The hand-written converters this replaced: `(s * 1e9).round() as u64` (which
        // saturates and maps NaN and negatives to 0 by itself) and the checked variant.
        let old = |s: f64| (s * 1e9).round() as u64;
        for s in [
            1e-3,
            5e-4,
            0.1,
            0.2,
            0.7,
            1.0 / 3.0,
            13.723,
            42.0,
            1e-9,
            3e-10,
        ] {
            assert_eq!(secs_to_ns(s), old(s), "{s}");
        }
    }
}
