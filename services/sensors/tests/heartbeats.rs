#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The sensors watch the nodes' heartbeats (docs/can-protocol.md, "Node state machine"):
//! a node silent for more than `host.safety.heartbeat_missed_max` heartbeat periods raises
//! `node-heartbeat-lost` (SAFETY, detail = the node id); it ends when all are heard again.

use rig_can::CanFrame;
use rig_config::RigConfig;
use rig_contract::{Fault, FaultCode, SensorSample, Severity, Stamp};
use rig_protocol::{Heartbeat, NmtState, Node};
use rig_sensors::safety::SensorsSafety;

const MS: u64 = 1_000_000;

fn heartbeat(node: Node, t: u64) -> CanFrame {
    let raw = Heartbeat {
        node,
        state: NmtState::Operational,
        uptime_ms: (t / MS) as u32,
        error_count: 0,
    }
    .encode();
    CanFrame::standard(raw.raw_id(), raw.payload())
        .unwrap()
        .with_timestamp(t)
}

/// Runs `steps` 1 ms cycles from `t0`; `beat(node, t)` says whether a node's heartbeat is
/// on the bus at `t` (on its 100 ms grid). Returns the faults with their cycle.
fn run(
    s: &mut SensorsSafety,
    t0: u64,
    steps: u64,
    beat: impl Fn(Node, u64) -> bool,
) -> Vec<(u64, Fault)> {
    let mut out = Vec::new();
    for k in 0..steps {
        let t = t0 + k * MS;
        for node in [Node::Motor, Node::Steering, Node::Grip] {
            if (t / MS) % 100 == u64::from(node as u8) && beat(node, t) {
                s.on_frame(&heartbeat(node, t));
            }
        }
        let sample = SensorSample {
            stamp: Stamp { seq: k, t_ns: t },
            steering_rx_ns: t,
            grip_rx_ns: t,
            ..Default::default()
        };
        s.check(&sample);
        s.drain(|f| {
            if f.code == FaultCode::NodeHeartbeatLost as u8 {
                out.push((t / MS, f));
            }
        });
    }
    out
}

#[test]
fn a_silent_node_heartbeat_is_lost_after_the_configured_periods_and_ends_when_heard() {
    for missed in [3u64, 7] {
        let mut cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
        cfg.host.safety.heartbeat_missed_max = missed;
        let mut s = SensorsSafety::new(&cfg);
        // The grip node's heartbeats stop after 1004 ms, come back at 2004 ms.
        let faults = run(&mut s, 0, 3_000, |node, t| {
            node != Node::Grip || !(1_005 * MS..2_004 * MS).contains(&t)
        });
        assert_eq!(faults.len(), 2, "{faults:?}");
        let (at, f) = faults[0];
        assert_eq!(at, 1_004 + missed * 100 + 1, "missed = {missed}");
        assert!(f.active);
        assert_eq!(f.detail, Node::Grip as u64);
        assert_eq!(f.severity, Severity::Safety as u8);
        assert_eq!(f.limit, missed as f64 * 0.1);
        let (at, f) = faults[1];
        assert_eq!(at, 2_004);
        assert!(!f.active);
    }
}

#[test]
fn nodes_never_heard_are_lost_from_the_first_check_and_the_lowest_id_is_named() {
    let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
    let mut s = SensorsSafety::new(&cfg);
    let faults = run(&mut s, 5 * MS, 400, |_, _| false);
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0].0, 5 + 301);
    assert_eq!(faults[0].1.detail, Node::Motor as u64);
}

#[test]
fn heartbeats_on_time_raise_nothing_and_a_garbled_one_does_not_count() {
    let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
    let mut s = SensorsSafety::new(&cfg);
    assert!(run(&mut s, 0, 2_000, |_, _| true).is_empty());
    // Frames with the motor heartbeat's id but the wrong DLC are not heartbeats.
    let mut s = SensorsSafety::new(&cfg);
    for k in 0..400u64 {
        s.on_frame(
            &CanFrame::standard(0x702, &[5])
                .unwrap()
                .with_timestamp(k * MS),
        );
    }
    let faults = run(&mut s, 0, 400, |node, _| node != Node::Motor);
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0].0, 301);
    assert_eq!(faults[0].1.detail, Node::Motor as u64);
}
