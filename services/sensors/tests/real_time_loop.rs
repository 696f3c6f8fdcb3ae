//! The sensors' real-time loop ([`RealTimeLoop`]) on simulated time: the bus traffic of a
//! running rig (SteeringState, MotorState and MotorCommand at 1 kHz, GripForce at 80 Hz,
//! heartbeats) fed wake-up by wake-up as the shell's `recv_timeout(rt.wait(now))` would
//! deliver it. Every frame of another id wakes the loop, so a loop that published and
//! checked only on SteeringState frames or on a receive timeout never raised
//! `steering-timeout` while SteeringState frames were missing (docs/safety.md, the row
//! "SteeringState missing or stale"). Deterministic: the instants are exact.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] fns

use rig_can::CanFrame;
use rig_config::RigConfig;
use rig_contract::{Fault, FaultCode, SensorSample, ServiceId};
use rig_protocol::{AliveCounter, GripForce, GripStatus, SteeringState, SteeringStatus};
use rig_sensors::process::RealTimeLoop;

const MS: u64 = 1_000_000;
const US: u64 = 1_000;
const MOTOR_STATE: u16 = 0x182;
const MOTOR_COMMAND: u16 = 0x202;
const HEARTBEATS: [u16; 4] = [0x701, 0x702, 0x703, 0x704];

fn cfg() -> RigConfig {
    RigConfig::preset("seed-ch2-assistive").unwrap()
}

fn ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}

fn steering(k: u64, t_ns: u64) -> CanFrame {
    let s = SteeringState {
        encoder_count: k as i32,
        torque_nm: 0.5,
        status: SteeringStatus::default(),
    };
    let raw = s.encode(AliveCounter::wrapping((k % 15) as u8));
    CanFrame::standard(raw.raw_id(), raw.payload())
        .unwrap()
        .with_timestamp(t_ns)
}

fn grip(k: u64, t_ns: u64) -> CanFrame {
    let g = GripForce {
        raw_count: 1000,
        force_n: 10.0,
        status: GripStatus::default(),
    };
    let raw = g.encode(AliveCounter::wrapping((k % 15) as u8));
    CanFrame::standard(raw.raw_id(), raw.payload())
        .unwrap()
        .with_timestamp(t_ns)
}

fn other(id: u16, t_ns: u64) -> CanFrame {
    CanFrame::standard(id, &[0; 8])
        .unwrap()
        .with_timestamp(t_ns)
}

/// A rig's traffic from 0 to `until_ns`, sorted by timestamp: per 1 ms cycle k ≥ 1 a
/// SteeringState at k ms + 100 µs when `steering_in(k)`, a MotorState at k ms + 300 µs and
/// a MotorCommand at k ms + 600 µs; a GripForce every 12.5 ms (from 50 µs); the four
/// heartbeats every 100 ms.
fn traffic(until_ns: u64, steering_in: impl Fn(u64) -> bool) -> Vec<CanFrame> {
    let mut v = Vec::new();
    for k in 1..until_ns / MS {
        let t = k * MS;
        if steering_in(k) {
            v.push(steering(k, t + 100 * US));
        }
        v.push(other(MOTOR_STATE, t + 300 * US));
        v.push(other(MOTOR_COMMAND, t + 600 * US));
        if k % 100 == 0 {
            for (i, id) in HEARTBEATS.into_iter().enumerate() {
                // A valid heartbeat (DLC 7, Operational): the sensors watch them.
                let hb = CanFrame::standard(id, &[5, 0, 0, 0, 0, 0, 0]).unwrap();
                v.push(hb.with_timestamp(t + 700 * US + i as u64 * 10 * US));
            }
        }
    }
    let mut t = 50 * US;
    let mut k = 0;
    while t < until_ns {
        v.push(grip(k, t));
        t += 12_500 * US;
        k += 1;
    }
    v.sort_by_key(|f| f.timestamp_ns);
    v
}

/// What the loop published and raised.
struct Run {
    samples: Vec<SensorSample>,
    faults: Vec<Fault>,
    wakeups: u64,
}

/// Runs the loop from 0 to `until_ns` as the shell does: wait at most `rt.wait(now)` for
/// the next frame; a frame that arrives within the wait wakes it at its timestamp, else the
/// wait runs out.
fn run(frames: &[CanFrame], until_ns: u64) -> Run {
    let mut rt = RealTimeLoop::new(&cfg(), 0);
    let mut now = 0u64;
    let mut next = 0usize;
    let mut out = Run {
        samples: Vec::new(),
        faults: Vec::new(),
        wakeups: 0,
    };
    loop {
        let wake_at = now + u64::try_from(rt.wait(now).as_nanos()).unwrap();
        assert_eq!(wake_at, rt.deadline_ns().max(now));
        let frame = match frames.get(next) {
            Some(f) if f.timestamp_ns <= wake_at => {
                next += 1;
                now = now.max(f.timestamp_ns);
                Some(*f)
            }
            _ => {
                now = wake_at;
                None
            }
        };
        if now > until_ns {
            return out;
        }
        out.wakeups += 1;
        if let Some(s) = rt.on_wake(frame.as_ref(), now) {
            assert_eq!(s.stamp.t_ns, now);
            out.samples.push(s);
            rt.drain_faults(|f| out.faults.push(f));
        }
    }
}

fn steering_timeouts(faults: &[Fault]) -> Vec<&Fault> {
    faults
        .iter()
        .filter(|f| f.fault_code() == Some(FaultCode::SteeringTimeout))
        .collect()
}

#[test]
fn missing_steering_frames_among_other_1khz_frames_raise_steering_timeout_when_it_is_due() {
    let c = cfg();
    let stale = ns(c.host.sensors.steering_stale_after_s);
    let timeout = ns(c.host.safety.steering_timeout_s);
    // SteeringState frames are dropped for cycles 501..=799; everything else flows.
    let (last_k, resume_k) = (500, 800);
    let until = 1_000 * MS;
    let frames = traffic(until, |k| !(last_k + 1..resume_k).contains(&k));
    let r = run(&frames, until);
    let last_rx = last_k * MS + 100 * US;
    let resumed_rx = resume_k * MS + 100 * US;
    // The other frames woke the loop all the time (at least twice per cycle).
    assert!(r.wakeups > 2 * 1_000, "{} wake-ups", r.wakeups);

    // While SteeringState frames flow, exactly one sample per frame, at its arrival, fresh.
    let steering_rx: Vec<u64> = frames
        .iter()
        .filter(|f| f.raw_id() == u32::from(SteeringState::SPEC.id))
        .map(|f| f.timestamp_ns)
        .collect();
    let published = |from: u64, to: u64| -> Vec<&SensorSample> {
        r.samples
            .iter()
            .filter(|s| (from..=to).contains(&s.stamp.t_ns))
            .collect()
    };
    let flowing: Vec<u64> = published(0, last_rx).iter().map(|s| s.stamp.t_ns).collect();
    let expected: Vec<u64> = steering_rx
        .iter()
        .copied()
        .filter(|&t| t <= last_rx)
        .collect();
    assert_eq!(flowing, expected, "one sample per SteeringState frame");
    for s in published(0, last_rx) {
        assert!(
            !s.steering_stale && s.steering_rx_ns == s.stamp.t_ns,
            "{s:?}"
        );
    }

    // During the drop: a sample at least every staleness bound (+1 ns), each one stale, and
    // no more of them than that.
    let dropped = published(last_rx + 1, resumed_rx - 1);
    assert!(!dropped.is_empty());
    let mut prev = last_rx;
    for s in &dropped {
        assert!(s.steering_stale, "{s:?}");
        assert_eq!(s.steering_rx_ns, last_rx);
        let gap = s.stamp.t_ns - prev;
        assert!(gap >= 1 && gap <= stale + 1, "gap {gap} ns before {s:?}");
        prev = s.stamp.t_ns;
    }
    assert!(resumed_rx - prev <= stale + 1);
    assert!(dropped.len() as u64 <= (resumed_rx - last_rx) / stale + 2);
    // The first one is due one staleness bound after the last frame's sample.
    assert_eq!(dropped[0].stamp.t_ns, last_rx + stale + 1);

    // steering-timeout: raised at the instant the timeout is exceeded (11th cycle), by the
    // sensors, as a safety fault; ended by the first frame after the drop.
    let events = steering_timeouts(&r.faults);
    assert_eq!(events.len(), 2, "{events:?}");
    let (onset, end) = (events[0], events[1]);
    assert!(onset.is_safety_onset(), "{onset:?}");
    assert_eq!(onset.source_service(), Some(ServiceId::Sensors));
    assert_eq!(onset.stamp.t_ns, last_rx + timeout + 1, "{onset:?}");
    assert!(onset.value > onset.limit, "{onset:?}");
    assert!(!end.active, "{end:?}");
    assert_eq!(end.stamp.t_ns, resumed_rx, "{end:?}");
    // Nothing else was raised (no grip timeout, E2E burst or babble).
    assert_eq!(r.faults.len(), 2, "{:?}", r.faults);

    // After the drop: one sample per frame again.
    let after: Vec<u64> = published(resumed_rx, until)
        .iter()
        .map(|s| s.stamp.t_ns)
        .collect();
    let expected: Vec<u64> = steering_rx
        .iter()
        .copied()
        .filter(|&t| t >= resumed_rx)
        .collect();
    assert_eq!(after, expected);
}

#[test]
fn a_bus_without_steering_frames_gets_stale_samples_and_the_timeout_when_it_is_due() {
    let c = cfg();
    let stale = ns(c.host.sensors.steering_stale_after_s);
    let timeout = ns(c.host.safety.steering_timeout_s);
    // Only MotorState and MotorCommand frames (and grip): no SteeringState at all.
    let until = 100 * MS;
    let frames = traffic(until, |_| false);
    let r = run(&frames, until);
    // The first sample comes at the first deadline (the stream is measured from it).
    let first = r.samples[0].stamp.t_ns;
    assert_eq!(first, stale + 1);
    for w in r.samples.windows(2) {
        let gap = w[1].stamp.t_ns - w[0].stamp.t_ns;
        assert!(gap >= 1 && gap <= stale + 1, "{gap}");
    }
    assert!(
        r.samples
            .iter()
            .all(|s| s.steering_stale && s.steering_rx_ns == 0)
    );
    let events = steering_timeouts(&r.faults);
    assert_eq!(events.len(), 1, "{events:?}");
    assert!(events[0].is_safety_onset());
    assert_eq!(events[0].stamp.t_ns, first + timeout + 1);
}

#[test]
fn a_silent_bus_still_gets_a_sample_every_staleness_bound_and_the_timeout() {
    let c = cfg();
    let stale = ns(c.host.sensors.steering_stale_after_s);
    let timeout = ns(c.host.safety.steering_timeout_s);
    let grip_timeout = ns(c.host.safety.grip_timeout_s);
    let until = 300 * MS;
    let r = run(&[], until);
    let first = r.samples[0].stamp.t_ns;
    assert_eq!(first, stale + 1);
    let onset = steering_timeouts(&r.faults)[0];
    assert_eq!(onset.stamp.t_ns, first + timeout + 1);
    // The grip stream's timeout is due too, at its own instant.
    let grip = r
        .faults
        .iter()
        .find(|f| f.fault_code() == Some(FaultCode::GripTimeout))
        .expect("grip-timeout");
    assert!(grip.active);
    assert_eq!(grip.stamp.t_ns, first + grip_timeout + 1);
    // Between them, no more samples than one per staleness bound (plus the due instants).
    assert!(
        r.samples.len() as u64 <= until / stale + 2,
        "{}",
        r.samples.len()
    );
}
