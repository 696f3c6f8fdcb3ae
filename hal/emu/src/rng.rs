//! A small seeded random number generator, written here so that bit-exact replay of a run
//! never depends on a dependency's version.
//!
//! * Integer stream: xoshiro256** 1.0 (Blackman & Vigna), its 256-bit state seeded from a
//!   `u64` through SplitMix64, as the authors recommend. The `u64` stream is bit-exact on
//!   every platform.
//! * Uniform `f64` in `[0, 1)`: the top 53 bits of one `u64`.
//! * Standard normal: Marsaglia's polar method (two uniforms, one rejection test, one
//!   `ln` and one `sqrt`, two normals per accepted pair; the second is kept for the next
//!   call). `sqrt` is exact under IEEE 754; `ln` comes from the platform's libm, so Gaussian
//!   streams are bit-exact for one build target (the rig's and CI's), and equal to a few ulp
//!   across libms.
//! * Independent streams: [`Rng::stream`] applies xoshiro's `jump` (2^128 steps) `k` times,
//!   so e.g. the driver's noise and each sensor's noise never overlap and adding a consumer
//!   never changes another consumer's numbers.
//!
//! No allocation, no global state, no wall clock.

/// SplitMix64, the seeding generator of xoshiro256**: rig-world's (one definition for the
/// course generator, the run plans and the emulator's seeding).
pub use rig_world::rng::SplitMix64;

/// xoshiro256** with a cached second normal deviate (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Rng {
    s: [u64; 4],
    spare_normal: Option<f64>,
}

impl Rng {
    /// A generator seeded from `seed` through SplitMix64. Every seed (including 0) gives a
    /// valid, non-zero state.
    pub fn new(seed: u64) -> Self {
        let mut sm = SplitMix64::new(seed);
        let s = [sm.next_u64(), sm.next_u64(), sm.next_u64(), sm.next_u64()];
        Self::from_state(s)
    }

    /// Independent stream number `k` of the generator seeded with `seed`: [`Rng::new`]
    /// followed by `k` jumps of 2^128 steps each.
    pub fn stream(seed: u64, k: u16) -> Self {
        let mut r = Self::new(seed);
        for _ in 0..k {
            r.jump();
        }
        r
    }

    /// A generator with exactly this xoshiro256** state (for reference-vector tests). An
    /// all-zero state, which xoshiro cannot leave, is replaced by SplitMix64(0)'s state.
    pub fn from_state(s: [u64; 4]) -> Self {
        if s == [0; 4] {
            return Self::new(0);
        }
        Self {
            s,
            spare_normal: None,
        }
    }

    /// The next 64-bit output of xoshiro256**.
    pub fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Advances the state by 2^128 outputs (xoshiro256**'s `jump`). Clears the cached
    /// normal deviate.
    pub fn jump(&mut self) {
        const JUMP: [u64; 4] = [
            0x180E_C6D3_3CFD_0ABA,
            0xD5A6_1266_F0C9_392C,
            0xA958_2618_E03F_C9AA,
            0x39AB_DC45_29B1_661C,
        ];
        let mut acc = [0u64; 4];
        for word in JUMP {
            for b in 0..64 {
                if word & (1u64 << b) != 0 {
                    for (a, s) in acc.iter_mut().zip(self.s.iter()) {
                        *a ^= *s;
                    }
                }
                self.next_u64();
            }
        }
        self.s = acc;
        self.spare_normal = None;
    }

    /// A uniform deviate in `[0, 1)` with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        // 2^-53: the spacing of the 53-bit grid on [0, 1).
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform deviate in `(-1, 1)` (never exactly ±1).
    fn symmetric_uniform(&mut self) -> f64 {
        2.0 * self.uniform() - 1.0
    }

    /// A standard normal deviate N(0, 1) (Marsaglia's polar method).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        loop {
            let u = self.symmetric_uniform();
            let v = self.symmetric_uniform();
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let m = (-2.0 * s.ln() / s).sqrt();
                self.spare_normal = Some(v * m);
                return u * m;
            }
        }
    }

    /// A normal deviate with this mean and standard deviation.
    pub fn gaussian(&mut self, mean: f64, sigma: f64) -> f64 {
        mean + sigma * self.normal()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_reference_vector() {
        // Reference outputs of Vigna's splitmix64.c for seed 1234567.
        let mut sm = SplitMix64::new(1_234_567);
        let expected = [
            6_457_827_717_110_365_317u64,
            3_203_168_211_198_807_973,
            9_817_491_932_198_370_423,
            4_593_380_528_125_082_431,
            16_408_922_859_458_223_821,
        ];
        for e in expected {
            assert_eq!(sm.next_u64(), e);
        }
    }

    #[test]
    fn xoshiro256starstar_matches_reference_vector() {
        // Reference outputs of xoshiro256starstar.c from the state [1, 2, 3, 4].
        let mut r = Rng::from_state([1, 2, 3, 4]);
        let expected = [
            11_520u64,
            0,
            1_509_978_240,
            1_215_971_899_390_074_240,
            1_216_172_134_540_287_360,
            607_988_272_756_665_600,
            16_172_922_978_634_559_625,
            8_476_171_486_693_032_832,
            10_595_114_339_597_558_777,
            2_904_607_092_377_533_576,
        ];
        for e in expected {
            assert_eq!(r.next_u64(), e);
        }
    }

    #[test]
    fn same_seed_gives_same_stream_and_different_seeds_differ() {
        let mut a = Rng::new(42);
        let mut b = Rng::new(42);
        let mut c = Rng::new(43);
        let mut differ = 0;
        for _ in 0..1000 {
            let (x, y, z) = (a.normal(), b.normal(), c.normal());
            assert_eq!(x.to_bits(), y.to_bits());
            if x.to_bits() != z.to_bits() {
                differ += 1;
            }
        }
        assert!(differ > 990);
    }

    #[test]
    fn streams_are_distinct_and_reproducible() {
        let mut s0 = Rng::stream(7, 0);
        let mut s1 = Rng::stream(7, 1);
        let mut s1b = Rng::stream(7, 1);
        assert_eq!(s0, Rng::new(7));
        for _ in 0..100 {
            let (x, y) = (s1.next_u64(), s1b.next_u64());
            assert_eq!(x, y);
            assert_ne!(s0.next_u64(), x);
        }
    }

    #[test]
    fn uniform_is_in_unit_interval() {
        let mut r = Rng::new(1);
        for _ in 0..100_000 {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
        }
    }

    #[test]
    fn normal_has_standard_moments() {
        let mut r = Rng::new(2024);
        let n = 400_000usize;
        let (mut m1, mut m2, mut m3, mut m4) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..n {
            let z = r.normal();
            m1 += z;
            m2 += z * z;
            m3 += z * z * z;
            m4 += z * z * z * z;
        }
        let nf = n as f64;
        let (mean, var, skew, kurt) = (m1 / nf, m2 / nf, m3 / nf, m4 / nf);
        // Standard errors at n = 4e5: mean 1.6e-3, var 2.2e-3, skew 3.9e-3, kurt 1.5e-2.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.015, "variance {var}");
        assert!(skew.abs() < 0.025, "third moment {skew}");
        assert!((kurt - 3.0).abs() < 0.08, "fourth moment {kurt}");
    }

    #[test]
    fn gaussian_scales_and_shifts() {
        let mut r = Rng::new(5);
        let n = 100_000;
        let mut s = 0.0;
        let mut s2 = 0.0;
        for _ in 0..n {
            let x = r.gaussian(3.0, 0.5);
            s += x;
            s2 += x * x;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!((mean - 3.0).abs() < 0.01);
        assert!((var.sqrt() - 0.5).abs() < 0.01);
    }
}
