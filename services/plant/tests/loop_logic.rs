//! The cycle's logic: impedance law, duty in both output modes, staleness, fallback,
//! extrapolation of θ_A, rejected inputs, stamps and timing bookkeeping.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

mod common;

use common::{MS, cfg, command, sample};
use rig_config::RigConfig;
use rig_config::host::ImpedanceOutput;
use rig_contract::{LoopTiming, MotorModeCode, MotorStatus};
use rig_plant::{ENCODER_FAULT_BIT, PlantLoop, PlantOutput};

/// Runs `n` cycles at 1 ms with the column still at `theta_s`, the command re-sent each
/// cycle (stamped with the cycle's time), and returns the last output.
fn hold(
    lp: &mut PlantLoop,
    n: u64,
    theta_s: f64,
    b: f64,
    k: f64,
    theta_a: f64,
    rate_a: f64,
) -> PlantOutput {
    let mut out = None;
    for i in 0..n {
        let t = (i + 1) * MS;
        lp.on_sensor_sample(&sample(i, t, theta_s, 0.0, 20.0), t)
            .unwrap();
        lp.on_impedance(&command(i, t, b, k, theta_a, rate_a), t)
            .unwrap();
        out = Some(lp.step(t));
    }
    out.unwrap()
}

fn duty_of(cfg: &RigConfig, tau_a: f64, rate_s: f64) -> f64 {
    let n = cfg.mechanics.belt_ratio;
    let m = &cfg.motor;
    let i = tau_a / (n * m.torque_constant_nm_per_a);
    (m.resistance_ohm * i + m.back_emf_v_s_per_rad * n * rate_s) / m.supply_voltage_v
}

/// `c` with Z_A's bounds opened to the commands' own validation limits, for the tests that
/// drive the duty paths with gains far above the shipped bounds.
fn unbounded(mut c: RigConfig) -> RigConfig {
    c.automation.max_damping_nms_per_rad = 1e4;
    c.automation.max_stiffness_nm_per_rad = 1e5;
    c
}

#[test]
fn impedance_law_sign_and_magnitude() {
    let c = cfg();
    let mut lp = PlantLoop::new(&c).unwrap();
    // θ_A > θ_S: positive τ_A = K_A(θ_A − θ_S) = 2·0.2, positive duty.
    let o = hold(&mut lp, 20, 0.1, 0.5, 2.0, 0.3, 0.0);
    assert_eq!(o.state.column_rate_rad_per_s, 0.0);
    assert!(
        (o.request.column_torque_nm - 0.4).abs() < 1e-12,
        "{}",
        o.request.column_torque_nm
    );
    assert!(o.request.duty > 0.0);
    assert!((o.request.duty - duty_of(&c, 0.4, 0.0)).abs() < 1e-12);
    assert_eq!(o.request.mode, MotorModeCode::Duty as u8);
    assert_eq!(o.state.automation_torque_nm, o.request.column_torque_nm);
    assert_eq!(o.state.duty, o.request.duty);
    assert_eq!(o.state.automation_stiffness_nm_per_rad, 2.0);
    assert_eq!(o.state.automation_damping_nms_per_rad, 0.5);
    assert!(!o.state.impedance_stale && !o.state.sensors_stale);
    // θ_A < θ_S: negative.
    let mut lp = PlantLoop::new(&c).unwrap();
    let o = hold(&mut lp, 20, 0.1, 0.5, 2.0, -0.2, 0.0);
    assert!((o.request.column_torque_nm + 0.6).abs() < 1e-12);
    assert!(o.request.duty < 0.0);
    // The damping term: θ_A = θ_S, θ̇_A = 1 rad/s, column still → τ_A = B_A·1.
    let mut lp = PlantLoop::new(&c).unwrap();
    let o = hold(&mut lp, 20, 0.1, 0.5, 2.0, 0.1, 1.0);
    assert!(
        (o.request.column_torque_nm - 0.5).abs() < 1e-12,
        "{}",
        o.request.column_torque_nm
    );
}

#[test]
fn torque_mode_duty_goes_through_the_belt_and_compensates_the_back_emf() {
    // The real rig's belt, n = 4.8.
    let c = unbounded(RigConfig::preset("rig-hardware").unwrap());
    assert_eq!(c.mechanics.belt_ratio, 4.8);
    let mut lp = PlantLoop::new(&c).unwrap();
    let o = hold(&mut lp, 20, 0.0, 0.0, 1.0, 0.5, 0.0);
    let i = 0.5 / (4.8 * c.motor.torque_constant_nm_per_a);
    assert!((o.request.duty - c.motor.resistance_ohm * i / c.motor.supply_voltage_v).abs() < 1e-12);
    // Column turning at 2 rad/s, automation yielding (Z_A = 0): zero current asked, so
    // the duty just matches the back-EMF k_b·n·θ̇_S.
    let mut lp = PlantLoop::new(&c).unwrap();
    let mut o = None;
    for k in 0..500u64 {
        let t = (k + 1) * MS;
        let theta = 2.0 * t as f64 * 1e-9;
        lp.on_sensor_sample(&sample(k, t, theta, 0.0, 20.0), t)
            .unwrap();
        lp.on_impedance(&command(k, t, 0.0, 0.0, 0.0, 0.0), t)
            .unwrap();
        o = Some(lp.step(t));
    }
    let o = o.unwrap();
    assert_eq!(o.request.column_torque_nm, 0.0);
    let expect = c.motor.back_emf_v_s_per_rad * 4.8 * 2.0 / c.motor.supply_voltage_v;
    assert!(
        (o.request.duty - expect).abs() < 1e-9,
        "{} vs {expect}",
        o.request.duty
    );
    assert_eq!(lp.current_limited_cycles(), 0);
    // Beyond host.plant.command_current_limit_a the current command saturates, below the
    // host's over-current threshold, and the cycles are counted.
    let mut lp = PlantLoop::new(&c).unwrap();
    let o = hold(&mut lp, 5, 0.0, 0.0, 1e3, 10.0, 0.0);
    let lim = c.host.plant.command_current_limit_a;
    assert!(lim < c.host.safety.current_limit_a);
    let expect = c.motor.resistance_ohm * lim / c.motor.supply_voltage_v;
    assert!((o.request.duty - expect).abs() < 1e-12);
    assert_eq!(
        o.request.column_torque_nm, 1e4,
        "τ_A reports what the law asked for"
    );
    assert_eq!(lp.current_limited_cycles(), 5);
}

/// The command's current limit on the seed preset (n = 1, the ideal actuator) and on a
/// narrowed limit, in both outputs: the steady-state current `(duty·V − k_b n θ̇_S)/R` of the
/// duty never exceeds the limit, whatever the impedance, the error or the column's rate.
#[test]
fn the_laws_current_saturates_at_the_command_limit_in_both_outputs() {
    for (output, limit) in [
        (ImpedanceOutput::Torque, None),
        (ImpedanceOutput::Torque, Some(20.0)),
        (ImpedanceOutput::VoltageEq36, None),
        (ImpedanceOutput::VoltageEq36, Some(20.0)),
    ] {
        let mut c = unbounded(cfg());
        c.host.plant.impedance_output = output;
        if let Some(l) = limit {
            c.host.plant.command_current_limit_a = l;
        }
        let lim = c.host.plant.command_current_limit_a;
        let (n, m) = (c.mechanics.belt_ratio, c.motor.clone());
        for (k, err, rate) in [
            (1e3, 2.0, 0.0),
            (1e3, -2.0, 0.0),
            (50.0, 1.9, 3.0),
            (50.0, -1.9, -3.0),
            (0.5, 0.1, 0.0),
        ] {
            let mut lp = PlantLoop::new(&c).unwrap();
            let mut o = None;
            for i in 0..50u64 {
                let t = (i + 1) * MS;
                let theta = rate * t as f64 * 1e-9;
                lp.on_sensor_sample(&sample(i, t, theta, 0.0, 20.0), t)
                    .unwrap();
                lp.on_impedance(&command(i, t, 0.0, k, theta + err, rate), t)
                    .unwrap();
                o = Some(lp.step(t));
            }
            let o = o.unwrap();
            let current = (o.request.duty * m.supply_voltage_v
                - m.back_emf_v_s_per_rad * n * o.state.column_rate_rad_per_s)
                / m.resistance_ohm;
            let asked = (k * err).abs() / (n * m.torque_constant_nm_per_a);
            assert!(
                current.abs() <= lim * (1.0 + 1e-9),
                "{output:?} K={k} e={err}: {current} A beyond {lim} A"
            );
            if output == ImpedanceOutput::Torque && asked > 1.01 * lim {
                assert!(
                    (current.abs() - lim).abs() < 1e-6 * lim,
                    "{current} vs {lim}"
                );
            }
            if asked > 2.0 * lim {
                assert!(lp.current_limited_cycles() > 0, "{output:?} K={k}");
            }
            if asked < 0.5 * lim && output == ImpedanceOutput::Torque {
                assert_eq!(lp.current_limited_cycles(), 0);
            }
        }
    }
}

#[test]
fn voltage_eq36_mode_follows_the_seeds_formula() {
    let mut c = unbounded(cfg());
    c.host.plant.impedance_output = ImpedanceOutput::VoltageEq36;
    c.automation.voltage_feedback_inertia = 0.01; // large enough to see the J_A term
    let mut lp = PlantLoop::new(&c).unwrap();
    let (b, k, ja) = (0.5, 3.0, 0.01);
    let mut o = None;
    // Column on a parabola (non-zero θ̇_S and θ̈_S), automation intent with θ̈_A = 5.
    for i in 0..300u64 {
        let t = (i + 1) * MS;
        let ts = t as f64 * 1e-9;
        lp.on_sensor_sample(&sample(i, t, 0.4 * ts * ts, 0.0, 20.0), t)
            .unwrap();
        let mut cmd = command(i, t, b, k, 0.6, 0.2);
        cmd.intent_accel_rad_per_s2 = 5.0;
        lp.on_impedance(&cmd, t).unwrap();
        o = Some(lp.step(t));
    }
    let s = o.unwrap().state;
    assert!(s.column_rate_rad_per_s > 0.0 && s.column_accel_rad_per_s2 > 0.7);
    let vt = k * (0.6 - s.column_angle_rad)
        + b * (0.2 - s.column_rate_rad_per_s)
        + ja * (5.0 - s.column_accel_rad_per_s2);
    assert!(
        (s.duty - vt / c.motor.supply_voltage_v).abs() < 1e-12,
        "{} vs {}",
        s.duty,
        vt / 24.0
    );
    // τ_A is still the impedance law's.
    let tau = b * (0.2 - s.column_rate_rad_per_s) + k * (0.6 - s.column_angle_rad);
    assert!((s.automation_torque_nm - tau).abs() < 1e-12);
    // Saturation: a v_t whose current would exceed host.plant.command_current_limit_a is held
    // at R·i_max (column still: no back-EMF).
    let mut lp = PlantLoop::new(&c).unwrap();
    let o = hold(&mut lp, 5, 0.0, 0.0, 1e3, -1.0, 0.0);
    let expect =
        -c.motor.resistance_ohm * c.host.plant.command_current_limit_a / c.motor.supply_voltage_v;
    assert!(
        (o.request.duty - expect).abs() < 1e-12,
        "{}",
        o.request.duty
    );
    assert_eq!(lp.current_limited_cycles(), 5);
}

#[test]
fn stale_or_missing_sensor_gives_zero_duty() {
    let c = cfg();
    let check_zero = |o: &PlantOutput| {
        assert_eq!(o.request.duty, 0.0);
        assert_eq!(o.request.column_torque_nm, 0.0);
        assert_eq!(o.request.mode, MotorModeCode::Disabled as u8);
        assert!(o.state.sensors_stale);
        assert_eq!(o.state.duty, 0.0);
    };
    // Missing.
    let mut lp = PlantLoop::new(&c).unwrap();
    lp.on_impedance(&command(0, 0, 1.0, 5.0, 1.0, 0.0), 0)
        .unwrap();
    check_zero(&lp.step(0));
    // Fresh, then older than sensors_stale_after_s (3 ms) while the command stays fresh.
    let mut lp = PlantLoop::new(&c).unwrap();
    lp.on_sensor_sample(&sample(0, 0, 0.0, 0.0, 20.0), 0)
        .unwrap();
    lp.on_impedance(&command(0, 0, 1.0, 5.0, 1.0, 0.0), 0)
        .unwrap();
    assert!(lp.step(0).request.duty > 0.0);
    assert!(
        lp.step(3 * MS).request.duty > 0.0,
        "exactly at the bound: still fresh"
    );
    check_zero(&lp.step(3 * MS + 1));
    // Fresh again: active again.
    lp.on_sensor_sample(&sample(1, 4 * MS, 0.0, 0.0, 20.0), 4 * MS)
        .unwrap();
    let o = lp.step(4 * MS);
    assert!(o.request.duty > 0.0 && !o.state.sensors_stale);
    // Flagged steering_stale by the sensors service.
    let mut s = sample(2, 5 * MS, 0.0, 0.0, 20.0);
    s.steering_stale = true;
    lp.on_sensor_sample(&s, 5 * MS).unwrap();
    check_zero(&lp.step(5 * MS));
    // Encoder fault bit.
    let mut s = sample(3, 6 * MS, 0.0, 0.0, 20.0);
    s.steering_status_bits = ENCODER_FAULT_BIT;
    lp.on_sensor_sample(&s, 6 * MS).unwrap();
    check_zero(&lp.step(6 * MS));
}

#[test]
fn stale_or_missing_impedance_uses_the_fallback_gains() {
    let mut c = cfg();
    c.host.plant.fallback_damping_nms_per_rad = 0.3;
    c.host.plant.fallback_stiffness_nm_per_rad = 0.7;
    let mut lp = PlantLoop::new(&c).unwrap();
    // Missing: fallback Z_A, θ_A = θ_S (no pull), τ_A = −B_fb θ̇_S (a damper).
    let mut o = None;
    for k in 0..300u64 {
        let t = (k + 1) * MS;
        lp.on_sensor_sample(&sample(k, t, 0.2 + 0.5 * t as f64 * 1e-9, 0.0, 20.0), t)
            .unwrap();
        o = Some(lp.step(t));
    }
    let s = o.unwrap().state;
    assert!(s.impedance_stale && !s.sensors_stale);
    assert_eq!(s.automation_damping_nms_per_rad, 0.3);
    assert_eq!(s.automation_stiffness_nm_per_rad, 0.7);
    assert_eq!(s.automation_intent_rad, s.column_angle_rad);
    assert_eq!(s.automation_intent_rate_rad_per_s, 0.0);
    assert!(
        (s.automation_torque_nm + 0.3 * 0.5).abs() < 1e-9,
        "{}",
        s.automation_torque_nm
    );
    // A command, then silence longer than impedance_stale_after_s (50 ms).
    let c0 = cfg(); // fallback 0, 0: the automation yields
    let mut lp = PlantLoop::new(&c0).unwrap();
    lp.on_sensor_sample(&sample(0, 0, 0.0, 0.0, 20.0), 0)
        .unwrap();
    lp.on_impedance(&command(7, 0, 0.5, 1.0, 0.4, 0.0), 0)
        .unwrap();
    let o = lp.step(0);
    assert!(!o.state.impedance_stale);
    assert!((o.request.column_torque_nm - 0.4).abs() < 1e-12);
    assert_eq!(o.state.impedance_seq, 7);
    let t = 50 * MS + 1;
    lp.on_sensor_sample(&sample(1, t, 0.0, 0.0, 20.0), t)
        .unwrap();
    let o = lp.step(t);
    assert!(o.state.impedance_stale);
    assert_eq!(o.state.automation_stiffness_nm_per_rad, 0.0);
    assert_eq!(o.state.automation_damping_nms_per_rad, 0.0);
    assert_eq!(o.request.column_torque_nm, 0.0);
    assert_eq!(
        o.request.mode,
        MotorModeCode::Duty as u8,
        "sensors are fine: the loop still runs"
    );
}

#[test]
fn an_impedance_outside_the_bounds_is_not_applied_and_raises_impedance_range() {
    use rig_contract::{Fault, FaultCode, Severity};
    // The shipped bounds, and a non-default configuration with a floor and a lower ceiling.
    let mut narrow = cfg();
    narrow.automation.min_damping_nms_per_rad = 0.1;
    narrow.automation.max_stiffness_nm_per_rad = 2.0;
    narrow.host.plant.fallback_damping_nms_per_rad = 0.1;
    narrow.check("test").unwrap();
    for c in [cfg(), narrow] {
        let (lo, hi) = (c.automation.impedance_min(), c.automation.impedance_max());
        let mut lp = PlantLoop::new(&c).unwrap();
        let mut faults: Vec<Fault> = Vec::new();
        // In bounds: applied, no fault.
        let ok = hold(&mut lp, 3, 0.0, lo[0] + 0.1, 1.0, 0.3, 0.0);
        assert!((ok.request.column_torque_nm - 0.3).abs() < 1e-12);
        lp.drain_faults(|f| faults.push(f));
        assert!(faults.is_empty(), "{faults:?}");
        // Below a floor, above a ceiling, both at once (a negative gain never gets here: the
        // message's own validation rejects it). Each is refused.
        let below = if lo[0] > 0.0 {
            lo[0] * 0.5
        } else {
            hi[0] + 0.5
        };
        let below_limit = if lo[0] > 0.0 { lo[0] } else { hi[0] };
        for (b, k, bits, value, limit) in [
            (below, 1.0, 1, below, below_limit),
            (lo[0] + 0.1, hi[1] + 1.0, 2, hi[1] + 1.0, hi[1]),
            (hi[0] * 2.0, hi[1] * 2.0, 3, hi[0] * 2.0, hi[0]),
        ] {
            let o = hold(&mut lp, 2, 0.0, b, k, 0.3, 0.0);
            // The loop yields as without a command: the plant's fallback Z_A (B_fb, 0), no pull.
            assert_eq!(o.state.automation_stiffness_nm_per_rad, 0.0);
            assert_eq!(o.request.column_torque_nm, 0.0);
            lp.drain_faults(|f| faults.push(f));
            let f = faults.last().copied().unwrap();
            assert_eq!(f.fault_code(), Some(FaultCode::ImpedanceRange));
            assert_eq!(f.severity, Severity::Safety as u8);
            assert!(f.active);
            assert_eq!((f.detail, f.value, f.limit), (bits, value, limit));
            // Back in bounds: the fault ends, the command applies again.
            let o = hold(&mut lp, 1, 0.0, lo[0] + 0.1, 1.0, 0.3, 0.0);
            assert!((o.request.column_torque_nm - 0.3).abs() < 1e-12);
            lp.drain_faults(|f| faults.push(f));
            let end = faults.last().copied().unwrap();
            assert_eq!(end.fault_code(), Some(FaultCode::ImpedanceRange));
            assert!(!end.active);
        }
    }
}

#[test]
fn theta_a_is_extrapolated_from_the_commands_stamp_and_bounded() {
    let c = cfg();
    let t0 = 1_000 * MS;
    let fresh = |lp: &mut PlantLoop, t: u64| {
        lp.on_sensor_sample(&sample(0, t, 0.0, 0.0, 20.0), t)
            .unwrap();
        lp.step(t)
    };
    // Stamped t0, received at t0, used 3 ms later: θ_A + θ̇_A·3 ms.
    let mut lp = PlantLoop::new(&c).unwrap();
    lp.on_impedance(&command(0, t0, 0.0, 1.0, 0.1, 2.0), t0)
        .unwrap();
    let s = fresh(&mut lp, t0 + 3 * MS).state;
    assert!(
        (s.automation_intent_rad - 0.106).abs() < 1e-12,
        "{}",
        s.automation_intent_rad
    );
    assert_eq!(s.automation_intent_rate_rad_per_s, 2.0);
    assert!((s.automation_torque_nm - 0.106).abs() < 1e-12);
    // Received late (its stamp 20 ms before receipt): extrapolated from the stamp.
    let mut lp = PlantLoop::new(&c).unwrap();
    lp.on_impedance(&command(0, t0, 0.0, 1.0, 0.1, 2.0), t0 + 20 * MS)
        .unwrap();
    let s = fresh(&mut lp, t0 + 21 * MS).state;
    assert!((s.automation_intent_rad - (0.1 + 2.0 * 0.021)).abs() < 1e-12);
    // A stamp far in the past: the extrapolation interval is bounded by
    // impedance_stale_after_s (50 ms).
    let mut lp = PlantLoop::new(&c).unwrap();
    lp.on_impedance(&command(0, t0 - 900 * MS, 0.0, 1.0, 0.1, 2.0), t0)
        .unwrap();
    let s = fresh(&mut lp, t0).state;
    assert!(
        (s.automation_intent_rad - (0.1 + 2.0 * 0.05)).abs() < 1e-12,
        "{}",
        s.automation_intent_rad
    );
    // A stamp in the future: not extrapolated backwards.
    let mut lp = PlantLoop::new(&c).unwrap();
    lp.on_impedance(&command(0, t0 + 5 * MS, 0.0, 1.0, 0.1, 2.0), t0)
        .unwrap();
    let s = fresh(&mut lp, t0).state;
    assert_eq!(s.automation_intent_rad, 0.1);
}

#[test]
fn a_non_finite_result_commands_zero_and_is_flagged() {
    let c = unbounded(cfg());
    let mut lp = PlantLoop::new(&c).unwrap();
    let t0 = 100 * MS;
    lp.on_sensor_sample(&sample(0, t0, 0.0, 0.0, 20.0), t0)
        .unwrap();
    // Valid (finite) but absurd θ̇_A: extrapolated over 50 ms and multiplied by K_A it
    // overflows to +∞.
    lp.on_impedance(&command(0, 0, 0.0, 1e5, 0.0, 1e308), t0)
        .unwrap();
    let o = lp.step(t0);
    assert!(o.non_finite);
    assert_eq!(o.request.duty, 0.0);
    assert_eq!(o.request.mode, MotorModeCode::Disabled as u8);
    assert!(o.request.validate().is_ok());
    assert_eq!(lp.non_finite_cycles(), 1);
}

#[test]
fn invalid_messages_are_counted_and_never_used() {
    let c = cfg();
    let mut lp = PlantLoop::new(&c).unwrap();
    lp.on_sensor_sample(&sample(0, 0, 0.25, 0.5, 20.0), 0)
        .unwrap();
    lp.on_impedance(&command(0, 0, 0.5, 1.0, 0.25, 0.0), 0)
        .unwrap();
    let bad_samples = [
        sample(1, 0, f64::NAN, 0.0, 20.0),
        sample(1, 0, 0.0, f64::INFINITY, 20.0),
        sample(1, 0, 0.0, 0.0, f64::NAN),
        sample(1, 0, 1e3, 0.0, 20.0),
    ];
    for s in &bad_samples {
        assert!(lp.on_sensor_sample(s, MS).is_err());
    }
    let bad_cmds = [
        command(1, 0, -0.1, 1.0, 0.0, 0.0),
        command(1, 0, 0.5, f64::NAN, 0.0, 0.0),
        command(1, 0, 0.5, 1.0, f64::INFINITY, 0.0),
        command(1, 0, 0.5, 1.0, 0.0, f64::NAN),
    ];
    for cmd in &bad_cmds {
        assert!(lp.on_impedance(cmd, MS).is_err());
    }
    lp.on_motor_status(
        &MotorStatus {
            current_a: f64::NAN,
            ..MotorStatus::default()
        },
        MS,
    );
    lp.on_motor_status(
        &MotorStatus {
            node_mode: 99,
            ..MotorStatus::default()
        },
        MS,
    );
    let r = lp.rejected();
    assert_eq!(
        (r.sensor_samples, r.impedance_commands, r.motor_statuses),
        (4, 4, 2)
    );
    assert_eq!(r.total(), 10);
    // The valid messages received at 0 are still in force (and fresh at 1 ms).
    let o = lp.step(MS);
    assert_eq!(o.state.column_angle_rad, 0.25);
    assert_eq!(o.state.sensor_torque_nm, 0.5);
    assert_eq!(o.state.sensor_seq, 0);
    assert_eq!(o.state.automation_stiffness_nm_per_rad, 1.0);
    assert_eq!(o.request.column_torque_nm, 0.0);
    assert!(o.state.motor_stale, "no valid motor status yet");
}

#[test]
fn motor_status_staleness() {
    let c = cfg(); // motor_state_stale_after_s = 5 ms
    let mut lp = PlantLoop::new(&c).unwrap();
    assert!(lp.step(0).state.motor_stale);
    lp.on_motor_status(&MotorStatus::default(), MS);
    assert!(!lp.step(MS).state.motor_stale);
    assert!(!lp.step(6 * MS).state.motor_stale);
    assert!(lp.step(6 * MS + 1).state.motor_stale);
    lp.on_motor_status(
        &MotorStatus {
            motor_state_stale: true,
            ..MotorStatus::default()
        },
        7 * MS,
    );
    assert!(lp.step(7 * MS).state.motor_stale);
}

#[test]
fn stamps_and_the_whole_rig_state() {
    let c = cfg();
    let mut lp = PlantLoop::new(&c).unwrap();
    for k in 0..5u64 {
        let t = 10 * MS + k * MS;
        lp.on_sensor_sample(&sample(40 + k, t, 0.01, 0.2, 32.5), t)
            .unwrap();
        lp.on_impedance(&command(90 + k, t, 0.5, 1.0, 0.02, 0.0), t)
            .unwrap();
        lp.on_motor_status(&MotorStatus::default(), t);
        let o = lp.step(t);
        assert_eq!(o.request.stamp.seq, 0);
        assert_eq!(o.request.stamp.t_ns, t);
        assert_eq!(o.state.stamp.seq, k, "RigState.stamp.seq = cycle index");
        assert_eq!(o.state.stamp.t_ns, t);
        assert_eq!(o.state.sensor_seq, 40 + k);
        assert_eq!(o.state.impedance_seq, 90 + k);
        assert!(o.request.validate().is_ok());
        assert_eq!(o.state.sensor_torque_nm, 0.2);
        assert_eq!(o.state.grip_level, 2);
        assert!(!o.state.motor_stale && !o.state.sensors_stale && !o.state.impedance_stale);
        assert_eq!(o.state.reserved, [0; 4]);
        assert_eq!(o.request.reserved, [0; 7]);
    }
    assert_eq!(lp.cycles(), 5);
    // Repeated time (dt = 0): no state update of the vehicle, no NaN anywhere.
    let o = lp.step(14 * MS);
    assert!(o.state.vehicle_distance_m > 0.0);
    assert_eq!(
        o.state.vehicle_distance_m,
        4.0 * 1e-3 * c.vehicle.speed_m_per_s
    );
}

#[test]
fn timing_bookkeeping() {
    let c = cfg(); // period 1 ms, publish every 100 cycles
    let mut lp = PlantLoop::new(&c).unwrap();
    assert_eq!(lp.period_ns(), 1_000_000);
    for k in 0..100u64 {
        let t = k * MS;
        let _ = lp.step(t);
        assert_eq!(lp.timing_publish_due(), k == 99);
        lp.record_timing(
            k * 1_000,
            if k == 50 { 1_500_000 } else { 20_000 },
            u64::from(k == 10),
        );
    }
    let t = lp.timing();
    assert_eq!(t.cycles, 100);
    assert_eq!(t.skipped, 1);
    assert_eq!(t.overruns, 1);
    assert_eq!(t.max_lateness_ns, 99_000);
    assert_eq!(t.max_compute_ns, 1_500_000);
    assert_eq!(t.stamp.t_ns, 99 * MS);
    assert_eq!(t.lateness_us_log2.iter().sum::<u64>(), 100);
    assert_eq!(t.compute_us_log2.iter().sum::<u64>(), 100);
    // 99 compute times of 20 µs (bucket [16, 32)) and one of 1.5 ms.
    assert_eq!(LoopTiming::quantile_us(&t.compute_us_log2, 0.5), 32);
    assert_eq!(LoopTiming::quantile_us(&t.compute_us_log2, 1.0), 2048);
}

#[test]
fn construction_rejects_what_the_loop_cannot_run_with() {
    let mut c = cfg();
    c.motor.torque_constant_nm_per_a = 0.0;
    assert!(PlantLoop::new(&c).is_err());
    let mut c = cfg();
    c.mechanics.belt_ratio = f64::NAN;
    assert!(PlantLoop::new(&c).is_err());
    let mut c = cfg();
    c.grip.calibration_max_n = c.grip.calibration_min_n;
    assert!(PlantLoop::new(&c).is_err());
    let mut c = cfg();
    c.grip.levels.clear();
    assert!(PlantLoop::new(&c).is_err());
    let mut c = cfg();
    c.host.plant.rate_filter_cutoff_hz = -1.0;
    assert!(PlantLoop::new(&c).is_err());
    let mut c = cfg();
    c.vehicle.speed_m_per_s = 0.0;
    assert!(PlantLoop::new(&c).is_err());
}
