//! Integration tests of the plant (seed Eq. 2.1-2.2c, 3.4-3.5) at the seed's stiffness.

// A test crate: its helpers may unwrap (clippy's allow-unwrap-in-tests covers only #[test]s).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Complex, DMatrix, SMatrix};
use proptest::prelude::*;
use rig_config::RigConfig;
use rig_emu::physics::{BridgeCommand, Plant, PlantInputs, PlantParams, PlantState};

const CYCLE_S: f64 = 1e-3;

fn seed_cfg() -> RigConfig {
    RigConfig::preset("seed-ch2-assistive").unwrap()
}

fn seed_params() -> PlantParams {
    PlantParams::from_config(&seed_cfg())
}

fn plant(p: PlantParams) -> Plant {
    Plant::new(p).unwrap()
}

fn torsion(angle: f64) -> PlantState {
    PlantState {
        wheel_angle_rad: angle,
        ..PlantState::default()
    }
}

/// Runs `cycles` steps of 1 ms with fixed inputs; returns the plant.
fn run(p: &mut Plant, u: &PlantInputs, cycles: usize) {
    for _ in 0..cycles {
        p.step(CYCLE_S, u);
    }
}

/// Jacobian of the (linear, off the stops and below the current limit) right-hand side at
/// the origin, by central differences.
fn jacobian(p: &Plant, u: &PlantInputs) -> SMatrix<f64, 5, 5> {
    let to = |s: PlantState| {
        [
            s.wheel_angle_rad,
            s.wheel_rate_rad_per_s,
            s.column_angle_rad,
            s.column_rate_rad_per_s,
            s.current_a,
        ]
    };
    let from = |x: [f64; 5]| PlantState {
        wheel_angle_rad: x[0],
        wheel_rate_rad_per_s: x[1],
        column_angle_rad: x[2],
        column_rate_rad_per_s: x[3],
        current_a: x[4],
    };
    let mut a = SMatrix::<f64, 5, 5>::zeros();
    let h = 1e-6;
    for j in 0..5 {
        let mut xp = [0.0; 5];
        let mut xm = [0.0; 5];
        xp[j] = h;
        xm[j] = -h;
        let fp = to(p.derivative(&from(xp), u));
        let fm = to(p.derivative(&from(xm), u));
        for i in 0..5 {
            a[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    a
}

fn spectral_radius(m: &SMatrix<f64, 5, 5>) -> f64 {
    let d = DMatrix::from_iterator(5, 5, m.iter().copied());
    d.complex_eigenvalues()
        .iter()
        .map(|z: &Complex<f64>| z.norm())
        .fold(0.0, f64::max)
}

// ---------------------------------------------------------------------------------------
// (a) stability at the seed's stiffness; explicit Euler at 1 ms diverges on the same plant
// ---------------------------------------------------------------------------------------

#[test]
fn torsion_mode_is_at_426_rad_per_s() {
    let p = seed_params();
    assert!(
        (p.torsion_mode_rad_per_s() - 426.4).abs() < 0.1,
        "{}",
        p.torsion_mode_rad_per_s()
    );
}

#[test]
fn rk4_is_stable_and_decays_while_explicit_euler_at_1ms_diverges() {
    let params = seed_params();
    let mut ours = plant(params.clone());
    let x0 = torsion(0.01); // 10 N·m of initial sensor torque
    ours.set_state(x0);
    let e0 = ours.energy().total_j();
    // Motor shorted (duty 0): back-EMF braking and b_M are the only damping.
    let u = PlantInputs::default();
    let mut max_abs = 0.0f64;
    for _ in 0..10_000 {
        let o = ours.step(CYCLE_S, &u);
        assert_eq!(o.substeps, 20);
        let s = o.state;
        max_abs = max_abs
            .max(s.wheel_angle_rad.abs())
            .max(s.column_angle_rad.abs())
            .max(s.wheel_rate_rad_per_s.abs() / 1000.0);
        assert!(
            o.energy.total_j() <= e0 * (1.0 + 1e-9),
            "bounded by the initial energy"
        );
    }
    let e_end = ours.energy().total_j();
    assert!(max_abs.is_finite() && max_abs < 0.02, "{max_abs}");
    assert!(e_end < 0.1 * e0, "decays: {e_end} vs {e0}");

    // The same plant's right-hand side integrated with explicit Euler at h = 1 ms.
    let euler = plant(params);
    let mut x = x0;
    let h = CYCLE_S;
    let mut blew_up_at = None;
    for k in 0..10_000 {
        let d = euler.derivative(&x, &u);
        x = PlantState {
            wheel_angle_rad: x.wheel_angle_rad + h * d.wheel_angle_rad,
            wheel_rate_rad_per_s: x.wheel_rate_rad_per_s + h * d.wheel_rate_rad_per_s,
            column_angle_rad: x.column_angle_rad + h * d.column_angle_rad,
            column_rate_rad_per_s: x.column_rate_rad_per_s + h * d.column_rate_rad_per_s,
            current_a: x.current_a + h * d.current_a,
        };
        let e = euler.energy_of(&x).total_j();
        if e.is_nan() || e >= 1e6 * e0 {
            blew_up_at = Some(k);
            break;
        }
    }
    let k = blew_up_at.expect("explicit Euler at 1 ms must diverge");
    // Growth ≈ 1.087 per step: a factor 1e6 in energy (1e3 in amplitude) within ~100 steps.
    assert!(k < 200, "diverged after {k} steps");
}

#[test]
fn growth_factors_of_euler_and_rk4_on_the_linearised_plant() {
    let p = plant(seed_params());
    let u = PlantInputs::default();
    let a = jacobian(&p, &u);
    let i5 = SMatrix::<f64, 5, 5>::identity();
    let rho_a = spectral_radius(&a);
    assert!(rho_a > 420.0, "fastest eigenvalue {rho_a}");

    let euler = |h: f64| spectral_radius(&(i5 + a * h));
    let rk4 = |h: f64| {
        let z = a * h;
        let z2 = z * z;
        let z3 = z2 * z;
        let z4 = z3 * z;
        spectral_radius(&(i5 + z + z2 / 2.0 + z3 / 6.0 + z4 / 24.0))
    };
    // Seed's T_s = 10 ms: ≈ 4.4; 2 ms: ≈ 1.3; 1 ms: ≈ 1.087 — all > 1: divergent.
    assert!(euler(10e-3) > 4.0);
    assert!(euler(2e-3) > 1.25);
    let g1 = euler(1e-3);
    assert!(g1 > 1.08 && g1 < 1.1, "Euler growth at 1 ms {g1}");
    // RK4 at the emulator's 50 µs sub-step, and even at 1 ms, is contractive.
    let h_sub = p.params().max_substep_s;
    assert!((h_sub - 50e-6).abs() < 1e-12);
    // (1 + 1e-12: the free rigid-body mode has eigenvalue 0, whose factor is exactly 1.)
    assert!(rk4(h_sub) <= 1.0 + 1e-12, "{}", rk4(h_sub));
    assert!(rk4(1e-3) <= 1.0 + 1e-12, "{}", rk4(1e-3));
    // The sub-step guard's bound really bounds the fastest eigenvalue.
    assert!(p.spectral_radius_bound_at(&u) >= rho_a);
}

#[test]
fn stiff_inputs_get_more_substeps() {
    let mut p = plant(seed_params());
    let u = PlantInputs {
        arm_stiffness_nm_per_rad: 1e8,
        arm_damping_nms_per_rad: 1000.0,
        intent_rad: 0.1,
        ..PlantInputs::default()
    };
    let mut last = None;
    for _ in 0..2000 {
        last = Some(p.step(CYCLE_S, &u));
    }
    let o = last.unwrap();
    assert!(o.substeps > 20, "{}", o.substeps);
    assert!(o.state.wheel_angle_rad.is_finite());
    assert!((o.state.wheel_angle_rad - 0.1).abs() < 1e-3);
}

// ---------------------------------------------------------------------------------------
// (b) static equilibrium
// ---------------------------------------------------------------------------------------

fn hold_inputs(theta_h: f64, k_h: f64, b_h: f64) -> PlantInputs {
    PlantInputs {
        bridge: BridgeCommand::Duty(0.0),
        intent_rad: theta_h,
        intent_rate_rad_per_s: 0.0,
        arm_damping_nms_per_rad: b_h,
        arm_stiffness_nm_per_rad: k_h,
        road_torque_nm: 0.0,
    }
}

#[test]
fn driver_alone_moves_wheel_and_column_to_the_intent() {
    let mut p = plant(seed_params());
    run(&mut p, &hold_inputs(0.5, 1.0, 0.5), 20_000);
    let s = p.state();
    assert!((s.wheel_angle_rad - 0.5).abs() < 1e-6, "{s:?}");
    assert!((s.column_angle_rad - 0.5).abs() < 1e-6, "{s:?}");
    assert!(s.current_a.abs() < 1e-6);
}

/// Static equilibrium of the series chain K_H – K_T – k_S:
/// θ_SW = θ_H K_H (K_T + k_S) / D, θ_S = θ_H K_H K_T / D, D = K_H K_T + K_H k_S + K_T k_S.
fn equilibrium(theta_h: f64, k_h: f64, k_t: f64, k_s: f64) -> (f64, f64) {
    let d = k_h * k_t + k_h * k_s + k_t * k_s;
    (theta_h * k_h * (k_t + k_s) / d, theta_h * k_h * k_t / d)
}

#[test]
fn with_column_stiffness_the_wheel_settles_at_the_spring_chain_equilibrium() {
    let mut params = seed_params();
    params.column_stiffness_nm_per_rad = 2.0;
    let k_t = params.torque_sensor_stiffness_nm_per_rad;
    let mut p = plant(params);
    run(&mut p, &hold_inputs(0.5, 1.0, 0.5), 20_000);
    let (w, c) = equilibrium(0.5, 1.0, k_t, 2.0);
    let s = p.state();
    assert!((s.wheel_angle_rad - w).abs() < 1e-7, "{s:?} vs {w}");
    assert!((s.column_angle_rad - c).abs() < 1e-7, "{s:?} vs {c}");
    // ≈ K_H θ_H / (K_H + k_S) since K_T ≫ K_H, k_S.
    assert!((c - 0.5 / 3.0).abs() < 1e-3);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 8, .. ProptestConfig::default() })]
    #[test]
    fn static_equilibrium_for_random_stiffnesses(
        theta_h in -1.0f64..1.0,
        k_h in 0.2f64..5.0,
        k_s in 0.0f64..5.0,
    ) {
        let mut params = seed_params();
        params.column_stiffness_nm_per_rad = k_s;
        params.column_damping_nms_per_rad = 0.5;
        let k_t = params.torque_sensor_stiffness_nm_per_rad;
        let mut p = plant(params);
        // Run until the slowest mode has decayed below the tolerance: its time constant is
        // (B_H + B_S)/(K_H + k_S) (K_T is stiff), and e^(−18) · |θ_H| < 1e-7 rad.
        let tau_s = (0.5 + 0.5) / (k_h + k_s);
        let cycles = ((18.0 * tau_s / 1e-3).ceil() as usize).max(15_000);
        run(&mut p, &hold_inputs(theta_h, k_h, 0.5), cycles);
        let (w, c) = equilibrium(theta_h, k_h, k_t, k_s);
        let s = p.state();
        prop_assert!((s.wheel_angle_rad - w).abs() < 1e-6);
        prop_assert!((s.column_angle_rad - c).abs() < 1e-6);
    }
}

// ---------------------------------------------------------------------------------------
// (c) energy
// ---------------------------------------------------------------------------------------

fn lossless_params() -> PlantParams {
    let mut p = seed_params();
    p.torque_sensor_damping_nms_per_rad = 0.0;
    p.column_damping_nms_per_rad = 0.0;
    p.motor_friction_nms_per_rad = 0.0;
    p.column_stiffness_nm_per_rad = 3.0;
    p
}

#[test]
fn energy_is_conserved_without_driver_voltage_or_damping() {
    let mut p = plant(lossless_params());
    p.set_state(PlantState {
        wheel_angle_rad: 0.02,
        wheel_rate_rad_per_s: 1.0,
        column_angle_rad: -0.01,
        column_rate_rad_per_s: 0.0,
        current_a: 0.0,
    });
    let e0 = p.energy().total_j();
    // Coast: the bridge is open, no current flows.
    let u = PlantInputs {
        bridge: BridgeCommand::Coast,
        ..PlantInputs::default()
    };
    let mut worst = 0.0f64;
    for _ in 0..10_000 {
        let o = p.step(CYCLE_S, &u);
        worst = worst.max((o.energy.total_j() - e0).abs() / e0);
    }
    assert!(worst < 1e-6, "relative energy drift over 10 s: {worst}");
    // And the ledger agrees: nothing crossed the boundary.
    let l = p.ledger();
    assert!(l.net_inflow_j().abs() < 1e-12 * e0.max(1.0), "{l:?}");
}

#[test]
fn with_damping_energy_is_non_increasing_and_the_ledger_balances() {
    let mut params = seed_params();
    params.torque_sensor_damping_nms_per_rad = 0.02;
    params.column_damping_nms_per_rad = 0.05;
    params.column_stiffness_nm_per_rad = 3.0;
    let mut p = plant(params);
    p.set_state(torsion(0.02));
    let e0 = p.energy().total_j();
    let mut prev = e0;
    let u = PlantInputs::default(); // duty 0: shorted motor
    for _ in 0..5_000 {
        let o = p.step(CYCLE_S, &u);
        let e = o.energy.total_j();
        assert!(e <= prev + 1e-12 * e0, "energy rose: {prev} -> {e}");
        prev = e;
        let balance = e - e0 - o.ledger.net_inflow_j();
        assert!(balance.abs() < 1e-7 * e0, "ledger off by {balance}");
    }
    assert!(prev < 1e-3 * e0);
}

#[test]
fn ledger_balances_with_driver_motor_road_and_end_stop() {
    let mut params = seed_params();
    params.torque_sensor_damping_nms_per_rad = 0.01;
    params.column_damping_nms_per_rad = 0.02;
    params.wheel_angle_limit_rad = 0.3;
    let mut p = plant(params.clone());
    let mut hit_stop = false;
    let mut max_wheel = 0.0f64;
    let mut scale = 0.0f64;
    for k in 0..6_000 {
        let t = k as f64 * CYCLE_S;
        let u = PlantInputs {
            bridge: BridgeCommand::Duty(0.03 * (3.0 * t).sin()),
            intent_rad: 0.6 * (2.0 * t).sin(),
            intent_rate_rad_per_s: 1.2 * (2.0 * t).cos(),
            arm_damping_nms_per_rad: 0.5,
            arm_stiffness_nm_per_rad: 5.0,
            road_torque_nm: -0.2 * (1.0 * t).sin(),
        };
        let o = p.step(CYCLE_S, &u);
        hit_stop |= o.end_stop_torque_nm != 0.0;
        max_wheel = max_wheel.max(o.state.wheel_angle_rad.abs());
        let l = o.ledger;
        scale = scale
            .max(l.supplied_j.abs())
            .max(l.driver_work_j.abs())
            .max(l.dissipated_j.abs());
        let balance = o.energy.total_j() - l.net_inflow_j();
        assert!(
            balance.abs() < 1e-6 * scale.max(1e-3),
            "step {k}: off by {balance}, {l:?}"
        );
    }
    assert!(hit_stop, "the scenario reaches the end stops");
    // The stop holds the wheel to within a few mrad of the limit.
    assert!(
        max_wheel < params.wheel_angle_limit_rad + 0.01,
        "{max_wheel}"
    );
}

#[test]
fn end_stop_bounces_a_free_wheel_back() {
    let mut params = lossless_params();
    params.wheel_angle_limit_rad = 0.5;
    let mut p = plant(params);
    p.set_state(PlantState {
        wheel_angle_rad: 0.4,
        wheel_rate_rad_per_s: 5.0,
        column_angle_rad: 0.4,
        column_rate_rad_per_s: 5.0,
        current_a: 0.0,
    });
    let e0 = p.energy().total_j();
    let u = PlantInputs {
        bridge: BridgeCommand::Coast,
        ..PlantInputs::default()
    };
    let mut max_angle = 0.0f64;
    let mut min_rate = f64::INFINITY;
    for _ in 0..60 {
        let o = p.step(CYCLE_S, &u);
        max_angle = max_angle.max(o.state.wheel_angle_rad);
        min_rate = min_rate.min(o.state.column_rate_rad_per_s);
    }
    assert!(min_rate < -1.0, "bounced back: {min_rate}");
    assert!(max_angle > 0.5 && max_angle < 0.52, "{max_angle}");
    // The stop's damping took some energy; none was created.
    assert!(p.energy().total_j() < e0);
}

// ---------------------------------------------------------------------------------------
// (d) motor
// ---------------------------------------------------------------------------------------

fn blocked(preset: &str) -> PlantParams {
    let mut p = PlantParams::from_config(&RigConfig::preset(preset).unwrap());
    p.column_inertia_kg_m2 = 1e9; // the column is blocked
    p
}

#[test]
fn blocked_motor_current_tends_to_v_over_r_and_torque_is_reflected() {
    let params = blocked("rig-hardware");
    let n = params.belt_ratio;
    assert_eq!(n, 4.8);
    let mut p = plant(params.clone());
    let duty = 0.03;
    let u = PlantInputs {
        bridge: BridgeCommand::Duty(duty),
        ..PlantInputs::default()
    };
    run(&mut p, &u, 50); // 35 L/R time constants
    let o = p.step(CYCLE_S, &u);
    let i_expected = duty * params.supply_voltage_v / params.resistance_ohm;
    assert!(i_expected < params.current_limit_a);
    assert!(
        (o.state.current_a - i_expected).abs() < 1e-6 * i_expected,
        "{}",
        o.state.current_a
    );
    assert!(!o.current_limited);
    let k_i = params.torque_constant_nm_per_a;
    assert!((o.motor_torque_nm - k_i * i_expected).abs() < 1e-6);
    assert!((o.column_motor_torque_nm - n * k_i * i_expected).abs() < 1e-5);
    assert!((o.bridge_voltage_v - duty * params.supply_voltage_v).abs() < 1e-12);
}

#[test]
fn blocked_motor_current_is_held_at_the_bridge_limit() {
    let params = blocked("rig-hardware");
    let mut p = plant(params.clone());
    for sign in [1.0, -1.0] {
        let u = PlantInputs {
            bridge: BridgeCommand::Duty(sign * 0.5),
            ..PlantInputs::default()
        };
        let mut peak = 0.0f64;
        for _ in 0..50 {
            let o = p.step(CYCLE_S, &u);
            peak = peak.max(o.state.current_a.abs());
        }
        let o = p.step(CYCLE_S, &u);
        let lim = params.current_limit_a;
        assert!(peak <= lim + 1e-12, "never beyond the limit: {peak}");
        assert!(
            (o.state.current_a - sign * lim).abs() < 1e-9,
            "{}",
            o.state.current_a
        );
        assert!(o.current_limited);
        assert!(
            (o.column_motor_torque_nm
                - sign * params.belt_ratio * params.torque_constant_nm_per_a * lim)
                .abs()
                < 1e-6
        );
        // The bridge backs its average voltage off to R·I_lim (+ a negligible back-EMF).
        assert!((o.bridge_voltage_v - sign * params.resistance_ohm * lim).abs() < 1e-3);
    }
}

#[test]
fn back_emf_limits_free_speed() {
    for preset in ["seed-ch2-assistive", "rig-hardware"] {
        let mut params = PlantParams::from_config(&RigConfig::preset(preset).unwrap());
        params.end_stop_stiffness_nm_per_rad = 0.0; // free to spin
        params.column_damping_nms_per_rad = 0.0;
        let n = params.belt_ratio;
        let mut p = plant(params.clone());
        let duty = 0.02;
        let v = duty * params.supply_voltage_v;
        let u = PlantInputs {
            bridge: BridgeCommand::Duty(duty),
            ..PlantInputs::default()
        };
        run(&mut p, &u, 12_000);
        let s = p.state();
        let (k_i, k_b, r, b_m) = (
            params.torque_constant_nm_per_a,
            params.back_emf_v_s_per_rad,
            params.resistance_ohm,
            params.motor_friction_nms_per_rad,
        );
        // Steady state: k_I i = b_M ω_M and v = R i + k_b ω_M.
        let omega_m = v * k_i / (k_i * k_b + r * b_m);
        let omega_col = s.column_rate_rad_per_s;
        assert!(
            (omega_col - omega_m / n).abs() < 1e-3 * omega_m / n,
            "{preset}: {omega_col} vs {}",
            omega_m / n
        );
        assert!(
            (omega_col - v / k_b / n).abs() < 0.01 * v / k_b / n,
            "≈ V/k_b/ratio"
        );
        assert!(
            (s.wheel_rate_rad_per_s - omega_col).abs() < 1e-3 * omega_col,
            "wheel follows: {s:?}"
        );
    }
}

#[test]
fn coasting_motor_carries_no_current_and_adds_no_braking() {
    let mut p = plant(seed_params());
    p.set_state(PlantState {
        current_a: 5.0,
        ..PlantState::default()
    });
    let o = p.step(
        CYCLE_S,
        &PlantInputs {
            bridge: BridgeCommand::Coast,
            ..PlantInputs::default()
        },
    );
    assert_eq!(o.state.current_a, 0.0);
    assert_eq!(o.motor_torque_nm, 0.0);
    assert_eq!(o.bridge_voltage_v, 0.0);
}

// ---------------------------------------------------------------------------------------
// Outputs and robustness
// ---------------------------------------------------------------------------------------

#[test]
fn outputs_follow_eq_2_2a_and_2_2c() {
    let params = seed_params();
    let mut p = plant(params.clone());
    let u = PlantInputs {
        bridge: BridgeCommand::Duty(0.01),
        intent_rad: 0.3,
        intent_rate_rad_per_s: 0.2,
        arm_damping_nms_per_rad: 0.5,
        arm_stiffness_nm_per_rad: 1.0,
        road_torque_nm: 0.0,
    };
    let mut o = p.step(CYCLE_S, &u);
    for _ in 0..100 {
        o = p.step(CYCLE_S, &u);
    }
    let s = o.state;
    let tau_t =
        params.torque_sensor_stiffness_nm_per_rad * (s.wheel_angle_rad - s.column_angle_rad);
    assert!((o.sensor_torque_nm - tau_t).abs() < 1e-12);
    // The intent moved at its rate during the step: θ_H at the end = θ_H + θ̇_H dt.
    let theta_h_end = 0.3 + 0.2 * CYCLE_S;
    let tau_h = -params.arm_inertia_kg_m2 * o.wheel_accel_rad_per_s2
        + 0.5 * (0.2 - s.wheel_rate_rad_per_s)
        + 1.0 * (theta_h_end - s.wheel_angle_rad);
    assert!((o.driver_torque_nm - tau_h).abs() < 1e-12);
    // Eq. 2.1a: J_SW θ̈_SW = τ_H − τ_T (c_T = 0, off the stops).
    assert!(
        (params.wheel_inertia_kg_m2 * o.wheel_accel_rad_per_s2
            - (o.driver_torque_nm - o.sensor_torque_nm))
            .abs()
            < 1e-9
    );
    assert_eq!(o.motor_angle_rad, params.belt_ratio * s.column_angle_rad);
}

#[test]
fn non_finite_inputs_do_not_poison_the_state() {
    let mut p = plant(seed_params());
    let bad = PlantInputs {
        bridge: BridgeCommand::Duty(f64::NAN),
        intent_rad: f64::INFINITY,
        intent_rate_rad_per_s: f64::NAN,
        arm_damping_nms_per_rad: -3.0,
        arm_stiffness_nm_per_rad: f64::NAN,
        road_torque_nm: f64::NEG_INFINITY,
    };
    for dt in [CYCLE_S, f64::NAN, -1.0, 0.0, f64::INFINITY] {
        let o = p.step(dt, &bad);
        assert!(o.state.wheel_angle_rad.is_finite() && o.state.current_a.is_finite());
    }
    assert_eq!(p.state(), PlantState::default());
    assert!(
        Plant::new(PlantParams {
            inductance_h: 0.0,
            ..seed_params()
        })
        .is_err()
    );
    assert!(
        Plant::new(PlantParams {
            column_damping_nms_per_rad: -1.0,
            ..seed_params()
        })
        .is_err()
    );
}

#[test]
fn replay_is_bit_exact() {
    let go = || {
        let mut p = plant(seed_params());
        let mut acc = 0u64;
        for k in 0..2000 {
            let t = k as f64 * CYCLE_S;
            let o = p.step(
                CYCLE_S,
                &PlantInputs {
                    bridge: BridgeCommand::Voltage(2.0 * (5.0 * t).sin()),
                    intent_rad: 0.5 * t.sin(),
                    intent_rate_rad_per_s: 0.5 * t.cos(),
                    arm_damping_nms_per_rad: 0.5,
                    arm_stiffness_nm_per_rad: 1.0,
                    road_torque_nm: 0.0,
                },
            );
            acc = acc.rotate_left(5)
                ^ o.state.column_angle_rad.to_bits()
                ^ o.state.current_a.to_bits();
        }
        acc
    };
    assert_eq!(go(), go());
}

#[test]
fn step_length_other_than_the_cycle_uses_proportional_substeps() {
    let mut p = plant(seed_params());
    let o = p.step(2.5e-3, &PlantInputs::default());
    assert_eq!(o.substeps, 50);
    let o = p.step(1e-4, &PlantInputs::default());
    assert_eq!(o.substeps, 2);
    assert!((p.time_s() - 2.6e-3).abs() < 1e-15);
}

// ---------------------------------------------------------------------------------------
// Allocation-free stepping (counted per thread, so parallel tests do not interfere)
// ---------------------------------------------------------------------------------------

mod counting {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    thread_local! {
        static ALLOCS: Cell<u64> = const { Cell::new(0) };
    }

    pub struct Counting;

    // SAFETY: forwards to the system allocator; only counts calls.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
            // SAFETY: same contract as the caller's.
            unsafe { System.alloc(layout) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            // SAFETY: same contract as the caller's.
            unsafe { System.dealloc(ptr, layout) }
        }
    }

    pub fn count() -> u64 {
        ALLOCS.with(Cell::get)
    }
}

#[global_allocator]
static GLOBAL: counting::Counting = counting::Counting;

#[test]
fn stepping_plant_driver_and_sensors_does_not_allocate() {
    use rig_emu::driver::{IntentProfile, SimDriver};
    use rig_emu::rng::Rng;
    use rig_emu::sensors::{Encoder, GripAdc, TorqueSensor};
    let cfg = seed_cfg();
    let mut p = Plant::from_config(&cfg).unwrap();
    let mut d = SimDriver::new(
        &cfg.driver,
        IntentProfile::from_config(&cfg.driver),
        Rng::new(1),
    )
    .unwrap();
    let enc = Encoder::from_config(&cfg.sensors);
    let ts = TorqueSensor::from_config(&cfg.sensors);
    let mut adc = GripAdc::from_config(&cfg.sensors);
    let mut rng = Rng::stream(1, 1);
    // The counter works: a Vec allocates once.
    let probe = counting::count();
    std::hint::black_box(vec![1u8; 4]);
    assert_eq!(counting::count(), probe + 1);
    let before = counting::count();
    let mut u = PlantInputs::default();
    let mut sink = 0i64;
    for k in 0..2000 {
        let t = k as f64 * CYCLE_S;
        let s = d.step(t, CYCLE_S);
        s.apply_to(&mut u);
        u.bridge = BridgeCommand::Duty(0.01);
        let o = p.step(CYCLE_S, &u);
        sink ^= enc.count(o.state.column_angle_rad);
        sink ^= ts.read(o.sensor_torque_nm, &mut rng).raw_lsb;
        sink ^= i64::from(adc.poll(t, s.grip_force_n, &mut rng).count);
    }
    assert_eq!(counting::count(), before, "allocations during stepping");
    std::hint::black_box(sink);
}
