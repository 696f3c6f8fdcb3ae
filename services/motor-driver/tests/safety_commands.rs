//! The motor driver's answers to `rig reset` / `rig estop` (each tied to its command by the
//! command's token) and the e-stop's quiet time measured on the driver's own clock, whatever
//! clock the e-stop frames are stamped with. The driver is stepped as its process shell
//! does in lock-step: per cycle the faults, the frames, the commands, then `step` at the
//! cycle's (simulated) time.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_can::CanFrame;
use rig_config::RigConfig;
use rig_contract::safety::FaultTracker;
use rig_contract::{Fault, FaultCode, SafetyCommand, SafetyCommandCode, ServiceId, Stamp};
use rig_motor_driver::MotorDriver;
use rig_protocol::spec;

const MS: u64 = 1_000_000;
/// `ESTOP_QUIET_US` in 1 ms cycles.
const QUIET_CYCLES: u64 = spec::ESTOP_QUIET_US as u64 / 1_000;

/// The preset, with the MotorState timeout at its maximum (no motor node here: these tests
/// stay well within 1 s of the first step).
fn driver() -> MotorDriver {
    let mut c = RigConfig::preset("seed-ch2-assistive").unwrap();
    c.host.safety.motor_state_timeout_s = 1.0;
    MotorDriver::new(&c)
}

/// A command as `rig` makes it: its pid and the request's time identify it.
fn command(code: SafetyCommandCode, t_ns: u64) -> SafetyCommand {
    SafetyCommand {
        stamp: Stamp { seq: 0, t_ns },
        command: code as u8,
        reserved: [0; 7],
        requester_pid: 4242,
    }
}

/// One cycle at `t`: `frame` (if any) read, then `cmd` (if any), then the step; returns
/// the faults the cycle published.
fn cycle(
    d: &mut MotorDriver,
    t: u64,
    frame: Option<CanFrame>,
    cmd: Option<&SafetyCommand>,
) -> Vec<Fault> {
    if let Some(f) = frame {
        d.on_frame(&f);
    }
    if let Some(c) = cmd {
        d.answer_safety_command(c, t);
    }
    let _ = d.step(t);
    let mut out = Vec::new();
    d.drain_faults(|f| out.push(f));
    out
}

/// The one answer to `c` among `faults` (panics unless there is exactly one).
fn answer(c: &SafetyCommand, faults: &[Fault]) -> Fault {
    let a: Vec<&Fault> = faults.iter().filter(|f| c.is_answered_by(f)).collect();
    assert_eq!(a.len(), 1, "one answer to {c:?} expected: {faults:?}");
    *a[0]
}

fn estop_frame(node: spec::Node, stamp_ns: u64) -> CanFrame {
    CanFrame::standard(spec::estop_spec(node).id, &[0, 0, 0, 0])
        .unwrap()
        .with_timestamp(stamp_ns)
}

/// E-stop frames stamped on `frame_clock(k)` (k: the cycle) while the driver runs on
/// simulated time from 1 s: three frames 10 ms apart (as `rig estop` sends them), then a
/// reset every cycle. The reset must be refused, naming the frame's node, until exactly
/// `ESTOP_QUIET_US` of the driver's own time after the cycle that read the last frame, and
/// accepted in that cycle; the driver's `e-stop` fault ends in the same cycle.
fn quiet_time_is_measured_on_the_drivers_clock(frame_clock: impl Fn(u64) -> u64) {
    let mut d = driver();
    let t0 = 1_000 * MS;
    let t = |k: u64| t0 + k * MS;
    let mut k = 0;
    for _ in 0..10 {
        assert!(cycle(&mut d, t(k), None, None).is_empty());
        k += 1;
    }
    let mut last_frame_cycle = 0;
    let mut estop_on = None;
    for i in 0..3 {
        for j in 0..10 {
            let frame = (j == 0).then(|| estop_frame(spec::Node::Host, frame_clock(k)));
            let faults = cycle(&mut d, t(k), frame, None);
            if j == 0 {
                last_frame_cycle = k;
            }
            if i == 0 && j == 0 {
                estop_on = faults
                    .iter()
                    .find(|f| f.fault_code() == Some(FaultCode::EStop) && f.active)
                    .copied();
            }
            k += 1;
        }
    }
    let on = estop_on.expect("the first e-stop frame raises e-stop in its cycle");
    assert_eq!(on.detail, u64::from(spec::Node::Host as u8));
    assert_eq!(
        on.stamp.t_ns,
        t(10),
        "stamped with the driver's cycle, not the frame"
    );
    assert!(d.latched().is_some());
    // A reset each cycle until one is accepted (bounded: 10 × the quiet time). The
    // driver's `e-stop` stays active meanwhile (the accepted reset publishes its end).
    let mut accepted = None;
    let mut n = 0u64;
    while accepted.is_none() && k < last_frame_cycle + 10 * QUIET_CYCLES {
        n += 1;
        let c = command(SafetyCommandCode::Reset, n);
        let faults = cycle(&mut d, t(k), None, Some(&c));
        let a = answer(&c, &faults);
        let estop_ended = faults
            .iter()
            .any(|f| f.fault_code() == Some(FaultCode::EStop) && !f.active);
        match a.fault_code() {
            Some(FaultCode::ResetRefused) => {
                assert!(
                    !estop_ended,
                    "e-stop ended before the quiet time: {faults:?}"
                );
                assert_eq!(a.detail, FaultCode::EStop as u64, "{}", a.describe());
                // The node's CAN id, not a ServiceId.
                assert_eq!(
                    a.value,
                    f64::from(spec::Node::Host as u8),
                    "{}",
                    a.describe()
                );
                assert!(d.latched().is_some());
            }
            Some(FaultCode::Reset) => {
                assert_eq!(a.detail, FaultCode::EStop as u64, "the cause cleared");
                assert!(d.latched().is_none());
                // Every onset gets an end: the reset publishes the end of the e-stop it
                // cleared, and of the latch.
                assert!(estop_ended, "no end of the e-stop at the reset: {faults:?}");
                assert!(
                    faults
                        .iter()
                        .any(|f| f.fault_code() == Some(FaultCode::Latched) && !f.active),
                    "{faults:?}"
                );
                accepted = Some(k);
            }
            other => panic!("not an answer to a reset: {other:?}"),
        }
        k += 1;
    }
    assert_eq!(
        accepted,
        Some(last_frame_cycle + QUIET_CYCLES),
        "the reset must be accepted exactly {QUIET_CYCLES} cycles after the last e-stop frame was read"
    );
    // And the latch stays clear: no e-stop left over from the frames.
    for _ in 0..QUIET_CYCLES {
        let faults = cycle(&mut d, t(k), None, None);
        assert!(faults.is_empty(), "{faults:?}");
        k += 1;
    }
    assert!(d.latched().is_none());
}

#[test]
fn estop_frames_stamped_by_a_monotonic_clock_ahead_of_simulated_time_let_a_reset_through_after_100_ms_of_the_drivers_time()
 {
    // `rig estop` on a lock-step rig: CLOCK_MONOTONIC stamps (~10 000 s) against a driver at
    // ~1 s of simulated time. Before the fix the quiet time never passed.
    quiet_time_is_measured_on_the_drivers_clock(|k| 10_000_000 * MS + k * MS);
}

#[test]
fn estop_frames_stamped_by_a_clock_far_behind_the_driver_refuse_a_reset_for_100_ms_of_the_drivers_time()
 {
    // Frames stamped near 0 (a lock-step sender's simulated time) against a driver at 1 s:
    // before the fix the quiet time had passed before the frame was even read.
    quiet_time_is_measured_on_the_drivers_clock(|_| 0);
}

#[test]
fn an_estop_frame_read_in_the_same_cycle_as_a_reset_refuses_it() {
    let mut d = driver();
    let t = |k: u64| 1_000 * MS + k * MS;
    let _ = cycle(&mut d, t(0), None, None);
    let _ = cycle(&mut d, t(1), Some(estop_frame(spec::Node::Grip, 0)), None);
    for k in 2..(2 + 2 * QUIET_CYCLES) {
        let _ = cycle(&mut d, t(k), None, None);
    }
    // Quiet for 200 ms; a reset read after a (backlog) e-stop frame in the same cycle.
    let c = command(SafetyCommandCode::Reset, 1);
    let faults = cycle(
        &mut d,
        t(2 + 2 * QUIET_CYCLES),
        Some(estop_frame(spec::Node::Steering, 5)),
        Some(&c),
    );
    let a = answer(&c, &faults);
    assert_eq!(a.fault_code(), Some(FaultCode::ResetRefused), "{faults:?}");
    assert_eq!(
        (a.detail, a.value),
        (
            FaultCode::EStop as u64,
            f64::from(spec::Node::Steering as u8)
        )
    );
    assert!(d.latched().is_some());
}

#[test]
fn every_command_gets_exactly_one_answer_carrying_its_token() {
    let mut d = driver();
    let t = |k: u64| 2_000 * MS + k * MS;
    let mut k = 0;
    let mut next = |d: &mut MotorDriver, frame, cmd: Option<&SafetyCommand>| {
        let f = cycle(d, t(k), frame, cmd);
        k += 1;
        (k - 1, f)
    };
    let _ = next(&mut d, None, None);

    // A reset with nothing latched: `reset`, detail 0.
    let r1 = command(SafetyCommandCode::Reset, 11);
    let (_, f) = next(&mut d, None, Some(&r1));
    let a = answer(&r1, &f);
    assert_eq!((a.fault_code(), a.detail), (Some(FaultCode::Reset), 0));
    assert_eq!(a.source, ServiceId::MotorDriver as u8);
    assert_eq!(a.limit, r1.token_f64());

    // An e-stop: `latched` by the e-stop, with its token.
    let e1 = command(SafetyCommandCode::EStop, 12);
    let (k_e1, f) = next(&mut d, None, Some(&e1));
    let first = answer(&e1, &f);
    assert_eq!(first.fault_code(), Some(FaultCode::Latched));
    assert_eq!(first.detail, FaultCode::EStop as u64);
    assert_eq!(first.value, f64::from(ServiceId::MotorDriver as u8));
    assert_eq!(first.stamp.t_ns, t(k_e1));
    // The answer to another command does not answer this one, nor the other way round.
    assert!(!r1.is_answered_by(&first));

    // A second e-stop while latched: the latch restated (its own time and cause), with the
    // second command's token; not the first answer again.
    let _ = next(&mut d, None, None);
    let e2 = command(SafetyCommandCode::EStop, 13);
    let (_, f) = next(&mut d, None, Some(&e2));
    let again = answer(&e2, &f);
    assert!(!e1.is_answered_by(&again));
    assert_eq!(again.fault_code(), Some(FaultCode::Latched));
    assert_eq!(
        (again.stamp.t_ns, again.detail, again.value),
        (first.stamp.t_ns, first.detail, first.value)
    );
    assert_eq!(again.limit, e2.token_f64());

    // Another service's safety fault is active: refused, naming it and its source.
    let mut plant = FaultTracker::new(ServiceId::Plant);
    let on = plant
        .update(FaultCode::TorqueRange, true, 5, 0, 41.0, 40.0)
        .unwrap();
    d.on_fault(&on);
    let r2 = command(SafetyCommandCode::Reset, 14);
    let (_, f) = next(&mut d, None, Some(&r2));
    let a = answer(&r2, &f);
    assert_eq!(a.fault_code(), Some(FaultCode::ResetRefused));
    assert_eq!(
        (a.detail, a.value),
        (
            FaultCode::TorqueRange as u64,
            f64::from(ServiceId::Plant as u8)
        )
    );
    assert!(d.latched().is_some());

    // It ends: the next reset clears the latch set by the e-stop.
    let off = plant
        .update(FaultCode::TorqueRange, false, 6, 0, 1.0, 40.0)
        .unwrap();
    d.on_fault(&off);
    let r3 = command(SafetyCommandCode::Reset, 15);
    let (_, f) = next(&mut d, None, Some(&r3));
    let a = answer(&r3, &f);
    assert_eq!(
        (a.fault_code(), a.detail),
        (Some(FaultCode::Reset), FaultCode::EStop as u64)
    );
    assert!(d.latched().is_none());
    // None of the earlier commands takes this answer.
    for c in [r1, r2, e1, e2] {
        assert!(!c.is_answered_by(&a), "{c:?}");
    }
}

#[test]
fn untokened_commands_are_acted_on_but_their_answers_answer_no_request() {
    // `on_safety_command` (the in-process rig's path) acts the same; its answers carry no
    // token (limit 0), so no `rig` request can mistake them for its own.
    let mut d = driver();
    d.on_safety_command(&command(SafetyCommandCode::EStop, 1), MS);
    assert!(d.latched().is_some());
    let mut out = Vec::new();
    d.drain_faults(|f| out.push(f));
    let latched = out
        .iter()
        .find(|f| f.fault_code() == Some(FaultCode::Latched))
        .unwrap();
    assert_eq!(latched.limit, 0.0);
    assert!(!command(SafetyCommandCode::EStop, 1).is_answered_by(latched));
}
