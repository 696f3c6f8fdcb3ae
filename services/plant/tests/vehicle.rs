//! The linear bicycle model (seed Eq. 4.4-4.6, Table 4.1).

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

mod common;

use common::{MS, sample};
use rig_config::{RigConfig, Vehicle};
use rig_plant::{Bicycle, PlantLoop};

/// Table 4.1's vehicle, written out here (not taken from a preset).
fn table_4_1() -> Vehicle {
    Vehicle {
        mass_kg: 1385.0,
        yaw_inertia_kg_m2: 2065.0,
        cg_to_front_axle_m: 1.114,
        cg_to_rear_axle_m: 1.436,
        steering_ratio: 15.0,
        front_cornering_stiffness_n_per_rad: 85_000.0,
        rear_cornering_stiffness_n_per_rad: 123_000.0, // Table 4.1's "C_t"
        speed_m_per_s: 20.0,
    }
}

/// Closed-form steady state of the linear bicycle: r = v_x δ / (L + K_us v_x²) with
/// K_us = m (l_r C_r − l_f C_f) / (L C_f C_r), and v_y from the rear axle's slip.
fn steady_state(v: &Vehicle, delta: f64) -> (f64, f64) {
    let (m, lf, lr, cf, cr, vx) = (
        v.mass_kg,
        v.cg_to_front_axle_m,
        v.cg_to_rear_axle_m,
        v.front_cornering_stiffness_n_per_rad,
        v.rear_cornering_stiffness_n_per_rad,
        v.speed_m_per_s,
    );
    let l = lf + lr;
    let k_us = m * (lr * cr - lf * cf) / (l * cf * cr);
    let r = vx * delta / (l + k_us * vx * vx);
    // Rear lateral force F_yr = m v_x r l_f / L = −C_r (v_y − l_r r)/v_x.
    let vy = lr * r - m * vx * vx * r * lf / (l * cr);
    (r, vy)
}

#[test]
fn the_ch4_preset_is_table_4_1() {
    assert_eq!(
        RigConfig::preset("seed-ch4-assistive").unwrap().vehicle,
        table_4_1()
    );
}

#[test]
fn a_matrix_is_the_corrected_eq_4_5() {
    let b = Bicycle::from_config(&table_4_1()).unwrap();
    let a = b.a_matrix();
    let v = table_4_1();
    let (m, iz, lf, lr, cf, cr, vx) = (1385.0, 2065.0, 1.114, 1.436, 85e3, 123e3, 20.0);
    assert!((a[0][0] + (cf + cr) / (m * vx)).abs() < 1e-12);
    // Row 1 as the seed prints it: (−l_f C_f + l_r C_r − m v_x²)/(m v_x).
    assert!((a[0][1] - (-lf * cf + lr * cr - m * vx * vx) / (m * vx)).abs() < 1e-12);
    // Row 2, corrected signs: yaw damping is negative (the seed's print gives +3.6 s⁻¹).
    assert!((a[1][0] - (-lf * cf + lr * cr) / (iz * vx)).abs() < 1e-12);
    assert!((a[1][1] + (lf * lf * cf + lr * lr * cr) / (iz * vx)).abs() < 1e-12);
    assert!(a[1][1] < -8.0);
    // Rows 3-4: ẏ = v_y + v_x ψ, ψ̇ = r.
    assert_eq!(a[2], [1.0, 0.0, 0.0, vx]);
    assert_eq!(a[3], [0.0, 1.0, 0.0, 0.0]);
    // B_V divides by r_sw once.
    let bv = b.b_vector();
    assert!((bv[0] - cf / (m * v.steering_ratio)).abs() < 1e-15);
    assert!((bv[1] - lf * cf / (iz * v.steering_ratio)).abs() < 1e-15);
    assert_eq!((bv[2], bv[3]), (0.0, 0.0));
}

#[test]
fn steady_state_yaw_rate_matches_the_closed_form_within_1_percent() {
    let v = table_4_1();
    for theta_s in [0.3, -0.5, 1.0] {
        let delta = theta_s / v.steering_ratio; // road-wheel angle
        let (r_ss, vy_ss) = steady_state(&v, delta);
        for dt in [1e-3, 1e-2, 0.1] {
            let mut b = Bicycle::from_config(&v).unwrap();
            let n = (10.0 / dt) as usize;
            for _ in 0..n {
                b.step(dt, theta_s, theta_s);
            }
            let s = b.state();
            let rel = (s.yaw_rate_rad_per_s - r_ss).abs() / r_ss.abs();
            assert!(
                rel < 0.01,
                "θ_S {theta_s}, dt {dt}: r {} vs {r_ss}",
                s.yaw_rate_rad_per_s
            );
            assert!(
                rel < 1e-9,
                "the RK4 fixed point is the exact equilibrium ({rel})"
            );
            assert!((s.lateral_velocity_m_per_s - vy_ss).abs() < 1e-6 * r_ss.abs().max(1e-3));
            assert!((s.distance_m - 20.0 * n as f64 * dt).abs() < 1e-9);
        }
    }
}

#[test]
fn steady_state_through_the_loop_at_1_khz() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let mut lp = PlantLoop::new(&cfg).unwrap();
    let theta_s = 0.45;
    let mut last = None;
    for k in 0..8000u64 {
        let t = k * MS;
        lp.on_sensor_sample(&sample(k, t, theta_s, 0.0, 20.0), t)
            .unwrap();
        last = Some(lp.step(t));
    }
    let s = last.unwrap().state;
    let (r_ss, _) = steady_state(&cfg.vehicle, theta_s / cfg.vehicle.steering_ratio);
    assert!(
        (s.vehicle_yaw_rate_rad_per_s - r_ss).abs() < 0.01 * r_ss,
        "{} vs {r_ss}",
        s.vehicle_yaw_rate_rad_per_s
    );
    assert!(
        s.vehicle_yaw_rad > 0.0 && s.vehicle_lateral_position_m > 0.0,
        "a left turn"
    );
    assert!((s.vehicle_distance_m - 20.0 * 7.999).abs() < 1e-9);
}

#[test]
fn zero_input_keeps_the_vehicle_straight() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let mut lp = PlantLoop::new(&cfg).unwrap();
    let mut last = None;
    for k in 0..5000u64 {
        let t = k * MS;
        lp.on_sensor_sample(&sample(k, t, 0.0, 0.0, 20.0), t)
            .unwrap();
        last = Some(lp.step(t));
    }
    let s = last.unwrap().state;
    assert_eq!(s.vehicle_lateral_velocity_m_per_s, 0.0);
    assert_eq!(s.vehicle_yaw_rate_rad_per_s, 0.0);
    assert_eq!(s.vehicle_lateral_position_m, 0.0);
    assert_eq!(s.vehicle_yaw_rad, 0.0);
    assert!((s.vehicle_distance_m - 20.0 * 4.999).abs() < 1e-9);
}

#[test]
fn stable_for_huge_steps_and_slow_speeds() {
    let mut v = table_4_1();
    v.speed_m_per_s = 0.5; // the fastest dynamics the configuration allows
    let mut b = Bicycle::from_config(&v).unwrap();
    let (r_ss, _) = steady_state(&v, 0.2 / 15.0);
    for _ in 0..50 {
        b.step(0.1, 0.2, 0.2);
        assert!(b.state().yaw_rate_rad_per_s.abs() < 10.0 * r_ss.abs());
    }
    assert!((b.state().yaw_rate_rad_per_s - r_ss).abs() < 1e-6 * r_ss.abs());
    // A stall of 5 s in one call: bounded (capped sub-steps), finite.
    b.step(5.0, 0.2, -0.2);
    assert!(b.state().yaw_rate_rad_per_s.is_finite());
    assert!(b.state().yaw_rate_rad_per_s.abs() < 10.0 * r_ss.abs());
}
