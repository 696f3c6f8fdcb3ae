//! The sensors' fault detection (docs/safety.md), once per published sample: a stream with
//! no usable frame for longer than its timeout (`host.safety.steering_timeout_s`: safety
//! fault; `grip_timeout_s`: warning), and E2E errors of a stream (lost + repeated + corrupt
//! + wrong sequence + undecodable) above `host.safety.e2e_max_errors_per_window` within
//! `e2e_window_s` (SteeringState: safety fault; GripForce: warning). A stream that never
//! delivered is measured from the first sample. Faults are edge-triggered and collected
//! until the shell publishes them ([`SensorsSafety::drain`]).

use rig_config::RigConfig;
use rig_contract::safety::{FaultTracker, RateWindow, cycles_of};
use rig_contract::{Fault, FaultCode, SensorSample, ServiceId, StreamCounters};

/// The sensors' detectors.
#[derive(Debug, Clone)]
pub struct SensorsSafety {
    tracker: FaultTracker,
    steering_timeout_ns: u64,
    grip_timeout_ns: u64,
    e2e_max: u64,
    steering_e2e: RateWindow,
    grip_e2e: RateWindow,
    first_ns: Option<u64>,
    out: Vec<Fault>,
}

fn ns(s: f64) -> u64 {
    if s.is_finite() && s > 0.0 {
        (s * 1e9).round() as u64
    } else {
        0
    }
}

fn errors(c: &StreamCounters) -> u64 {
    c.lost
        .saturating_add(c.repeated)
        .saturating_add(c.corrupt)
        .saturating_add(c.wrong_sequence)
        .saturating_add(c.undecodable)
}

impl SensorsSafety {
    /// From `host.safety` (windows in cycles of `host.plant.period_s`).
    pub fn new(cfg: &RigConfig) -> Self {
        let s = &cfg.host.safety;
        let window = cycles_of(s.e2e_window_s, cfg.host.plant.period_s) as usize;
        Self {
            tracker: FaultTracker::new(ServiceId::Sensors),
            steering_timeout_ns: ns(s.steering_timeout_s),
            grip_timeout_ns: ns(s.grip_timeout_s),
            e2e_max: s.e2e_max_errors_per_window,
            steering_e2e: RateWindow::new(window),
            grip_e2e: RateWindow::new(window),
            first_ns: None,
            out: Vec::with_capacity(16),
        }
    }

    fn push(&mut self, f: Option<Fault>) {
        if let Some(f) = f {
            self.out.push(f);
        }
    }

    /// Checks one sample (the one just published).
    pub fn check(&mut self, s: &SensorSample) {
        let now = s.stamp.t_ns;
        let first = *self.first_ns.get_or_insert(now);
        for (code, rx, timeout) in [
            (
                FaultCode::SteeringTimeout,
                s.steering_rx_ns,
                self.steering_timeout_ns,
            ),
            (FaultCode::GripTimeout, s.grip_rx_ns, self.grip_timeout_ns),
        ] {
            // rx 0: no usable frame yet.
            let since = if rx == 0 { first } else { rx.max(first) };
            let age = now.saturating_sub(since);
            let f = self.tracker.update(
                code,
                age > timeout,
                now,
                0,
                age as f64 * 1e-9,
                timeout as f64 * 1e-9,
            );
            self.push(f);
        }
        let n = self.steering_e2e.push_total(errors(&s.steering));
        let f = self.tracker.update(
            FaultCode::SteeringE2eBurst,
            n > self.e2e_max,
            now,
            n,
            n as f64,
            self.e2e_max as f64,
        );
        self.push(f);
        let n = self.grip_e2e.push_total(errors(&s.grip));
        let f = self.tracker.update(
            FaultCode::GripE2eBurst,
            n > self.e2e_max,
            now,
            n,
            n as f64,
            self.e2e_max as f64,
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
