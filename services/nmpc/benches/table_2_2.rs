//! Seed Table 2.2 on this machine: time per modulator update (one C/GMRES continuation
//! step, `Modulator::update`) for N_p ∈ {10, 20, 30} × k_max ∈ {10, 15, 20} × {active
//! safety, assistive}, nominal and PC (order 2), median and p99, next to the seed's
//! microcontroller figures (µs) and the 2 ms loop requirement.
//!
//! `cargo bench -p rig-nmpc --bench table_2_2` (≈ 10-20 s). Optional argument: `pc3` adds
//! the order-3 PC rows. `NMPC_BENCH_ONE=N,k` times one active-safety cell only (nominal;
//! `N,k,order` for PC), printing `(median, p99, fallbacks)`.

#[path = "../tests/common/rigid.rs"]
mod rigid;

use std::hint::black_box;
use std::time::Instant;

use rig_config::{NmpcVariant, RigConfig};
use rig_nmpc::{Measurement, Modulator};

/// Seed Table 2.2 (µs): [scheme][N index][k index], Arduino Mega2560 and STM32F4.
const SEED_MEGA: [[[u32; 3]; 3]; 2] = [
    [[280, 410, 570], [420, 630, 910], [620, 980, 1380]],
    [[210, 390, 510], [370, 590, 860], [580, 910, 1210]],
];
const SEED_STM32: [[[u32; 3]; 3]; 2] = [
    [[80, 110, 150], [120, 160, 230], [170, 250, 400]],
    [[70, 90, 130], [100, 140, 210], [150, 230, 370]],
];

fn intent(t: f64) -> f64 {
    // Smooth and periodic, with Eq. 2.24's amplitude (1 rad) and peak rate (≈ 0.31 rad/s).
    0.5 - 0.5 * (2.0 * std::f64::consts::PI * t / 10.0).cos()
}

/// Times `updates` updates of a closed loop against the reduced model (so the solver works
/// on a moving problem) after `warm` untimed ones; returns (median, p99) in µs.
fn time_cell(preset: &str, variant: NmpcVariant, order: u64, n: u64, k: u64) -> (f64, f64, usize) {
    let Ok(mut cfg) = RigConfig::preset(preset) else {
        panic!("preset {preset}")
    };
    cfg.nmpc.horizon_steps = n;
    cfg.nmpc.control_horizon_steps = n;
    cfg.nmpc.max_iterations = k;
    cfg.nmpc.variant = variant;
    cfg.nmpc.pc_order = order;
    let Ok(mut m) = Modulator::from_config(&cfg) else {
        panic!("modulator")
    };
    let ts = cfg.nmpc.sample_time_s;
    let z_h = [
        cfg.driver.mean_damping_nms_per_rad,
        cfg.driver.mean_stiffness_nm_per_rad,
    ];
    let sigma = [
        cfg.driver.damping_sigma_nms_per_rad,
        cfg.driver.stiffness_sigma_nm_per_rad,
    ];
    let (mut theta, mut omega) = (0.0, 0.0);
    let mut z_a = [
        cfg.automation.initial_damping_nms_per_rad,
        cfg.automation.initial_stiffness_nm_per_rad,
    ];
    let (warm, updates) = (200usize, 1000usize);
    let mut samples = Vec::with_capacity(updates);
    let mut fallbacks = 0;
    for step in 0..warm + updates {
        let t = 1.0 + step as f64 * ts;
        let _ = m.set_intents_with(t, |tt| [intent(tt), -0.9 * intent(tt), 0.0]);
        let _ = m.set_driver_impedance(t, z_h, sigma, None);
        let meas = Measurement::rigid(theta, omega, z_a);
        let t0 = Instant::now();
        let out = black_box(m.update(black_box(t), black_box(&meas)));
        let el = t0.elapsed().as_secs_f64() * 1e6;
        if step >= warm {
            samples.push(el);
            if out.status.fallback.is_some() {
                fallbacks += 1;
                if std::env::var_os("NMPC_BENCH_DEBUG").is_some() && fallbacks < 4 {
                    eprintln!(
                        "step {step}: {:?} θ={theta:.3} ω={omega:.3} z_a={z_a:?}",
                        out.status
                    );
                }
            }
        }
        // Crude rigid plant: semi-implicit Euler of the reduced dynamics (not timed).
        let (th_h, th_a) = (intent(t), -0.9 * intent(t));
        rigid::rigid_step(&cfg, z_h, z_a, th_h, th_a, ts, &mut theta, &mut omega);
        z_a = out.z_a_next;
    }
    samples.sort_by(f64::total_cmp);
    let med = samples[samples.len() / 2];
    let p99 = samples[(samples.len() * 99) / 100];
    (med, p99, fallbacks)
}

fn main() {
    let pc3 = std::env::args().any(|a| a == "pc3");
    let mut variants = vec![
        ("nominal", NmpcVariant::Nominal, 2u64),
        ("PC order 2", NmpcVariant::Pc, 2),
    ];
    if pc3 {
        variants.push(("PC order 3", NmpcVariant::Pc, 3));
    }
    println!(
        "\nSeed Table 2.2 on this machine: µs per modulator update (median / p99), loop requirement 2000 µs"
    );
    println!(
        "Seed figures: Arduino Mega2560 | STM32F4 Discovery (µs, the seed's claim, docs/nmpc.md §7)\n"
    );
    println!(
        "| scheme | N_p | k_max | {} | seed Mega2560 | seed STM32F4 |",
        variants
            .iter()
            .map(|v| format!("{} med / p99", v.0))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    println!("|---|---|---|{}---|---|", "---|".repeat(variants.len()));
    if let Ok(one) = std::env::var("NMPC_BENCH_ONE") {
        // `N,k` (nominal) or `N,k,order` (PC of that order), active safety.
        let v: Vec<u64> = one.split(',').filter_map(|x| x.parse().ok()).collect();
        let (variant, order) = match v.get(2) {
            Some(&o) => (NmpcVariant::Pc, o),
            None => (NmpcVariant::Nominal, 2),
        };
        let r = time_cell("seed-ch2-active-safety", variant, order, v[0], v[1]);
        println!("{r:?}");
        return;
    }
    for (si, (scheme, preset)) in [
        ("active safety", "seed-ch2-active-safety"),
        ("assistive", "seed-ch2-assistive"),
    ]
    .iter()
    .enumerate()
    {
        for (ni, n) in [10u64, 20, 30].iter().enumerate() {
            for (ki, k) in [10u64, 15, 20].iter().enumerate() {
                let mut cells = Vec::new();
                for (_, v, o) in &variants {
                    let (med, p99, fb) = time_cell(preset, *v, *o, *n, *k);
                    let flag = if fb > 0 {
                        format!(" ({fb} fallbacks)")
                    } else {
                        String::new()
                    };
                    cells.push(format!("{med:.1} / {p99:.1}{flag}"));
                }
                println!(
                    "| {scheme} | {n} | {k} | {} | {} | {} |",
                    cells.join(" | "),
                    SEED_MEGA[si][ni][ki],
                    SEED_STM32[si][ni][ki]
                );
            }
        }
    }
}
