//! The crude rigid plant of `benches/table_2_2.rs` and `tests/robustness.rs`: semi-implicit
//! Euler of the reduced dynamics over one sample, in 20 sub-steps (the bench's closed loop).

use rig_config::RigConfig;

/// Advances `(θ, θ̇)` by `ts` under the driver's `z_h` towards `th_h` and the automation's
/// `z_a` towards `th_a` (no friction, no road torque).
#[allow(clippy::too_many_arguments)]
pub fn rigid_step(
    cfg: &RigConfig,
    z_h: [f64; 2],
    z_a: [f64; 2],
    th_h: f64,
    th_a: f64,
    ts: f64,
    theta: &mut f64,
    omega: &mut f64,
) {
    let n = cfg.mechanics.belt_ratio;
    let j = cfg.mechanics.wheel_inertia_kg_m2
        + cfg.driver.arm_inertia_kg_m2
        + cfg.mechanics.column_inertia_kg_m2
        + n * n * cfg.mechanics.motor_inertia_kg_m2;
    let sub = 20;
    let h = ts / sub as f64;
    for _ in 0..sub {
        let acc = (z_h[0] * -*omega
            + z_h[1] * (th_h - *theta)
            + n * z_a[0] * -n * *omega
            + n * z_a[1] * (th_a - n * *theta))
            / j;
        *omega += h * acc;
        *theta += h * *omega;
    }
}
