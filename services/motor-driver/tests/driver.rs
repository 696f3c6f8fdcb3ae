//! The motor driver's step function: limits and slew, the stale-request safe state, request
//! validation, the alive counter, the MotorCommand frames and the MotorStatus mirror.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] fns

use proptest::prelude::*;
use rig_can::CanFrame;
use rig_config::RigConfig;
use rig_contract::{InvalidMessage, MotorCommandRequest, MotorModeCode, Stamp};
use rig_motor_driver::{
    MotorDriver, MotorDriverOutput, motor_fault_bits, motor_faults_from_bits, motor_mode_code,
    motor_mode_from_code,
};
use rig_protocol::{
    AliveCounter, Checker, MotorCommand, MotorFaults, MotorMode, MotorState, SteeringState,
    Verdict, e2e,
};

const MS: u64 = 1_000_000;
const EPS: f64 = 1e-9;

/// The preset, with the MotorState timeout at its maximum: these tests drive the driver
/// without a motor node for up to 1 s (a missing MotorState latches the safe state after
/// `host.safety.motor_state_timeout_s`: tests/safety.rs).
fn cfg() -> RigConfig {
    let mut c = RigConfig::preset("seed-ch2-assistive").unwrap();
    c.host.safety.motor_state_timeout_s = 1.0;
    c
}

fn req(mode: MotorModeCode, duty: f64) -> MotorCommandRequest {
    MotorCommandRequest {
        stamp: Stamp::default(),
        duty,
        column_torque_nm: 0.0,
        mode: mode as u8,
        reserved: [0; 7],
    }
}

fn duty(d: f64) -> MotorCommandRequest {
    req(MotorModeCode::Duty, d)
}

fn decode(out: &MotorDriverOutput) -> (MotorCommand, AliveCounter) {
    assert_eq!(out.frame.raw_id(), 0x202);
    assert_eq!(out.frame.dlc(), 4);
    assert!(!out.frame.is_extended());
    MotorCommand::decode(out.frame.id(), out.frame.data()).unwrap()
}

/// Sends `r` at `t` and steps at `t`; returns the decoded command and the output.
fn cycle(
    d: &mut MotorDriver,
    r: &MotorCommandRequest,
    t: u64,
) -> (MotorCommand, MotorDriverOutput) {
    d.on_request(r, t).unwrap();
    let out = d.step(t);
    (decode(&out).0, out)
}

#[test]
fn without_a_request_the_driver_sends_the_safe_state() {
    let mut d = MotorDriver::new(&cfg());
    let out = d.step(5 * MS);
    let (cmd, _) = decode(&out);
    assert_eq!(
        cmd,
        MotorCommand {
            mode: MotorMode::Disabled,
            duty: 0.0
        }
    );
    let s = out.status;
    assert!(s.request_stale && s.motor_state_stale && !s.limited);
    assert_eq!(s.commanded_duty, 0.0);
    assert_eq!(
        s.stamp,
        Stamp {
            seq: 0,
            t_ns: 5 * MS
        }
    );
    assert_eq!(s.commands_sent, 1);
    assert_eq!(out.frame.timestamp_ns, 5 * MS);
}

#[test]
fn duty_is_clamped_and_slew_limited_on_the_way_up() {
    let c = cfg();
    let limit = c.host.motor_driver.duty_limit;
    let step = c.host.motor_driver.duty_rate_limit_per_s * c.host.motor_driver.command_period_s;
    let mut d = MotorDriver::new(&c);
    assert!((d.duty_step() - step).abs() < EPS && d.duty_limit() == limit);
    let mut expected = 0.0f64;
    for k in 0..20u64 {
        let (cmd, out) = cycle(&mut d, &duty(1.0), k * MS);
        expected = (expected + step).min(limit);
        assert_eq!(cmd.mode, MotorMode::Duty);
        assert!(
            (cmd.duty - expected).abs() < EPS,
            "step {k}: {} vs {expected}",
            cmd.duty
        );
        assert_eq!(
            out.status.commanded_duty, cmd.duty,
            "status says what the frame says"
        );
        assert!(
            out.status.limited,
            "1.0 is beyond the limit: always limited"
        );
        assert!(!out.status.request_stale);
    }
    assert!((expected - limit).abs() < EPS);
    // A request within the limit, reached: not limited.
    let (cmd, out) = cycle(&mut d, &duty(0.75), 20 * MS);
    assert!((cmd.duty - 0.75).abs() < EPS, "down is immediate");
    assert!(!out.status.limited);
    let (cmd, out) = cycle(&mut d, &duty(0.75), 21 * MS);
    assert!((cmd.duty - 0.75).abs() < EPS && !out.status.limited);
    // A small step up within the rate: not limited.
    let (cmd, out) = cycle(&mut d, &duty(0.78), 22 * MS);
    assert!((cmd.duty - 0.78).abs() < EPS && !out.status.limited);
}

#[test]
fn negative_duty_mirrors_positive() {
    let c = cfg();
    let mut d = MotorDriver::new(&c);
    let outs: Vec<f64> = (0..10)
        .map(|k| cycle(&mut d, &duty(-1.0), k * MS).0.duty)
        .collect();
    let expected = [-0.1, -0.2, -0.3, -0.4, -0.5, -0.6, -0.7, -0.8, -0.8, -0.8];
    for (o, e) in outs.iter().zip(expected) {
        assert!((o - e).abs() < EPS, "{outs:?}");
    }
}

#[test]
fn the_way_down_and_through_zero_is_immediate() {
    let mut d = MotorDriver::new(&cfg());
    for k in 0..10 {
        let _ = cycle(&mut d, &duty(0.6), k * MS);
    }
    assert!((d.last_duty() - 0.6).abs() < EPS);
    let (cmd, out) = cycle(&mut d, &duty(0.0), 10 * MS);
    assert_eq!(cmd.duty, 0.0);
    assert!(!out.status.limited);
    for k in 11..20 {
        let _ = cycle(&mut d, &duty(0.6), k * MS);
    }
    // Sign change: straight through zero, then up the other way at the rate.
    let (cmd, out) = cycle(&mut d, &duty(-0.6), 20 * MS);
    assert!((cmd.duty - -0.1).abs() < EPS, "{}", cmd.duty);
    assert!(out.status.limited);
    let (cmd, _) = cycle(&mut d, &duty(-0.6), 21 * MS);
    assert!((cmd.duty - -0.2).abs() < EPS);
    // Back to a small positive value: through zero, within one step.
    let (cmd, out) = cycle(&mut d, &duty(0.05), 22 * MS);
    assert!((cmd.duty - 0.05).abs() < EPS);
    assert!(!out.status.limited);
}

#[test]
fn a_stale_request_gives_zero_at_once_measured_from_receipt() {
    let c = cfg();
    let bound = (c.host.motor_driver.request_stale_after_s * 1e9).round() as u64;
    let mut d = MotorDriver::new(&c);
    // The stamp is on another clock (far in the past): only the receipt time counts.
    let mut r = duty(0.8);
    r.stamp = Stamp { seq: 7, t_ns: 1 };
    let t0 = 1_000 * MS;
    for k in 0..10 {
        d.on_request(&r, t0 + k * MS).unwrap();
        let _ = d.step(t0 + k * MS);
    }
    let last_rx = t0 + 9 * MS;
    assert!((d.last_duty() - 0.8).abs() < EPS);
    // No request any more: still the last request until the bound...
    let out = d.step(last_rx + bound);
    assert!((decode(&out).0.duty - 0.8).abs() < EPS);
    assert!(!out.status.request_stale);
    // ... then the safe state, at once.
    let out = d.step(last_rx + bound + 1);
    assert_eq!(
        decode(&out).0,
        MotorCommand {
            mode: MotorMode::Disabled,
            duty: 0.0
        }
    );
    assert!(out.status.request_stale && !out.status.limited);
    assert_eq!(out.status.commanded_duty, 0.0);
    // A fresh request ramps up from zero again.
    let (cmd, out) = cycle(&mut d, &duty(0.8), last_rx + bound + 2);
    assert!((cmd.duty - 0.1).abs() < EPS);
    assert!(!out.status.request_stale);
    // A stamp from the future does not make a request fresh or stale either.
    let mut future = duty(0.8);
    future.stamp.t_ns = u64::MAX;
    d.on_request(&future, 2_000 * MS).unwrap();
    assert!(!d.step(2_000 * MS).status.request_stale);
    assert!(d.step(2_000 * MS + bound + 1).status.request_stale);
}

#[test]
fn invalid_requests_are_rejected_counted_and_never_sent() {
    let mut d = MotorDriver::new(&cfg());
    let _ = cycle(&mut d, &duty(0.05), 0);
    let mut bad_torque = duty(0.5);
    bad_torque.column_torque_nm = f64::NAN;
    let mut bad_mode = duty(0.5);
    bad_mode.mode = 4;
    let mut worse_mode = duty(0.5);
    worse_mode.mode = 255;
    let bad = [
        duty(f64::NAN),
        duty(f64::INFINITY),
        duty(f64::NEG_INFINITY),
        duty(1.5),
        duty(-1.0001),
        bad_torque,
        bad_mode,
        worse_mode,
    ];
    for (k, r) in bad.iter().enumerate() {
        let e = d.on_request(r, MS).unwrap_err();
        assert!(
            matches!(
                e,
                InvalidMessage::NotFinite { .. }
                    | InvalidMessage::OutOfRange { .. }
                    | InvalidMessage::UnknownCode { .. }
            ),
            "{k}: {e}"
        );
        let (cmd, _) = decode(&d.step(MS));
        assert!(
            (cmd.duty - 0.05).abs() < EPS,
            "{k}: the valid request still holds"
        );
    }
    assert_eq!(d.counters().requests_rejected, bad.len() as u64);
    assert_eq!(d.counters().requests_accepted, 1);
    // Invalid requests do not keep the last valid one alive.
    for k in 2..10 {
        assert!(d.on_request(&duty(f64::NAN), k * MS).is_err());
    }
    let out = d.step(9 * MS);
    assert!(out.status.request_stale);
    assert_eq!(
        decode(&out).0,
        MotorCommand {
            mode: MotorMode::Disabled,
            duty: 0.0
        }
    );
}

#[test]
fn modes_brake_disabled_and_clear_faults_once() {
    let mut d = MotorDriver::new(&cfg());
    for k in 0..5 {
        let _ = cycle(&mut d, &duty(0.5), k * MS);
    }
    let (cmd, _) = cycle(&mut d, &req(MotorModeCode::Brake, 0.5), 5 * MS);
    assert_eq!(
        cmd,
        MotorCommand {
            mode: MotorMode::Brake,
            duty: 0.0
        }
    );
    let (cmd, out) = cycle(&mut d, &req(MotorModeCode::Disabled, 0.5), 6 * MS);
    assert_eq!(
        cmd,
        MotorCommand {
            mode: MotorMode::Disabled,
            duty: 0.0
        }
    );
    assert!(!out.status.request_stale && !out.status.limited);
    // ClearFaults: sent once per request, then Disabled until the next request.
    let (cmd, _) = cycle(&mut d, &req(MotorModeCode::ClearFaults, 0.0), 7 * MS);
    assert_eq!(cmd.mode, MotorMode::ClearFaults);
    let out = d.step(8 * MS);
    assert_eq!(
        decode(&out).0,
        MotorCommand {
            mode: MotorMode::Disabled,
            duty: 0.0
        }
    );
    assert!(!out.status.request_stale);
    let (cmd, _) = cycle(&mut d, &req(MotorModeCode::ClearFaults, 0.0), 9 * MS);
    assert_eq!(cmd.mode, MotorMode::ClearFaults);
    // Then Duty again, ramping from zero (the slew restarts after any non-Duty frame).
    let (cmd, _) = cycle(&mut d, &duty(0.5), 10 * MS);
    assert_eq!(cmd.mode, MotorMode::Duty);
    assert!((cmd.duty - 0.1).abs() < EPS);
    // A ClearFaults request that goes stale before a step is not sent.
    d.on_request(&req(MotorModeCode::ClearFaults, 0.0), 11 * MS)
        .unwrap();
    assert_eq!(decode(&d.step(20 * MS)).0.mode, MotorMode::Disabled);
}

#[test]
fn the_alive_counter_advances_every_step() {
    let mut d = MotorDriver::new(&cfg());
    let mut rx = Checker::new(MotorCommand::SPEC.id, 1);
    for k in 0..40u64 {
        if k % 3 == 0 {
            d.on_request(&duty(0.2), k * MS).unwrap();
        }
        // Steps with and without a fresh request, and in the safe state.
        let out = d.step(k * MS + if k > 30 { 100 * MS } else { 0 });
        let (_, counter) = decode(&out);
        assert_eq!(u64::from(counter.value()), k % 15);
        let v = rx.check(out.frame.data());
        assert!(matches!(v, Verdict::Initial | Verdict::Ok), "{k}: {v:?}");
        assert_eq!(out.status.commands_sent, k + 1);
    }
    assert_eq!(d.counters().commands_sent, 40);
}

#[test]
fn fault_bits_follow_the_struct_order() {
    for bits in 0..=255u8 {
        assert_eq!(motor_fault_bits(&motor_faults_from_bits(bits)), bits);
    }
    let f = MotorFaults {
        watchdog_tripped: true,
        ..MotorFaults::default()
    };
    assert_eq!(motor_fault_bits(&f), 0x01);
    let f = MotorFaults {
        estop_latched: true,
        bridge_fault: true,
        ..MotorFaults::default()
    };
    assert_eq!(motor_fault_bits(&f), 0x88);
    for code in [
        MotorModeCode::Disabled,
        MotorModeCode::Duty,
        MotorModeCode::Brake,
        MotorModeCode::ClearFaults,
    ] {
        let m = motor_mode_from_code(code);
        assert_eq!(m as u8, code as u8);
        assert_eq!(motor_mode_code(m), code);
    }
}

fn motor_state_frame(s: &MotorState, c: u8, t: u64) -> CanFrame {
    let raw = s.encode(AliveCounter::wrapping(c));
    CanFrame::standard(raw.raw_id(), raw.payload())
        .unwrap()
        .with_timestamp(t)
}

#[test]
fn status_mirrors_the_motor_nodes_state_frames() {
    let c = cfg();
    let bound = (c.host.motor_driver.motor_state_stale_after_s * 1e9).round() as u64;
    let mut d = MotorDriver::new(&c);
    let st = MotorState {
        mode: MotorMode::Brake,
        applied_duty: -0.4321,
        current_a: 12.34,
        bus_voltage_v: 23.75,
        faults: MotorFaults {
            watchdog_tripped: true,
            undervoltage: true,
            sequence_error_seen: true,
            ..MotorFaults::default()
        },
    };
    d.on_frame(&motor_state_frame(&st, 0, 3 * MS));
    let s = d.step(3 * MS).status;
    assert_eq!(s.motor_rx_ns, 3 * MS);
    assert!((s.applied_duty - -0.4321).abs() < EPS);
    assert!((s.current_a - 12.34).abs() < EPS);
    assert!((s.bus_voltage_v - 23.75).abs() < EPS);
    assert_eq!(s.node_fault_bits, 0b0010_0101);
    assert_eq!(motor_faults_from_bits(s.node_fault_bits), st.faults);
    assert_eq!(s.node_mode, MotorModeCode::Brake as u8);
    assert!(!s.motor_state_stale);
    assert_eq!(s.motor_state.ok, 1);
    assert!(!d.step(3 * MS + bound).status.motor_state_stale);
    assert!(d.step(3 * MS + bound + 1).status.motor_state_stale);
    assert_eq!(d.latest_motor_state().map(|(_, t)| t), Some(3 * MS));

    // Counting: lost, repeated, corrupt, wrong sequence, undecodable; none of them used
    // except the lost-but-good one.
    let mut t = 10 * MS;
    let next = |duty: f64| MotorState {
        applied_duty: duty,
        ..st
    };
    d.on_frame(&motor_state_frame(&next(0.1), 3, t)); // after a silence: fresh start
    t += MS;
    d.on_frame(&motor_state_frame(&next(0.2), 5, t)); // one lost
    d.on_frame(&motor_state_frame(&next(0.9), 5, t)); // repeated
    let mut bad = motor_state_frame(&next(0.9), 6, t);
    bad.data_mut()[2] ^= 1;
    d.on_frame(&bad); // corrupt
    d.on_frame(&motor_state_frame(&next(0.9), 14, t)); // delta 9: wrong sequence
    let mut p = vec![0u8; 8];
    p[2..4].copy_from_slice(&20_000i16.to_le_bytes()); // duty raw 20000 > 10000
    e2e::protect(0x182, &mut p, AliveCounter::wrapping(0));
    d.on_frame(&CanFrame::standard(0x182, &p).unwrap().with_timestamp(t)); // undecodable
    // Other ids are ignored.
    let ss = SteeringState::default().encode(AliveCounter::ZERO);
    d.on_frame(&CanFrame::standard(ss.raw_id(), ss.payload()).unwrap());
    let s = d.step(t).status;
    let m = s.motor_state;
    assert_eq!(
        (
            m.ok,
            m.lost,
            m.repeated,
            m.corrupt,
            m.wrong_sequence,
            m.undecodable
        ),
        (3, 1, 1, 1, 1, 1)
    );
    assert_eq!(d.motor_state_counts(), m);
    assert!((s.applied_duty - 0.2).abs() < EPS);
    assert_eq!(s.motor_rx_ns, t);
}

#[derive(Debug, Clone)]
enum Op {
    /// A request (any duty, incl. NaN / inf, any mode code), then a step.
    Request { duty: f64, mode: u8 },
    /// A step without a request.
    Step,
    /// Time passes without a step (a staleness gap).
    Gap(u64),
}

fn arb_duty() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1.0f64..=1.0,
        1 => -2.0f64..=2.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(0.0),
        1 => Just(1.0),
        1 => Just(-1.0),
        1 => any::<f64>(),
    ]
}

fn arb_op() -> impl Strategy<Value = Op> {
    prop_oneof![
        8 => (arb_duty(), prop_oneof![4 => Just(1u8), 1 => 0u8..=5]).prop_map(|(duty, mode)| Op::Request { duty, mode }),
        3 => Just(Op::Step),
        1 => (0u64..10_000_000).prop_map(Op::Gap),
    ]
}

proptest! {
    #[test]
    fn sent_duty_stays_within_limit_and_rate(ops in proptest::collection::vec(arb_op(), 1..400)) {
        let c = cfg();
        let limit = c.host.motor_driver.duty_limit;
        let step = c.host.motor_driver.duty_rate_limit_per_s * c.host.motor_driver.command_period_s;
        let mut d = MotorDriver::new(&c);
        let mut t = 0u64;
        let mut prev = 0.0f64;
        let mut counter = None::<AliveCounter>;
        for op in ops {
            match op {
                Op::Gap(dt) => { t += dt; continue; }
                Op::Request { duty, mode } => {
                    let r = MotorCommandRequest { duty, mode, ..Default::default() };
                    let valid = r.validate().is_ok();
                    prop_assert_eq!(d.on_request(&r, t).is_ok(), valid);
                }
                Op::Step => {}
            }
            let out = d.step(t);
            t += 1_000_000;
            let (cmd, ctr) = MotorCommand::decode(out.frame.id(), out.frame.data())
                .map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(cmd.duty.is_finite());
            prop_assert!(cmd.duty.abs() <= limit + 1e-12, "|{}| > {}", cmd.duty, limit);
            prop_assert_eq!(out.status.commanded_duty, cmd.duty);
            if cmd.mode != MotorMode::Duty {
                prop_assert_eq!(cmd.duty, 0.0);
            }
            if out.status.request_stale {
                prop_assert_eq!(cmd, MotorCommand { mode: MotorMode::Disabled, duty: 0.0 });
            }
            // Up in magnitude by at most one step (from zero after a sign change); towards
            // zero anything goes.
            let base = if prev * cmd.duty > 0.0 { prev } else { 0.0 };
            if cmd.duty.abs() > base.abs() {
                prop_assert!(cmd.duty.abs() - base.abs() <= step + 1e-9,
                    "{} -> {} (step {})", prev, cmd.duty, step);
            }
            if let Some(p) = counter {
                prop_assert_eq!(ctr, p.succ());
            }
            counter = Some(ctr);
            prev = cmd.duty;
        }
    }
}
