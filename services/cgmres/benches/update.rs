//! One C/GMRES update for the rig-sized stand-in (8 states; 2 inputs + 2 slacks + 2 multipliers
//! per stage) at N ∈ {10, 20, 30} × k_max ∈ {10, 15, 20} (the grid of seed Table 2.2).
//!
//! `cargo bench -p rig-cgmres --bench update` — also prints a table of medians measured
//! directly (median over batches of 100 updates) after the criterion groups.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, criterion_group};
use rig_cgmres::problems::SteeringStandIn;
use rig_cgmres::{Cgmres, CgmresConfig, Horizon};

const DT: f64 = 0.002;
const X0: [f64; 8] = [0.05, 0.0, 0.02, 0.0, 0.5, 1.0, 0.2, 0.2];

fn solver(n: usize, k_max: usize) -> Cgmres<SteeringStandIn, 8, 6> {
    let p = SteeringStandIn::default();
    let mut cfg = CgmresConfig::new(n, Horizon::Fixed { length: 0.1 }, DT);
    cfg.k_max = k_max;
    let Ok(mut s) = Cgmres::new(p, cfg) else {
        panic!("invalid bench configuration")
    };
    s.set_stage_guess(&p.stage_guess());
    // Convergence of the start is not what is timed; ignore its report.
    let _ = s.init(0.0, &X0);
    s
}

fn bench_update(c: &mut Criterion) {
    let mut group = c.benchmark_group("cgmres_update");
    group
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_millis(800))
        .sample_size(20);
    for n in [10, 20, 30] {
        for k in [10, 15, 20] {
            let mut s = solver(n, k);
            let mut step = 0u64;
            group.bench_with_input(BenchmarkId::new(format!("N{n}"), k), &k, |b, _| {
                b.iter(|| {
                    step += 1;
                    let t = step as f64 * DT;
                    black_box(s.update(black_box(t), black_box(&X0), DT))
                })
            });
        }
    }
    group.finish();
}

fn median_table() {
    println!("\nmedian time per update (stand-in 8 states x 6 unknowns/stage, batches of 100):");
    println!("{:>4} {:>6} {:>12}", "N", "k_max", "median [us]");
    for n in [10, 20, 30] {
        for k in [10, 15, 20] {
            let mut s = solver(n, k);
            let mut samples = Vec::with_capacity(200);
            let mut step = 0u64;
            for batch in 0..220 {
                let start = Instant::now();
                for _ in 0..100 {
                    step += 1;
                    let t = step as f64 * DT;
                    let _ = black_box(s.update(black_box(t), black_box(&X0), DT));
                }
                if batch >= 20 {
                    samples.push(start.elapsed().as_secs_f64() / 100.0 * 1e6);
                }
            }
            samples.sort_by(f64::total_cmp);
            let iters = s
                .update(step as f64 * DT, &X0, DT)
                .map_or(0, |st| st.gmres_iterations);
            println!(
                "{n:>4} {k:>6} {:>12.2}   (GMRES iterations used: {iters})",
                samples[samples.len() / 2]
            );
        }
    }
}

criterion_group!(benches, bench_update);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    median_table();
}
