//! The rig in one process, in lock-step: deterministic, and the physics of the seed's
//! non-adaptive baseline.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::Scenario;
use rig_runner::{InProcessRig, StepRecord};

fn run(name: &str) -> Vec<StepRecord> {
    let s = Scenario::shipped(name).unwrap();
    let mut rig = InProcessRig::new(&s).unwrap();
    let mut out = Vec::new();
    rig.run(|r| out.push(*r));
    out
}

#[test]
fn two_lock_step_runs_of_a_scenario_give_bit_identical_streams() {
    let a = run("uncooperative-assistive");
    let b = run("uncooperative-assistive");
    assert_eq!(a.len(), 15_000, "15 s at 1 kHz");
    let bits = |r: &StepRecord| {
        let s = &r.state;
        [
            s.column_angle_rad,
            s.column_rate_rad_per_s,
            s.sensor_torque_nm,
            s.automation_torque_nm,
            s.duty,
            s.vehicle_lateral_position_m,
        ]
        .map(f64::to_bits)
    };
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(bits(x), bits(y), "step {k} differs");
        assert_eq!(x, y, "step {k} differs");
    }
}

#[test]
fn no_sample_is_lost_and_every_cycle_is_fresh() {
    let recs = run("uncooperative-assistive");
    for (k, r) in recs.iter().enumerate() {
        assert_eq!(r.state.stamp.seq, k as u64);
        assert_eq!(r.sample.stamp.seq, k as u64);
        assert_eq!(r.state.stamp.t_ns, k as u64 * 1_000_000);
    }
    let last = recs.last().unwrap();
    assert_eq!(last.sample.steering.lost, 0);
    assert_eq!(last.sample.steering.corrupt, 0);
    assert_eq!(last.motor.motor_state.lost, 0);
    // From the second step on, the loop has fresh sensors and a fresh impedance command.
    for r in &recs[20..] {
        assert!(!r.state.sensors_stale, "t = {} ns", r.state.stamp.t_ns);
        assert!(!r.state.impedance_stale, "t = {} ns", r.state.stamp.t_ns);
    }
}

#[test]
fn non_adaptive_uncooperative_baseline_torques_cancel_and_the_wheel_stays_near_zero() {
    // Seed §2.4, Fig. 2.5's baseline: Z_A = Z̄_H, θ_A = −0.9 θ_H. In the hold phase of Eq. 2.24
    // (θ_H = W = 1 rad from 6 to 8 s) the static balance K_H(θ_H − θ) + K_A(θ_A − θ) = 0 puts
    // θ_S at (K_H − 0.9 K_A)/(K_H + K_A) ≈ 0.05 rad: near zero, while τ_A ≈ −τ_H.
    let recs = run("uncooperative-assistive");
    let c = Scenario::shipped("uncooperative-assistive")
        .unwrap()
        .rig_config("x")
        .unwrap();
    for r in recs
        .iter()
        .filter(|r| (6.5e9..8.0e9).contains(&(r.state.stamp.t_ns as f64)))
    {
        let p = &r.truth.plant;
        let (tau_h, tau_a) = (p.driver_torque_nm, p.column_motor_torque_nm);
        assert!(r.truth.driver.intent.angle_rad > 0.999);
        assert!(
            p.state.column_angle_rad.abs() < 0.12,
            "θ_S = {}",
            p.state.column_angle_rad
        );
        assert!(tau_h > 0.5, "the driver pushes: τ_H = {tau_h}");
        assert!(
            (tau_a + tau_h).abs() < 0.05 * tau_h,
            "τ_A = {tau_a}, τ_H = {tau_h}"
        );
        // The modulator runs the fixed baseline.
        assert_eq!(
            r.state.automation_stiffness_nm_per_rad,
            c.automation.initial_stiffness_nm_per_rad
        );
        // The motor commands stay within the host's limits.
        assert!(r.motor.commanded_duty.abs() <= c.host.motor_driver.duty_limit + 1e-12);
    }
}
