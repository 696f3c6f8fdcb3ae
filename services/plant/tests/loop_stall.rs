//! The real-time loop's stall check (`loop-stall`, docs/safety.md row "1 kHz loop stalls") and
//! timing statistics with the ticker's own semantics: `rig_core::Ticker::wait` measures the
//! lateness from the deadline it missed first, and `skipped = ⌊lateness / period⌋` counts the
//! periods inside that lateness. So a stall of 120 ms is a Tick of ~120 ms lateness and 120
//! skipped periods, and it is a 0.12 s stall, not 0.24 s.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

mod common;

use common::{MS, cfg};
use rig_config::RigConfig;
use rig_contract::{Fault, FaultCode, LoopTiming};
use rig_core::{Tick, Ticker};
use rig_plant::PlantLoop;
use rig_plant::safety::stall_ns;
use std::time::Duration;

/// The Tick `Ticker::wait` returns when it wakes at `now_ns` for the deadline `deadline_ns`
/// (its arithmetic, hal/can/src/clock.rs).
fn tick(deadline_ns: u64, now_ns: u64, period_ns: u64) -> Tick {
    let lateness_ns = now_ns.saturating_sub(deadline_ns);
    Tick {
        deadline_ns,
        lateness_ns,
        skipped: lateness_ns / period_ns,
    }
}

/// A loop that ran `cycles` healthy cycles, then woke from a stall of `stall_ns` past its
/// deadline (plus 37 µs of ordinary lateness); returns the `loop-stall` faults it raised.
fn stalled(c: &RigConfig, stall: u64) -> (Vec<Fault>, Tick) {
    let mut lp = PlantLoop::new(c).unwrap();
    let period = lp.period_ns();
    let mut t = 0;
    for _ in 0..100 {
        t += period;
        let tk = tick(t, t + 20_000, period);
        let _ = lp.step(t + 20_000);
        lp.record_timing(tk.lateness_ns, 30_000, tk.skipped);
        lp.check_timing(t + 20_000, tk.lateness_ns, 30_000, tk.skipped);
    }
    let deadline = t + period;
    let now = deadline + stall + 37_000;
    let tk = tick(deadline, now, period);
    let _ = lp.step(now);
    lp.record_timing(tk.lateness_ns, 30_000, tk.skipped);
    lp.check_timing(now, tk.lateness_ns, 30_000, tk.skipped);
    let mut faults = Vec::new();
    lp.drain_faults(|f| faults.push(f));
    faults.retain(|f| f.fault_code() == Some(FaultCode::LoopStall));
    (faults, tk)
}

#[test]
fn a_120_ms_stall_is_0_12_s_and_does_not_trip_the_0_2_s_bound_and_250_ms_does() {
    let c = cfg();
    assert_eq!(c.host.safety.stall_fault_after_s, 0.2);
    let (faults, tk) = stalled(&c, 120 * MS);
    assert_eq!(tk.skipped, 120, "{tk:?}");
    assert!(
        faults.is_empty(),
        "a 0.12 s stall tripped the 0.2 s bound: {faults:?}"
    );

    let (faults, tk) = stalled(&c, 250 * MS);
    assert_eq!(faults.len(), 1, "{faults:?}");
    let f = &faults[0];
    assert!(f.is_safety_onset(), "{f:?}");
    assert_eq!(f.detail, tk.skipped);
    assert_eq!(f.detail, 250);
    assert!((f.value - 0.250_037).abs() < 1e-9, "{f:?}");
    assert!((f.limit - 0.2).abs() < 1e-12, "{f:?}");
}

#[test]
fn the_reported_stall_is_the_ticker_lateness_not_twice_it() {
    // With a 0.1 s bound a 120 ms stall trips: its value is the stall, 0.120037 s.
    let mut c = cfg();
    c.host.safety.stall_fault_after_s = 0.1;
    let (faults, tk) = stalled(&c, 120 * MS);
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0].value, tk.lateness_ns as f64 * 1e-9);
    assert!((faults[0].value - 0.120_037).abs() < 1e-9, "{faults:?}");
    // Just under and just over the bound (lateness, skipped periods included).
    let c = cfg();
    assert!(stalled(&c, 199 * MS).0.is_empty());
    assert_eq!(stalled(&c, 200 * MS).0.len(), 1); // 200.037 ms > 200 ms
}

#[test]
fn stall_ns_takes_the_ticker_lateness_as_it_is() {
    let p = MS;
    for lateness in [0, 999_999, 1_000_000, 120_037_000, 250_000_000, 7 * p + 3] {
        let tk = tick(1_000 * p, 1_000 * p + lateness, p);
        assert_eq!(stall_ns(tk.lateness_ns, tk.skipped, p), lateness);
    }
    // A caller that gives the lateness past the last skipped deadline (less than the skipped
    // periods) has the skipped periods added.
    assert_eq!(stall_ns(500_000, 200, p), 200 * p + 500_000);
    assert_eq!(stall_ns(u64::MAX, u64::MAX, p), u64::MAX);
}

#[test]
fn a_real_ticker_tick_after_a_stall_is_checked_as_its_lateness() {
    // The ticker's semantics on the real clock: after a sleep of several periods the tick's
    // lateness holds the skipped periods (nothing about how long the sleep took is asserted
    // beyond the sleep's own minimum).
    let period = Duration::from_millis(1);
    let mut ticker = Ticker::new(period);
    ticker.wait();
    std::thread::sleep(Duration::from_millis(30));
    let tk = ticker.wait();
    let p = ticker.period_ns();
    assert!(tk.skipped >= 28, "{tk:?}");
    assert_eq!(tk.skipped, tk.lateness_ns / p, "{tk:?}");
    assert_eq!(stall_ns(tk.lateness_ns, tk.skipped, p), tk.lateness_ns);
}

#[test]
fn the_timing_statistics_count_a_stall_once() {
    let c = cfg();
    let mut lp = PlantLoop::new(&c).unwrap();
    let p = lp.period_ns();
    let tk = tick(10 * p, 10 * p + 120 * MS + 37_000, p);
    let _ = lp.step(10 * p);
    lp.record_timing(tk.lateness_ns, 30_000, tk.skipped);
    let t = lp.timing();
    assert_eq!(t.skipped, 120);
    assert_eq!(t.max_lateness_ns, 120 * MS + 37_000);
    // One wake-up, in the bucket of 120 037 µs: [2^16, 2^17) µs, not that of 240 ms.
    assert_eq!(t.lateness_us_log2.iter().sum::<u64>(), 1);
    assert_eq!(LoopTiming::quantile_us(&t.lateness_us_log2, 1.0), 1 << 17);
}
