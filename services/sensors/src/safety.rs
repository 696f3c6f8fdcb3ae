//! The sensors' fault detection (docs/safety.md), once per published sample: a stream with
//! no usable frame for longer than its timeout (`host.safety.steering_timeout_s`: safety
//! fault; `grip_timeout_s`: warning), and E2E errors of a stream (lost + repeated + corrupt
//! + wrong sequence + undecodable) above `host.safety.e2e_max_errors_per_window` within
//! `e2e_window_s` (SteeringState: safety fault; GripForce: warning). A stream that never
//! delivered is measured from the first sample. Faults are edge-triggered and collected
//! until the shell publishes them ([`SensorsSafety::drain`]).
//!
//! Every frame the sensors read also goes through [`SensorsSafety::on_frame`] (the sensors
//! see every frame on the bus, no filter): the babbling-node detector counts the data and
//! remote frames of each id of the protocol table within `host.safety.babble_window_s`
//! (ids not in the table together, at the fastest stream's rate) and raises
//! `babble-loop-id` (SAFETY: SteeringState, MotorState, MotorCommand, the e-stops) or
//! `babble-other-id` (warning) in the frame's cycle when the count exceeds
//! `babble_rate_factor` × the id's nominal count; it ends when every id is back under its
//! bound. Error frames (SocketCAN's, or injected on the virtual bus) are decoded
//! ([`CanFrame::controller_state`]): bus-off raises `bus-off` (SAFETY) until a restart,
//! error-passive raises `error-passive` (warning) until error-active or a restart.
//!
//! Heartbeats: the newest `Heartbeat_<Node>` of the motor, steering and grip nodes
//! (0x702..0x704, decodable); a node silent for more than `host.safety.heartbeat_missed_max`
//! periods of `nodes.heartbeat_cycle_s` (300 ms in the presets) raises `node-heartbeat-lost`
//! (SAFETY, detail = the node id) at the sample's check; it ends when all three are heard.

use rig_can::{CanFrame, FrameKind};
use rig_config::RigConfig;
use rig_contract::safety::{EventWindow, FaultTracker, RateWindow, cycles_of};
use rig_contract::{Fault, FaultCode, SensorSample, ServiceId, StreamCounters};
use rig_protocol::spec::{self, MessageKind};

/// One id (or the pool of unknown ids) of the babbling-node detector.
#[derive(Debug, Clone)]
struct BabbleSlot {
    /// The id (0xFFFF_FFFF for the pool of ids not in the protocol table).
    id: u32,
    code: FaultCode,
    bound: u64,
    window: EventWindow,
    over: bool,
}

/// The pool slot's id in [`Fault::detail`] when no single id is known.
const UNKNOWN_ID: u32 = u32::MAX;

fn babble_slots(cfg: &RigConfig) -> Vec<BabbleSlot> {
    let s = &cfg.host.safety;
    let period_ns = ns(cfg.host.plant.period_s).max(1);
    let cycles = cycles_of(s.babble_window_s, cfg.host.plant.period_s);
    let window_us = cycles as f64 * period_ns as f64 * 1e-3;
    let bound =
        |cycle_us: u32| (s.babble_rate_factor * window_us / f64::from(cycle_us)).ceil() as u64;
    let mut slots: Vec<BabbleSlot> = spec::MESSAGES
        .iter()
        .map(|m| BabbleSlot {
            id: u32::from(m.id),
            code: match m.kind {
                MessageKind::SteeringState
                | MessageKind::MotorState
                | MessageKind::MotorCommand
                | MessageKind::EStop(_) => FaultCode::BabbleLoopId,
                MessageKind::GripForce | MessageKind::Heartbeat(_) => FaultCode::BabbleOtherId,
            },
            bound: bound(m.cycle_us),
            window: EventWindow::new(cycles as usize, period_ns),
            over: false,
        })
        .collect();
    let fastest = spec::MESSAGES
        .iter()
        .map(|m| m.cycle_us)
        .min()
        .unwrap_or(spec::FAST_CYCLE_US);
    slots.push(BabbleSlot {
        id: UNKNOWN_ID,
        code: FaultCode::BabbleOtherId,
        bound: bound(fastest),
        window: EventWindow::new(cycles as usize, period_ns),
        over: false,
    });
    slots
}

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
    /// When the next check would raise a stream timeout not active yet (after the last check).
    timeout_due_ns: Option<u64>,
    babble: Vec<BabbleSlot>,
    /// Newest heartbeat of the motor, steering and grip nodes (frame timestamps).
    heartbeats: [Option<u64>; 3],
    heartbeat_lost_after_ns: u64,
    out: Vec<Fault>,
}

/// The nodes whose heartbeats the sensors watch, in [`SensorsSafety::heartbeats`] order.
const WATCHED_NODES: [spec::Node; 3] = [spec::Node::Motor, spec::Node::Steering, spec::Node::Grip];

fn ns(s: f64) -> u64 {
    rig_core::secs_to_ns(s)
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
            timeout_due_ns: None,
            babble: babble_slots(cfg),
            heartbeats: [None; 3],
            heartbeat_lost_after_ns: ns(cfg.nodes.heartbeat_cycle_s)
                .saturating_mul(s.heartbeat_missed_max),
            out: Vec::with_capacity(16),
        }
    }

    fn push(&mut self, f: Option<Fault>) {
        if let Some(f) = f {
            self.out.push(f);
        }
    }

    /// The babbling-node bound of an id (frames per window), for tests and the docs.
    pub fn babble_bound(&self, id: u32) -> u64 {
        let slot = self
            .babble
            .iter()
            .position(|b| b.id == id)
            .unwrap_or(self.babble.len() - 1);
        self.babble[slot].bound
    }

    /// One frame read from the bus (any kind, any id), stamped with its receive time.
    pub fn on_frame(&mut self, f: &CanFrame) {
        match f.kind() {
            FrameKind::Data => {
                self.count_frame(f);
                self.on_heartbeat(f);
            }
            FrameKind::Remote => self.count_frame(f),
            FrameKind::Error(class) => self.on_error_frame(f, class),
        }
    }

    fn on_error_frame(&mut self, f: &CanFrame, class: u32) {
        let Some(s) = f.controller_state() else {
            return;
        };
        let t = f.timestamp_ns;
        let detail_passive = (u64::from(class) << 8) | u64::from(f.raw_data()[1]);
        // A restart (or back to error-active) ends the state; a frame saying both ends it
        // first, then starts it again.
        if s.restarted {
            let e = self
                .tracker
                .update(FaultCode::BusOff, false, t, u64::from(class), 0.0, 0.0);
            self.push(e);
        }
        if s.restarted || s.error_active {
            let e =
                self.tracker
                    .update(FaultCode::ErrorPassive, false, t, detail_passive, 0.0, 0.0);
            self.push(e);
        }
        if s.bus_off {
            let e = self
                .tracker
                .update(FaultCode::BusOff, true, t, u64::from(class), 0.0, 0.0);
            self.push(e);
        }
        if s.error_passive {
            let e = self
                .tracker
                .update(FaultCode::ErrorPassive, true, t, detail_passive, 0.0, 0.0);
            self.push(e);
        }
    }

    /// A `Heartbeat_<Node>` of a watched node (decodable: DLC 7, a known NMT state).
    fn on_heartbeat(&mut self, f: &CanFrame) {
        if f.is_extended() {
            return;
        }
        let Some(k) = WATCHED_NODES
            .iter()
            .position(|n| f.raw_id() == u32::from(spec::ids::HEARTBEAT_BASE + *n as u16))
        else {
            return;
        };
        if rig_protocol::Heartbeat::decode(f.id(), f.data()).is_ok() {
            let t = f.timestamp_ns;
            self.heartbeats[k] = Some(self.heartbeats[k].map_or(t, |h| h.max(t)));
        }
    }

    /// `node-heartbeat-lost` at `now`: a watched node's heartbeat silent for more than
    /// `heartbeat_missed_max` periods (measured from the first check for a node never
    /// heard). One fault for the three nodes: detail = the lowest id among the lost nodes
    /// at the onset, value = its silence; it ends when every node is heard again.
    fn check_heartbeats(&mut self, now: u64, first: u64) {
        let mut lost: Option<(spec::Node, u64)> = None;
        for (k, node) in WATCHED_NODES.iter().enumerate() {
            let since = self.heartbeats[k].map_or(first, |t| t.max(first));
            let age = now.saturating_sub(since);
            if age > self.heartbeat_lost_after_ns && lost.is_none() {
                lost = Some((*node, age));
            }
        }
        let (node, age) = lost.map_or((0, 0), |(n, a)| (u64::from(n as u8), a));
        let f = self.tracker.update(
            FaultCode::NodeHeartbeatLost,
            lost.is_some(),
            now,
            node,
            age as f64 * 1e-9,
            self.heartbeat_lost_after_ns as f64 * 1e-9,
        );
        self.push(f);
    }

    fn count_frame(&mut self, f: &CanFrame) {
        let id = f.raw_id();
        let last = self.babble.len() - 1;
        let i = if f.is_extended() {
            last
        } else {
            self.babble[..last]
                .iter()
                .position(|b| b.id == id)
                .unwrap_or(last)
        };
        let slot = &mut self.babble[i];
        let n = slot.window.record(f.timestamp_ns);
        if n > slot.bound && !slot.over {
            slot.over = true;
            let (code, bound) = (slot.code, slot.bound);
            let fault = self.tracker.update(
                code,
                true,
                f.timestamp_ns,
                u64::from(id),
                n as f64,
                bound as f64,
            );
            self.push(fault);
        }
    }

    /// Ends the babble faults of which no id is over its bound any more at `now`.
    fn check_babble(&mut self, now: u64) {
        let mut over = [false; 2];
        for slot in &mut self.babble {
            slot.over = slot.window.count_at(now) > slot.bound;
            over[usize::from(slot.code == FaultCode::BabbleOtherId)] |= slot.over;
        }
        for (k, code) in [FaultCode::BabbleLoopId, FaultCode::BabbleOtherId]
            .into_iter()
            .enumerate()
        {
            if !over[k] && self.tracker.is_active(code) {
                let f = self.tracker.update(code, false, now, 0, 0.0, 0.0);
                self.push(f);
            }
        }
    }

    /// Checks one sample (the one just published).
    pub fn check(&mut self, s: &SensorSample) {
        let now = s.stamp.t_ns;
        self.check_babble(now);
        let first = *self.first_ns.get_or_insert(now);
        self.check_heartbeats(now, first);
        let mut due: Option<u64> = None;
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
            let timed_out = age > timeout;
            let f = self.tracker.update(
                code,
                timed_out,
                now,
                0,
                age as f64 * 1e-9,
                timeout as f64 * 1e-9,
            );
            self.push(f);
            if !timed_out {
                // The first instant at which `age > timeout` holds if nothing new comes
                // (after `now`, since `age <= timeout` now).
                let at = since.saturating_add(timeout).saturating_add(1);
                due = Some(due.map_or(at, |d| d.min(at)));
            }
        }
        self.timeout_due_ns = due;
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

    /// The earliest time at which a [`check`](Self::check) would raise a stream timeout
    /// (`steering-timeout`, `grip-timeout`) that the last check found not active: just past
    /// the timeout after the newest usable frame that sample knew of (or after the first
    /// check, for a stream that never delivered). `None` before the first check and while
    /// both timeouts are active. The real-time loop checks then at the latest, frames or no
    /// frames, so a timeout is raised in the cycle it is due (docs/safety.md).
    pub fn timeout_due_ns(&self) -> Option<u64> {
        self.timeout_due_ns
    }

    /// Hands every fault since the last call to `sink`.
    pub fn drain(&mut self, mut sink: impl FnMut(Fault)) {
        for f in self.out.drain(..) {
            sink(f);
        }
    }
}
