//! The loop against the emulator's physics (`rig_emu::Plant`): the duty it computes yields
//! the requested column torque, and the closed loop with a simulated driver settles where
//! the statics say.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

mod common;

use common::{MS, cfg, command, sample};
use rig_config::RigConfig;
use rig_emu::{BridgeCommand, Plant, PlantInputs, PlantOutputs, PlantState};
use rig_plant::PlantLoop;

/// The sensor sample the sensors service would publish for this plant output (no
/// quantisation or noise: the loop's arithmetic is what is tested here).
fn sample_of(k: u64, t: u64, o: &PlantOutputs) -> rig_contract::SensorSample {
    sample(k, t, o.state.column_angle_rad, o.sensor_torque_nm, 20.0)
}

fn torque_realised(cfg: &RigConfig, k_a: f64, theta_a: f64) {
    let n = cfg.mechanics.belt_ratio;
    let k_i = cfg.motor.torque_constant_nm_per_a;
    let mut plant = Plant::from_config(cfg).unwrap();
    let mut lp = PlantLoop::new(cfg).unwrap();
    let mut o = plant.step(1e-3, &PlantInputs::default());
    let mut tau_a = 0.0;
    for k in 0..300u64 {
        let t = k * MS;
        // The column is held at 0 (see the end of the loop body).
        lp.on_sensor_sample(&sample(k, t, 0.0, 0.0, 20.0), t)
            .unwrap();
        lp.on_impedance(&command(k, t, 0.5, k_a, theta_a, 0.0), t)
            .unwrap();
        let out = lp.step(t);
        tau_a = out.request.column_torque_nm;
        o = plant.step(
            1e-3,
            &PlantInputs {
                bridge: BridgeCommand::Duty(out.request.duty),
                ..PlantInputs::default()
            },
        );
        // Hold the column (and wheel) still: keep only the current.
        let s = plant.state();
        plant.set_state(PlantState {
            current_a: s.current_a,
            ..PlantState::default()
        });
    }
    assert!((tau_a - k_a * theta_a).abs() < 1e-12);
    assert!(!o.current_limited);
    let i_expect = tau_a / (n * k_i);
    let rel_i = (o.state.current_a - i_expect).abs() / i_expect.abs();
    let rel_tau = (o.column_motor_torque_nm - tau_a).abs() / tau_a.abs();
    assert!(
        rel_i < 0.02,
        "n = {n}: i {} vs {i_expect}",
        o.state.current_a
    );
    assert!(
        rel_tau < 0.02,
        "n = {n}: column torque {} vs τ_A {tau_a}",
        o.column_motor_torque_nm
    );
    // Sign convention: positive τ_A ↔ positive duty ↔ positive column torque.
    assert_eq!(o.column_motor_torque_nm.signum(), tau_a.signum());
    eprintln!(
        "n = {n}: τ_A {tau_a:.4} N·m, realised {:.4} N·m ({:.3} %), i {:.4} A",
        o.column_motor_torque_nm,
        100.0 * rel_tau,
        o.state.current_a
    );
}

#[test]
fn torque_mode_duty_produces_the_requested_column_torque_belt_1() {
    let c = cfg();
    torque_realised(&c, 1.0, 0.2); // 0.2 N·m → 5 A
    torque_realised(&c, 2.0, -0.15); // −0.3 N·m → −7.5 A
}

#[test]
fn torque_mode_duty_produces_the_requested_column_torque_belt_4_8() {
    let c = RigConfig::preset("rig-hardware").unwrap();
    torque_realised(&c, 2.0, 0.4); // 0.8 N·m at the column → 4.2 A
    torque_realised(&c, 2.0, -0.6);
}

#[test]
fn closed_loop_uncooperative_non_adaptive_baseline_settles_near_zero() {
    // Seed §2.4, Fig. 2.5's baseline: Z_A = Z̄_H = [0.5, 1], θ_A = −0.9 θ_H, θ_H = 0.5 held,
    // belt ratio 1, no road torque.
    let c = cfg();
    assert_eq!(c.mechanics.belt_ratio, 1.0);
    let (b_h, k_h, theta_h) = (0.5, 1.0, 0.5);
    let (b_a, k_a, theta_a) = (0.5, 1.0, -0.9 * theta_h);
    let mut plant = Plant::from_config(&c).unwrap();
    let mut lp = PlantLoop::new(&c).unwrap();
    let driver = |duty: f64| PlantInputs {
        bridge: BridgeCommand::Duty(duty),
        intent_rad: theta_h,
        intent_rate_rad_per_s: 0.0,
        arm_damping_nms_per_rad: b_h,
        arm_stiffness_nm_per_rad: k_h,
        road_torque_nm: 0.0,
    };
    let mut o = plant.step(1e-3, &driver(0.0));
    let mut out = None;
    let mut max_abs = 0.0f64;
    for k in 0..10_000u64 {
        let t = k * MS;
        lp.on_sensor_sample(&sample_of(k, t, &o), t).unwrap();
        lp.on_impedance(&command(k, t, b_a, k_a, theta_a, 0.0), t)
            .unwrap();
        let r = lp.step(t);
        o = plant.step(1e-3, &driver(r.request.duty));
        max_abs = max_abs.max(o.state.column_angle_rad.abs());
        out = Some(r);
    }
    let out = out.unwrap();
    // Statics: the driver's arm spring in series with the torque sensor (K_e = K_H K_T /
    // (K_H + K_T)) against the automation's spring: θ_S = (K_e θ_H + K_A θ_A)/(K_e + K_A);
    // with a rigid sensor (K_e → K_H) this is (K_H θ_H + K_A θ_A)/(K_H + K_A) = 0.025 rad.
    let k_t = c.mechanics.torque_sensor_stiffness_nm_per_rad;
    let k_e = k_h * k_t / (k_h + k_t);
    let theta_eq = (k_e * theta_h + k_a * theta_a) / (k_e + k_a);
    let theta_rigid = (k_h * theta_h + k_a * theta_a) / (k_h + k_a);
    assert!((theta_rigid - 0.025).abs() < 1e-12);
    let theta_s = o.state.column_angle_rad;
    assert!(
        (theta_s - theta_eq).abs() < 2e-4,
        "θ_S {theta_s} vs {theta_eq}"
    );
    assert!((theta_s - 0.025).abs() < 1e-3, "θ_S {theta_s} vs 0.025");
    assert!(o.state.column_rate_rad_per_s.abs() < 1e-4);
    assert!(
        max_abs < 0.6,
        "no overshoot beyond the driver's intent ({max_abs})"
    );
    // τ_A ≈ −τ_H at equilibrium: the automation's torque balances the driver's.
    let tau_a = out.request.column_torque_nm;
    let tau_h = o.driver_torque_nm;
    assert!((tau_a - k_a * (theta_a - theta_s)).abs() < 1e-3);
    assert!(
        tau_a < -0.4,
        "the automation pulls against the driver ({tau_a})"
    );
    assert!((tau_a + tau_h).abs() < 2e-3, "τ_A {tau_a} vs τ_H {tau_h}");
    eprintln!("θ_S {theta_s:.6} (statics {theta_eq:.6}), τ_A {tau_a:.6}, τ_H {tau_h:.6}");
    // … and the motor really produces it.
    assert!((o.column_motor_torque_nm - tau_a).abs() < 0.02 * tau_a.abs());
    // The sensor torque carries the driver's torque to the column.
    assert!((o.sensor_torque_nm - tau_h).abs() < 2e-3);
}
