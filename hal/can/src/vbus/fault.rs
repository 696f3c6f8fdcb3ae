//! Fault injection: a plain configuration struct ([`FaultConfig`]), a tiny deterministic RNG
//! ([`SplitMix64`]), the per-endpoint state that applies a configuration to outgoing frames,
//! and a babbling-node injector ([`Babbler`]).
//!
//! Faults are applied on the sending side, before a frame enters the bus, in two layers:
//! the endpoint's own configuration ([`super::VirtualBus::set_faults`]) and the bus-wide one
//! in the bus's shared memory ([`super::BusFaults`]), which any process may change at run time
//! and every endpoint re-reads (one atomic load per send) before sending.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::ring::FAULT_WORDS;
use super::{VbusError, VbusOptions, VirtualBus};
use crate::{CanBus, CanFrame, FrameKind};

/// Most sender ids or CAN ids one list of a [`FaultConfig`] may hold.
pub const MAX_SENDERS: usize = 8;
/// Most CAN ids one id list of a [`FaultConfig`] may hold.
pub const MAX_IDS: usize = 16;
/// Longest delay a [`FaultConfig`] accepts.
pub const MAX_DELAY: Duration = Duration::from_secs(60);

/// SplitMix64 (Steele, Lea, Flood 2014): a tiny, fast, seedable generator. Deterministic for a
/// given seed on every platform; not for cryptography.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator starting from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `0..n` (`n > 0`; returns 0 for `n == 0`).
    pub fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            return 0;
        }
        // Multiply-shift: negligible bias for the small ranges used here.
        ((u128::from(self.next_u64()) * u128::from(n)) >> 64) as u64
    }
}

/// What to do to frames on their way onto the bus. `Default` is "no faults".
///
/// Evaluation order per frame: outside the time window nothing happens; a frame from a
/// silenced sender or with a silenced id is dropped; otherwise, if the frame is targeted
/// (empty target lists target everything), it is dropped with `drop_probability`, else its
/// payload gets `corrupt_bits` distinct bits flipped with `corrupt_probability`, and it is
/// held back by `delay` (frames are released in order). Random draws come from a
/// [`SplitMix64`] seeded with `seed` (for a bus-wide configuration, mixed with a hash of the sending
/// endpoint's node name so senders are independent and reproducible across runs).
#[derive(Debug, Clone, PartialEq)]
pub struct FaultConfig {
    /// Seed of the random draws.
    pub seed: u64,
    /// Probability in `[0, 1]` that a targeted frame is dropped.
    pub drop_probability: f64,
    /// Probability in `[0, 1]` that a targeted frame's payload is corrupted.
    pub corrupt_probability: f64,
    /// Distinct payload bits flipped per corrupted frame (1..=64; capped at the frame's
    /// `8 * dlc`). Remote frames and empty payloads are left alone.
    pub corrupt_bits: u8,
    /// Hold targeted frames back this long (on the sender's clock) before they enter the bus.
    pub delay: Duration,
    /// Drop every frame from these sender endpoint ids ([`VirtualBus::endpoint_id`]).
    pub silenced_senders: Vec<u64>,
    /// Drop every frame with one of these raw CAN ids (standard or extended alike).
    pub silenced_ids: Vec<u32>,
    /// Restrict drop/corrupt/delay to frames from these senders (empty: all senders).
    pub target_senders: Vec<u64>,
    /// Restrict drop/corrupt/delay to frames with these raw ids (empty: all ids).
    pub target_ids: Vec<u32>,
    /// Active only while `from_ns <= now < until_ns` on the sending endpoint's clock
    /// (`None`: always).
    pub window: Option<(u64, u64)>,
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            drop_probability: 0.0,
            corrupt_probability: 0.0,
            corrupt_bits: 1,
            delay: Duration::ZERO,
            silenced_senders: Vec::new(),
            silenced_ids: Vec::new(),
            target_senders: Vec::new(),
            target_ids: Vec::new(),
            window: None,
        }
    }
}

impl FaultConfig {
    /// No faults.
    pub fn none() -> Self {
        Self::default()
    }

    /// Drop frames with probability `p`, draws seeded with `seed`.
    pub fn drop(p: f64, seed: u64) -> Self {
        Self {
            drop_probability: p,
            seed,
            ..Self::default()
        }
    }

    /// Flip `bits` distinct payload bits with probability `p`, draws seeded with `seed`.
    pub fn corrupt(p: f64, bits: u8, seed: u64) -> Self {
        Self {
            corrupt_probability: p,
            corrupt_bits: bits,
            seed,
            ..Self::default()
        }
    }

    /// Hold every frame back by `delay`.
    pub fn delay(delay: Duration) -> Self {
        Self {
            delay,
            ..Self::default()
        }
    }

    /// Drop everything from the given sender endpoint.
    pub fn silence_sender(endpoint_id: u64) -> Self {
        Self {
            silenced_senders: vec![endpoint_id],
            ..Self::default()
        }
    }

    /// Drop every frame with one of the given raw ids.
    pub fn silence_ids(ids: &[u32]) -> Self {
        Self {
            silenced_ids: ids.to_vec(),
            ..Self::default()
        }
    }

    /// The same configuration, active only from `from_ns` (inclusive) to `until_ns`
    /// (exclusive) on the sender's clock.
    pub fn with_window(mut self, from_ns: u64, until_ns: u64) -> Self {
        self.window = Some((from_ns, until_ns));
        self
    }

    /// `true` if this configuration never changes a frame.
    pub fn is_none(&self) -> bool {
        self.drop_probability == 0.0
            && self.corrupt_probability == 0.0
            && self.delay.is_zero()
            && self.silenced_senders.is_empty()
            && self.silenced_ids.is_empty()
    }

    /// Checks ranges and list lengths.
    pub fn validate(&self) -> Result<(), VbusError> {
        let bad =
            |field: &'static str, reason: String| Err(VbusError::InvalidFault { field, reason });
        for (field, p) in [
            ("drop_probability", self.drop_probability),
            ("corrupt_probability", self.corrupt_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad(field, format!("{p} is not a probability in [0, 1]"));
            }
        }
        if !(1..=64).contains(&self.corrupt_bits) {
            return bad(
                "corrupt_bits",
                format!("{} is not in 1..=64", self.corrupt_bits),
            );
        }
        if self.delay > MAX_DELAY {
            return bad("delay", format!("{:?} exceeds {MAX_DELAY:?}", self.delay));
        }
        for (field, n, max) in [
            ("silenced_senders", self.silenced_senders.len(), MAX_SENDERS),
            ("target_senders", self.target_senders.len(), MAX_SENDERS),
            ("silenced_ids", self.silenced_ids.len(), MAX_IDS),
            ("target_ids", self.target_ids.len(), MAX_IDS),
        ] {
            if n > max {
                return bad(field, format!("{n} entries, at most {max}"));
            }
        }
        for (field, ids) in [
            ("silenced_ids", &self.silenced_ids),
            ("target_ids", &self.target_ids),
        ] {
            if let Some(id) = ids.iter().find(|&&id| id > 0x1FFF_FFFF) {
                return bad(field, format!("{id:#x} is not a 29-bit CAN id"));
            }
        }
        if let Some((a, b)) = self.window
            && a >= b
        {
            return bad("window", format!("from {a} ns is not before until {b} ns"));
        }
        Ok(())
    }

    pub(crate) fn to_words(&self) -> [u64; FAULT_WORDS] {
        let mut w = [0u64; FAULT_WORDS];
        w[0] = u64::from(self.window.is_some());
        w[1] = self.seed;
        w[2] = self.drop_probability.to_bits();
        w[3] = self.corrupt_probability.to_bits();
        w[4] = u64::from(self.corrupt_bits);
        w[5] = u64::try_from(self.delay.as_nanos()).unwrap_or(u64::MAX);
        let (a, b) = self.window.unwrap_or((0, u64::MAX));
        w[6] = a;
        w[7] = b;
        let n = |v: usize, max: usize| v.min(max) as u64;
        w[8] = n(self.silenced_senders.len(), MAX_SENDERS)
            | n(self.target_senders.len(), MAX_SENDERS) << 8
            | n(self.silenced_ids.len(), MAX_IDS) << 16
            | n(self.target_ids.len(), MAX_IDS) << 24;
        for (d, s) in w[9..17].iter_mut().zip(&self.silenced_senders) {
            *d = *s;
        }
        for (d, s) in w[17..25].iter_mut().zip(&self.target_senders) {
            *d = *s;
        }
        for (d, s) in w[25..41].iter_mut().zip(&self.silenced_ids) {
            *d = u64::from(*s);
        }
        for (d, s) in w[41..57].iter_mut().zip(&self.target_ids) {
            *d = u64::from(*s);
        }
        w
    }

    /// Decodes a fault block; `None` if it does not hold a valid configuration.
    pub(crate) fn from_words(w: &[u64; FAULT_WORDS]) -> Option<Self> {
        let count = |shift: u32, max: usize| ((w[8] >> shift) & 0xFF).min(max as u64) as usize;
        let ids = |range: &[u64], n: usize| -> Option<Vec<u32>> {
            range[..n].iter().map(|&v| u32::try_from(v).ok()).collect()
        };
        let cfg = Self {
            seed: w[1],
            drop_probability: f64::from_bits(w[2]),
            corrupt_probability: f64::from_bits(w[3]),
            corrupt_bits: u8::try_from(w[4]).ok()?,
            delay: Duration::from_nanos(w[5]),
            window: (w[0] & 1 == 1).then_some((w[6], w[7])),
            silenced_senders: w[9..17][..count(0, MAX_SENDERS)].to_vec(),
            target_senders: w[17..25][..count(8, MAX_SENDERS)].to_vec(),
            silenced_ids: ids(&w[25..41], count(16, MAX_IDS))?,
            target_ids: ids(&w[41..57], count(24, MAX_IDS))?,
        };
        cfg.validate().ok()?;
        Some(cfg)
    }
}

/// Counters of what the fault hooks did to this endpoint's outgoing frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultStats {
    /// Frames dropped by `drop_probability`.
    pub dropped: u64,
    /// Frames dropped because their sender or id was silenced.
    pub silenced: u64,
    /// Frames whose payload was corrupted.
    pub corrupted: u64,
    /// Frames held back by a delay.
    pub delayed: u64,
}

pub(crate) enum Verdict {
    Drop { silenced: bool },
    Pass { delay_ns: u64, corrupted: bool },
}

/// One active configuration and its random state.
pub(crate) struct FaultState {
    cfg: FaultConfig,
    rng: SplitMix64,
    idle: bool,
}

impl FaultState {
    pub(crate) fn new(cfg: FaultConfig, seed: u64) -> Self {
        Self {
            idle: cfg.is_none(),
            cfg,
            rng: SplitMix64::new(seed),
        }
    }

    pub(crate) fn config(&self) -> &FaultConfig {
        &self.cfg
    }

    pub(crate) fn apply(&mut self, frame: &mut CanFrame, sender: u64, now_ns: u64) -> Verdict {
        let pass = Verdict::Pass {
            delay_ns: 0,
            corrupted: false,
        };
        if self.idle {
            return pass;
        }
        let c = &self.cfg;
        if let Some((a, b)) = c.window
            && !(a <= now_ns && now_ns < b)
        {
            return pass;
        }
        let id = frame.raw_id();
        if c.silenced_senders.contains(&sender) || c.silenced_ids.contains(&id) {
            return Verdict::Drop { silenced: true };
        }
        let targeted = (c.target_senders.is_empty() || c.target_senders.contains(&sender))
            && (c.target_ids.is_empty() || c.target_ids.contains(&id));
        if !targeted {
            return pass;
        }
        if c.drop_probability > 0.0 && self.rng.next_f64() < c.drop_probability {
            return Verdict::Drop { silenced: false };
        }
        let mut corrupted = false;
        if c.corrupt_probability > 0.0
            && self.rng.next_f64() < c.corrupt_probability
            && frame.kind() != FrameKind::Remote
        {
            let bits = frame.dlc() * 8;
            let k = usize::from(c.corrupt_bits).min(bits);
            if k > 0 {
                // Partial Fisher-Yates over bit positions: k distinct bits.
                let mut pos: [u8; 64] = std::array::from_fn(|i| i as u8);
                let data = frame.data_mut();
                for i in 0..k {
                    let j = i + self.rng.below((bits - i) as u64) as usize;
                    pos.swap(i, j);
                    let b = usize::from(pos[i]);
                    data[b / 8] ^= 1 << (b % 8);
                }
                corrupted = true;
            }
        }
        Verdict::Pass {
            delay_ns: u64::try_from(c.delay.as_nanos()).unwrap_or(u64::MAX),
            corrupted,
        }
    }
}

/// What a babbling node sends.
#[derive(Debug, Clone)]
pub struct BabbleConfig {
    /// The frame sent over and over (a real babbler often holds a high-priority id).
    pub frame: CanFrame,
    /// Frames per second, in `(0, 10_000_000]`.
    pub rate_hz: f64,
    /// Stop after this many frames (`None`: until stopped).
    pub max_frames: Option<u64>,
}

/// A babbling node: a thread with its own endpoint that floods the bus with one frame at a
/// fixed rate (paced on CLOCK_MONOTONIC with absolute deadlines; after a stall it catches up
/// in bursts of at most 1000 frames). Stops on [`Babbler::stop`] or drop.
pub struct Babbler {
    stop: Arc<AtomicBool>,
    endpoint_id: u64,
    thread: Option<JoinHandle<Result<u64, VbusError>>>,
}

impl Babbler {
    /// Opens an endpoint on `bus` in `domain` with `options` and starts babbling.
    pub fn start(
        domain: &str,
        bus: &str,
        config: BabbleConfig,
        options: VbusOptions,
    ) -> Result<Self, VbusError> {
        if !(config.rate_hz > 0.0 && config.rate_hz <= 10_000_000.0) {
            return Err(VbusError::InvalidFault {
                field: "rate_hz",
                reason: format!("{} is not in (0, 1e7]", config.rate_hz),
            });
        }
        let mut bus = VirtualBus::open(domain, bus, options)?;
        let endpoint_id = bus.endpoint_id();
        let stop = Arc::new(AtomicBool::new(false));
        let stop2 = Arc::clone(&stop);
        let period = Duration::from_secs_f64(1.0 / config.rate_hz);
        let thread = std::thread::Builder::new()
            .name("vbus-babbler".into())
            .spawn(move || {
                let mut sent = 0u64;
                let mut next = Instant::now();
                let limit = config.max_frames.unwrap_or(u64::MAX);
                while !stop2.load(Ordering::Relaxed) && sent < limit {
                    let mut burst = 0;
                    while next <= Instant::now() && burst < 1000 && sent < limit {
                        bus.send(&config.frame)?;
                        sent += 1;
                        burst += 1;
                        next += period;
                    }
                    let now = Instant::now();
                    if next > now {
                        std::thread::sleep((next - now).min(Duration::from_millis(10)));
                    } else if burst >= 1000 {
                        std::thread::yield_now();
                    }
                }
                Ok(sent)
            })
            .map_err(|e| VbusError::Io {
                domain: String::new(),
                bus: String::new(),
                op: "spawning the babbler thread",
                source: e,
            })?;
        Ok(Self {
            stop,
            endpoint_id,
            thread: Some(thread),
        })
    }

    /// Endpoint id the babbler sends from (to silence it, for instance).
    pub fn endpoint_id(&self) -> u64 {
        self.endpoint_id
    }

    /// Stops and returns how many frames were sent.
    pub fn stop(mut self) -> Result<u64, VbusError> {
        self.stop_inner()
    }

    fn stop_inner(&mut self) -> Result<u64, VbusError> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take() {
            Some(t) => t.join().unwrap_or_else(|_| {
                Err(VbusError::Panicked {
                    op: "joining the babbler thread",
                })
            }),
            None => Ok(0),
        }
    }
}

impl Drop for Babbler {
    fn drop(&mut self) {
        let _ = self.stop_inner();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_is_deterministic_and_uniform_enough() {
        let mut a = SplitMix64::new(42);
        let mut b = SplitMix64::new(42);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let mut r = SplitMix64::new(1);
        let n = 100_000;
        let hits = (0..n).filter(|_| r.next_f64() < 0.25).count();
        assert!((24_000..26_000).contains(&hits), "{hits}");
        assert!((0..1000).all(|_| r.below(7) < 7));
    }

    #[test]
    fn config_validates_and_round_trips() {
        let mut c = FaultConfig::drop(0.5, 7).with_window(10, 20);
        c.silenced_ids = vec![0x100, 0x1FFF_FFFF];
        c.target_senders = vec![3];
        c.delay = Duration::from_micros(1500);
        c.validate().unwrap();
        assert_eq!(FaultConfig::from_words(&c.to_words()), Some(c.clone()));
        assert_eq!(
            FaultConfig::from_words(&[0; FAULT_WORDS]),
            None,
            "all-zero block has corrupt_bits 0"
        );
        for bad in [
            FaultConfig::drop(1.5, 0),
            FaultConfig::drop(f64::NAN, 0),
            FaultConfig::corrupt(0.1, 0, 0),
            FaultConfig::delay(Duration::from_secs(61)),
            FaultConfig::silence_ids(&[0x2000_0000]),
            FaultConfig::none().with_window(5, 5),
            FaultConfig {
                silenced_senders: vec![1; 9],
                ..FaultConfig::none()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn corruption_flips_exactly_k_distinct_bits() {
        let mut s = FaultState::new(FaultConfig::corrupt(1.0, 5, 9), 9);
        for _ in 0..100 {
            let orig = CanFrame::standard(0x10, &[0xA5; 8]).unwrap();
            let mut f = orig;
            assert!(matches!(
                s.apply(&mut f, 1, 0),
                Verdict::Pass {
                    corrupted: true,
                    ..
                }
            ));
            let flipped: u32 = orig
                .data()
                .iter()
                .zip(f.data())
                .map(|(a, b)| (a ^ b).count_ones())
                .sum();
            assert_eq!(flipped, 5);
        }
    }
}
