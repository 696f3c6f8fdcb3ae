//! Sensor realism of the steering and grip nodes (seed Table 3.1): the column encoder's
//! quantisation, the torque sensor's noise, resolution and saturation, and the HX711 grip
//! channel's 24-bit counts, saturation and output data rate.
//!
//! Pure structs: every reading is a function of the true value, the simulated time and a
//! seeded [`Rng`]. No allocation, no wall clock.

use crate::rng::Rng;
use rig_config::Sensors;
use std::f64::consts::TAU;

/// The column's incremental encoder (US Digital HB6M, 4096 PPR, quadrature): seed §2.2
/// "θ_S can be measured using the encoder attached to the steering column".
///
/// Counts per revolution = `encoder_pulses_per_rev × encoder_edges_per_pulse`. The count is
/// that of a real up/down counter zeroed at θ_S = 0 with an edge at every multiple of the
/// resolution: `floor(θ_S / resolution)`, so −0.1 LSB reads −1 and +0.9 LSB reads 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoder {
    counts_per_rev: u64,
}

impl Encoder {
    /// From the sensors section.
    pub fn from_config(cfg: &Sensors) -> Self {
        Self::new(cfg.encoder_pulses_per_rev, cfg.encoder_edges_per_pulse)
    }

    /// An encoder with `pulses_per_rev × edges_per_pulse` counts per revolution (each at
    /// least 1).
    pub fn new(pulses_per_rev: u64, edges_per_pulse: u64) -> Self {
        Self {
            counts_per_rev: pulses_per_rev.max(1).saturating_mul(edges_per_pulse.max(1)),
        }
    }

    /// Counts per revolution.
    pub fn counts_per_rev(&self) -> u64 {
        self.counts_per_rev
    }

    /// One count in radians.
    pub fn resolution_rad(&self) -> f64 {
        TAU / self.counts_per_rev as f64
    }

    /// The counter's value at `angle_rad` (floor semantics). Saturates at the `i64` range;
    /// a non-finite angle reads 0.
    pub fn count(&self, angle_rad: f64) -> i64 {
        if !angle_rad.is_finite() {
            return 0;
        }
        // `as` saturates for out-of-range floats.
        (angle_rad / TAU * self.counts_per_rev as f64).floor() as i64
    }

    /// The angle a count stands for (the lower edge of its bin).
    pub fn angle_rad(&self, count: i64) -> f64 {
        count as f64 * self.resolution_rad()
    }
}

/// One torque reading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TorqueReading {
    /// The reading in N·m: `raw_lsb × resolution`.
    pub torque_nm: f64,
    /// The converter's output in LSB (rounded to nearest).
    pub raw_lsb: i64,
    /// The noisy torque was beyond ±range and the reading is clipped.
    pub saturated: bool,
}

/// The differential torque sensor's electronics (TAT200, ±50 N·m): Gaussian noise,
/// clipping at ±`torque_range_nm`, rounding to `torque_resolution_nm`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueSensor {
    range_nm: f64,
    resolution_nm: f64,
    noise_nm: f64,
    max_lsb: i64,
}

impl TorqueSensor {
    /// From the sensors section.
    pub fn from_config(cfg: &Sensors) -> Self {
        Self::new(
            cfg.torque_range_nm,
            cfg.torque_resolution_nm,
            cfg.torque_noise_nm,
        )
    }

    /// A sensor with this range, LSB and noise σ (non-positive or non-finite resolution is
    /// treated as the range itself; negative noise as 0).
    pub fn new(range_nm: f64, resolution_nm: f64, noise_nm: f64) -> Self {
        let range_nm = if range_nm.is_finite() {
            range_nm.abs()
        } else {
            0.0
        };
        let resolution_nm = if resolution_nm.is_finite() && resolution_nm > 0.0 {
            resolution_nm
        } else {
            range_nm.max(f64::MIN_POSITIVE)
        };
        let noise_nm = if noise_nm.is_finite() {
            noise_nm.max(0.0)
        } else {
            0.0
        };
        Self {
            range_nm,
            resolution_nm,
            noise_nm,
            max_lsb: (range_nm / resolution_nm).floor() as i64,
        }
    }

    /// Reads `true_torque_nm` (one normal deviate from `rng` per reading, always drawn so
    /// the stream does not depend on the noise level). A non-finite torque reads as
    /// saturated at its sign (NaN: 0).
    pub fn read(&self, true_torque_nm: f64, rng: &mut Rng) -> TorqueReading {
        let z = rng.normal();
        let noisy = if true_torque_nm.is_nan() {
            0.0
        } else {
            true_torque_nm + self.noise_nm * z
        };
        let saturated = noisy.abs() > self.range_nm;
        let raw = ((noisy / self.resolution_nm).round() as i64).clamp(-self.max_lsb, self.max_lsb);
        TorqueReading {
            torque_nm: raw as f64 * self.resolution_nm,
            raw_lsb: raw,
            saturated,
        }
    }
}

/// One poll of the grip channel.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GripSample {
    /// The HX711's signed output (two's complement, `grip_adc_bits` wide), held between
    /// conversions.
    pub count: i32,
    /// The force that count stands for: `count / full_scale × capacity`.
    pub force_n: f64,
    /// `true` only on the first poll after a new conversion finished (the HX711's DOUT-low
    /// "data ready").
    pub new_data: bool,
    /// The conversion was clipped at the capacity.
    pub saturated: bool,
    /// Simulated time at which the held conversion was taken.
    pub sample_time_s: f64,
}

/// The grip load cell on an HX711 (TAL220 10 kg, 24 bit, 80 Hz).
///
/// Scaling: ± capacity maps to ± full scale, `2^(bits−1) − 1` counts (the emulator's
/// simplification of bridge sensitivity × gain 128; a calibration maps counts to newtons
/// anyway). Conversions complete at `k / grip_rate_hz`; a poll at time t returns the latest
/// conversion with index `floor(t · rate)`, taken from the force at that poll, plus noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripAdc {
    capacity_n: f64,
    full_scale: i64,
    rate_hz: f64,
    noise_n: f64,
    last_index: Option<i64>,
    held: GripSample,
}

impl GripAdc {
    /// From the sensors section.
    pub fn from_config(cfg: &Sensors) -> Self {
        Self::new(
            cfg.grip_capacity_n,
            cfg.grip_adc_bits,
            cfg.grip_rate_hz,
            cfg.grip_noise_n,
        )
    }

    /// An ADC of `bits` (clamped to 2..=32) with this capacity, output rate and noise σ.
    pub fn new(capacity_n: f64, bits: u64, rate_hz: f64, noise_n: f64) -> Self {
        let bits = bits.clamp(2, 32) as u32;
        Self {
            capacity_n: if capacity_n.is_finite() && capacity_n > 0.0 {
                capacity_n
            } else {
                1.0
            },
            full_scale: (1i64 << (bits - 1)) - 1,
            rate_hz: if rate_hz.is_finite() && rate_hz > 0.0 {
                rate_hz
            } else {
                1.0
            },
            noise_n: if noise_n.is_finite() {
                noise_n.max(0.0)
            } else {
                0.0
            },
            last_index: None,
            held: GripSample::default(),
        }
    }

    /// Counts at full scale (`2^(bits−1) − 1`).
    pub fn full_scale_counts(&self) -> i64 {
        self.full_scale
    }

    /// Newtons per count.
    pub fn newtons_per_count(&self) -> f64 {
        self.capacity_n / self.full_scale as f64
    }

    /// Polls the channel at simulated time `t_s` with the true grip force `force_n`. A new
    /// conversion (one normal deviate from `rng`) happens only if `floor(t_s · rate)` moved
    /// on since the last one; otherwise the held sample returns with `new_data = false`.
    pub fn poll(&mut self, t_s: f64, force_n: f64, rng: &mut Rng) -> GripSample {
        let index = if t_s.is_finite() {
            (t_s * self.rate_hz).floor() as i64
        } else {
            i64::MIN
        };
        let fresh = match self.last_index {
            None => t_s.is_finite(),
            Some(last) => index > last,
        };
        if !fresh {
            return GripSample {
                new_data: false,
                ..self.held
            };
        }
        self.last_index = Some(index);
        let noisy = if force_n.is_nan() {
            0.0
        } else {
            force_n + self.noise_n * rng.normal()
        };
        let scaled = noisy / self.capacity_n * self.full_scale as f64;
        let saturated = scaled.abs() > self.full_scale as f64;
        let count = (scaled.round() as i64).clamp(-self.full_scale - 1, self.full_scale);
        self.held = GripSample {
            count: i32::try_from(count).unwrap_or(if count < 0 { i32::MIN } else { i32::MAX }),
            force_n: count as f64 * self.newtons_per_count(),
            new_data: true,
            saturated,
            sample_time_s: index as f64 / self.rate_hz,
        };
        self.held
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use proptest::prelude::*;

    fn cfg() -> Sensors {
        rig_config::RigConfig::preset("seed-ch2-assistive")
            .unwrap()
            .sensors
    }

    #[test]
    fn encoder_has_16384_counts_per_rev_and_floor_semantics() {
        let e = Encoder::from_config(&cfg());
        assert_eq!(e.counts_per_rev(), 4096 * 4);
        let lsb = e.resolution_rad();
        assert_eq!(e.count(0.0), 0);
        assert_eq!(e.count(0.9 * lsb), 0);
        assert_eq!(e.count(1.1 * lsb), 1);
        assert_eq!(e.count(-0.1 * lsb), -1);
        assert_eq!(e.count(-1.1 * lsb), -2);
        assert_eq!(e.count(TAU + 0.5 * lsb), 16384);
        assert_eq!(e.count(f64::NAN), 0);
    }

    proptest! {
        #[test]
        fn encoder_angle_lies_in_its_count_bin(theta in -60.0f64..60.0) {
            let e = Encoder::from_config(&cfg());
            let c = e.count(theta);
            let lo = e.angle_rad(c);
            let eps = 1e-12 * theta.abs().max(1.0);
            prop_assert!(lo <= theta + eps && theta < lo + e.resolution_rad() + eps);
        }

        #[test]
        fn encoder_is_monotone(a in -60.0f64..60.0, d in 0.0f64..1.0) {
            let e = Encoder::from_config(&cfg());
            prop_assert!(e.count(a) <= e.count(a + d));
        }

        #[test]
        fn torque_reading_is_within_noise_and_lsb(tau in -49.0f64..49.0) {
            let s = TorqueSensor::new(50.0, 0.002, 0.0);
            let mut rng = Rng::new(1);
            let r = s.read(tau, &mut rng);
            prop_assert!((r.torque_nm - tau).abs() <= 0.001 + 1e-12);
            prop_assert!(!r.saturated);
        }
    }

    #[test]
    fn torque_sensor_saturates_at_range() {
        let s = TorqueSensor::from_config(&cfg());
        let mut rng = Rng::new(3);
        for tau in [60.0, 1e6, f64::INFINITY] {
            let r = s.read(tau, &mut rng);
            assert!(r.saturated);
            assert!((r.torque_nm - 50.0).abs() < 1e-9, "{}", r.torque_nm);
            let r = s.read(-tau, &mut rng);
            assert!(r.saturated);
            assert!((r.torque_nm + 50.0).abs() < 1e-9);
        }
        assert!(!s.read(f64::NAN, &mut rng).saturated);
    }

    #[test]
    fn torque_noise_has_configured_sigma_and_resolution() {
        let c = cfg();
        let s = TorqueSensor::from_config(&c);
        let mut rng = Rng::new(9);
        let n = 50_000;
        let (mut m, mut m2) = (0.0, 0.0);
        for _ in 0..n {
            let r = s.read(1.234, &mut rng);
            let k = r.torque_nm / c.torque_resolution_nm;
            assert!((k - k.round()).abs() < 1e-6, "reading on the LSB grid");
            m += r.torque_nm;
            m2 += r.torque_nm * r.torque_nm;
        }
        let mean = m / n as f64;
        let sd = (m2 / n as f64 - mean * mean).sqrt();
        assert!((mean - 1.234).abs() < 2e-4, "mean {mean}");
        // σ² of the reading = noise² + LSB²/12.
        let expected = (c.torque_noise_nm.powi(2) + c.torque_resolution_nm.powi(2) / 12.0).sqrt();
        assert!((sd / expected - 1.0).abs() < 0.03, "sd {sd} vs {expected}");
    }

    #[test]
    fn hx711_updates_only_at_its_rate_and_holds() {
        let c = cfg();
        let mut adc = GripAdc::from_config(&c);
        let mut rng = Rng::new(4);
        let dt = 1e-3;
        let mut new_count = 0;
        let mut last = GripSample::default();
        for k in 0..1000 {
            let t = k as f64 * dt;
            let s = adc.poll(t, 20.0 + t, &mut rng);
            if s.new_data {
                new_count += 1;
                assert!(s.sample_time_s <= t + 1e-12 && t - s.sample_time_s < 1.0 / c.grip_rate_hz);
            } else {
                assert_eq!(s.count, last.count, "held between conversions");
                assert_eq!(s.sample_time_s, last.sample_time_s);
            }
            last = s;
        }
        // One second at 80 Hz: conversions 0..=79.
        assert_eq!(new_count, 80);
    }

    #[test]
    fn hx711_counts_scale_and_saturate() {
        let c = cfg();
        let mut adc = GripAdc::new(c.grip_capacity_n, 24, c.grip_rate_hz, 0.0);
        let mut rng = Rng::new(4);
        assert_eq!(adc.full_scale_counts(), (1 << 23) - 1);
        let s = adc.poll(0.0, 0.5 * c.grip_capacity_n, &mut rng);
        assert!(s.new_data && !s.saturated);
        assert!((s.count - (1 << 22)).abs() <= 1);
        assert!((s.force_n - 0.5 * c.grip_capacity_n).abs() < 1e-4);
        let s = adc.poll(1.0, 3.0 * c.grip_capacity_n, &mut rng);
        assert!(s.saturated);
        assert_eq!(s.count, (1 << 23) - 1);
        let s = adc.poll(2.0, -3.0 * c.grip_capacity_n, &mut rng);
        assert!(s.saturated);
        assert_eq!(s.count, -(1 << 23));
        // Polling again within the same conversion period: no new data.
        let s = adc.poll(2.001, 0.0, &mut rng);
        assert!(!s.new_data);
        assert_eq!(s.count, -(1 << 23));
    }

    #[test]
    fn hx711_noise_is_drawn_per_conversion() {
        let mut adc = GripAdc::new(98.0, 24, 80.0, 0.05);
        let mut rng = Rng::new(11);
        let n = 20_000;
        let (mut m, mut m2) = (0.0, 0.0);
        for k in 0..n {
            let s = adc.poll((k as f64 + 0.5) / 80.0, 30.0, &mut rng);
            assert!(s.new_data);
            m += s.force_n;
            m2 += s.force_n * s.force_n;
        }
        let mean = m / n as f64;
        let sd = (m2 / n as f64 - mean * mean).sqrt();
        assert!((mean - 30.0).abs() < 2e-3);
        assert!((sd - 0.05).abs() < 0.002);
    }
}
