//! The 1 kHz loop's own fault detection (docs/safety.md): the physical ranges of θ_S, θ̇_S
//! and τ_T (`host.safety.{angle,rate,sensor_torque}_limit*`), checked every cycle on usable
//! sensor data, and — in real time only, lock-step runs are immune — repeated overruns
//! (`host.safety.overrun_fault_cycles` in a row) and stalls (one wake-up later than
//! `host.safety.stall_fault_after_s`: the ticker's lateness, which includes the periods it
//! skipped, [`stall_ns`]). Faults are edge-triggered and collected until the shell
//! publishes them ([`PlantSafety::drain`]).

use rig_config::RigConfig;
use rig_contract::safety::{FaultTracker, Persistence};
use rig_contract::{Fault, FaultCode, RigState, ServiceId};

/// The loop's detectors.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantSafety {
    tracker: FaultTracker,
    angle_limit_rad: f64,
    rate_limit_rad_per_s: f64,
    torque_limit_nm: f64,
    overrun_fault_cycles: u64,
    stall_fault_after_ns: u64,
    period_ns: u64,
    overruns: Persistence,
    out: Vec<Fault>,
}

impl PlantSafety {
    /// From `host.safety` and the loop's period.
    pub fn new(cfg: &RigConfig, period_ns: u64) -> Self {
        let s = &cfg.host.safety;
        let stall = s.stall_fault_after_s;
        Self {
            tracker: FaultTracker::new(ServiceId::Plant),
            angle_limit_rad: s.angle_limit_rad,
            rate_limit_rad_per_s: s.rate_limit_rad_per_s,
            torque_limit_nm: s.sensor_torque_limit_nm,
            overrun_fault_cycles: s.overrun_fault_cycles.max(1),
            stall_fault_after_ns: if stall.is_finite() && stall > 0.0 {
                rig_core::secs_to_ns(stall)
            } else {
                u64::MAX
            },
            period_ns,
            overruns: Persistence::default(),
            out: Vec::with_capacity(16),
        }
    }

    fn push(&mut self, f: Option<Fault>) {
        if let Some(f) = f {
            self.out.push(f);
        }
    }

    /// One cycle's state: range checks when the sensor data was usable (stale data is the
    /// staleness detectors' business, and holds the last value).
    pub fn check_state(&mut self, s: &RigState) {
        let t = s.stamp.t_ns;
        let usable = !s.sensors_stale;
        for (code, value, limit) in [
            (
                FaultCode::AngleRange,
                s.column_angle_rad,
                self.angle_limit_rad,
            ),
            (
                FaultCode::RateRange,
                s.column_rate_rad_per_s,
                self.rate_limit_rad_per_s,
            ),
            (
                FaultCode::TorqueRange,
                s.sensor_torque_nm,
                self.torque_limit_nm,
            ),
        ] {
            // NaN never passes.
            let bad = usable && (value.is_nan() || value.abs() > limit);
            let f = self.tracker.update(code, bad, t, s.stamp.seq, value, limit);
            self.push(f);
        }
    }

    /// One real-time cycle's timing at `t_ns`: wake-up lateness, compute time, periods
    /// skipped before this wake-up, as the ticker reports them (`rig_core::Tick`: the
    /// lateness is measured from the deadline that was missed first, so it already holds the
    /// skipped periods, `skipped = ⌊lateness / period⌋`). The stall is the lateness
    /// ([`stall_ns`]); `loop-stall` is raised when it exceeds `stall_fault_after_s` (detail =
    /// the skipped periods, value = the stall, s). Never called in lock-step.
    pub fn check_timing(&mut self, t_ns: u64, lateness_ns: u64, compute_ns: u64, skipped: u64) {
        let run = self.overruns.update(compute_ns > self.period_ns);
        let f = self.tracker.update(
            FaultCode::LoopOverrun,
            run >= self.overrun_fault_cycles,
            t_ns,
            run,
            compute_ns as f64 * 1e-9,
            self.period_ns as f64 * 1e-9,
        );
        self.push(f);
        let late = stall_ns(lateness_ns, skipped, self.period_ns);
        let f = self.tracker.update(
            FaultCode::LoopStall,
            late > self.stall_fault_after_ns,
            t_ns,
            skipped,
            late as f64 * 1e-9,
            self.stall_fault_after_ns as f64 * 1e-9,
        );
        self.push(f);
    }

    /// One cycle's impedance check: `violation` is [`crate::impedance_violation`]
    /// of the fresh command (`None`: in bounds, or no fresh command). `impedance-range`
    /// (SAFETY) while it is `Some`; detail = the bits, value = the gain, limit = the bound.
    pub fn check_impedance(&mut self, t_ns: u64, violation: Option<(u64, f64, f64)>) {
        let (bits, value, limit) = violation.unwrap_or((0, 0.0, 0.0));
        let f = self.tracker.update(
            FaultCode::ImpedanceRange,
            violation.is_some(),
            t_ns,
            bits,
            value,
            limit,
        );
        self.push(f);
    }

    /// Hands every fault since the last call to `sink`.
    pub fn drain(&mut self, mut sink: impl FnMut(Fault)) {
        for f in self.out.drain(..) {
            sink(f);
        }
    }
}

/// How long a wake-up stalled, ns, from the ticker's lateness and skipped periods.
///
/// The ticker's lateness already includes the skipped periods (`skipped = ⌊lateness /
/// period⌋`, `rig_core::Ticker::wait`): then the stall is the lateness, and the skipped
/// periods are not added again (adding them counted every stall twice and tripped the
/// stall bound at half of it). A caller that passes the lateness past the last skipped
/// deadline instead (less than the skipped periods) has them added.
pub fn stall_ns(lateness_ns: u64, skipped: u64, period_ns: u64) -> u64 {
    let skipped_ns = skipped.saturating_mul(period_ns);
    if lateness_ns >= skipped_ns {
        lateness_ns
    } else {
        skipped_ns.saturating_add(lateness_ns)
    }
}
