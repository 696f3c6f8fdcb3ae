#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Property: whatever sequence of requests (any mode, any duty: huge, NaN, infinite),
//! safety faults, their ends, resets, e-stop commands and e-stop frames the motor driver
//! gets, the duty on the bus never exceeds `host.motor_driver.duty_limit`, grows by at most
//! `duty_rate_limit_per_s × command_period_s` per frame, and is 0 (mode Disabled) in every
//! frame while the safe-state latch is set; and every reset and e-stop command gets exactly
//! one answer with its token, which says what happened to the latch.

use proptest::prelude::*;
use rig_can::CanFrame;
use rig_config::RigConfig;
use rig_contract::safety::FaultTracker;
use rig_contract::{
    FaultCode, MotorCommandRequest, SafetyCommand, SafetyCommandCode, ServiceId, Stamp,
};
use rig_motor_driver::MotorDriver;
use rig_protocol::{MotorCommand, MotorMode};

const MS: u64 = 1_000_000;

#[derive(Debug, Clone)]
enum Op {
    Request(u8, f64),
    FaultOn(u8),
    FaultOff(u8),
    Reset,
    EStop,
    EStopFrame,
    Steps(u8),
}

fn duty() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1.5f64..1.5,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(-1e300),
        Just(0.8),
        Just(-0.8),
    ]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => (0u8..5, duty()).prop_map(|(m, d)| Op::Request(m, d)),
        1 => (0u8..3).prop_map(Op::FaultOn),
        1 => (0u8..3).prop_map(Op::FaultOff),
        1 => Just(Op::Reset),
        1 => Just(Op::EStop),
        1 => Just(Op::EStopFrame),
        4 => (1u8..20).prop_map(Op::Steps),
    ]
}

const CODES: [FaultCode; 3] = [
    FaultCode::TorqueRange,
    FaultCode::SteeringTimeout,
    FaultCode::LoopOverrun,
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]
    #[test]
    fn duty_on_the_bus_stays_within_the_limits_and_zero_while_latched(
        ops in proptest::collection::vec(op(), 1..80)
    ) {
        let mut cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
        cfg.host.safety.motor_state_timeout_s = 1.0; // no motor node in this test
        let mut d = MotorDriver::new(&cfg);
        let limit = d.duty_limit();
        let step = d.duty_step();
        let mut plant = FaultTracker::new(ServiceId::Plant);
        let mut t = 0u64;
        let mut prev = 0.0f64;
        let mut requests = 0u64;
        for op in ops {
            match op {
                Op::Request(m, duty) => {
                    let r = MotorCommandRequest { duty, mode: m, ..Default::default() };
                    let _ = d.on_request(&r, t);
                }
                Op::FaultOn(i) | Op::FaultOff(i) => {
                    let on = matches!(op, Op::FaultOn(_));
                    if let Some(f) = plant.update(CODES[i as usize], on, t, 0, 1.0, 0.5) {
                        d.on_fault(&f);
                    }
                }
                Op::Reset | Op::EStop => {
                    let code = if matches!(op, Op::Reset) {
                        SafetyCommandCode::Reset
                    } else {
                        SafetyCommandCode::EStop
                    };
                    // A distinct request each time (its time), as `rig reset` / `rig estop`.
                    requests += 1;
                    let c = SafetyCommand {
                        stamp: Stamp { seq: 0, t_ns: requests },
                        command: code as u8,
                        reserved: [0; 7],
                        requester_pid: 77,
                    };
                    d.answer_safety_command(&c, t);
                    let mut answers = Vec::new();
                    d.drain_faults(|f| {
                        if c.is_answered_by(&f) {
                            answers.push(f);
                        }
                    });
                    // Exactly one answer, and it says what happened to the latch.
                    prop_assert_eq!(answers.len(), 1, "{:?}", answers);
                    let latched = d.latched().is_some();
                    match answers[0].fault_code() {
                        Some(FaultCode::Latched) => prop_assert!(latched),
                        Some(FaultCode::Reset) => prop_assert!(!latched),
                        Some(FaultCode::ResetRefused) => prop_assert!(latched),
                        other => prop_assert!(false, "answer {:?}", other),
                    }
                }
                Op::EStopFrame => {
                    d.on_frame(&CanFrame::standard(0x002, &[1, 2, 3, 4]).unwrap().with_timestamp(t));
                }
                Op::Steps(n) => {
                    for _ in 0..n {
                        let latched = d.latched().is_some();
                        let out = d.step(t);
                        let (cmd, _) = MotorCommand::decode(out.frame.id(), out.frame.data()).unwrap();
                        prop_assert!(cmd.duty.abs() <= limit + 1e-12, "duty {} > {limit}", cmd.duty);
                        prop_assert!(cmd.duty.is_finite());
                        let grows = cmd.duty * prev > 0.0 && cmd.duty.abs() > prev.abs();
                        let from_zero = cmd.duty * prev <= 0.0;
                        if grows {
                            prop_assert!(cmd.duty.abs() - prev.abs() <= step + 1e-9);
                        } else if from_zero {
                            prop_assert!(cmd.duty.abs() <= step + 1e-9);
                        }
                        if latched {
                            prop_assert_eq!(cmd.mode, MotorMode::Disabled);
                            prop_assert_eq!(cmd.duty, 0.0);
                        }
                        if cmd.mode != MotorMode::Duty {
                            prop_assert_eq!(cmd.duty, 0.0);
                        }
                        prev = cmd.duty;
                        t += MS;
                    }
                }
            }
        }
    }
}

#[derive(Debug, Clone)]
enum EventOp {
    /// Another service's safety fault (index into CODES) starts or ends.
    Fault(u8, bool),
    Reset,
    EStop,
    EStopFrame,
    /// A MotorState frame: e-stop latched, watchdog tripped, Duty mode with duty 0.3.
    Node(bool, bool, bool),
    Steps(u8),
}

fn event_op() -> impl Strategy<Value = EventOp> {
    prop_oneof![
        2 => (0u8..3, any::<bool>()).prop_map(|(i, on)| EventOp::Fault(i, on)),
        2 => Just(EventOp::Reset),
        2 => Just(EventOp::EStop),
        1 => Just(EventOp::EStopFrame),
        3 => (any::<bool>(), any::<bool>(), any::<bool>()).prop_map(|(e, w, d)| EventOp::Node(e, w, d)),
        3 => (1u8..150).prop_map(EventOp::Steps),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    /// Every fault onset gets at most one end, and no onset repeats while it is active
    /// (issue #11 item 3): over random sequences of other services' faults, `rig estop`,
    /// `rig reset`, e-stop frames and MotorState frames (node latches, Duty against the
    /// host's Disabled). The answers to commands are not onsets: `reset` / `reset-refused`,
    /// and a `latched` restated while the latch is set (with the command's token).
    #[test]
    fn every_onset_has_at_most_one_end_and_never_repeats_while_active(
        ops in proptest::collection::vec(event_op(), 1..60)
    ) {
        let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
        let mut d = MotorDriver::new(&cfg);
        let mut plant = FaultTracker::new(ServiceId::Plant);
        let mut node_tx = rig_protocol::CounterGen::new();
        let mut node = rig_protocol::MotorState { bus_voltage_v: 24.0, ..Default::default() };
        let mut t = 0u64;
        let mut requests = 0u64;
        let mut published = Vec::new();
        for op in ops {
            match op {
                EventOp::Fault(i, on) => {
                    if let Some(f) = plant.update(CODES[i as usize], on, t, 0, 1.0, 0.5) {
                        d.on_fault(&f);
                    }
                }
                EventOp::Reset | EventOp::EStop => {
                    requests += 1;
                    let code = if matches!(op, EventOp::Reset) {
                        SafetyCommandCode::Reset
                    } else {
                        SafetyCommandCode::EStop
                    };
                    let c = SafetyCommand {
                        stamp: Stamp { seq: 0, t_ns: requests },
                        command: code as u8,
                        reserved: [0; 7],
                        requester_pid: 78,
                    };
                    d.answer_safety_command(&c, t);
                }
                EventOp::EStopFrame => {
                    d.on_frame(&CanFrame::standard(0x003, &[0; 4]).unwrap().with_timestamp(t));
                }
                EventOp::Node(estop, watchdog, duty) => {
                    node.faults.estop_latched = estop;
                    node.faults.watchdog_tripped = watchdog;
                    node.mode = if duty { MotorMode::Duty } else { MotorMode::Disabled };
                    node.applied_duty = if duty { 0.3 } else { 0.0 };
                }
                EventOp::Steps(n) => {
                    for _ in 0..n {
                        let raw = node.encode(node_tx.tick());
                        d.on_frame(
                            &CanFrame::standard(raw.raw_id(), raw.payload()).unwrap().with_timestamp(t),
                        );
                        let _ = d.step(t);
                        d.drain_faults(|f| published.push(f));
                        t += MS;
                    }
                }
            }
            d.drain_faults(|f| published.push(f));
        }
        let mut active = std::collections::HashSet::new();
        for f in &published {
            let code = f.fault_code().unwrap();
            if matches!(code, FaultCode::Reset | FaultCode::ResetRefused) {
                continue;
            }
            let key = (f.source, f.code);
            if code == FaultCode::Latched && f.active && f.limit != 0.0 && active.contains(&key) {
                continue; // a restated latch: the answer to a repeated rig estop
            }
            if f.active {
                prop_assert!(active.insert(key), "a second onset while active: {}", f.describe());
            } else {
                prop_assert!(active.remove(&key), "an end without an onset: {}", f.describe());
            }
        }
    }
}
