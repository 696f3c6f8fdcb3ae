//! `PlantLoop::step` and the `on_*` inputs allocate nothing (counted per thread by the test
//! kit's global allocator).

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

mod common;

use common::{MS, cfg, command, sample};
use rig_contract::MotorStatus;
use rig_plant::PlantLoop;

// Counts the calling thread's allocations only: the test harness's other threads (its
// timer, output capture) allocate now and then on a loaded host, and a process-wide count
// saw them (tests/soak run 5: 4 allocations that were not the loop's).
#[global_allocator]
static GLOBAL: rig_testkit::alloc::Counting = rig_testkit::alloc::Counting;

#[test]
fn a_cycle_does_not_allocate() {
    let mut lp = PlantLoop::new(&cfg()).unwrap();
    let samples: Vec<_> = (0..2000u64)
        .map(|k| {
            sample(
                k,
                k * MS,
                0.3 * (k as f64 * 1e-3).sin(),
                0.1,
                10.0 + k as f64 * 0.02,
            )
        })
        .collect();
    let cmds: Vec<_> = (0..2000u64)
        .map(|k| command(k, k * MS, 0.5, 1.0, -0.2, 0.1))
        .collect();
    let bad = command(0, 0, f64::NAN, 1.0, 0.0, 0.0);
    let before = rig_testkit::alloc::allocations();
    let mut acc = 0.0;
    for k in 0..2000usize {
        let t = k as u64 * MS;
        // Gaps exercise the stale paths too.
        if k % 100 < 90 {
            let _ = lp.on_sensor_sample(&samples[k], t);
        }
        if k % 300 < 200 {
            let _ = lp.on_impedance(&cmds[k], t);
        } else {
            let _ = lp.on_impedance(&bad, t);
        }
        lp.on_motor_status(&MotorStatus::default(), t);
        let o = lp.step(t);
        lp.record_timing(1_000, 20_000, 0);
        acc += o.request.duty + lp.timing().max_compute_ns as f64;
    }
    let after = rig_testkit::alloc::allocations();
    assert!(acc.is_finite());
    assert_eq!(after - before, 0, "allocations during 2000 cycles");
}
