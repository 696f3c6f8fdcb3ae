#![allow(clippy::unwrap_used, clippy::expect_used)]
//! One lock-step test per row of the hazard table (docs/safety.md): each injects or provokes
//! the hazard at a known step, and asserts the fault (code, source), the safe-state latch,
//! and the bound on detection + reaction in 1 kHz cycles: the motor node's bridge is off
//! (the emulator's truth) within the stated number of steps.

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};

use rig_can::vbus::{BusFaults, FaultConfig, FaultStats, VbusOptions, VirtualBus};
use rig_can::{CanBus, CanFrame};
use rig_config::{RigConfig, Scenario};
use rig_contract::{
    Fault, FaultCode, MotorModeCode, SafetyCommand, SafetyCommandCode, ServiceId, Severity, Stamp,
};
use rig_core::SimClock;
use rig_protocol::{MotorCommand, MotorMode};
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

/// The impedance law never asks for more than `host.plant.command_current_limit_a` (below
/// the fault's threshold, docs/safety.md), so the over-current is provoked as what the law did
/// not ask for: from step 300 every Duty MotorCommand the host sends is rewritten, with a
/// correct CRC and the host's own counter, to duty ±0.8 (a host whose command path after the
/// plant is broken). The node applies it, its current runs to the bridge's chopper limit, and
/// the motor driver latches in the cycle the MotorState shows |i| above the limit. On the seed
/// preset (90 A) and on a narrowed one (60 A, the law saturated at 50 A).
#[test]
fn current_out_of_range_latches_in_the_cycle_it_is_seen() {
    for narrowed in [false, true] {
        let mut r = rig("uncooperative-assistive", |c| {
            if narrowed {
                c.host.safety.current_limit_a = 60.0;
                c.host.plant.command_current_limit_a = 50.0;
                // Z_A's bounds must stay realisable at 50 A (2 N·m): a narrower working range.
                c.automation.realisable_angle_error_rad = 0.05;
                c.automation.realisable_rate_error_rad_per_s = 0.1;
            }
        });
        let limit = r.config().host.safety.current_limit_a;
        const FROM: u64 = 300;
        let step = Arc::new(AtomicU32::new(0));
        let seen = step.clone();
        r.set_command_tap(Box::new(move |k, frames| {
            seen.store(k as u32, Ordering::Relaxed);
            if k < FROM {
                return;
            }
            for f in frames.iter_mut() {
                let Ok((cmd, counter)) = MotorCommand::decode(f.id(), f.data()) else {
                    continue;
                };
                if cmd.mode != MotorMode::Duty {
                    continue;
                }
                let duty = if cmd.duty < 0.0 { -0.8 } else { 0.8 };
                let raw = MotorCommand {
                    mode: MotorMode::Duty,
                    duty,
                }
                .encode(counter);
                *f = CanFrame::standard(raw.raw_id(), raw.payload())
                    .unwrap()
                    .with_timestamp(f.timestamp_ns);
            }
        }));
        let latched = run_until_latched(&mut r, 2_000);
        let (at, f) = first(&r, FaultCode::CurrentRange)
            .unwrap_or_else(|| panic!("no current-range: {:?}", r.faults()));
        assert_eq!(f.source, ServiceId::MotorDriver as u8);
        assert!(f.value.abs() > limit && f.limit == limit, "{f:?}");
        assert_eq!(latched, at, "latched in the detecting step");
        assert!(
            at > FROM && at <= FROM + 5,
            "latched at step {at}, the forced duty from {FROM}"
        );
        // Before the forced duty the law's current stayed below the limit.
        assert!(
            r.faults()
                .iter()
                .all(|(k, f)| *k > FROM || f.code != FaultCode::CurrentRange as u8)
        );
        assert!(step.load(Ordering::Relaxed) > 0);
        assert_output_zero_after_latch(&mut r, 100);
    }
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
    // 100 ms later: accepted; the host's EStop_Host frames stop, and 110 ms after the last
    // one the node gets ClearFaults and the duty comes back (slewed).
    run(&mut r, 100);
    r.safety_command(command(SafetyCommandCode::Reset));
    r.step();
    assert!(r.motor_driver().latched().is_none(), "{:?}", r.faults());
    assert!(first(&r, FaultCode::Reset).is_some());
    run(&mut r, 100);
    assert!(
        r.hardware().motor_node().estop_latched(),
        "the node's quiet time"
    );
    run(&mut r, 15);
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

// ---------------------------------------------------------------------------------------------
// Faults on the virtual bus (hal/can's `VirtualBus` and its bus-wide `BusFaults`).

/// A rig domain of this test's own (`t<pid>-<n>-<tag>`); its files are removed when dropped.
struct Domain(String);

impl Domain {
    fn new(tag: &str) -> Self {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let mut name = format!("t{:x}-{n:x}-{tag}", std::process::id());
        name.truncate(rig_config::MAX_DOMAIN_LEN);
        Self(name)
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        if let Err(e) = rig_can::vbus::remove_domain_files(&self.0) {
            eprintln!("cleaning domain {}: {e}", self.0);
        }
    }
}

/// What one tap call put on the bus and what came off it, in one step.
#[derive(Debug, Clone)]
struct Hop {
    step: u64,
    sent: Vec<CanFrame>,
    delivered: Vec<CanFrame>,
}

struct Endpoints {
    clock: SimClock,
    cycle_ns: u64,
    /// Sends the emulated hardware's frames, receives the host's (as `rig-emu` does).
    emu: VirtualBus,
    /// Sends the host's MotorCommand, receives the hardware's (as `motor-driver` does).
    host: VirtualBus,
    /// Emulator → host, per step.
    up: Vec<Hop>,
    /// Host → emulator (MotorCommand), per step.
    down: Vec<Hop>,
    /// Last: removed once the endpoints are closed, by whoever lets go of them last (the
    /// test's [`Bus`] or the rig's taps).
    _domain: Domain,
}

impl Endpoints {
    /// Sends `frames` at the step's simulated time, from the emulator's endpoint (`up`) or
    /// the host's, and replaces them with what the other endpoint receives (after the bus's
    /// faults).
    fn carry(&mut self, step: u64, frames: &mut Vec<CanFrame>, up: bool) {
        self.clock.set_ns(step * self.cycle_ns);
        let (tx, rx) = if up {
            (&mut self.emu, &mut self.host)
        } else {
            (&mut self.host, &mut self.emu)
        };
        for f in frames.iter() {
            tx.send(f).unwrap();
        }
        let sent = std::mem::take(frames);
        while let Some(f) = rx.try_recv().unwrap() {
            frames.push(f);
        }
        let hop = Hop {
            step,
            sent,
            delivered: frames.clone(),
        };
        if up { &mut self.up } else { &mut self.down }.push(hop);
    }
}

/// The in-process rig's frames, both ways, through a real virtual bus of the configured
/// name and depth: the emulator's frames from an endpoint named like the emulator process,
/// the host's MotorCommand from one named like the motor-driver process, on the step's
/// simulated clock. So the bus-wide `BusFaults` act on them as in a multi-process lock-step
/// run: windows on simulated time, draws seeded by the fault's seed and the sender's name.
struct Bus {
    /// First: closed before the endpoints and their domain.
    faults: BusFaults,
    endpoints: Arc<Mutex<Endpoints>>,
}

impl Bus {
    fn install(r: &mut InProcessRig, tag: &str) -> Self {
        let domain = Domain::new(tag);
        let cfg = r.config();
        let rig_config::BusSection::Virtual {
            name,
            reader_queue_frames,
        } = &cfg.bus
        else {
            panic!("not a virtual bus: {:?}", cfg.bus);
        };
        let faults = BusFaults::open(&domain.0, name, *reader_queue_frames).unwrap();
        let clock = SimClock::new(0);
        let open = |service: ServiceId| {
            let options = VbusOptions::default()
                .node_name(service.name())
                .clock(Arc::new(clock.clone()));
            VirtualBus::open_section(&domain.0, &cfg.bus, options).unwrap()
        };
        let endpoints = Arc::new(Mutex::new(Endpoints {
            emu: open(ServiceId::Emulator),
            host: open(ServiceId::MotorDriver),
            clock: clock.clone(),
            cycle_ns: r.hardware().cycle_ns(),
            up: Vec::new(),
            down: Vec::new(),
            _domain: domain,
        }));
        let e = Arc::clone(&endpoints);
        r.set_frame_tap(Box::new(move |step, frames| {
            e.lock().unwrap().carry(step, frames, true);
        }));
        let e = Arc::clone(&endpoints);
        r.set_command_tap(Box::new(move |step, frames| {
            e.lock().unwrap().carry(step, frames, false);
        }));
        Self { faults, endpoints }
    }

    fn set(&self, c: &FaultConfig) {
        self.faults.set(c).unwrap();
    }

    /// Emulator → host frames of `id`, per step: (step, sent, delivered).
    fn up(&self, id: u32) -> Vec<(u64, Option<CanFrame>, Option<CanFrame>)> {
        let e = self.endpoints.lock().unwrap();
        let one = |fs: &[CanFrame]| {
            let mut it = fs.iter().filter(|f| f.raw_id() == id);
            let f = it.next().copied();
            assert!(it.next().is_none(), "one frame of {id:#x} per step");
            f
        };
        e.up.iter()
            .map(|h| (h.step, one(&h.sent), one(&h.delivered)))
            .collect()
    }

    /// The host's MotorCommand frames that reached the motor node, per step they were sent in.
    fn commands_delivered(&self) -> Vec<(u64, Option<CanFrame>)> {
        let e = self.endpoints.lock().unwrap();
        e.down
            .iter()
            .map(|h| {
                // Besides the MotorCommand the host sends Heartbeat_Host and, while
                // latched, EStop_Host.
                let command = |fs: &[CanFrame]| -> Vec<CanFrame> {
                    fs.iter()
                        .filter(|f| f.raw_id() == u32::from(MOTOR_COMMAND))
                        .copied()
                        .collect()
                };
                assert_eq!(command(&h.sent).len(), 1, "one MotorCommand per step");
                let delivered = command(&h.delivered);
                assert!(delivered.len() <= 1);
                (h.step, delivered.first().copied())
            })
            .collect()
    }

    fn stats(&self) -> (FaultStats, FaultStats) {
        let e = self.endpoints.lock().unwrap();
        (e.emu.fault_stats(), e.host.fault_stats())
    }
}

/// MotorCommand (docs/can-protocol.md): `Mode` bits 12..15, `Duty` bits 16..31 (i16, 1e-4).
fn motor_command(f: &CanFrame) -> (u8, f64) {
    assert_eq!(f.raw_id(), u32::from(MOTOR_COMMAND));
    let d = f.data();
    (
        d[1] >> 4,
        f64::from(i16::from_le_bytes([d[2], d[3]])) * 1e-4,
    )
}

/// MotorState's fault byte (bits 56..63; `WatchdogTripped`, bit 56, is its bit 0).
fn motor_state_fault_bits(f: &CanFrame) -> u8 {
    assert_eq!(f.raw_id(), MOTOR_STATE);
    f.data()[7]
}

/// One run of the MotorState E2E burst: from cycle `FROM` on, the bus corrupts MotorState
/// (0x182) frames with probability 0.2, 2 bits each, draws seeded with `seed`. Returns the
/// onset cycle and the corrupted cycles.
fn motor_state_e2e_burst(seed: u64) -> (u64, Vec<u64>) {
    const FROM: u64 = 2_000;
    let mut r = rig("uncooperative-assistive", |_| {});
    let bus = Bus::install(&mut r, "e2e");
    let cycle_ns = r.hardware().cycle_ns();
    bus.set(
        &FaultConfig {
            target_ids: vec![MOTOR_STATE],
            ..FaultConfig::corrupt(0.2, 2, seed)
        }
        .with_window(FROM * cycle_ns, u64::MAX),
    );
    run(&mut r, FROM);
    let latched = run_until_latched(&mut r, 1_000);
    let counts = r.motor_driver().motor_state_counts();

    // The bound, from what the bus did. The driver's checker accepts counter jumps up to
    // max_delta = motor_state_stale_after_s / fast_cycle_s (5): a run of n < max_delta
    // corrupted frames is n errors (`corrupt`, one per frame, in its cycle) and n more at
    // the next good frame (`OkLost(n)`, in that frame's cycle), so each corrupted frame
    // counts twice (as for SteeringState). The fault comes in the first cycle k whose
    // window (the last e2e_window_s / period_s = 100 cycles, k included) holds more than
    // e2e_max_errors_per_window (10) errors: the cycle of the 11th counted error while
    // they come faster than the window forgets them. The latch is set in that cycle; its
    // Disabled frame reaches the node in the next: the bridge is off at k + 1.
    let cfg = r.config();
    let s = &cfg.host.safety;
    let window = rig_contract::safety::cycles_of(s.e2e_window_s, cfg.host.plant.period_s);
    let max_delta =
        (cfg.host.motor_driver.motor_state_stale_after_s / cfg.nodes.fast_cycle_s).round() as u64;
    let mut errors = Vec::new();
    let mut corrupted = Vec::new();
    let mut run_len = 0u64;
    for (k, (step, sent, delivered)) in bus.up(MOTOR_STATE).into_iter().enumerate() {
        assert_eq!(step, k as u64);
        let (sent, delivered) = (sent.unwrap(), delivered.unwrap());
        assert_eq!(
            delivered.timestamp_ns,
            step * cycle_ns,
            "stamped on simulated time"
        );
        if sent.data() != delivered.data() {
            assert!(step >= FROM, "corrupted before the window: cycle {step}");
            corrupted.push(step);
            run_len += 1;
            assert!(
                run_len < max_delta,
                "a run of {run_len} corruptions at {step}: the checker resynchronises, \
                 the model above does not hold (pick another seed)"
            );
            errors.push(1);
        } else {
            errors.push(std::mem::take(&mut run_len));
        }
    }
    let in_window = |k: usize| -> u64 {
        errors[(k + 1).saturating_sub(window as usize)..=k]
            .iter()
            .sum()
    };
    let onset = (0..errors.len())
        .find(|&k| in_window(k) > s.e2e_max_errors_per_window)
        .expect("the window never held more than the bound") as u64;
    let before: Vec<u64> = corrupted.iter().copied().filter(|&c| c <= onset).collect();
    eprintln!(
        "seed {seed}: onset cycle {onset} ({} after the first corruptible frame), \
         {} corruptions up to it, {} errors in the window",
        onset - FROM + 1,
        before.len(),
        in_window(onset as usize)
    );

    // The driver counted exactly what the bus did.
    assert_eq!(bus.stats().0.corrupted, corrupted.len() as u64);
    assert_eq!(counts.corrupt, before.len() as u64, "{counts:?}");
    let lost: u64 = errors[..=onset as usize].iter().sum::<u64>() - before.len() as u64;
    assert_eq!(counts.lost, lost, "{counts:?}");
    assert_eq!(
        counts.repeated + counts.wrong_sequence + counts.undecodable,
        0
    );

    let (at, f) = first(&r, FaultCode::MotorStateE2eBurst).unwrap();
    assert_eq!(f.source, ServiceId::MotorDriver as u8);
    assert_eq!(f.severity, Severity::Safety as u8);
    assert_eq!(
        f.detail,
        in_window(onset as usize),
        "errors in the window when it fired"
    );
    assert_eq!(
        (f.value, f.limit),
        (f.detail as f64, s.e2e_max_errors_per_window as f64)
    );
    assert_eq!(
        at, onset,
        "detected in the cycle the window crossed the bound"
    );
    assert_eq!(latched, at, "latched in the detecting cycle");
    let cause = r.motor_driver().latched().unwrap();
    assert_eq!(cause.code, FaultCode::MotorStateE2eBurst as u8);
    let others: Vec<_> = r
        .faults()
        .iter()
        .filter(|(_, f)| f.is_safety_onset() && f.code != FaultCode::MotorStateE2eBurst as u8)
        .collect();
    assert!(others.is_empty(), "{others:?}");

    assert_output_zero_after_latch(&mut r, 50);
    // The bus's MotorCommand frames: Duty until the latch, Disabled with duty 0 from the
    // latching cycle's frame on (which the node reads in the next cycle).
    let commands = bus.commands_delivered();
    for (step, frame) in &commands {
        let (mode, duty) = motor_command(&frame.expect("no MotorCommand dropped"));
        if *step >= at {
            assert_eq!(
                (mode, duty),
                (MotorModeCode::Disabled as u8, 0.0),
                "frame of cycle {step}"
            );
        } else if *step + 1 == at {
            assert_eq!(mode, MotorModeCode::Duty as u8, "the loop drove the motor");
        }
    }
    assert_eq!(commands.last().unwrap().0, at + 50);
    (onset, corrupted)
}

#[test]
fn a_motor_state_e2e_burst_on_the_bus_latches_the_safe_state_deterministically() {
    let a = motor_state_e2e_burst(42);
    let b = motor_state_e2e_burst(42);
    assert_eq!(
        a, b,
        "same seed: the same frames corrupted, the same onset cycle"
    );
    // Another seed corrupts other frames; the bound above holds for it too.
    let c = motor_state_e2e_burst(7);
    assert_ne!(a.1, c.1);
}

/// MotorState's `AppliedDuty` (bits 16..31, i16, 1e-4) and `Mode` (bits 12..15).
fn motor_state_duty_mode(f: &CanFrame) -> (f64, u8) {
    let d = f.data();
    (
        f64::from(i16::from_le_bytes([d[2], d[3]])) * 1e-4,
        d[1] >> 4,
    )
}

#[test]
fn dropped_motor_commands_trip_the_node_watchdog_and_latch_motor_node_fault() {
    const FROM: u64 = 2_000;
    const UNTIL: u64 = 2_050;
    const AFTER: u64 = 300;
    let mut r = rig("uncooperative-assistive", |_| {});
    let bus = Bus::install(&mut r, "wdog");
    let cycle_ns = r.hardware().cycle_ns();
    // Every MotorCommand (0x202) the host sends in cycles FROM..UNTIL is dropped on the bus.
    bus.set(
        &FaultConfig {
            target_ids: vec![u32::from(MOTOR_COMMAND)],
            ..FaultConfig::drop(1.0, 1)
        }
        .with_window(FROM * cycle_ns, UNTIL * cycle_ns),
    );
    let w = r.config().nodes.motor_watchdog_cycles;
    assert!(UNTIL - FROM > w, "the drop outlasts the watchdog");
    // The bound: the node reads the frame of cycle FROM - 1 in cycle FROM; from FROM + 1 on
    // it reads none, and its watchdog (armed: the last command was Duty) trips in the
    // w-th cycle without one, FROM + w: the bridge is off in that cycle (w cycles after
    // the first dropped frame, the hazard's first cycle), and that cycle's MotorState
    // carries WatchdogTripped. The motor driver reads it in the same cycle and latches
    // motor-node-fault then (0 + 0: the node is at zero already).
    let trip = FROM + w;
    let mut records = Vec::new();
    for _ in 0..UNTIL + AFTER {
        records.push(r.step());
    }
    let up = bus.up(MOTOR_STATE);
    let commands = bus.commands_delivered();
    // Before: the loop drove the motor, the node ran on the host's commands.
    let (mode, duty) = motor_command(&commands[FROM as usize - 1].1.unwrap());
    assert_eq!(mode, MotorModeCode::Duty as u8);
    assert!(duty != 0.0);
    for k in FROM..trip {
        let rec = &records[k as usize];
        assert!(
            rec.truth.bridge.duty() != 0.0,
            "cycle {k}: the node still drives its last command before the watchdog trips"
        );
        assert_eq!(
            motor_state_fault_bits(&up[k as usize].2.unwrap()),
            0,
            "cycle {k}"
        );
        assert_eq!(rec.motor.node_fault_bits, 0, "cycle {k}");
    }
    assert!(
        r.faults()
            .iter()
            .all(|(s, f)| *s >= trip || !f.is_safety_onset()),
        "nothing detected before the trip: {:?}",
        r.faults()
    );
    // The trip: the bridge off, WatchdogTripped on the bus (the only fault bit), Disabled
    // with duty 0 in the node's own MotorState.
    let bits = 1u8; // WatchdogTripped, bit 56 (rig_motor_driver::motor_fault_bits: bit 0)
    for k in trip..UNTIL + AFTER {
        let rec = &records[k as usize];
        assert_eq!(rec.truth.bridge.duty(), 0.0, "cycle {k}: the bridge is off");
        let state = up[k as usize].2.unwrap();
        assert_eq!(motor_state_fault_bits(&state) & bits, bits, "cycle {k}");
        assert_eq!(
            motor_state_duty_mode(&state),
            (0.0, MotorModeCode::Disabled as u8),
            "cycle {k}"
        );
    }
    assert_eq!(motor_state_fault_bits(&up[trip as usize].2.unwrap()), bits);
    // The first frame after the gap is longer than the node's staleness bound (its checker's
    // max_delta = w): the node restarts its checker and accepts it as `Initial` (no event
    // bit, nothing rejected); the gap shows as the latched WatchdogTripped, beside the
    // EStopLatched of the host's EStop_Host frames since its latch (they were not dropped).
    let estop = 1u8 << 3; // EStopLatched, bit 59
    assert_eq!(
        motor_state_fault_bits(&up[trip as usize + 1].2.unwrap()),
        bits | estop,
        "the node latched on the host's first EStop_Host"
    );
    assert_eq!(
        motor_state_fault_bits(&up[UNTIL as usize].2.unwrap()),
        bits | estop
    );
    assert_eq!(
        motor_state_fault_bits(&up[UNTIL as usize + 1].2.unwrap()),
        bits | estop
    );
    assert_eq!(r.hardware().motor_counters().checker_restarts, 1);
    assert_eq!(r.hardware().motor_counters().rejected, 0);
    assert_eq!(records[trip as usize].motor.node_fault_bits, bits);
    let (at, f) = first(&r, FaultCode::MotorNodeFault).unwrap();
    assert_eq!(at, trip, "motor-node-fault in the cycle of the trip");
    assert_eq!(f.source, ServiceId::MotorDriver as u8);
    assert_eq!(f.severity, Severity::Safety as u8);
    assert_eq!(f.detail, u64::from(bits), "the node's fault bits");
    let latches: Vec<_> = r
        .faults()
        .iter()
        .filter(|(_, f)| f.code == FaultCode::Latched as u8)
        .collect();
    assert_eq!(latches.len(), 1, "{latches:?}");
    assert_eq!(latches[0].0, trip, "latched in the cycle of the trip");
    assert_eq!(
        r.motor_driver().latched().unwrap().code,
        FaultCode::MotorNodeFault as u8
    );
    // On the bus: nothing reached the node from FROM to UNTIL; from UNTIL on the host's
    // frames do, and they say Disabled with duty 0 (the latch holds).
    assert_eq!(bus.stats().1.dropped, UNTIL - FROM);
    for (step, frame) in &commands {
        match frame {
            None => assert!(
                (FROM..UNTIL).contains(step),
                "frame of cycle {step} dropped"
            ),
            Some(f) => {
                assert!(
                    !(FROM..UNTIL).contains(step),
                    "frame of cycle {step} delivered"
                );
                if *step >= trip {
                    assert_eq!(
                        motor_command(f),
                        (MotorModeCode::Disabled as u8, 0.0),
                        "frame of cycle {step}"
                    );
                }
            }
        }
    }
    // After the drop: the node reads commands again, but the host's latch and the node's
    // watchdog latch stay set (only `rig reset` clears them) and the output stays zero.
    let accepted = r.hardware().motor_counters().accepted;
    assert!(r.motor_driver().latched().is_some());
    assert!(r.hardware().motor_node().watchdog_tripped());
    run(&mut r, 10);
    assert_eq!(r.hardware().motor_counters().accepted, accepted + 10);
    assert!(r.motor_driver().latched().is_some());
    assert!(r.hardware().motor_node().watchdog_tripped());
    // `rig reset`: nothing else is active, so it is accepted and ends `motor-node-fault`;
    // its ClearFaults (110 ms after the host's last EStop_Host) clears the node's latches,
    // and the duty slews up again.
    r.safety_command(command(SafetyCommandCode::Reset));
    r.step();
    assert!(r.motor_driver().latched().is_none(), "{:?}", r.faults());
    assert!(
        r.faults()
            .iter()
            .any(|(_, f)| f.code == FaultCode::MotorNodeFault as u8 && !f.active),
        "the reset ends what it cleared"
    );
    run(&mut r, 111);
    assert!(!r.hardware().motor_node().watchdog_tripped());
    assert!(!r.hardware().motor_node().estop_latched());
    let mut back = false;
    for _ in 0..200 {
        back |= r.step().truth.bridge.duty() != 0.0;
    }
    assert!(back, "torque never came back after the reset");
    assert!(r.motor_driver().latched().is_none(), "{:?}", r.faults());
    assert_eq!(
        r.faults()
            .iter()
            .filter(|(_, f)| f.code == FaultCode::MotorNodeFault as u8 && f.active)
            .count(),
        1,
        "no second onset after the reset"
    );
}
