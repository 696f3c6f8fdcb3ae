//! The `sensors` service's step functions: the steering node's `SteeringState` (0x183) and
//! the grip node's `GripForce` (0x184) CAN frames in, the [`SensorSample`] message out.
//!
//! Pure: no IPC, no clock, no allocation per step. The process shell feeds every received
//! frame to [`Sensors::on_frame`] and, once per cycle, publishes [`Sensors::sample`] taken at
//! the cycle's time.
//!
//! Per stream (steering, grip) the service keeps one E2E [`Checker`]
//! (`max_delta = host.sensors.max_counter_delta`), the latest *usable* value (E2E verdict
//! `Initial` / `Ok` / `OkLost` and decodable) with the receive timestamp of its frame, and
//! [`StreamCounters`]. Timestamps (`CanFrame::timestamp_ns`, `now_ns`) are all ns of the
//! one clock the bus stamps frames with (CLOCK_MONOTONIC, or simulated time in lock-step).
//!
//! ```
//! use rig_config::RigConfig;
//! use rig_protocol::{CounterGen, SteeringState};
//! use rig_sensors::Sensors;
//!
//! let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
//! let mut sensors = Sensors::new(&cfg);
//! let raw = SteeringState { encoder_count: 4096, ..Default::default() }.encode(CounterGen::new().tick());
//! let frame = rig_can::CanFrame::standard(raw.raw_id(), raw.payload()).unwrap().with_timestamp(1_000_000);
//! sensors.on_frame(&frame);
//! let s = sensors.sample(1_500_000);
//! assert!((s.column_angle_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12); // a quarter turn
//! assert!(!s.steering_stale);
//! assert!(s.grip_stale); // no GripForce frame yet
//! ```

/// The process shell (the service binary).
pub mod cycle;
pub mod process;
/// Fault detection on the published samples.
pub mod safety;

use rig_can::{CanFrame, FrameKind};
use rig_config::RigConfig;
use rig_contract::{SensorSample, Stamp, StreamCounters};
use rig_core::secs_to_ns;
use rig_protocol::{
    AliveCounter, Checker, DecodeError, GripForce, GripStatus, SteeringState, SteeringStatus,
    Verdict,
};

/// The counters of both input streams (what [`Sensors::counts`] returns).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SensorCounts {
    /// The SteeringState (0x183) stream.
    pub steering: StreamCounters,
    /// The GripForce (0x184) stream.
    pub grip: StreamCounters,
}

/// The sensors service's state: one receiver per stream.
///
/// Counting, per stream (every frame with the stream's 11-bit id, data kind, is counted in
/// exactly one of `ok`, `repeated`, `corrupt`, `wrong_sequence`, `undecodable`):
///
/// | E2E verdict | counter | value used |
/// |---|---|---|
/// | `Initial`, `Ok` (and decodes) | `ok` | yes |
/// | `OkLost(n)` (and decodes) | `ok`, and `lost += n` | yes |
/// | usable but does not decode (DLC, range, reserved value) | `undecodable` (`lost += n` still) | no |
/// | `Repeated` | `repeated` | no |
/// | `CrcError`, `WrongId` | `corrupt` | no |
/// | `WrongSequence` | `wrong_sequence` | no |
///
/// Resynchronisation: when a stream has been *silent* — no CRC-good frame at all — for longer
/// than its staleness bound (measured between frame timestamps), its checker is reset before
/// the next frame is checked, so that frame counts as a fresh start (`ok`) rather than a
/// `wrong_sequence` (docs/can-protocol.md, "Timeout / no data is the caller's"). Frames lost
/// during such a silence are not in `lost` (the 4-bit counter cannot tell how many there
/// were); the silence shows as staleness instead. A sender stuck repeating one frame is not
/// silent: it stays `repeated` and the stream goes stale.
///
/// Frames with any other id, extended ids, remote and error frames are ignored (not counted).
#[derive(Debug, Clone)]
pub struct Sensors {
    steering: Stream<SteeringState>,
    grip: Stream<GripForce>,
    counts_per_rev: u64,
}

impl Sensors {
    /// From the rig's configuration: `host.sensors` (staleness bounds, `max_counter_delta`,
    /// clamped to 1..=14 by the checker) and `sensors.encoder_pulses_per_rev` ×
    /// `sensors.encoder_edges_per_pulse` (counts per column revolution).
    pub fn new(cfg: &RigConfig) -> Self {
        let s = &cfg.host.sensors;
        let max_delta = u8::try_from(s.max_counter_delta.clamp(1, 14)).unwrap_or(14);
        Self {
            steering: Stream::new(
                Checker::new(SteeringState::SPEC.id, max_delta),
                secs_to_ns(s.steering_stale_after_s),
            ),
            grip: Stream::new(
                Checker::new(GripForce::SPEC.id, max_delta),
                secs_to_ns(s.grip_stale_after_s),
            ),
            counts_per_rev: cfg
                .sensors
                .encoder_pulses_per_rev
                .saturating_mul(cfg.sensors.encoder_edges_per_pulse),
        }
    }

    /// Handles one received frame: SteeringState (0x183) and GripForce (0x184) data frames
    /// with standard ids are E2E-checked, decoded and, if usable, kept as the stream's latest
    /// value with `frame.timestamp_ns` as its receive time; the verdict is counted (see
    /// [`Sensors`]). Every other frame is ignored. Never panics, whatever the frame holds.
    pub fn on_frame(&mut self, frame: &CanFrame) {
        if frame.is_extended() || frame.kind() != FrameKind::Data {
            return;
        }
        let id = frame.raw_id();
        if id == u32::from(SteeringState::SPEC.id) {
            self.steering
                .on_frame(frame, |f| SteeringState::decode(f.id(), f.data()));
        } else if id == u32::from(GripForce::SPEC.id) {
            self.grip
                .on_frame(frame, |f| GripForce::decode(f.id(), f.data()));
        }
    }

    /// The message to publish at `now_ns`:
    ///
    /// * `stamp.t_ns = now_ns`; `stamp.seq` is left 0 (the IPC writer numbers the messages).
    /// * The latest usable value of each stream, also when it is stale (the stale flags say
    ///   so); zeros before the first usable frame. `steering_rx_ns` / `grip_rx_ns`: the
    ///   timestamp of the frame the value came from, 0 before the first one.
    /// * `column_angle_rad = encoder_count · 2π / counts_per_rev` (0 if counts_per_rev is 0).
    /// * `steering_stale`: no usable SteeringState yet, or
    ///   `now_ns − steering_rx_ns > host.sensors.steering_stale_after_s` (a frame stamped
    ///   after `now_ns` counts as fresh); `grip_stale` likewise with `grip_stale_after_s`.
    /// * Status bits: [`steering_status_bits`], [`grip_status_bits`].
    /// * The counters of both streams.
    #[must_use]
    pub fn sample(&self, now_ns: u64) -> SensorSample {
        let (steering, steering_rx_ns) = self.steering.latest.unwrap_or_default();
        let (grip, grip_rx_ns) = self.grip.latest.unwrap_or_default();
        SensorSample {
            stamp: Stamp {
                seq: 0,
                t_ns: now_ns,
            },
            steering_rx_ns,
            column_angle_rad: self.angle_rad(steering.encoder_count),
            encoder_count: i64::from(steering.encoder_count),
            sensor_torque_nm: steering.torque_nm,
            steering_status_bits: steering_status_bits(&steering.status),
            steering_stale: self.steering.is_stale(now_ns),
            grip_status_bits: grip_status_bits(&grip.status),
            grip_stale: self.grip.is_stale(now_ns),
            reserved: [0; 4],
            grip_rx_ns,
            grip_force_n: grip.force_n,
            grip_raw_count: i64::from(grip.raw_count),
            steering: self.steering.counters,
            grip: self.grip.counters,
        }
    }

    /// The counters of both streams (the same as in [`Sensors::sample`]).
    pub fn counts(&self) -> SensorCounts {
        SensorCounts {
            steering: self.steering.counters,
            grip: self.grip.counters,
        }
    }

    /// The latest usable SteeringState and its frame's timestamp, if any.
    pub fn latest_steering(&self) -> Option<(SteeringState, u64)> {
        self.steering.latest
    }

    /// The latest usable GripForce and its frame's timestamp, if any.
    pub fn latest_grip(&self) -> Option<(GripForce, u64)> {
        self.grip.latest
    }

    /// Encoder counts per column revolution (`encoder_pulses_per_rev × encoder_edges_per_pulse`).
    pub fn counts_per_rev(&self) -> u64 {
        self.counts_per_rev
    }

    fn angle_rad(&self, count: i32) -> f64 {
        if self.counts_per_rev == 0 {
            return 0.0;
        }
        f64::from(count) * std::f64::consts::TAU / self.counts_per_rev as f64
    }
}

/// SteeringStatus → `SensorSample::steering_status_bits`: bit 0 encoder fault, bit 1 torque
/// fault, bit 2 torque over range, bit 3 not homed (the order of the struct and of the
/// frame's bits 12..15).
pub fn steering_status_bits(s: &SteeringStatus) -> u8 {
    u8::from(s.encoder_fault)
        | u8::from(s.torque_fault) << 1
        | u8::from(s.torque_overrange) << 2
        | u8::from(s.not_homed) << 3
}

/// The inverse of [`steering_status_bits`] (bits 4..7 are ignored).
pub fn steering_status_from_bits(bits: u8) -> SteeringStatus {
    SteeringStatus {
        encoder_fault: bits & 1 != 0,
        torque_fault: bits & 1 << 1 != 0,
        torque_overrange: bits & 1 << 2 != 0,
        not_homed: bits & 1 << 3 != 0,
    }
}

/// GripStatus → `SensorSample::grip_status_bits`: bit 0 sample stale, bit 1 ADC saturated,
/// bit 2 not tared, bit 3 sensor fault (the order of the struct and of the frame's bits
/// 12..15).
pub fn grip_status_bits(s: &GripStatus) -> u8 {
    u8::from(s.sample_stale)
        | u8::from(s.adc_saturated) << 1
        | u8::from(s.not_tared) << 2
        | u8::from(s.sensor_fault) << 3
}

/// The inverse of [`grip_status_bits`] (bits 4..7 are ignored).
pub fn grip_status_from_bits(bits: u8) -> GripStatus {
    GripStatus {
        sample_stale: bits & 1 != 0,
        adc_saturated: bits & 1 << 1 != 0,
        not_tared: bits & 1 << 2 != 0,
        sensor_fault: bits & 1 << 3 != 0,
    }
}

/// One E2E-protected input stream.
#[derive(Debug, Clone)]
struct Stream<T> {
    checker: Checker,
    stale_after_ns: u64,
    /// The latest usable value and its frame's timestamp.
    latest: Option<(T, u64)>,
    /// Timestamp of the last CRC-good frame (the checker's sequence reference).
    last_heard_ns: Option<u64>,
    counters: StreamCounters,
}

impl<T: Copy> Stream<T> {
    fn new(checker: Checker, stale_after_ns: u64) -> Self {
        Self {
            checker,
            stale_after_ns,
            latest: None,
            last_heard_ns: None,
            counters: StreamCounters::default(),
        }
    }

    fn on_frame(
        &mut self,
        frame: &CanFrame,
        decode: impl FnOnce(&CanFrame) -> Result<(T, AliveCounter), DecodeError>,
    ) {
        let t = frame.timestamp_ns;
        if self
            .last_heard_ns
            .is_some_and(|heard| t.saturating_sub(heard) > self.stale_after_ns)
        {
            self.checker.reset();
        }
        let c = &mut self.counters;
        match self.checker.check(frame.data()) {
            Verdict::CrcError | Verdict::WrongId { .. } => {
                c.corrupt = c.corrupt.saturating_add(1);
                return;
            }
            Verdict::Repeated => c.repeated = c.repeated.saturating_add(1),
            Verdict::WrongSequence => c.wrong_sequence = c.wrong_sequence.saturating_add(1),
            v @ (Verdict::Initial | Verdict::Ok | Verdict::OkLost(_)) => {
                if let Verdict::OkLost(n) = v {
                    c.lost = c.lost.saturating_add(u64::from(n));
                }
                match decode(frame) {
                    Ok((value, _counter)) => {
                        c.ok = c.ok.saturating_add(1);
                        self.latest = Some((value, t));
                    }
                    Err(_) => c.undecodable = c.undecodable.saturating_add(1),
                }
            }
        }
        self.last_heard_ns = Some(self.last_heard_ns.map_or(t, |h| h.max(t)));
    }

    fn is_stale(&self, now_ns: u64) -> bool {
        match self.latest {
            None => true,
            Some((_, rx)) => now_ns.saturating_sub(rx) > self.stale_after_ns,
        }
    }
}
