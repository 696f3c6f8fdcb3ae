//! End to end against the emulated motor node: the driver's frames go into rig-emu's
//! Hardware every cycle and the node's MotorState frames come back.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] fns

use rig_config::{IntentProfile, RigConfig};
use rig_contract::{MotorCommandRequest, MotorModeCode, MotorStatus};
use rig_emu::{BridgeOutput, DriverScenario, Hardware};
use rig_motor_driver::{MotorDriver, motor_fault_bits};
use rig_protocol::{MotorCommand, MotorMode, MotorState};

const EPS: f64 = 1e-9;

struct Rig {
    hw: Hardware,
    driver: MotorDriver,
}

/// One bus cycle, in the order a real cycle has it: the nodes send (MotorState of the cycle
/// that just ended), the driver takes the loop's request and sends its command, which the
/// motor node applies in the next cycle.
fn cycle(rig: &mut Rig, request: Option<MotorCommandRequest>) -> (MotorCommand, MotorStatus) {
    let t = rig.hw.time_ns();
    let driver = &mut rig.driver;
    let mut node_state = None;
    rig.hw.tick(&mut |f| {
        driver.on_frame(&f);
        if let Ok((s, _)) = MotorState::decode(f.id(), f.data()) {
            node_state = Some(s);
        }
    });
    if let Some(r) = request {
        rig.driver.on_request(&r, t).unwrap();
    }
    let out = rig.driver.step(t);
    for f in out.frames() {
        rig.hw.receive(f);
    }
    let (cmd, _) = MotorCommand::decode(out.frame.id(), out.frame.data()).unwrap();
    // MotorStatus mirrors the node's MotorState of this cycle, field for field.
    let st = node_state.expect("one MotorState per cycle");
    let s = &out.status;
    assert_eq!(s.motor_rx_ns, t);
    assert_eq!(s.applied_duty, st.applied_duty);
    assert_eq!(s.current_a, st.current_a);
    assert_eq!(s.bus_voltage_v, st.bus_voltage_v);
    assert_eq!(s.node_fault_bits, motor_fault_bits(&st.faults));
    assert_eq!(s.node_mode, st.mode as u8);
    assert!(!s.motor_state_stale);
    (cmd, out.status)
}

fn duty(d: f64) -> Option<MotorCommandRequest> {
    Some(MotorCommandRequest {
        duty: d,
        mode: MotorModeCode::Duty as u8,
        ..Default::default()
    })
}

#[test]
fn the_emulated_motor_node_follows_the_limited_duty() {
    let mut cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
    // Full duty into a free motor draws the 100 A chopper limit: above the host's current
    // fault (host.safety.current_limit_a, tests/safety.rs), which this test is not about.
    cfg.host.safety.current_limit_a = 1000.0;
    let hw = Hardware::new(
        &cfg,
        &DriverScenario {
            intent: IntentProfile::Constant { angle_rad: 0.0 },
            seed: 3,
            road_torque_nm: 0.0,
            impedance: Vec::new(),
        },
    )
    .unwrap();
    let mut rig = Rig {
        hw,
        driver: MotorDriver::new(&cfg),
    };
    let limit = cfg.host.motor_driver.duty_limit;
    let node_step = cfg.nodes.motor_duty_rate_limit_per_s * cfg.nodes.fast_cycle_s;

    // Ramp up to the host's limit (below the node's own): the node applies exactly what the
    // driver sent the cycle before.
    let mut sent = 0.0;
    for k in 0..30 {
        let (cmd, status) = cycle(&mut rig, duty(1.0));
        let applied = rig.hw.truth().bridge.duty();
        assert!(
            (applied - sent).abs() < EPS,
            "cycle {k}: node {applied}, sent {sent}"
        );
        if k > 0 {
            // MotorStatus mirrors the node's MotorState of the cycle that just ended.
            assert!((status.applied_duty - sent).abs() < 1e-4, "cycle {k}");
            assert!(!status.motor_state_stale);
            assert_eq!(
                status.node_mode,
                MotorMode::Duty as u8,
                "cycle {k}: latched by {:?}",
                rig.driver.latched().map(|f| f.describe())
            );
        }
        assert!(cmd.duty <= limit + EPS);
        sent = cmd.duty;
    }
    assert!((rig.hw.truth().bridge.duty() - limit).abs() < EPS);
    let (_, status) = cycle(&mut rig, duty(1.0));
    assert!(status.limited && !status.request_stale);
    assert!((status.applied_duty - limit).abs() < 1e-4);
    // Only the live overcurrent bit may be set (full duty into a held wheel hits the
    // bridge's current limit): no watchdog, e-stop, CRC or sequence fault.
    assert_eq!(
        status.node_fault_bits & !0b10,
        0,
        "{:#010b}",
        status.node_fault_bits
    );
    assert!(status.bus_voltage_v > 20.0, "the node reports its supply");
    let mc = status.motor_state;
    assert_eq!(
        (
            mc.lost,
            mc.repeated,
            mc.corrupt,
            mc.wrong_sequence,
            mc.undecodable
        ),
        (0, 0, 0, 0, 0)
    );
    assert_eq!(mc.ok, 31);

    // Down to 0.2: the driver drops at once, the node slews down at its own rate.
    let mut prev = rig.hw.truth().bridge.duty();
    for _ in 0..6 {
        let (cmd, _) = cycle(&mut rig, duty(0.2));
        assert!((cmd.duty - 0.2).abs() < EPS);
        let applied = rig.hw.truth().bridge.duty();
        assert!(applied <= prev + EPS && applied >= 0.2 - EPS);
        assert!(prev - applied <= node_step + EPS);
        prev = applied;
    }
    assert!((rig.hw.truth().bridge.duty() - 0.2).abs() < EPS);

    // The loop stops sending requests: after request_stale_after_s the driver sends Disabled
    // and the node's bridge is off in the next cycle, without tripping its watchdog.
    let stale_cycles =
        (cfg.host.motor_driver.request_stale_after_s / cfg.nodes.fast_cycle_s).round() as usize;
    let mut off_at = None;
    for k in 0..stale_cycles + 3 {
        let (cmd, status) = cycle(&mut rig, None);
        if status.request_stale && off_at.is_none() {
            assert_eq!(
                cmd,
                MotorCommand {
                    mode: MotorMode::Disabled,
                    duty: 0.0
                }
            );
            off_at = Some(k);
        }
    }
    assert_eq!(
        off_at,
        Some(stale_cycles),
        "stale after the bound, not before"
    );
    assert_eq!(rig.hw.truth().bridge, BridgeOutput::Off);
    let node = rig.hw.motor_node();
    assert!(
        !node.watchdog_tripped(),
        "a command every cycle: the watchdog never trips"
    );
    let counters = rig.hw.motor_counters();
    assert_eq!(
        counters.rejected, 0,
        "every frame of the driver is accepted"
    );
    assert_eq!(counters.accepted, rig.driver.counters().commands_sent);
    let (_, status) = cycle(&mut rig, None);
    assert_eq!(status.node_mode, MotorMode::Disabled as u8);
    assert_eq!(status.applied_duty, 0.0);
}
