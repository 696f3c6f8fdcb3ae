#![allow(clippy::unwrap_used, clippy::expect_used)]
//! One lock-step test per row of the hazard table (docs/safety.md): each injects or provokes
//! the hazard at a known step, and asserts the fault (code, source), the safe-state latch,
//! and the bound on detection + reaction in 1 kHz cycles: the motor node's bridge is off
//! (the emulator's truth) within the stated number of steps.

use rig_can::CanFrame;
use rig_config::{RigConfig, Scenario};
use rig_contract::{
    Fault, FaultCode, SafetyCommand, SafetyCommandCode, ServiceId, Severity, Stamp,
};
use rig_runner::InProcessRig;

const STEERING_STATE: u32 = 0x183;
const MOTOR_STATE: u32 = 0x182;

fn rig(scenario: &str, tweak: impl FnOnce(&mut RigConfig)) -> InProcessRig {
    let s = Scenario::shipped(scenario).unwrap();
    let mut cfg = s.rig_config(&s.name).unwrap();
    tweak(&mut cfg);
    cfg.check("test").unwrap();
    InProcessRig::with_config(cfg, &s).unwrap()
}

/// The first fault with `code` (step, fault).
fn first(rig: &InProcessRig, code: FaultCode) -> Option<(u64, Fault)> {
    rig.faults()
        .iter()
        .find(|(_, f)| f.code == code as u8 && f.active)
        .copied()
}

/// Runs until the motor driver latched (at most `max` steps); returns the step it latched in.
fn run_until_latched(rig: &mut InProcessRig, max: u64) -> u64 {
    for _ in 0..max {
        let t = rig.time_ns();
        rig.step();
        if rig.motor_driver().latched().is_some() {
            return t / 1_000_000;
        }
    }
    panic!("no latch within {max} steps; faults: {:?}", rig.faults());
}

/// After the latch: the bridge is off within one step and stays off for `hold` steps.
fn assert_output_zero_after_latch(rig: &mut InProcessRig, hold: u64) -> u64 {
    let mut zero_after = None;
    for k in 1..=hold {
        let r = rig.step();
        if r.truth.bridge.duty() == 0.0 {
            zero_after.get_or_insert(k);
        } else {
            assert!(
                zero_after.is_none(),
                "output came back {k} steps after the latch"
            );
        }
        assert_eq!(
            r.motor.commanded_duty, 0.0,
            "latched: the driver commands 0"
        );
    }
    let k = zero_after.expect("the bridge never went off");
    assert!(k <= 1, "bridge off {k} steps after the latch (bound: 1)");
    k
}

fn run(rig: &mut InProcessRig, steps: u64) {
    for _ in 0..steps {
        rig.step();
    }
}

#[test]
fn nominal_scenarios_raise_no_safety_fault() {
    for s in [
        "uncooperative-assistive",
        "uncooperative-active-safety",
        "cooperative-assistive",
        "cooperative-active-safety",
    ] {
        let mut r = rig(s, |_| {});
        run(&mut r, 15_000);
        let safety: Vec<_> = r
            .faults()
            .iter()
            .filter(|(_, f)| f.severity == Severity::Safety as u8)
            .collect();
        assert!(safety.is_empty(), "{s}: {safety:?}");
        assert!(r.motor_driver().latched().is_none(), "{s}");
    }
}

#[test]
fn missing_steering_frames_latch_the_safe_state_within_11_cycles() {
    let mut r = rig("uncooperative-assistive", |_| {});
    const FROM: u64 = 2_000;
    r.set_frame_tap(Box::new(|step, frames| {
        if step >= FROM {
            frames.retain(|f| f.raw_id() != STEERING_STATE);
        }
    }));
    run(&mut r, FROM);
    let latched = run_until_latched(&mut r, 100);
    let (at, f) = first(&r, FaultCode::SteeringTimeout).unwrap();
    assert_eq!(f.source, ServiceId::Sensors as u8);
    // Last frame at FROM-1; stale > 10 ms: the sample of step FROM-1+11.
    assert!(
        at - FROM < 11,
        "detected {} cycles after the last frame",
        at - FROM + 1
    );
    assert_eq!(latched, at, "latched in the detecting step");
    assert_output_zero_after_latch(&mut r, 50);
}

#[test]
fn a_steering_e2e_burst_latches_the_safe_state() {
    let mut r = rig("uncooperative-assistive", |_| {});
    const FROM: u64 = 2_000;
    // Every 5th SteeringState corrupted (20 %): never stale. Each corrupted frame counts
    // twice (corrupt, then the gap it leaves: lost at the next good frame), so the 11th
    // error in the 100-cycle window is the 6th corruption.
    r.set_frame_tap(Box::new(|step, frames| {
        if step >= FROM && step % 5 == 0 {
            for f in frames.iter_mut() {
                if f.raw_id() == STEERING_STATE {
                    f.data_mut()[0] ^= 0x01;
                }
            }
        }
    }));
    run(&mut r, FROM);
    let latched = run_until_latched(&mut r, 200);
    let (at, f) = first(&r, FaultCode::SteeringE2eBurst).unwrap();
    assert_eq!(f.source, ServiceId::Sensors as u8);
    assert_eq!(f.detail, 11, "errors in the window when it fired");
    assert_eq!(at, FROM + 25);
    assert_eq!(latched, at);
    assert!(first(&r, FaultCode::SteeringTimeout).is_none());
    assert_output_zero_after_latch(&mut r, 50);
}

#[test]
fn missing_motor_state_latches_within_11_cycles() {
    let mut r = rig("uncooperative-assistive", |_| {});
    const FROM: u64 = 2_000;
    r.set_frame_tap(Box::new(|step, frames| {
        if step >= FROM {
            frames.retain(|f| f.raw_id() != MOTOR_STATE);
        }
    }));
    run(&mut r, FROM);
    let latched = run_until_latched(&mut r, 100);
    let (at, f) = first(&r, FaultCode::MotorStateTimeout).unwrap();
    assert_eq!(f.source, ServiceId::MotorDriver as u8);
    assert!(at - FROM < 11);
    assert_eq!(latched, at);
    assert_output_zero_after_latch(&mut r, 50);
}

/// A range row: the fault comes in the first cycle whose value is beyond the limit.
fn range_row(
    scenario: &str,
    code: FaultCode,
    source: ServiceId,
    tweak: impl FnOnce(&mut RigConfig),
) {
    let mut r = rig(scenario, tweak);
    let latched = run_until_latched(&mut r, 15_000);
    let (at, f) = first(&r, code).unwrap_or_else(|| panic!("{code:?}: {:?}", r.faults()));
    assert_eq!(f.source, source as u8);
    assert!(f.value.abs() > f.limit, "{f:?}");
    assert_eq!(latched, at, "{code:?}: latched in the detecting step");
    assert_output_zero_after_latch(&mut r, 100);
}

#[test]
fn angle_out_of_range_latches_in_the_cycle_it_is_seen() {
    range_row(
        "cooperative-assistive",
        FaultCode::AngleRange,
        ServiceId::Plant,
        |c| c.host.safety.angle_limit_rad = 0.5,
    );
}

#[test]
fn rate_out_of_range_latches_in_the_cycle_it_is_seen() {
    range_row(
        "cooperative-assistive",
        FaultCode::RateRange,
        ServiceId::Plant,
        |c| c.host.safety.rate_limit_rad_per_s = 0.2,
    );
}

#[test]
fn current_out_of_range_latches_in_the_cycle_it_is_seen() {
    range_row(
        "uncooperative-assistive",
        FaultCode::CurrentRange,
        ServiceId::MotorDriver,
        |c| c.host.safety.current_limit_a = 10.0,
    );
}

#[test]
fn bus_voltage_out_of_range_latches_at_the_first_motor_state() {
    let mut r = rig("uncooperative-assistive", |c| {
        c.host.safety.bus_voltage_min_v = 25.0;
    });
    let latched = run_until_latched(&mut r, 10);
    let (at, f) = first(&r, FaultCode::BusVoltageRange).unwrap();
    assert_eq!(f.source, ServiceId::MotorDriver as u8);
    assert_eq!((f.value, f.limit), (24.0, 25.0));
    assert!(at <= 1);
    assert_eq!(latched, at);
}

/// Seed §2.4's four-modes baseline with the ch. 2 preset's ideal actuator: the wheel-column
/// torsion mode goes unstable (docs/safety.md); the torque range stops it at 40 N·m.
#[test]
fn the_four_modes_torsion_oscillation_is_stopped_by_the_torque_range() {
    let mut r = rig("four-modes", |_| {});
    let latched = run_until_latched(&mut r, 15_000);
    let (at, f) = first(&r, FaultCode::TorqueRange).unwrap();
    assert_eq!(f.source, ServiceId::Plant as u8);
    assert_eq!(latched, at);
    assert!((13_000..14_500).contains(&at), "latched at step {at}");
    assert_output_zero_after_latch(&mut r, 1);
    // With the output off, the oscillation dies out: the driver's damping alone.
    let mut peak_late = 0.0f64;
    for k in 0..1_000 {
        let s = r.step();
        if k >= 500 {
            peak_late = peak_late.max(s.state.sensor_torque_nm.abs());
        }
        assert_eq!(s.truth.bridge.duty(), 0.0);
    }
    assert!(
        peak_late < 40.0,
        "τ_T still {peak_late} N·m 0.5-1 s after the latch"
    );
}

fn command(code: SafetyCommandCode) -> SafetyCommand {
    SafetyCommand {
        stamp: Stamp::default(),
        command: code as u8,
        reserved: [0; 7],
        requester_pid: 0,
    }
}

#[test]
fn an_estop_frame_latches_and_reset_waits_for_100_ms_of_quiet() {
    let mut r = rig("uncooperative-assistive", |_| {});
    run(&mut r, 2_000);
    // One EStop_Steering frame, damaged content: the motor node and the driver latch anyway.
    let t = r.time_ns();
    r.inject_frame(
        CanFrame::standard(0x003, &[0, 0, 0, 0])
            .unwrap()
            .with_timestamp(t),
    );
    let latched = run_until_latched(&mut r, 2);
    assert_eq!(latched, 2_000);
    let (_, f) = first(&r, FaultCode::EStop).unwrap();
    assert_eq!((f.source, f.detail), (ServiceId::MotorDriver as u8, 3));
    assert_output_zero_after_latch(&mut r, 50);
    assert!(r.hardware().motor_node().estop_latched());
    // 50 ms after the frame: refused.
    r.safety_command(command(SafetyCommandCode::Reset));
    r.step();
    assert!(r.motor_driver().latched().is_some());
    assert!(first(&r, FaultCode::ResetRefused).is_some());
    // 100 ms later: accepted; the node gets ClearFaults and the duty comes back (slewed).
    run(&mut r, 100);
    r.safety_command(command(SafetyCommandCode::Reset));
    r.step();
    assert!(r.motor_driver().latched().is_none(), "{:?}", r.faults());
    assert!(first(&r, FaultCode::Reset).is_some());
    run(&mut r, 5);
    assert!(!r.hardware().motor_node().estop_latched());
    let mut back = false;
    for _ in 0..200 {
        back |= r.step().truth.bridge.duty() != 0.0;
    }
    assert!(back, "torque never came back after the reset");
    assert!(r.motor_driver().latched().is_none(), "{:?}", r.faults());
}

#[test]
fn rig_estop_command_latches_in_the_next_cycle_and_reset_clears_it() {
    let mut r = rig("uncooperative-assistive", |_| {});
    run(&mut r, 1_000);
    r.safety_command(command(SafetyCommandCode::EStop));
    assert_eq!(run_until_latched(&mut r, 1), 1_000);
    assert_output_zero_after_latch(&mut r, 20);
    r.safety_command(command(SafetyCommandCode::Reset));
    r.step();
    assert!(r.motor_driver().latched().is_none());
}

#[test]
fn repeated_overruns_and_a_stall_latch_the_safe_state_in_real_time_only() {
    // The shell calls check_timing only in real time; here its inputs are given.
    let mut r = rig("uncooperative-assistive", |_| {});
    run(&mut r, 1_000);
    let t = r.time_ns();
    for k in 0..4 {
        r.plant_mut().check_timing(t, 0, 2_000_000, 0);
        r.step();
        assert!(
            r.motor_driver().latched().is_none(),
            "after {} overruns",
            k + 1
        );
    }
    r.plant_mut().check_timing(t, 0, 2_000_000, 0);
    assert_eq!(run_until_latched(&mut r, 1), 1_004);
    let (_, f) = first(&r, FaultCode::LoopOverrun).unwrap();
    assert_eq!(f.detail, 5);
    assert_output_zero_after_latch(&mut r, 10);

    let mut r = rig("uncooperative-assistive", |_| {});
    run(&mut r, 1_000);
    // A stall of 199 ms (skipped periods + lateness) is below the bound; 201 ms is not.
    let t = r.time_ns();
    r.plant_mut().check_timing(t, 500_000, 0, 198);
    r.step();
    assert!(r.motor_driver().latched().is_none());
    let t = r.time_ns();
    r.plant_mut().check_timing(t, 500_000, 0, 200);
    run_until_latched(&mut r, 1);
    assert!(first(&r, FaultCode::LoopStall).is_some());
}

#[test]
fn the_modulator_fallback_is_a_warning_not_a_latch() {
    // The NMPC with a divergence bound it cannot meet: every command is its fallback.
    let mut r = rig("uncooperative-assistive", |c| {
        c.host.modulator.policy = rig_config::host::ModulatorPolicy::Nmpc;
        c.nmpc.divergence_kkt_norm = 1e-12;
    });
    run(&mut r, 500);
    let (_, f) = first(&r, FaultCode::ModulatorFallback).unwrap();
    assert_eq!(f.source, ServiceId::Modulator as u8);
    assert_eq!(f.severity, Severity::Warning as u8);
    assert!(r.motor_driver().latched().is_none());
}

const MOTOR_COMMAND: u16 = 0x202;
const HEARTBEAT_STEERING: u16 = 0x703;

/// Adds `per_step` frames of `id` (zero payload of `dlc` bytes) to every step's frames
/// from step `from` on: another node babbling, as the host's services see it.
fn babble(r: &mut InProcessRig, id: u16, dlc: usize, per_step: usize, from: u64) {
    r.set_frame_tap(Box::new(move |step, frames| {
        if step >= from {
            let t = frames.first().map_or(0, |f| f.timestamp_ns);
            for _ in 0..per_step {
                frames.push(
                    CanFrame::standard(id, &[0; 8][..dlc])
                        .unwrap()
                        .with_timestamp(t),
                );
            }
        }
    }));
}

#[test]
fn a_node_babbling_a_loop_id_latches_when_the_window_exceeds_three_times_its_rate() {
    let mut r = rig("uncooperative-assistive", |_| {});
    const FROM: u64 = 2_000;
    const PER_STEP: u64 = 5; // 5 kHz of MotorCommand frames from another node
    babble(&mut r, MOTOR_COMMAND, 4, PER_STEP as usize, FROM);
    // The bound: 3 × (100 ms / 1 ms) = 300 MotorCommand frames per 100-cycle window. In
    // lock-step the sensors see no MotorCommand of the host's own (it goes to the node), so
    // the window holds 5 per babbled cycle: 300 / 5 = 60 cycles reach the bound, the 61st
    // crosses it.
    let s = &r.config().host.safety;
    assert_eq!((s.babble_window_s, s.babble_rate_factor), (0.1, 3.0));
    let bound = 300;
    let cycles = bound / PER_STEP + 1;
    run(&mut r, FROM);
    let latched = run_until_latched(&mut r, 200);
    let (at, f) = first(&r, FaultCode::BabbleLoopId).unwrap();
    assert_eq!(f.source, ServiceId::Sensors as u8);
    assert_eq!(f.severity, Severity::Safety as u8);
    assert_eq!(f.detail, u64::from(MOTOR_COMMAND));
    assert_eq!((f.value, f.limit), (bound as f64 + 1.0, bound as f64));
    assert_eq!(at, FROM + cycles - 1, "detected in babbled cycle {cycles}");
    assert_eq!(latched, at, "latched in the detecting step");
    assert_output_zero_after_latch(&mut r, 20);
    // Nothing else was wrong: no other SAFETY fault.
    let others: Vec<_> = r
        .faults()
        .iter()
        .filter(|(_, f)| f.is_safety_onset() && f.code != FaultCode::BabbleLoopId as u8)
        .collect();
    assert!(others.is_empty(), "{others:?}");
    // While it babbles, a reset is refused.
    r.safety_command(command(SafetyCommandCode::Reset));
    r.step();
    assert!(r.motor_driver().latched().is_some());
}

#[test]
fn a_node_babbling_a_heartbeat_id_is_a_warning_in_the_cycle() {
    let mut r = rig("uncooperative-assistive", |_| {});
    const FROM: u64 = 2_000;
    // Heartbeats are 10 Hz: 3 × 1 = 3 per 100 ms window; 4 in one cycle cross it (plus
    // the node's own heartbeat, if it fell in the window).
    babble(&mut r, HEARTBEAT_STEERING, 7, 4, FROM);
    run(&mut r, FROM + 1);
    let (at, f) = first(&r, FaultCode::BabbleOtherId).unwrap();
    assert_eq!(at, FROM, "detected in the first babbled cycle");
    assert_eq!(f.severity, Severity::Warning as u8);
    assert_eq!(f.detail, u64::from(HEARTBEAT_STEERING));
    assert_eq!(f.limit, 3.0);
    run(&mut r, 100);
    assert!(
        r.motor_driver().latched().is_none(),
        "a warning does not latch"
    );
}

fn error_frame(r: &InProcessRig, class: u32, crtl: u8) -> CanFrame {
    CanFrame::error_frame(class, [0, crtl, 0, 0, 0, 0, 0, 0]).with_timestamp(r.time_ns())
}

#[test]
fn a_bus_off_error_frame_latches_in_the_cycle_and_reset_waits_for_the_restart() {
    use rig_can::error_class::{BUSOFF, RESTARTED};
    let mut r = rig("uncooperative-assistive", |_| {});
    run(&mut r, 2_000);
    r.inject_frame(error_frame(&r, BUSOFF, 0));
    let latched = run_until_latched(&mut r, 1);
    assert_eq!(latched, 2_000);
    let (at, f) = first(&r, FaultCode::BusOff).unwrap();
    assert_eq!((at, f.source), (2_000, ServiceId::Sensors as u8));
    assert_eq!(f.severity, Severity::Safety as u8);
    assert_eq!(f.detail, u64::from(BUSOFF));
    assert_output_zero_after_latch(&mut r, 20);
    // Still bus-off: the reset is refused.
    r.safety_command(command(SafetyCommandCode::Reset));
    r.step();
    assert!(r.motor_driver().latched().is_some());
    assert!(first(&r, FaultCode::ResetRefused).is_some());
    // The controller restarts: the fault ends, and a reset is accepted.
    r.inject_frame(error_frame(&r, RESTARTED, 0));
    r.step();
    assert!(
        r.faults()
            .iter()
            .any(|(_, f)| f.code == FaultCode::BusOff as u8 && !f.active),
        "bus-off ended"
    );
    r.safety_command(command(SafetyCommandCode::Reset));
    r.step();
    assert!(r.motor_driver().latched().is_none(), "{:?}", r.faults());
}

#[test]
fn an_error_passive_controller_is_a_warning_until_error_active() {
    use rig_can::error_class::{CRTL, CRTL_ACTIVE, CRTL_RX_PASSIVE, CRTL_TX_PASSIVE};
    let mut r = rig("uncooperative-assistive", |_| {});
    run(&mut r, 1_000);
    r.inject_frame(error_frame(&r, CRTL, CRTL_TX_PASSIVE));
    r.step();
    let (at, f) = first(&r, FaultCode::ErrorPassive).unwrap();
    assert_eq!((at, f.source), (1_000, ServiceId::Sensors as u8));
    assert_eq!(f.severity, Severity::Warning as u8);
    assert_eq!(
        f.detail,
        (u64::from(CRTL) << 8) | u64::from(CRTL_TX_PASSIVE)
    );
    // RX passive as well: still one active fault, no new onset.
    r.inject_frame(error_frame(&r, CRTL, CRTL_RX_PASSIVE));
    run(&mut r, 100);
    let onsets = |r: &InProcessRig, active: bool| {
        r.faults()
            .iter()
            .filter(|(_, f)| f.code == FaultCode::ErrorPassive as u8 && f.active == active)
            .count()
    };
    assert_eq!(onsets(&r, true), 1);
    assert!(
        r.motor_driver().latched().is_none(),
        "a warning does not latch"
    );
    r.inject_frame(error_frame(&r, CRTL, CRTL_ACTIVE));
    r.step();
    assert_eq!(onsets(&r, false), 1, "ended at error-active");
    assert!(r.motor_driver().latched().is_none());
}
