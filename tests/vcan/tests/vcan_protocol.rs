//! The rig's CAN protocol through the kernel: every message of `rig-protocol`, encoded as the
//! nodes and the host send it, goes over a vcan through the SocketCAN backend and decodes on
//! the other socket to exactly the values sent, with the E2E checker's verdicts of an intact
//! stream. Needs `RIG_VCAN` (tests/vcan/run); skips without it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_can::{CanBus, CanFrame};
use rig_protocol::{
    Checker, CounterGen, EStop, EStopReason, GripForce, GripStatus, Heartbeat, Message,
    MotorCommand, MotorFaults, MotorMode, MotorState, NmtState, Node, RawFrame, SteeringState,
    SteeringStatus, Verdict, decode_any,
};
use rig_vcan_tests::{open, recv, vcan};

/// Values on each signal's resolution grid, so a correct decoder gives them back exactly.
fn messages() -> Vec<Message> {
    let mut v = Vec::new();
    for (i, (count, torque)) in [
        (0, 0.0),
        (16_383, 1.5),
        (-8_192, -12.25),
        (i32::from(i16::MAX) * 4, 49.998),
    ]
    .into_iter()
    .enumerate()
    {
        v.push(Message::SteeringState(SteeringState {
            encoder_count: count,
            torque_nm: torque,
            status: SteeringStatus {
                not_homed: i == 0,
                torque_overrange: i == 3,
                ..SteeringStatus::default()
            },
        }));
    }
    for (raw, force) in [(0, 0.0), (8_388_607, 125.5), (-1_000, -0.25)] {
        v.push(Message::GripForce(GripForce {
            raw_count: raw,
            force_n: force,
            status: GripStatus {
                not_tared: raw == 0,
                ..GripStatus::default()
            },
        }));
    }
    for (mode, duty) in [
        (MotorMode::Disabled, 0.0),
        (MotorMode::Duty, 0.25),
        (MotorMode::Duty, -0.9999),
        (MotorMode::Brake, 0.0),
    ] {
        v.push(Message::MotorCommand(MotorCommand { mode, duty }));
    }
    for (duty, current, volts, estop) in [
        (0.0, 0.0, 24.0, false),
        (0.5, 7.25, 23.75, false),
        (-0.125, -3.5, 12.5, true),
    ] {
        v.push(Message::MotorState(MotorState {
            mode: if estop {
                MotorMode::Disabled
            } else {
                MotorMode::Duty
            },
            applied_duty: duty,
            current_a: current,
            bus_voltage_v: volts,
            faults: MotorFaults {
                estop_latched: estop,
                ..MotorFaults::default()
            },
        }));
    }
    for (source, reason) in [
        (Node::Host, EStopReason::SupervisorCommand),
        (Node::Motor, EStopReason::OperatorButton),
    ] {
        v.push(Message::EStop(EStop {
            source,
            reason,
            detail: 3,
        }));
    }
    for (node, state) in [
        (Node::Steering, NmtState::Operational),
        (Node::Grip, NmtState::PreOperational),
    ] {
        v.push(Message::Heartbeat(Heartbeat {
            node,
            state,
            uptime_ms: 123_456,
            error_count: 2,
        }));
    }
    v
}

/// Encodes `m` with the stream's next counter (heartbeats carry none).
fn encode(
    m: &Message,
    counters: &mut std::collections::HashMap<u16, CounterGen>,
    id: u16,
) -> RawFrame {
    let mut tick = || counters.entry(id).or_default().tick();
    match m {
        Message::SteeringState(s) => s.encode(tick()),
        Message::GripForce(g) => g.encode(tick()),
        Message::MotorCommand(c) => c.encode(tick()),
        Message::MotorState(s) => s.encode(tick()),
        Message::EStop(e) => e.encode(tick()),
        Message::Heartbeat(h) => h.encode(),
    }
}

/// The id a message is sent with (encoding once with a throw-away counter).
fn id_of(m: &Message) -> u16 {
    encode(m, &mut std::collections::HashMap::new(), 0).raw_id()
}

#[test]
fn every_message_decodes_to_the_values_sent_after_the_kernel_carried_it() {
    let Some((iface, _lock)) =
        vcan("every_message_decodes_to_the_values_sent_after_the_kernel_carried_it")
    else {
        return;
    };
    let mut tx = open(&iface);
    let mut rx = open(&iface);
    let mut counters = std::collections::HashMap::new();
    let mut checkers: std::collections::HashMap<u16, Checker> = std::collections::HashMap::new();
    let msgs = messages();
    // Three rounds, so every protected stream's counter advances and the checker judges it.
    for round in 0..3 {
        for m in &msgs {
            let id = id_of(m);
            let raw = encode(m, &mut counters, id);
            let frame = CanFrame::standard(raw.raw_id(), raw.payload()).unwrap();
            tx.send(&frame).unwrap();
            let got = recv(&mut rx, &format!("round {round}: {m:?}"));
            assert_eq!(
                (got.raw_id(), got.data()),
                (u32::from(raw.raw_id()), raw.payload()),
                "round {round}: the kernel changed the frame of {m:?}"
            );
            let (decoded, counter) = decode_any(got.id(), got.data())
                .unwrap_or_else(|e| panic!("round {round}: {got} ({m:?}) does not decode: {e:?}"));
            assert_eq!(
                &decoded, m,
                "round {round}: frame {got} decoded to other values than were sent"
            );
            if let Some(c) = counter {
                let first = !checkers.contains_key(&id);
                let checker = checkers.entry(id).or_insert_with(|| Checker::new(id, 1));
                let verdict = checker.check(got.data());
                let want = if first { Verdict::Initial } else { Verdict::Ok };
                assert_eq!(
                    verdict, want,
                    "round {round}: E2E verdict of {got} (counter {c:?})"
                );
            }
        }
    }
    assert_eq!(rx.stats().rx_lost, 0);
}
