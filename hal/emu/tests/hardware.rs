//! The emulated nodes, frame for frame: rates, E2E, the motor node's acceptance of commands,
//! limits, watchdog and e-stop latch, and the physics seen through the frames.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_can::CanFrame;
use rig_config::RigConfig;
use rig_emu::{BridgeOutput, DriverScenario, Hardware, IntentProfile};
use rig_protocol::{
    Checker, CounterGen, EStop, EStopReason, Heartbeat, Message, MotorCommand, MotorMode,
    MotorState, NmtState, Node, SteeringState, Verdict, decode_any,
};
use std::collections::HashMap;

fn cfg() -> RigConfig {
    RigConfig::preset("seed-ch2-assistive").unwrap()
}

fn hold(angle: f64) -> DriverScenario {
    DriverScenario {
        intent: IntentProfile::Constant { angle_rad: angle },
        seed: 7,
        road_torque_nm: 0.0,
        impedance: Vec::new(),
    }
}

fn to_can(raw: rig_protocol::RawFrame) -> CanFrame {
    CanFrame::standard(raw.raw_id(), raw.payload()).unwrap()
}

/// Runs `cycles` cycles, feeding `input(cycle)` frames before each, collecting all output.
fn run(
    hw: &mut Hardware,
    cycles: u64,
    mut input: impl FnMut(u64) -> Vec<CanFrame>,
) -> Vec<CanFrame> {
    let mut out = Vec::new();
    for k in 0..cycles {
        // The host is alive: its heartbeat every 100 cycles (the motor node needs it to be
        // Operational).
        if k % 100 == 0 {
            hw.receive(&host_heartbeat());
        }
        for f in input(k) {
            hw.receive(&f);
        }
        hw.tick(&mut |f| out.push(f));
    }
    out
}

fn host_heartbeat() -> CanFrame {
    to_can(
        Heartbeat {
            node: Node::Host,
            state: NmtState::Operational,
            uptime_ms: 0,
            error_count: 0,
        }
        .encode(),
    )
}

fn last_motor_state(frames: &[CanFrame]) -> MotorState {
    frames
        .iter()
        .rev()
        .find_map(|f| match decode_any(f.id(), f.data()) {
            Ok((Message::MotorState(s), _)) => Some(s),
            _ => None,
        })
        .unwrap()
}

#[test]
fn nodes_send_every_frame_at_its_rate_with_valid_e2e() {
    let mut hw = Hardware::new(&cfg(), &hold(0.0)).unwrap();
    let frames = run(&mut hw, 1000, |_| vec![]);
    let mut per_id: HashMap<u32, usize> = HashMap::new();
    let mut checkers: HashMap<u32, Checker> = HashMap::new();
    for f in &frames {
        *per_id.entry(f.raw_id()).or_default() += 1;
        let (msg, counter) = decode_any(f.id(), f.data()).unwrap_or_else(|e| panic!("{f}: {e}"));
        if counter.is_some() {
            let spec = msg.spec();
            let c = checkers
                .entry(f.raw_id())
                .or_insert_with(|| Checker::new(spec.id, 1));
            let v = c.check(f.data());
            assert!(matches!(v, Verdict::Initial | Verdict::Ok), "{f}: {v:?}");
        }
    }
    assert_eq!(
        per_id[&u32::from(SteeringState::SPEC.id)],
        1000,
        "steering state at 1 kHz"
    );
    assert_eq!(
        per_id[&u32::from(MotorState::SPEC.id)],
        1000,
        "motor state at 1 kHz"
    );
    assert_eq!(
        per_id[&u32::from(rig_protocol::GripForce::SPEC.id)],
        80,
        "grip at 80 Hz"
    );
    for node in [Node::Motor, Node::Steering, Node::Grip] {
        let id = u32::from(rig_protocol::spec::heartbeat_spec(node).id);
        assert_eq!(per_id[&id], 10, "{node:?} heartbeat at 10 Hz");
    }
    // Frames carry the simulated time of their cycle.
    assert!(
        frames
            .windows(2)
            .all(|w| w[0].timestamp_ns <= w[1].timestamp_ns)
    );
    assert_eq!(frames.last().unwrap().timestamp_ns, 999_000_000);
}

#[test]
fn with_the_motor_off_the_wheel_settles_at_the_drivers_fixed_intent() {
    // No column stiffness, no motor torque: the only static torque is K_H(θ_H − θ), so the
    // model's static equilibrium is θ_S = θ_SW = θ_H, with τ_T = 0.
    let mut hw = Hardware::new(&cfg(), &hold(0.5)).unwrap();
    let frames = run(&mut hw, 20_000, |_| vec![]);
    let cpr = hw.encoder_counts_per_rev() as f64;
    let (s, _) = frames
        .iter()
        .rev()
        .find_map(|f| SteeringState::decode(f.id(), f.data()).ok())
        .unwrap();
    let angle = s.angle_rad(cpr as u32);
    let lsb = std::f64::consts::TAU / cpr;
    assert!(
        (angle - 0.5).abs() <= 2.0 * lsb,
        "θ_S from the encoder = {angle}"
    );
    assert!(s.torque_nm.abs() < 0.03, "τ_T = {}", s.torque_nm);
    let truth = hw.truth();
    assert!((truth.plant.state.wheel_angle_rad - 0.5).abs() < 1e-3);
    assert_eq!(truth.bridge, BridgeOutput::Off);
}

#[test]
fn motor_node_accepts_valid_commands_with_its_own_limits_and_slew() {
    let c = cfg();
    let mut hw = Hardware::new(&c, &hold(0.0)).unwrap();
    let mut tx = CounterGen::new();
    let cmd = |tx: &mut CounterGen, duty| {
        to_can(
            MotorCommand {
                mode: MotorMode::Duty,
                duty,
            }
            .encode(tx.tick()),
        )
    };
    // Ask for full duty: the node limits it to nodes.motor_duty_limit and slews.
    let frames = run(&mut hw, 20, |_| vec![cmd(&mut tx, 1.0)]);
    let step = c.nodes.motor_duty_rate_limit_per_s * c.nodes.fast_cycle_s;
    let applied = hw.truth().bridge.duty();
    assert!(
        (applied - (20.0 * step).min(c.nodes.motor_duty_limit)).abs() < 1e-9,
        "{applied}"
    );
    let frames2 = run(&mut hw, 200, |_| vec![cmd(&mut tx, 1.0)]);
    assert!((hw.truth().bridge.duty() - c.nodes.motor_duty_limit).abs() < 1e-12);
    let st = last_motor_state(&frames2);
    assert_eq!(st.mode, MotorMode::Duty);
    assert!((st.applied_duty - c.nodes.motor_duty_limit).abs() < 1e-4);
    assert!(!st.faults.watchdog_tripped && !st.faults.crc_error_seen);
    assert!(
        hw.truth().plant.column_motor_torque_nm > 0.0,
        "positive duty, positive torque"
    );
    assert_eq!(hw.motor_counters().accepted, 220);
    drop(frames);
}

#[test]
fn motor_node_rejects_a_command_with_a_bad_crc() {
    let mut hw = Hardware::new(&cfg(), &hold(0.0)).unwrap();
    let mut tx = CounterGen::new();
    let good = |tx: &mut CounterGen| {
        to_can(
            MotorCommand {
                mode: MotorMode::Duty,
                duty: 0.001,
            }
            .encode(tx.tick()),
        )
    };
    run(&mut hw, 3, |_| vec![good(&mut tx)]);
    let before = hw.truth().bridge.duty();
    let mut bad = to_can(
        MotorCommand {
            mode: MotorMode::Duty,
            duty: 0.9,
        }
        .encode(tx.tick()),
    );
    bad.data_mut()[0] ^= 0x01; // corrupt the CRC byte
    let frames = run(&mut hw, 1, |_| vec![bad]);
    assert_eq!(hw.motor_counters().rejected, 1);
    assert!(
        (hw.truth().bridge.duty() - before).abs() < 1e-12,
        "bad command not applied"
    );
    assert!(last_motor_state(&frames).faults.crc_error_seen);
}

#[test]
fn watchdog_zeroes_the_output_after_the_configured_missed_commands_and_latches() {
    let c = cfg();
    let n = c.nodes.motor_watchdog_cycles;
    let mut hw = Hardware::new(&c, &hold(0.0)).unwrap();
    let mut tx = CounterGen::new();
    let mut cmd = |mode, duty| to_can(MotorCommand { mode, duty }.encode(tx.tick()));
    run(&mut hw, 50, |_| vec![cmd(MotorMode::Duty, 0.2)]);
    assert!(hw.truth().bridge.duty() > 0.19);
    // The host goes silent: output holds for n-1 cycles, and is zero from cycle n on.
    let mut zero_at = None;
    for k in 1..=n + 2 {
        run(&mut hw, 1, |_| vec![]);
        if zero_at.is_none() && hw.truth().bridge == BridgeOutput::Off {
            zero_at = Some(k);
        }
    }
    assert_eq!(
        zero_at,
        Some(n),
        "safe state after exactly {n} missed cycles"
    );
    assert!(hw.motor_node().watchdog_tripped());
    // Commands alone do not resume: the trip is latched.
    let frames = run(&mut hw, 10, |_| vec![cmd(MotorMode::Duty, 0.2)]);
    assert_eq!(hw.truth().bridge, BridgeOutput::Off);
    assert!(last_motor_state(&frames).faults.watchdog_tripped);
    // ClearFaults, then Duty again.
    run(&mut hw, 1, |_| vec![cmd(MotorMode::ClearFaults, 0.0)]);
    run(&mut hw, 5, |_| vec![cmd(MotorMode::Duty, 0.2)]);
    assert!(!hw.motor_node().watchdog_tripped());
    assert!(hw.truth().bridge.duty() > 0.0);
}

#[test]
fn any_estop_frame_latches_the_safe_state_until_cleared_after_quiet() {
    let mut hw = Hardware::new(&cfg(), &hold(0.0)).unwrap();
    let mut tx = CounterGen::new();
    let mut es = CounterGen::new();
    let mut cmd = |mode, duty| to_can(MotorCommand { mode, duty }.encode(tx.tick()));
    run(&mut hw, 20, |_| vec![cmd(MotorMode::Duty, 0.1)]);
    // Even a corrupted e-stop frame latches (fail-safe).
    let mut stop = to_can(
        EStop {
            source: Node::Host,
            reason: EStopReason::SupervisorCommand,
            detail: 0,
        }
        .encode(es.tick()),
    );
    stop.data_mut()[0] ^= 0xFF;
    let frames = run(&mut hw, 1, |k| {
        if k == 0 {
            vec![stop, cmd(MotorMode::Duty, 0.1)]
        } else {
            vec![]
        }
    });
    assert_eq!(
        hw.truth().bridge,
        BridgeOutput::Off,
        "zero output in the same cycle"
    );
    assert!(last_motor_state(&frames).faults.estop_latched);
    // ClearFaults within 100 ms of the e-stop does not clear it.
    run(&mut hw, 50, |_| vec![cmd(MotorMode::ClearFaults, 0.0)]);
    assert!(hw.motor_node().estop_latched());
    run(&mut hw, 60, |_| vec![cmd(MotorMode::ClearFaults, 0.0)]);
    assert!(!hw.motor_node().estop_latched());
    run(&mut hw, 3, |_| vec![cmd(MotorMode::Duty, 0.1)]);
    assert!(hw.truth().bridge.duty() > 0.0);
}

#[test]
fn two_runs_with_the_same_seed_give_identical_frames_and_another_seed_does_not() {
    let scenario = DriverScenario::seed_default(&cfg());
    let frames = |seed| {
        let mut hw = Hardware::new(
            &cfg(),
            &DriverScenario {
                seed,
                ..scenario.clone()
            },
        )
        .unwrap();
        run(&mut hw, 3000, |_| vec![])
    };
    let a = frames(1);
    assert_eq!(a, frames(1));
    assert_ne!(a, frames(2));
}

#[test]
fn watchdog_is_disarmed_while_the_output_is_disabled() {
    let c = cfg();
    let mut hw = Hardware::new(&c, &hold(0.0)).unwrap();
    let mut tx = CounterGen::new();
    let mut cmd = |mode, duty| to_can(MotorCommand { mode, duty }.encode(tx.tick()));
    run(&mut hw, 1, |_| vec![cmd(MotorMode::Disabled, 0.0)]);
    run(&mut hw, 10 * c.nodes.motor_watchdog_cycles, |_| vec![]);
    assert!(
        !hw.motor_node().watchdog_tripped(),
        "no trip while nothing was asked of the bridge"
    );
    run(&mut hw, 1, |_| vec![cmd(MotorMode::Duty, 0.1)]);
    run(&mut hw, c.nodes.motor_watchdog_cycles, |_| vec![]);
    assert!(
        hw.motor_node().watchdog_tripped(),
        "armed by a Duty command"
    );
}

#[test]
fn a_scenarios_impedance_schedule_moves_the_drivers_arm_impedance() {
    let s = rig_config::Scenario::shipped("four-modes").unwrap();
    let c = s.rig_config("four-modes").unwrap();
    let mut hw = Hardware::new(&c, &DriverScenario::from_scenario(&s)).unwrap();
    // Segment 1 (0-15 s): low Z̄_H = [0.1, 0.1]; segment 2 from 15 s: high [0.5, 1].
    run(&mut hw, 14_000, |_| vec![]);
    let z = hw.truth().driver.impedance;
    assert!(
        (z.stiffness_nm_per_rad - 0.1).abs() < 0.05,
        "low segment: {z:?}"
    );
    run(&mut hw, 10_000, |_| vec![]);
    let z = hw.truth().driver.impedance;
    // α = −1 s⁻¹: after 9 s the step response is within e⁻⁹ of the target, plus noise.
    assert!(
        (z.stiffness_nm_per_rad - 1.0).abs() < 0.1,
        "high segment: {z:?}"
    );
    assert!(
        (z.damping_nms_per_rad - 0.5).abs() < 0.1,
        "high segment: {z:?}"
    );
}

/// The event bits (CrcErrorSeen, SequenceErrorSeen) of a MotorState.
fn events(s: &MotorState) -> (bool, bool) {
    (s.faults.crc_error_seen, s.faults.sequence_error_seen)
}

/// The MotorState of each cycle.
fn motor_states(frames: &[CanFrame]) -> Vec<MotorState> {
    frames
        .iter()
        .filter_map(|f| MotorState::decode(f.id(), f.data()).ok().map(|(s, _)| s))
        .collect()
}

#[test]
fn event_bits_are_reported_once_in_the_next_motor_state_and_latched_bits_stay() {
    let c = cfg();
    let w = c.nodes.motor_watchdog_cycles;
    let mut hw = Hardware::new(&c, &hold(0.0)).unwrap();
    let mut tx = CounterGen::new();
    let mut cmd = |mode, duty| to_can(MotorCommand { mode, duty }.encode(tx.tick()));
    run(&mut hw, 20, |_| vec![cmd(MotorMode::Duty, 0.1)]);
    let corrupt = |mut f: CanFrame| {
        f.data_mut()[0] ^= 0x01;
        f
    };
    // Cycle 0: a good frame and its repeat; cycle 1: a good frame and a corrupted copy;
    // then 10 cycles of good frames only.
    let mut script = Vec::new();
    let a = cmd(MotorMode::Duty, 0.1);
    script.push(vec![a, a]);
    let b = cmd(MotorMode::Duty, 0.1);
    script.push(vec![b, corrupt(b)]);
    for _ in 0..10 {
        script.push(vec![cmd(MotorMode::Duty, 0.1)]);
    }
    let states = motor_states(&run(&mut hw, script.len() as u64, |k| {
        script[k as usize].clone()
    }));
    assert_eq!(states.len(), script.len());
    assert_eq!(
        events(&states[0]),
        (false, true),
        "the repeat, in its cycle"
    );
    assert_eq!(
        events(&states[1]),
        (true, false),
        "the CRC error, in its cycle"
    );
    for (k, s) in states.iter().enumerate().skip(2) {
        assert_eq!(
            events(s),
            (false, false),
            "cycle {k}: reported once, then clear"
        );
        assert_eq!(s.faults, Default::default(), "cycle {k}");
    }
    assert!(hw.truth().bridge.duty() > 0.0);

    // A burst of lost commands trips the watchdog; its bit is latched, the events are not.
    run(&mut hw, w + 5, |_| {
        let _lost = cmd(MotorMode::Duty, 0.1);
        vec![]
    });
    assert!(hw.motor_node().watchdog_tripped());
    let again = cmd(MotorMode::Duty, 0.1);
    let mut script = vec![vec![again], vec![again]];
    for _ in 0..200 {
        script.push(vec![cmd(MotorMode::Duty, 0.1)]);
    }
    let states = motor_states(&run(&mut hw, script.len() as u64, |k| {
        script[k as usize].clone()
    }));
    assert_eq!(
        events(&states[1]),
        (false, true),
        "the repeat after the gap"
    );
    for (k, s) in states.iter().enumerate() {
        assert!(
            s.faults.watchdog_tripped,
            "cycle {k}: latched until ClearFaults"
        );
        if k != 1 {
            assert_eq!(events(s), (false, false), "cycle {k}");
        }
    }
    // An event in the cycle of a ClearFaults is still reported (ClearFaults clears the
    // latched bits, an event bit is cleared by being reported); the next frame is clean.
    let clear = cmd(MotorMode::ClearFaults, 0.0);
    let script = [
        vec![corrupt(clear), clear],
        vec![cmd(MotorMode::Disabled, 0.0)],
    ];
    let states = motor_states(&run(&mut hw, 2, |k| script[k as usize].clone()));
    assert!(!states[0].faults.watchdog_tripped, "cleared");
    assert_eq!(events(&states[0]), (true, false));
    assert_eq!(states[1].faults, Default::default());
}

#[test]
fn a_gap_that_can_trip_the_watchdog_restarts_the_command_checker_and_is_never_ok_lost() {
    // For each watchdog bound (the presets' 5, 8, and 20 beyond the 4-bit counter's reach)
    // and each gap of g lost frames: g < bound (and the jump within the counter's range)
    // is OkLost(g) without a trip; a longer gap restarts the checker, so the first frame
    // after it is Initial (accepted, not a sequence error), whatever g mod 15.
    for w in [5u64, 8, 20] {
        let mut c = cfg();
        c.nodes.motor_watchdog_cycles = w;
        let max_delta = w.clamp(1, 14);
        for g in 1..=60u64 {
            let mut hw = Hardware::new(&c, &hold(0.0)).unwrap();
            let mut tx = CounterGen::new();
            let mut cmd = || {
                to_can(
                    MotorCommand {
                        mode: MotorMode::Duty,
                        duty: 0.1,
                    }
                    .encode(tx.tick()),
                )
            };
            run(&mut hw, 30, |_| vec![cmd()]);
            run(&mut hw, g, |_| {
                let _lost = cmd();
                vec![]
            });
            assert_eq!(hw.motor_node().watchdog_tripped(), g >= w, "w {w}, gap {g}");
            let before = (hw.motor_node().command_verdicts(), hw.motor_counters());
            let frames = run(&mut hw, 1, |_| vec![cmd()]);
            let after = (hw.motor_node().command_verdicts(), hw.motor_counters());
            let ctx = format!("w {w}, gap {g}: {:?} -> {:?}", before.0, after.0);
            assert_eq!(after.0.total(), before.0.total() + 1, "{ctx}");
            assert_eq!(after.1.accepted, before.1.accepted + 1, "{ctx}: accepted");
            assert_eq!(after.1.rejected, before.1.rejected, "{ctx}");
            if g < max_delta {
                assert_eq!(after.0.ok_lost, before.0.ok_lost + 1, "{ctx}");
                assert_eq!(
                    after.0.frames_lost,
                    before.0.frames_lost + g as u32,
                    "{ctx}"
                );
                assert_eq!(after.1.checker_restarts, before.1.checker_restarts, "{ctx}");
            } else {
                assert_eq!(after.0.initial, before.0.initial + 1, "{ctx}: a restart");
                assert_eq!(
                    after.1.checker_restarts,
                    before.1.checker_restarts + 1,
                    "{ctx}"
                );
            }
            assert_eq!(
                events(&last_motor_state(&frames)),
                (false, false),
                "{ctx}: no event"
            );
        }
    }
}

#[test]
fn a_sender_stuck_on_one_frame_is_never_restarted_into_acceptance() {
    // A repeated frame is CRC-good: it keeps the stream "heard", so the checker is never
    // reset and the stale frame never becomes Initial; the watchdog trips.
    let c = cfg();
    let mut hw = Hardware::new(&c, &hold(0.0)).unwrap();
    let mut tx = CounterGen::new();
    let mut cmd = || {
        to_can(
            MotorCommand {
                mode: MotorMode::Duty,
                duty: 0.1,
            }
            .encode(tx.tick()),
        )
    };
    run(&mut hw, 20, |_| vec![cmd()]);
    let stuck = cmd();
    run(&mut hw, 1, |_| vec![stuck]);
    let accepted = hw.motor_counters().accepted;
    let states = motor_states(&run(&mut hw, 100, |_| vec![stuck]));
    assert_eq!(hw.motor_counters().accepted, accepted);
    assert_eq!(hw.motor_counters().rejected, 100);
    assert_eq!(hw.motor_counters().checker_restarts, 0);
    assert!(hw.motor_node().watchdog_tripped());
    assert!(states.iter().all(|s| s.faults.sequence_error_seen));
}

fn heartbeats(frames: &[CanFrame], node: Node) -> Vec<Heartbeat> {
    frames
        .iter()
        .filter_map(|f| match decode_any(f.id(), f.data()) {
            Ok((Message::Heartbeat(h), _)) if h.node == node => Some(h),
            _ => None,
        })
        .collect()
}

fn duty_cmd(tx: &mut CounterGen, mode: MotorMode, duty: f64) -> CanFrame {
    to_can(MotorCommand { mode, duty }.encode(tx.tick()))
}

#[test]
fn the_motor_node_drives_the_bridge_only_after_the_hosts_heartbeat() {
    let mut hw = Hardware::new(&cfg(), &hold(0.0)).unwrap();
    let mut tx = CounterGen::new();
    // Valid Duty commands, but no Heartbeat_Host: PreOperational, bridge off.
    let mut frames = Vec::new();
    for _ in 0..250 {
        hw.receive(&duty_cmd(&mut tx, MotorMode::Duty, 0.3));
        hw.tick(&mut |f| frames.push(f));
        assert_eq!(hw.truth().bridge, BridgeOutput::Off);
    }
    assert!(!hw.motor_node().operational());
    let hb = heartbeats(&frames, Node::Motor);
    assert_eq!(hb.len(), 3);
    assert!(hb.iter().all(|h| h.state == NmtState::PreOperational));
    assert_eq!(last_motor_state(&frames).mode, MotorMode::Disabled);
    // A host heartbeat in another state does not count.
    let mut stopped = host_heartbeat();
    stopped.data_mut()[0] = NmtState::PreOperational as u8;
    hw.receive(&stopped);
    hw.receive(&duty_cmd(&mut tx, MotorMode::Duty, 0.3));
    hw.tick(&mut |_| {});
    assert_eq!(hw.truth().bridge, BridgeOutput::Off);
    // The host's heartbeat in Operational: Operational in the next cycle, the command applies.
    hw.receive(&host_heartbeat());
    hw.receive(&duty_cmd(&mut tx, MotorMode::Duty, 0.3));
    hw.tick(&mut |_| {});
    assert!(hw.motor_node().operational());
    assert!(hw.truth().bridge.duty() > 0.0);
    assert_eq!(hw.motor_counters().host_heartbeats, 1);
}

#[test]
fn a_lost_host_heartbeat_turns_the_bridge_off_latches_watchdog_and_needs_clear_faults() {
    for missed in [3u64, 6] {
        let mut c = cfg();
        c.nodes.host_heartbeat_missed_max = missed;
        let mut hw = Hardware::new(&c, &hold(0.0)).unwrap();
        let mut tx = CounterGen::new();
        // Heartbeats at 0 and 100 ms, then none: lost at the first cycle more than
        // missed × 100 ms after the one read at 100 ms.
        let mut frames = Vec::new();
        let mut off_at = None;
        for k in 0..(100 + missed * 100 + 50) {
            if k <= 100 && k % 100 == 0 {
                hw.receive(&host_heartbeat());
            }
            hw.receive(&duty_cmd(&mut tx, MotorMode::Duty, 0.2));
            hw.tick(&mut |f| frames.push(f));
            if k > 10 && hw.truth().bridge == BridgeOutput::Off {
                off_at.get_or_insert(k);
            }
        }
        assert_eq!(off_at, Some(100 + missed * 100 + 1), "missed = {missed}");
        assert!(hw.motor_node().watchdog_tripped());
        assert!(!hw.motor_node().operational());
        assert_eq!(hw.motor_counters().host_losses, 1);
        let st = last_motor_state(&frames);
        assert!(st.faults.watchdog_tripped);
        assert_eq!((st.mode, st.applied_duty), (MotorMode::Disabled, 0.0));
        assert_eq!(
            heartbeats(&frames, Node::Motor).last().unwrap().state,
            NmtState::PreOperational
        );
        // The heartbeat alone does not bring torque back: ClearFaults, then Duty.
        let frames = run(&mut hw, 5, |_| {
            vec![duty_cmd(&mut tx, MotorMode::Duty, 0.2)]
        });
        assert!(hw.motor_node().operational());
        assert_eq!(hw.truth().bridge, BridgeOutput::Off);
        assert!(last_motor_state(&frames).faults.watchdog_tripped);
        run(&mut hw, 1, |_| {
            vec![duty_cmd(&mut tx, MotorMode::ClearFaults, 0.0)]
        });
        assert_eq!(hw.truth().bridge, BridgeOutput::Off);
        run(&mut hw, 1, |_| {
            vec![duty_cmd(&mut tx, MotorMode::Duty, 0.2)]
        });
        assert!(hw.truth().bridge.duty() > 0.0);
    }
}

#[test]
fn the_motor_heartbeat_counts_rejections_and_watchdog_trips_in_error_count() {
    let mut hw = Hardware::new(&cfg(), &hold(0.0)).unwrap();
    let mut tx = CounterGen::new();
    // 3 corrupted commands among good ones, then a watchdog trip.
    let frames = run(&mut hw, 250, |k| {
        let mut f = duty_cmd(&mut tx, MotorMode::Duty, 0.1);
        if (10..13).contains(&k) {
            f.data_mut()[0] ^= 0x40;
        }
        if k >= 140 { vec![] } else { vec![f] }
    });
    let hb = heartbeats(&frames, Node::Motor);
    assert_eq!(hb[0].error_count, 0);
    assert_eq!(hb[1].error_count, 3, "3 rejections");
    assert_eq!(hb[2].error_count, 3 + 1, "and the watchdog trip");
    assert!(hw.motor_node().watchdog_tripped());
    // Each rejection showed in exactly one MotorState.
    let crc = motor_states(&frames)
        .iter()
        .filter(|s| s.faults.crc_error_seen)
        .count();
    assert_eq!(crc, 3);
}
