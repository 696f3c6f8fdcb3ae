//! The crate's one random source: SplitMix64 (Steele, Lea and Flood, "Fast splittable
//! pseudorandom number generators", OOPSLA 2014; the version in Vigna's `splitmix64.c`).
//!
//! Why this and not the `rand` crate: the course and the run plan must be the same, bit for
//! bit, for a given seed on every machine and with every future version of this crate, and
//! SplitMix64 is ten lines of integer arithmetic with a fixed output sequence (pinned by the
//! test below). Its 64-bit state passes BigCrush; the generator draws at most a few thousand
//! numbers per course, far below any period concern.
//!
//! Derived draws use only exact integer operations and IEEE-754 `+ − × ÷` (no libm), so they
//! are the same on every platform:
//!
//! * [`SplitMix64::next_f64`]: the top 53 bits as a multiple of 2⁻⁵³, uniform in [0, 1);
//! * [`SplitMix64::uniform`]: `lo + (hi − lo) · u`, in [lo, hi) (lo when lo = hi);
//! * [`SplitMix64::below`]: an integer uniform in [0, n) by rejection (no modulo bias);
//! * [`SplitMix64::shuffle`]: Fisher-Yates from the last element down.

/// SplitMix64: one 64-bit state, advanced by the golden-ratio increment and mixed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator whose first output is a function of `seed` alone.
    pub const fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1): the top 53 bits times 2⁻⁵³ (exact).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi] (lo if hi = lo): [lo, hi) in exact arithmetic, but the rounding of
    /// `lo + (hi − lo)·u` can give `hi` itself for the largest `u`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// Uniform integer in [0, n); 0 for n = 0. Rejection keeps it unbiased.
    pub fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            return 0;
        }
        let zone = (u64::MAX / n) * n;
        loop {
            let x = self.next_u64();
            if x < zone {
                return x % n;
            }
        }
    }

    /// Fisher-Yates shuffle: for i from the last index down to 1, swap i with a uniform
    /// index in [0, i].
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.below(i as u64 + 1) as usize;
            items.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_output_sequence_is_splitmix64s() {
        // Reference values of splitmix64.c for the state 0.
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(r.next_u64(), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn draws_stay_in_their_ranges() {
        let mut r = SplitMix64::new(7);
        for _ in 0..10_000 {
            let u = r.next_f64();
            assert!((0.0..1.0).contains(&u));
            let x = r.uniform(40.0, 50.0);
            assert!((40.0..50.0).contains(&x));
            assert!(r.below(10) < 10);
        }
        assert_eq!(r.below(0), 0);
    }

    #[test]
    fn a_shuffle_is_a_permutation_and_depends_on_the_seed() {
        let mut a: Vec<u32> = (0..10).collect();
        SplitMix64::new(1).shuffle(&mut a);
        let mut b: Vec<u32> = (0..10).collect();
        SplitMix64::new(2).shuffle(&mut b);
        assert_ne!(a, b);
        a.sort();
        assert_eq!(a, (0..10).collect::<Vec<_>>());
    }
}
