#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Lock-step tests of the motor node's side of the safety logic (docs/safety.md, the rows
//! "forged commands", "node rejections", "lost heartbeats"): the host's latch keeps the node
//! latched with EStop_Host frames, the node's rejections are counted on the host, the host
//! sends Heartbeat_Host and watches the nodes' heartbeats, the node needs the host's.

use std::sync::{Arc, Mutex};

use rig_can::CanFrame;
use rig_config::{RigConfig, Scenario};
use rig_contract::{
    Fault, FaultCode, SafetyCommand, SafetyCommandCode, ServiceId, Severity, Stamp,
};
use rig_protocol::{
    AliveCounter, EStop, EStopReason, Heartbeat, MotorCommand, MotorMode, NmtState,
};
use rig_runner::InProcessRig;

const ESTOP_HOST: u32 = 0x001;
const MOTOR_COMMAND: u32 = 0x202;
const HEARTBEAT_HOST: u32 = 0x701;

fn rig(tweak: impl FnOnce(&mut RigConfig)) -> InProcessRig {
    let s = Scenario::shipped("uncooperative-assistive").unwrap();
    let mut cfg = s.rig_config(&s.name).unwrap();
    tweak(&mut cfg);
    cfg.check("test").unwrap();
    InProcessRig::with_config(cfg, &s).unwrap()
}

fn run(r: &mut InProcessRig, steps: u64) {
    for _ in 0..steps {
        r.step();
    }
}

fn command(code: SafetyCommandCode, t: u64) -> SafetyCommand {
    SafetyCommand {
        stamp: Stamp { seq: 0, t_ns: t },
        command: code as u8,
        reserved: [0; 7],
        requester_pid: 4242,
    }
}

fn onsets(r: &InProcessRig, code: FaultCode) -> Vec<(u64, Fault)> {
    r.faults()
        .iter()
        .filter(|(_, f)| f.code == code as u8 && f.active)
        .copied()
        .collect()
}

fn ends(r: &InProcessRig, code: FaultCode) -> Vec<(u64, Fault)> {
    r.faults()
        .iter()
        .filter(|(_, f)| f.code == code as u8 && !f.active)
        .copied()
        .collect()
}

/// Every frame the host sent, with the step it was sent in (the command tap records them and,
/// with `drop`, removes the ids in it from the bus).
type Sent = Arc<Mutex<Vec<(u64, CanFrame)>>>;

fn record_host_frames(
    r: &mut InProcessRig,
    drop: impl Fn(u64, u32) -> bool + Send + 'static,
) -> Sent {
    let sent: Sent = Arc::default();
    let s = Arc::clone(&sent);
    r.set_command_tap(Box::new(move |step, frames| {
        let mut s = s.lock().unwrap();
        s.extend(frames.iter().map(|f| (step, *f)));
        frames.retain(|f| !drop(step, f.raw_id()));
    }));
    sent
}

/// The alive counter of a protected frame (byte 1, bits 0..3).
fn counter(f: &CanFrame) -> u8 {
    f.data()[1] & 0x0f
}

/// A forged MotorCommand with a correct CRC and the counter after the host's newest one
/// (sniffed from the bus): the node accepts it, and rejects the host's next frame as repeated.
fn forged(host_counter: u8, mode: MotorMode, duty: f64, t: u64) -> CanFrame {
    let raw = MotorCommand { mode, duty }.encode(AliveCounter::wrapping(host_counter + 1));
    CanFrame::standard(raw.raw_id(), raw.payload())
        .unwrap()
        .with_timestamp(t)
}

/// Forges for `steps` steps: a ClearFaults every 20 steps, Duty 0.3 otherwise (the attack of
/// issue #11: duty 0.30 and θ_S moving while `rig status` said latched). Returns the largest
/// |θ_S| change and the largest |duty| the bridge applied meanwhile.
fn forge(r: &mut InProcessRig, sent: &Sent, steps: u64) -> (Vec<f64>, f64) {
    let mut theta = Vec::new();
    let mut duty = 0.0f64;
    for k in 0..steps {
        let host = sent
            .lock()
            .unwrap()
            .iter()
            .rev()
            .find(|(_, f)| f.raw_id() == MOTOR_COMMAND)
            .map(|(_, f)| counter(f))
            .unwrap();
        let mode = if k % 20 == 0 {
            MotorMode::ClearFaults
        } else {
            MotorMode::Duty
        };
        let t = r.time_ns();
        r.inject_frame(forged(host, mode, 0.3, t));
        let rec = r.step();
        theta.push(rec.truth.plant.state.column_angle_rad);
        duty = duty.max(rec.truth.bridge.duty().abs());
    }
    (theta, duty)
}

#[test]
fn a_forged_second_sender_cannot_drive_the_node_while_the_host_is_latched() {
    let mut r = rig(|_| {});
    let sent = record_host_frames(&mut r, |_, _| false);
    run(&mut r, 1_000);
    r.safety_command(command(SafetyCommandCode::EStop, 1));
    r.step();
    assert!(r.motor_driver().latched().is_some());
    run(&mut r, 20);
    let (theta, duty) = forge(&mut r, &sent, 1_000);
    assert_eq!(duty, 0.0, "the node applied the forged duty");
    // θ_S is the driver's doing alone: bit for bit the run without the forger.
    let mut reference = rig(|_| {});
    run(&mut reference, 1_000);
    reference.safety_command(command(SafetyCommandCode::EStop, 1));
    run(&mut reference, 21);
    let untouched: Vec<f64> = (0..1_000)
        .map(|_| reference.step().truth.plant.state.column_angle_rad)
        .collect();
    assert!(theta == untouched, "the forger moved θ_S");
    assert!(r.hardware().motor_node().estop_latched());
    assert!(r.motor_driver().latched().is_some());
    // The host kept the node latched: EStop_Host every 10 ms from the latch's cycle,
    // Reason SupervisorCommand (the cause: rig estop).
    let estops: Vec<(u64, CanFrame)> = sent
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, f)| f.raw_id() == ESTOP_HOST)
        .copied()
        .collect();
    assert_eq!(estops[0].0, 1_000);
    for w in estops.windows(2) {
        assert_eq!(w[1].0 - w[0].0, 10, "EStop_Host every 10 ms");
    }
    let (e, _) = EStop::decode(estops[0].1.id(), estops[0].1.data()).unwrap();
    assert_eq!((e.reason, e.detail), (EStopReason::SupervisorCommand, 0));
    // The forger's frames were rejected or outvoted the host's: the node reported it, and
    // the host counted it (SafetyState) and warned.
    let (_, state) = *r.safety_states().last().unwrap();
    assert!(state.latched && state.node_estop_latched);
    assert!(state.node_sequence_error_reports > 100, "{state:?}");
    assert!(state.node_errors_this_run > 100, "{state:?}");
    assert!(state.estop_frames_sent >= 100, "{state:?}");
    let w = onsets(&r, FaultCode::NodeRejections);
    assert_eq!(w.len(), 1, "{w:?}");
    assert_eq!(w[0].1.severity, Severity::Warning as u8);
    assert_eq!(w[0].1.source, ServiceId::MotorDriver as u8);
}

#[test]
fn a_node_that_drives_while_the_host_commands_disabled_is_a_motor_node_mismatch() {
    for cycles in [3u64, 6] {
        // A broken e-stop path (every EStop_Host dropped) and a forger: the node obeys the
        // forger; the host sees the node's duty against its own Disabled.
        let mut r = rig(|c| c.host.safety.node_mismatch_cycles = cycles);
        let sent = record_host_frames(&mut r, |_, id| id == ESTOP_HOST);
        run(&mut r, 1_000);
        r.safety_command(command(SafetyCommandCode::EStop, 1));
        run(&mut r, 200);
        // The forger's first frame is a ClearFaults (no e-stop frame ever reached the node).
        let mut first_duty = None;
        let host = |sent: &Sent| {
            sent.lock()
                .unwrap()
                .iter()
                .rev()
                .find(|(_, f)| f.raw_id() == MOTOR_COMMAND)
                .map(|(_, f)| counter(f))
                .unwrap()
        };
        for k in 0..100u64 {
            let mode = if k == 0 {
                MotorMode::ClearFaults
            } else {
                MotorMode::Duty
            };
            let t = r.time_ns();
            r.inject_frame(forged(host(&sent), mode, 0.3, t));
            let step = t / 1_000_000;
            let rec = r.step();
            if rec.truth.bridge.duty() != 0.0 {
                first_duty.get_or_insert(step);
            }
        }
        let first_duty = first_duty.expect("the forger never drove the node");
        let m = onsets(&r, FaultCode::MotorNodeMismatch);
        assert_eq!(m.len(), 1, "{:?}", r.faults());
        let (at, f) = m[0];
        // The node's MotorState of the cycle it applies the duty shows it; the fault after
        // `cycles` + 1 such cycles in a row.
        assert_eq!(at, first_duty + cycles, "cycles = {cycles}");
        assert_eq!(f.severity, Severity::Safety as u8);
        assert_eq!(f.detail, MotorMode::Duty as u64);
        assert!(f.value != 0.0);
        assert_eq!(f.limit, cycles as f64);
    }
}

#[test]
fn heartbeat_host_is_on_the_bus_every_100_ms_after_the_command() {
    let mut r = rig(|_| {});
    let sent = record_host_frames(&mut r, |_, _| false);
    run(&mut r, 1_001);
    let sent = sent.lock().unwrap();
    let hb: Vec<(u64, Heartbeat)> = sent
        .iter()
        .filter(|(_, f)| f.raw_id() == HEARTBEAT_HOST)
        .map(|(k, f)| (*k, Heartbeat::decode(f.id(), f.data()).unwrap()))
        .collect();
    assert_eq!(hb.len(), 11);
    for (i, (k, h)) in hb.iter().enumerate() {
        assert_eq!(*k, 100 * i as u64);
        assert_eq!(h.state, NmtState::Operational);
        assert_eq!(u64::from(h.uptime_ms), 100 * i as u64);
    }
    // Bus order within a step: the command first, then the heartbeat.
    let step0: Vec<u32> = sent
        .iter()
        .filter(|(k, _)| *k == 0)
        .map(|(_, f)| f.raw_id())
        .collect();
    assert_eq!(step0, vec![MOTOR_COMMAND, HEARTBEAT_HOST]);
    assert!(r.hardware().motor_node().operational());
    assert_eq!(r.motor_driver().counters().heartbeats_sent, 11);
}

/// The first step at or after `from` in which the node heartbeats are gone for good.
fn drop_node_heartbeats(r: &mut InProcessRig, from: u64, until: u64) {
    r.set_frame_tap(Box::new(move |step, frames| {
        if (from..until).contains(&step) {
            frames.retain(|f| !(0x702..=0x704).contains(&f.raw_id()));
        }
    }));
}

#[test]
fn dropped_node_heartbeats_raise_node_heartbeat_lost_after_three_periods() {
    for (missed, onset) in [(3u64, 703u64), (5, 903)] {
        let mut r = rig(|c| c.host.safety.heartbeat_missed_max = missed);
        let sent = record_host_frames(&mut r, |_, _| false);
        // The motor node's heartbeats are at 2, 102, ..., 402 ms: dropped from 500 ms on,
        // its last one is 402; lost once the silence exceeds missed × 100 ms.
        drop_node_heartbeats(&mut r, 500, 2_000);
        let mut off = None;
        for _ in 0..1_500 {
            let t = r.time_ns() / 1_000_000;
            let rec = r.step();
            if t > onset && rec.truth.bridge.duty() == 0.0 {
                off.get_or_insert(t);
            }
        }
        let lost = onsets(&r, FaultCode::NodeHeartbeatLost);
        assert_eq!(lost.len(), 1, "{:?}", r.faults());
        let (at, f) = lost[0];
        assert_eq!(at, onset, "missed = {missed}");
        assert_eq!((f.source, f.detail), (ServiceId::Sensors as u8, 2));
        assert_eq!(f.severity, Severity::Safety as u8);
        let latch = onsets(&r, FaultCode::Latched);
        assert_eq!(latch[0].0, onset, "latched in the cycle of the fault");
        assert_eq!(latch[0].1.detail, FaultCode::NodeHeartbeatLost as u64);
        // The host's e-stop says why: HeartbeatLost, Detail = the motor node's id.
        let sent = sent.lock().unwrap();
        let (k, e) = sent
            .iter()
            .find(|(_, f)| f.raw_id() == ESTOP_HOST)
            .map(|(k, f)| (*k, EStop::decode(f.id(), f.data()).unwrap().0))
            .unwrap();
        assert_eq!(k, onset);
        assert_eq!((e.reason, e.detail), (EStopReason::HeartbeatLost, 2));
        assert_eq!(off, Some(onset + 1), "bridge off the cycle after");
        assert!(r.hardware().motor_node().estop_latched());
    }
}

#[test]
fn the_motor_node_turns_off_when_the_host_heartbeat_is_lost_and_the_host_latches() {
    for missed in [3u64, 4] {
        let mut r = rig(|c| c.nodes.host_heartbeat_missed_max = missed);
        // Heartbeat_Host dropped from 1000 ms on: the node's last one was sent at 900 and
        // read at 901; the host is lost in the first cycle more than missed × 100 ms later.
        let _sent = record_host_frames(&mut r, |step, id| id == HEARTBEAT_HOST && step >= 1_000);
        let trip = 901 + missed * 100 + 1;
        let mut first_off = None;
        for _ in 0..trip + 100 {
            let t = r.time_ns() / 1_000_000;
            let rec = r.step();
            if r.hardware().motor_node().watchdog_tripped() {
                first_off.get_or_insert(t);
                assert_eq!(rec.truth.bridge.duty(), 0.0, "off with the trip ({t})");
            } else if t > 1_100 {
                assert!(r.hardware().motor_node().operational(), "{t}");
            }
        }
        assert_eq!(first_off, Some(trip), "missed = {missed}");
        assert!(!r.hardware().motor_node().operational());
        assert_eq!(r.hardware().motor_counters().host_losses, 1);
        let f = onsets(&r, FaultCode::MotorNodeFault);
        assert_eq!(
            f[0].0, trip,
            "the host sees WatchdogTripped in the same cycle"
        );
        assert_eq!(f[0].1.detail & 1, 1);
        assert!(r.motor_driver().latched().is_some());
    }
}

#[test]
fn a_granted_reset_ends_what_it_cleared_waits_for_quiet_then_clears_the_node() {
    let mut r = rig(|_| {});
    let sent = record_host_frames(&mut r, |_, _| false);
    run(&mut r, 1_000);
    r.safety_command(command(SafetyCommandCode::EStop, 1));
    run(&mut r, 150);
    // A second rig estop: its `latched` answer, no second e-stop onset.
    r.safety_command(command(SafetyCommandCode::EStop, 2));
    run(&mut r, 50);
    assert_eq!(onsets(&r, FaultCode::EStop).len(), 1, "{:?}", r.faults());
    let latched = onsets(&r, FaultCode::Latched);
    assert_eq!(latched.len(), 2, "two answers");
    assert_eq!(
        latched[1].1.limit,
        command(SafetyCommandCode::EStop, 2).token_f64()
    );
    let reset = command(SafetyCommandCode::Reset, 3);
    r.safety_command(reset);
    let at = r.time_ns() / 1_000_000;
    r.step();
    assert!(r.motor_driver().latched().is_none(), "{:?}", r.faults());
    let answer = r
        .faults()
        .iter()
        .find(|(_, f)| reset.is_answered_by(f))
        .unwrap();
    assert_eq!(answer.1.code, FaultCode::Reset as u8);
    // The ends, published at the reset: e-stop and latched.
    assert_eq!(
        ends(&r, FaultCode::EStop),
        vec![(at, ends(&r, FaultCode::EStop)[0].1)]
    );
    assert_eq!(ends(&r, FaultCode::Latched).len(), 1);
    assert_eq!(ends(&r, FaultCode::Latched)[0].0, at);
    run(&mut r, 300);
    let sent = sent.lock().unwrap();
    let last_estop = sent
        .iter()
        .filter(|(_, f)| f.raw_id() == ESTOP_HOST)
        .map(|(k, _)| *k)
        .max()
        .unwrap();
    assert!(last_estop < at, "no EStop_Host after the reset");
    let clear: Vec<u64> = sent
        .iter()
        .filter(|(_, f)| f.raw_id() == MOTOR_COMMAND)
        .filter(|(_, f)| {
            MotorCommand::decode(f.id(), f.data()).unwrap().0.mode == MotorMode::ClearFaults
        })
        .map(|(k, _)| *k)
        .collect();
    assert_eq!(
        clear,
        vec![last_estop + 110],
        "ClearFaults 110 ms after the last EStop_Host"
    );
    drop(sent);
    assert!(!r.hardware().motor_node().estop_latched());
    assert!(r.motor_driver().latched().is_none(), "{:?}", r.faults());
    // Torque is back and nothing latched again.
    let mut back = false;
    for _ in 0..100 {
        back |= r.step().truth.bridge.duty() != 0.0;
    }
    assert!(back);
    assert_eq!(onsets(&r, FaultCode::EStop).len(), 1, "{:?}", r.faults());
    assert_eq!(onsets(&r, FaultCode::Latched).len(), 2);
}

#[test]
fn corrupted_commands_are_counted_from_the_node_reports_and_warned() {
    let mut r = rig(|c| c.host.safety.node_rejections_max_per_window = 4);
    run(&mut r, 500);
    // 5 MotorCommand frames with a bad CRC, one every 10 ms: the node flags each in one
    // MotorState and counts it in its heartbeat.
    for _ in 0..5 {
        let t = r.time_ns();
        r.inject_frame(
            CanFrame::standard(0x202, &[0, 0, 0, 0])
                .unwrap()
                .with_timestamp(t),
        );
        run(&mut r, 10);
    }
    run(&mut r, 200);
    let (_, s) = *r.safety_states().last().unwrap();
    assert_eq!(s.node_crc_error_reports, 5, "{s:?}");
    assert_eq!(s.node_sequence_error_reports, 0, "{s:?}");
    assert_eq!(s.node_errors_this_run, 5, "{s:?}");
    assert_eq!(s.node_error_count, 5, "{s:?}");
    assert_eq!(s.node_nmt_state, NmtState::Operational as u8);
    assert!(!s.latched);
    let w = onsets(&r, FaultCode::NodeRejections);
    assert_eq!(w.len(), 1, "{:?}", r.faults());
    assert_eq!(w[0].1.value, 5.0);
    assert_eq!(w[0].1.detail & 1, 1);
    assert_eq!(
        ends(&r, FaultCode::NodeRejections).len(),
        1,
        "ends when the window moves on"
    );
    assert!(r.motor_driver().latched().is_none(), "a warning, no latch");
    // SafetyState at least every 100 ms.
    let steps: Vec<u64> = r.safety_states().iter().map(|(k, _)| *k).collect();
    for w in steps.windows(2) {
        assert!(w[1] - w[0] <= 100, "{w:?}");
    }
}
