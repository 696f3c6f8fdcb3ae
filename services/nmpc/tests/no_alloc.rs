//! `Modulator::update` performs no heap allocation once initialised (nominal and PC): a
//! counting global allocator around the updates (per thread, so the test harness's own
//! allocations do not interfere).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_testkit::alloc::{Counting, allocations};

use rig_config::{NmpcVariant, RigConfig};
use rig_nmpc::{Measurement, Modulator};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn modulator_update_does_not_allocate() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(allocations() > before);
    drop(v);

    for (variant, order) in [
        (NmpcVariant::Nominal, 2),
        (NmpcVariant::Pc, 2),
        (NmpcVariant::Pc, 3),
    ] {
        let mut cfg = RigConfig::preset("seed-ch2-active-safety").unwrap();
        cfg.nmpc.variant = variant;
        cfg.nmpc.pc_order = order;
        let mut m = Modulator::from_config(&cfg).unwrap();
        let ts = cfg.nmpc.sample_time_s;
        let intents = |t: f64| [0.3 * t.sin(), -0.27 * t.sin(), 0.0];
        m.set_intents_with(0.0, intents).unwrap();
        m.set_driver_impedance(0.0, [0.5, 1.0], [0.05, 0.1], None)
            .unwrap();
        // The first update runs the initial solve; it is not part of the claim.
        let first = m.update(0.0, &Measurement::rigid(0.0, 0.0, [0.5, 1.0]));
        assert!(first.status.fallback.is_none());
        let mut z_a = first.z_a_next;

        let before = allocations();
        let mut acc = 0.0;
        for k in 1..100 {
            let t = k as f64 * ts;
            m.set_intents_with(t, intents).unwrap();
            m.set_driver_impedance(t, [0.5, 1.0], [0.05, 0.1], None)
                .unwrap();
            let out = m.update(t, &Measurement::rigid(0.3 * t.sin(), 0.3 * t.cos(), z_a));
            assert!(
                out.status.fallback.is_none(),
                "{variant:?} {order}: {out:?}"
            );
            assert!(!out.status.reinitialised);
            acc += out.gamma_a[0];
            z_a = out.z_a_next;
        }
        let after = allocations();
        std::hint::black_box(acc);
        assert_eq!(after - before, 0, "{variant:?} {order}: update allocated");
    }
}
