#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The motor driver's side of the motor node's safety (issue #11 items 3-6, docs/can-protocol.md
//! "The host's e-stop while latched", "Rejections on the host", "Node state machine"): the
//! frames of a cycle (EStop_Host while latched, MotorCommand, Heartbeat_Host), the reset
//! sequence, the node's reports in SafetyState, `node-rejections` and `motor-node-mismatch`.

use rig_can::CanFrame;
use rig_config::RigConfig;
use rig_contract::safety::FaultTracker;
use rig_contract::{
    Fault, FaultCode, MotorCommandRequest, MotorModeCode, SafetyCommand, SafetyCommandCode,
    ServiceId, Severity, Stamp,
};
use rig_motor_driver::{MotorDriver, MotorDriverOutput, safety::estop_reason};
use rig_protocol::{
    CounterGen, EStop, EStopReason, Heartbeat, MotorCommand, MotorFaults, MotorMode, MotorState,
    NmtState, Node,
};

const MS: u64 = 1_000_000;

fn cfg() -> RigConfig {
    RigConfig::preset("seed-ch2-assistive").unwrap()
}

/// A motor node that reports `state` every cycle (fresh MotorState frames).
struct Node1 {
    tx: CounterGen,
    state: MotorState,
}

impl Node1 {
    fn new() -> Self {
        Self {
            tx: CounterGen::new(),
            state: MotorState {
                bus_voltage_v: 24.0,
                ..Default::default()
            },
        }
    }

    fn frame(&mut self, t: u64) -> CanFrame {
        let raw = self.state.encode(self.tx.tick());
        CanFrame::standard(raw.raw_id(), raw.payload())
            .unwrap()
            .with_timestamp(t)
    }
}

fn duty_request(d: f64, t: u64) -> MotorCommandRequest {
    MotorCommandRequest {
        stamp: Stamp { seq: 0, t_ns: t },
        duty: d,
        mode: MotorModeCode::Duty as u8,
        ..Default::default()
    }
}

/// One cycle at `t`: the node's MotorState, a Duty 0.5 request, the step; the output and
/// the faults published.
fn cycle(d: &mut MotorDriver, node: &mut Node1, t: u64) -> (MotorDriverOutput, Vec<Fault>) {
    d.on_frame(&node.frame(t));
    d.on_request(&duty_request(0.5, t), t).unwrap();
    let out = d.step(t);
    let mut faults = Vec::new();
    d.drain_faults(|f| faults.push(f));
    (out, faults)
}

fn mode(out: &MotorDriverOutput) -> MotorMode {
    MotorCommand::decode(out.frame.id(), out.frame.data())
        .unwrap()
        .0
        .mode
}

fn latch_by(d: &mut MotorDriver, code: FaultCode, t: u64) {
    let mut plant = FaultTracker::new(ServiceId::Plant);
    d.on_fault(&plant.update(code, true, t, 0, 1.0, 0.5).unwrap());
}

#[test]
fn while_latched_the_driver_sends_estop_host_every_repeat_period_with_the_causes_reason() {
    for repeat_ms in [10u64, 25] {
        let mut c = cfg();
        c.host.supervisor.estop_repeat_s = repeat_ms as f64 * 1e-3;
        let mut d = MotorDriver::new(&c);
        let mut node = Node1::new();
        for k in 0..10 {
            let (out, _) = cycle(&mut d, &mut node, k * MS);
            assert!(out.estop.is_none(), "not latched: no EStop_Host");
        }
        latch_by(&mut d, FaultCode::TorqueRange, 10 * MS);
        let mut sent = Vec::new();
        for k in 10..110 {
            let (out, _) = cycle(&mut d, &mut node, k * MS);
            assert_eq!(mode(&out), MotorMode::Disabled);
            let ids: Vec<u32> = out.frames().map(CanFrame::raw_id).collect();
            if let Some(e) = out.estop {
                assert_eq!(ids[..2], [0x001, 0x202], "e-stop first, then the command");
                let (msg, counter) = EStop::decode(e.id(), e.data()).unwrap();
                assert_eq!(msg.source, Node::Host);
                assert_eq!((msg.reason, msg.detail), (EStopReason::TorqueLimit, 11));
                sent.push((k, counter.value()));
            }
        }
        let steps: Vec<u64> = sent.iter().map(|(k, _)| *k).collect();
        let expected: Vec<u64> = (0..100 / repeat_ms + u64::from(100 % repeat_ms != 0))
            .map(|i| 10 + i * repeat_ms)
            .collect();
        assert_eq!(steps, expected, "repeat {repeat_ms} ms");
        for w in sent.windows(2) {
            assert_eq!(w[1].1, (w[0].1 + 1) % 15, "its own alive counter");
        }
        assert_eq!(d.counters().estop_frames_sent, sent.len() as u64);
        // The node's EStopLatched caused by the driver's own frames is no `e-stop` fault.
        node.state.faults.estop_latched = true;
        let (_, faults) = cycle(&mut d, &mut node, 110 * MS);
        assert!(
            !faults.iter().any(|f| f.code == FaultCode::EStop as u8),
            "{faults:?}"
        );
    }
}

#[test]
fn estop_reasons_follow_the_latch_cause() {
    let f = |code: FaultCode, detail: u64| Fault {
        code: code as u8,
        detail,
        ..Default::default()
    };
    let cases = [
        (f(FaultCode::EStop, 1), (EStopReason::SupervisorCommand, 0)),
        (f(FaultCode::EStop, 3), (EStopReason::Unspecified, 3)),
        (
            f(FaultCode::NodeHeartbeatLost, 4),
            (EStopReason::HeartbeatLost, 4),
        ),
        (
            f(FaultCode::SteeringTimeout, 0),
            (EStopReason::StreamTimeout, 3),
        ),
        (
            f(FaultCode::MotorStateTimeout, 0),
            (EStopReason::StreamTimeout, 2),
        ),
        (
            f(FaultCode::SteeringE2eBurst, 12),
            (EStopReason::E2eErrors, 3),
        ),
        (
            f(FaultCode::CurrentRange, 0),
            (EStopReason::Overcurrent, 12),
        ),
        (f(FaultCode::AngleRange, 0), (EStopReason::AngleLimit, 9)),
        (
            f(FaultCode::LoopStall, 300),
            (EStopReason::SupervisorCommand, 8),
        ),
        (
            f(FaultCode::MotorNodeMismatch, 1),
            (EStopReason::SupervisorCommand, 29),
        ),
    ];
    for (cause, expected) in cases {
        assert_eq!(estop_reason(&cause), expected, "{cause:?}");
    }
}

#[test]
fn a_granted_reset_stops_the_estop_host_then_sends_clear_faults_after_the_quiet_time() {
    let mut d = MotorDriver::new(&cfg());
    let mut node = Node1::new();
    let _ = cycle(&mut d, &mut node, 0);
    let mut plant = FaultTracker::new(ServiceId::Plant);
    d.on_fault(
        &plant
            .update(FaultCode::AngleRange, true, MS, 0, 9.0, 8.0)
            .unwrap(),
    );
    let mut last_estop = 0;
    for k in 1..55 {
        let (out, _) = cycle(&mut d, &mut node, k * MS);
        if out.estop.is_some() {
            last_estop = k;
        }
    }
    assert_eq!(last_estop, 51);
    d.on_fault(
        &plant
            .update(FaultCode::AngleRange, false, 55 * MS, 0, 1.0, 8.0)
            .unwrap(),
    );
    let reset = SafetyCommand {
        stamp: Stamp { seq: 0, t_ns: 7 },
        command: SafetyCommandCode::Reset as u8,
        reserved: [0; 7],
        requester_pid: 9,
    };
    d.answer_safety_command(&reset, 55 * MS);
    let mut clear = Vec::new();
    let mut first = Vec::new();
    for k in 55..300 {
        let (out, faults) = cycle(&mut d, &mut node, k * MS);
        if k == 55 {
            first = faults;
        }
        assert!(
            out.estop.is_none(),
            "no EStop_Host after the reset (step {k})"
        );
        match mode(&out) {
            MotorMode::ClearFaults => clear.push(k),
            MotorMode::Duty => assert!(k > last_estop + 110, "Duty before the ClearFaults"),
            _ => {}
        }
    }
    assert_eq!(clear, vec![last_estop + 110]);
    let answer = first.iter().find(|f| reset.is_answered_by(f)).unwrap();
    assert_eq!(answer.code, FaultCode::Reset as u8);
    let latched_end = first
        .iter()
        .find(|f| f.code == FaultCode::Latched as u8 && !f.active)
        .expect("the end of `latched` at the reset");
    assert_eq!(latched_end.detail, FaultCode::AngleRange as u64);
    assert!(d.latched().is_none());
}

#[test]
fn heartbeat_host_goes_out_every_heartbeat_cycle_from_the_first_step() {
    for period_ms in [100u64, 250] {
        let mut c = cfg();
        c.nodes.heartbeat_cycle_s = period_ms as f64 * 1e-3;
        let mut d = MotorDriver::new(&c);
        let mut node = Node1::new();
        let mut hb = Vec::new();
        for k in 0..1_000 {
            // From 5 ms: uptime and the grid from the first step.
            let t = 5 * MS + k * MS;
            let (out, _) = cycle(&mut d, &mut node, t);
            if let Some(f) = out.heartbeat {
                let h = Heartbeat::decode(f.id(), f.data()).unwrap();
                assert_eq!((h.node, h.state), (Node::Host, NmtState::Operational));
                assert_eq!(
                    out.frames().last().unwrap().raw_id(),
                    0x701,
                    "last in the cycle"
                );
                hb.push((k, h.uptime_ms));
            }
        }
        let expected: Vec<(u64, u32)> = (0..1_000 / period_ms + u64::from(1_000 % period_ms != 0))
            .map(|i| (i * period_ms, (i * period_ms) as u32))
            .collect();
        assert_eq!(hb, expected);
    }
}

fn heartbeat_frame(errors: u16, state: NmtState) -> CanFrame {
    let raw = Heartbeat {
        node: Node::Motor,
        state,
        uptime_ms: 0,
        error_count: errors,
    }
    .encode();
    CanFrame::standard(raw.raw_id(), raw.payload()).unwrap()
}

#[test]
fn the_nodes_rejection_reports_are_counted_per_run_and_warned_above_the_threshold() {
    let mut c = cfg();
    c.host.safety.node_rejections_max_per_window = 3;
    let mut d = MotorDriver::new(&c);
    let mut node = Node1::new();
    // The node's count from before this run (70) is not this run's.
    d.on_frame(&heartbeat_frame(70, NmtState::Operational));
    let mut warned = Vec::new();
    let mut states = Vec::new();
    for k in 0..400u64 {
        node.state.faults = MotorFaults {
            crc_error_seen: k == 10 || k == 20,
            sequence_error_seen: k == 30 || k == 31,
            ..Default::default()
        };
        if k == 100 {
            d.on_frame(&heartbeat_frame(74, NmtState::Operational));
        }
        if k == 200 {
            // Backwards: the node rebooted; 2 errors since.
            d.on_frame(&heartbeat_frame(2, NmtState::PreOperational));
        }
        let (out, faults) = cycle(&mut d, &mut node, k * MS);
        warned.extend(
            faults
                .into_iter()
                .filter(|f| f.code == FaultCode::NodeRejections as u8)
                .map(|f| (k, f)),
        );
        states.extend(out.safety_state.map(|s| (k, s)));
    }
    let (_, s) = *states.last().unwrap();
    assert_eq!(s.node_crc_error_reports, 2);
    assert_eq!(s.node_sequence_error_reports, 2);
    assert_eq!(s.node_error_count, 2);
    assert_eq!(s.node_errors_this_run, 4 + 2);
    assert_eq!(s.node_nmt_state, NmtState::PreOperational as u8);
    assert!(!s.latched);
    // The 4th report (cycle 31) is above 3 in the window: the warning; it ends 100 cycles on.
    // The heartbeat's increase (4 at cycle 100) counts the same rejections as the bits: the
    // larger of the two, not their sum; the reboot's 2 at cycle 200 stay under the bound.
    assert_eq!(warned.len(), 2, "{warned:?}");
    assert_eq!(warned[0].0, 31);
    assert!(warned[0].1.active);
    assert_eq!(warned[0].1.severity, Severity::Warning as u8);
    assert_eq!((warned[0].1.detail, warned[0].1.value), (0b11, 4.0));
    assert!(!warned[1].1.active);
    assert!((105..=115).contains(&warned[1].0), "{warned:?}");
    assert!(d.latched().is_none(), "a warning, no latch");
    // SafetyState: at least every 100 ms, and at once on a change (the NMT state at 200).
    for w in states.windows(2) {
        assert!(w[1].0 - w[0].0 <= 100, "{w:?}");
    }
    assert!(states.iter().any(|(k, _)| *k == 200));
}

#[test]
fn a_node_driving_against_the_hosts_disabled_is_a_mismatch_after_the_configured_cycles() {
    for cycles in [3u64, 8] {
        let mut c = cfg();
        c.host.safety.node_mismatch_cycles = cycles;
        let mut d = MotorDriver::new(&c);
        let mut node = Node1::new();
        // The node follows a Duty command a cycle late: no mismatch.
        node.state.mode = MotorMode::Duty;
        node.state.applied_duty = 0.1;
        for k in 0..50 {
            let (_, faults) = cycle(&mut d, &mut node, k * MS);
            assert!(faults.is_empty(), "{faults:?}");
        }
        // Latched: the host sends Disabled; the node goes on driving.
        latch_by(&mut d, FaultCode::TorqueRange, 50 * MS);
        let mut onset = None;
        for k in 50..100 {
            let (_, faults) = cycle(&mut d, &mut node, k * MS);
            if let Some(f) = faults
                .iter()
                .find(|f| f.code == FaultCode::MotorNodeMismatch as u8 && f.active)
            {
                assert!(onset.is_none(), "one onset");
                onset = Some(k);
                assert_eq!(f.severity, Severity::Safety as u8);
                assert_eq!((f.detail, f.value, f.limit), (1, 0.1, cycles as f64));
            }
        }
        // Latched from cycle 50 on: cycles 50, 51, ... mismatch; the fault when the run
        // exceeds `cycles`.
        assert_eq!(onset, Some(50 + cycles), "cycles = {cycles}");
        // The node obeys: the fault ends in that cycle.
        node.state.mode = MotorMode::Disabled;
        node.state.applied_duty = 0.0;
        let (_, faults) = cycle(&mut d, &mut node, 100 * MS);
        assert!(
            faults
                .iter()
                .any(|f| f.code == FaultCode::MotorNodeMismatch as u8 && !f.active),
            "{faults:?}"
        );
    }
}
