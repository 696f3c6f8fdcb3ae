//! Tests of the virtual CAN bus (`rig_can::vbus`). Every test runs on its own domain and
//! removes the domain's files at the end. The cross-process tests re-execute this test binary
//! (`--exact xproc_child`) with `VBUS_TEST_ROLE` telling the child what to do, which works
//! under `cargo test` and `cargo nextest` alike.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::BufRead;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rig_can::vbus::{
    BabbleConfig, Babbler, BusFaults, FaultConfig, VbusError, VbusOptions, VirtualBus,
    cleanup_domain,
};
use rig_can::{BusError, BusErrorKind, CanBus, CanFrame};
use rig_core::SimClock;
use rig_testkit::{Kid, TestDomain};

// ---------------------------------------------------------------- helpers

type Domain = TestDomain;

fn open(d: &Domain, bus: &str) -> VirtualBus {
    VirtualBus::open(d.name(), bus, VbusOptions::default()).unwrap()
}

fn frame(id: u16, counter: u32) -> CanFrame {
    CanFrame::standard(id, &counter.to_le_bytes()).unwrap()
}

fn counter_of(f: &CanFrame) -> u32 {
    let d = f.data();
    u32::from_le_bytes([d[0], d[1], d[2], d[3]])
}

fn drain(bus: &mut VirtualBus) -> Vec<CanFrame> {
    let mut v = Vec::new();
    while let Some(f) = bus.try_recv().unwrap() {
        v.push(f);
    }
    v
}

/// Receives until `n` frames arrived or nothing came for `idle`.
fn recv_n(bus: &mut VirtualBus, n: usize, idle: Duration) -> Vec<CanFrame> {
    let mut v = Vec::new();
    while v.len() < n {
        match bus.recv_timeout(idle).unwrap() {
            Some(f) => v.push(f),
            None => break,
        }
    }
    v
}

fn fnv(h: u64, x: u64) -> u64 {
    let mut h = h;
    for b in x.to_le_bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}
const FNV0: u64 = 0xcbf2_9ce4_8422_2325;

// ---------------------------------------------------------------- in-process tests

#[test]
fn fan_out_to_two_receivers() {
    let d = Domain::new("fanout");
    {
        let mut tx = open(&d, "bus0");
        let mut a = open(&d, "bus0");
        let mut b = open(&d, "bus0");
        for i in 0..100 {
            tx.send(&frame(0x100, i)).unwrap();
        }
        for rx in [&mut a, &mut b] {
            let got = drain(rx);
            assert_eq!(got.len(), 100);
            assert!(
                got.iter()
                    .enumerate()
                    .all(|(i, f)| counter_of(f) == i as u32)
            );
            assert!(
                got.iter()
                    .all(|f| f.raw_id() == 0x100 && f.timestamp_ns > 0)
            );
            assert_eq!(rx.stats().rx_frames, 100);
            assert_eq!(rx.stats().rx_lost, 0);
        }
        assert_eq!(tx.stats().tx_frames, 100);
    }
    d.finish();
}

#[test]
fn two_concurrent_senders_every_receiver_sees_the_same_order() {
    let d = Domain::new("order");
    {
        let opts = VbusOptions::default().queue_frames(16384);
        let mut a = VirtualBus::open(d.name(), "bus0", opts.clone()).unwrap();
        let mut b = VirtualBus::open(d.name(), "bus0", opts.clone()).unwrap();
        let n = 5000u32;
        let go = Arc::new(AtomicBool::new(false));
        let senders: Vec<_> = (0..2u16)
            .map(|k| {
                let mut tx = VirtualBus::open(d.name(), "bus0", opts.clone()).unwrap();
                let go = Arc::clone(&go);
                std::thread::spawn(move || {
                    while !go.load(Ordering::Acquire) {
                        std::hint::spin_loop();
                    }
                    for i in 0..n {
                        tx.send(&frame(0x100 + k, i)).unwrap();
                        if i % 8 == 0 {
                            std::thread::yield_now();
                        }
                    }
                })
            })
            .collect();
        go.store(true, Ordering::Release);
        for s in senders {
            s.join().unwrap();
        }
        let ga = drain(&mut a);
        let gb = drain(&mut b);
        assert_eq!(ga.len(), 2 * n as usize);
        assert_eq!(ga, gb, "receivers disagree on the order");
        for k in 0..2u16 {
            let mine: Vec<u32> = ga
                .iter()
                .filter(|f| f.raw_id() == u32::from(0x100 + k))
                .map(counter_of)
                .collect();
            assert_eq!(mine, (0..n).collect::<Vec<_>>(), "per-sender FIFO");
        }
        let switches = ga
            .windows(2)
            .filter(|w| w[0].raw_id() != w[1].raw_id())
            .count();
        eprintln!(
            "interleaving: {switches} sender switches in {} frames",
            ga.len()
        );
        assert!(switches >= 1);
        // Timestamps follow the bus order (one clock, sequence taken under the bus lock
        // after the timestamp: non-decreasing per sender at least).
        assert_eq!(a.stats().rx_lost + b.stats().rx_lost, 0);
    }
    d.finish();
}

#[test]
fn no_self_echo_unless_asked() {
    let d = Domain::new("echo");
    {
        let mut plain = open(&d, "bus0");
        let mut echo =
            VirtualBus::open(d.name(), "bus0", VbusOptions::default().receive_own(true)).unwrap();
        plain.send(&frame(0x10, 1)).unwrap();
        echo.send(&frame(0x20, 2)).unwrap();
        let p = drain(&mut plain);
        let e = drain(&mut echo);
        assert_eq!(p.iter().map(|f| f.raw_id()).collect::<Vec<_>>(), vec![0x20]);
        assert_eq!(
            e.iter().map(|f| f.raw_id()).collect::<Vec<_>>(),
            vec![0x10, 0x20]
        );
        assert_eq!(plain.stats().rx_lost, 0);
        assert_eq!(echo.stats().rx_lost, 0);
    }
    d.finish();
}

#[test]
fn buses_and_domains_are_isolated() {
    let d1 = Domain::new("iso1");
    let d2 = Domain::new("iso2");
    {
        let mut a0 = open(&d1, "bus0");
        let mut a1 = open(&d1, "bus1");
        let mut b0 = open(&d2, "bus0");
        let mut tx = open(&d1, "bus0");
        let mut tx2 = open(&d2, "bus0");
        tx.send(&frame(0x1, 1)).unwrap();
        tx2.send(&frame(0x2, 2)).unwrap();
        assert_eq!(
            drain(&mut a0)
                .iter()
                .map(|f| f.raw_id())
                .collect::<Vec<_>>(),
            vec![1]
        );
        assert!(drain(&mut a1).is_empty(), "other bus name");
        assert_eq!(
            drain(&mut b0)
                .iter()
                .map(|f| f.raw_id())
                .collect::<Vec<_>>(),
            vec![2]
        );
        assert!(
            a1.recv_timeout(Duration::from_millis(20))
                .unwrap()
                .is_none()
        );
    }
    d1.finish();
    d2.finish();
}

#[test]
fn slow_reader_loses_oldest_and_counts_exactly() {
    let d = Domain::new("slow");
    {
        let opts = VbusOptions::default().queue_frames(64);
        let mut tx = VirtualBus::open(d.name(), "bus0", opts.clone()).unwrap();
        let mut rx = VirtualBus::open(d.name(), "bus0", opts).unwrap();
        assert_eq!(rx.queue_frames(), 64);
        for i in 0..1000 {
            tx.send(&frame(0x100, i)).unwrap();
        }
        let got = drain(&mut rx);
        assert_eq!(got.len(), 64);
        assert_eq!(counter_of(&got[0]), 1000 - 64);
        assert_eq!(counter_of(&got[63]), 999);
        assert_eq!(rx.stats().rx_lost, 1000 - 64);
        // The sender neither blocked nor counts its own overwritten frames as lost.
        assert_eq!(tx.stats().tx_frames, 1000);
        assert_eq!(tx.stats().rx_lost, 0);
        // After catching up, nothing more is lost.
        tx.send(&frame(0x100, 1000)).unwrap();
        assert_eq!(drain(&mut rx).len(), 1);
        assert_eq!(rx.stats().rx_lost, 936);
    }
    d.finish();
}

#[test]
fn recv_timeout_returns_none_after_the_timeout_and_wakes_on_a_frame() {
    let d = Domain::new("timeout");
    {
        let mut rx = open(&d, "bus0");
        assert!(rx.try_recv().unwrap().is_none());
        for t in [Duration::from_millis(20), Duration::from_micros(300)] {
            let start = Instant::now();
            assert!(rx.recv_timeout(t).unwrap().is_none());
            assert!(
                start.elapsed() >= t,
                "{t:?} returned after {:?}",
                start.elapsed()
            );
        }
        let mut tx = open(&d, "bus0");
        let h = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            tx.send(&frame(0x5, 5)).unwrap();
            tx
        });
        let f = rx.recv_timeout(Duration::from_secs(20)).unwrap();
        assert_eq!(f.map(|f| f.raw_id()), Some(5));
        drop(h.join().unwrap());
    }
    d.finish();
}

#[test]
fn invalid_names_and_options_are_errors_not_panics() {
    for (dom, bus) in [
        ("", "b"),
        ("UPPER", "b"),
        ("ok", "has space"),
        ("ok", &"x".repeat(33)),
    ] {
        let e = VirtualBus::open(dom, bus, VbusOptions::default()).unwrap_err();
        assert!(matches!(e, VbusError::InvalidName { .. }), "{e}");
        assert_eq!(e.kind(), BusErrorKind::NotFound);
    }
    let e = VirtualBus::open("ok", "b", VbusOptions::default().queue_frames(3)).unwrap_err();
    assert_eq!(e.kind(), BusErrorKind::Unsupported);
    assert!(e.to_string().contains("ok/b"), "{e}");
    let d = Domain::new("badfault");
    {
        let mut bus = open(&d, "bus0");
        assert!(bus.set_faults(FaultConfig::drop(2.0, 0)).is_err());
        let ctl = BusFaults::open(d.name(), "bus0", 64).unwrap();
        assert!(ctl.set(&FaultConfig::corrupt(0.5, 0, 0)).is_err());
    }
    d.finish();
}

#[test]
fn iceoryx2_config_gives_each_domain_its_own_prefix_and_root() {
    let a = rig_core::iceoryx2_config("rig-a").unwrap();
    let b = rig_core::iceoryx2_config("rig-b").unwrap();
    assert_ne!(a.global.prefix, b.global.prefix);
    assert_ne!(a.global.root_path(), b.global.root_path());
    assert!(rig_core::iceoryx2_config("no.dots").is_err());
}

// ---------------------------------------------------------------- faults

#[test]
fn fault_drop_all_and_none() {
    let d = Domain::new("drop1");
    {
        let mut tx = open(&d, "bus0");
        let mut rx = open(&d, "bus0");
        tx.set_faults(FaultConfig::drop(1.0, 1)).unwrap();
        for i in 0..200 {
            tx.send(&frame(0x100, i)).unwrap();
        }
        assert!(drain(&mut rx).is_empty());
        assert_eq!(tx.fault_stats().dropped, 200);
        assert_eq!(
            rx.stats().rx_lost,
            0,
            "dropped before the bus: not a reader loss"
        );
        tx.set_faults(FaultConfig::drop(0.0, 1)).unwrap();
        for i in 0..200 {
            tx.send(&frame(0x100, i)).unwrap();
        }
        assert_eq!(drain(&mut rx).len(), 200);
    }
    d.finish();
}

#[test]
fn fault_drop_half_is_deterministic_for_a_seed() {
    let d = Domain::new("drop05");
    {
        let mut rx = open(&d, "bus0");
        let mut run = |seed: u64| -> Vec<u32> {
            let mut tx = open(&d, "bus0");
            tx.set_faults(FaultConfig::drop(0.5, seed)).unwrap();
            for i in 0..1000 {
                tx.send(&frame(0x100, i)).unwrap();
            }
            drain(&mut rx).iter().map(counter_of).collect()
        };
        let a = run(42);
        let b = run(42);
        let c = run(43);
        assert_eq!(a, b, "same seed, same pattern");
        assert_ne!(a, c);
        assert!((400..=600).contains(&a.len()), "{} of 1000 passed", a.len());
    }
    d.finish();
}

#[test]
fn fault_corruption_flips_bits() {
    let d = Domain::new("corrupt");
    {
        let mut tx = open(&d, "bus0");
        let mut rx = open(&d, "bus0");
        tx.set_faults(FaultConfig::corrupt(1.0, 3, 5)).unwrap();
        let orig = CanFrame::standard(0x123, &[0x5A; 8]).unwrap();
        for _ in 0..50 {
            tx.send(&orig).unwrap();
        }
        let got = drain(&mut rx);
        assert_eq!(got.len(), 50);
        for f in &got {
            let flipped: u32 = f
                .data()
                .iter()
                .zip(orig.data())
                .map(|(a, b)| (a ^ b).count_ones())
                .sum();
            assert_eq!(flipped, 3);
            assert_eq!(f.raw_id(), 0x123);
        }
        assert_eq!(tx.fault_stats().corrupted, 50);
    }
    d.finish();
}

#[test]
fn fault_silence_sender_and_ids_bus_wide_at_run_time() {
    let d = Domain::new("silence");
    {
        let mut a = open(&d, "bus0");
        let mut b = open(&d, "bus0");
        let mut rx = open(&d, "bus0");
        let ctl = BusFaults::open(d.name(), "bus0", 1024).unwrap();
        let ids: Vec<u64> = ctl
            .participants()
            .iter()
            .filter(|p| !p.controller)
            .map(|p| p.id)
            .collect();
        assert_eq!(ids.len(), 3);
        ctl.set(&FaultConfig::silence_sender(a.endpoint_id()))
            .unwrap();
        a.send(&frame(0x1, 0)).unwrap();
        b.send(&frame(0x2, 0)).unwrap();
        assert_eq!(
            drain(&mut rx)
                .iter()
                .map(|f| f.raw_id())
                .collect::<Vec<_>>(),
            vec![2]
        );
        assert_eq!(a.fault_stats().silenced, 1);
        ctl.set(&FaultConfig::silence_ids(&[0x2])).unwrap();
        assert_eq!(ctl.get(), FaultConfig::silence_ids(&[0x2]));
        a.send(&frame(0x1, 1)).unwrap();
        b.send(&frame(0x2, 1)).unwrap();
        b.send(&frame(0x3, 1)).unwrap();
        assert_eq!(
            drain(&mut rx)
                .iter()
                .map(|f| f.raw_id())
                .collect::<Vec<_>>(),
            vec![1, 3]
        );
        ctl.clear();
        b.send(&frame(0x2, 2)).unwrap();
        assert_eq!(drain(&mut rx).len(), 1);
        // Local silencing by id works the same on one endpoint.
        b.set_faults(FaultConfig::silence_ids(&[0x7])).unwrap();
        b.send(&frame(0x7, 0)).unwrap();
        assert!(drain(&mut rx).is_empty());
    }
    d.finish();
}

#[test]
fn fault_babbling_node_floods_and_can_be_silenced() {
    let d = Domain::new("babble");
    {
        let mut rx =
            VirtualBus::open(d.name(), "bus0", VbusOptions::default().queue_frames(4096)).unwrap();
        let babbler = Babbler::start(
            d.name(),
            "bus0",
            BabbleConfig {
                frame: CanFrame::standard(0x000, &[0xFF; 8]).unwrap(),
                rate_hz: 5000.0,
                max_frames: Some(500),
            },
            VbusOptions::default().node_name("babbler"),
        )
        .unwrap();
        let got = recv_n(&mut rx, 500, Duration::from_secs(5));
        assert_eq!(got.len(), 500);
        assert!(got.iter().all(|f| f.raw_id() == 0));
        assert_eq!(babbler.stop().unwrap(), 500);

        // An endless babbler, silenced at run time by the bus-wide injector.
        let babbler = Babbler::start(
            d.name(),
            "bus0",
            BabbleConfig {
                frame: CanFrame::standard(0x001, &[1]).unwrap(),
                rate_hz: 2000.0,
                max_frames: None,
            },
            VbusOptions::default(),
        )
        .unwrap();
        assert!(rx.recv_timeout(Duration::from_secs(5)).unwrap().is_some());
        let ctl = BusFaults::open(d.name(), "bus0", 4096).unwrap();
        ctl.set(&FaultConfig::silence_sender(babbler.endpoint_id()))
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
        drain(&mut rx);
        std::thread::sleep(Duration::from_millis(50));
        assert!(drain(&mut rx).is_empty(), "silenced babbler still heard");
        let sent = babbler.stop().unwrap();
        assert!(sent > 0);
    }
    d.finish();
}

#[test]
fn fault_delay_holds_frames_and_preserves_order() {
    let d = Domain::new("delay");
    {
        let clock = SimClock::new(1_000);
        let mut tx = VirtualBus::open(
            d.name(),
            "bus0",
            VbusOptions::default().clock(Arc::new(clock.clone())),
        )
        .unwrap();
        let mut rx = open(&d, "bus0");
        let mut cfg = FaultConfig::delay(Duration::from_millis(5));
        cfg.target_ids = vec![0x200];
        tx.set_faults(cfg).unwrap();
        tx.send(&frame(0x200, 0)).unwrap(); // delayed
        tx.send(&frame(0x100, 1)).unwrap(); // not delayed, but must stay behind
        tx.send(&frame(0x200, 2)).unwrap(); // delayed
        assert_eq!(tx.pending_delayed(), 3);
        assert!(drain(&mut rx).is_empty());
        clock.advance_ns(4_999_999);
        assert_eq!(tx.flush_delayed(), 0);
        clock.advance_ns(1);
        assert_eq!(tx.flush_delayed(), 3);
        let got = drain(&mut rx);
        assert_eq!(
            got.iter().map(counter_of).collect::<Vec<_>>(),
            vec![0, 1, 2]
        );
        assert!(
            got.iter().all(|f| f.timestamp_ns == 5_001_000),
            "stamped at release"
        );
        assert_eq!(tx.fault_stats().delayed, 2);
    }
    d.finish();
}

#[test]
fn fault_time_window_on_the_sender_clock() {
    let d = Domain::new("window");
    {
        let clock = SimClock::new(0);
        let mut tx = VirtualBus::open(
            d.name(),
            "bus0",
            VbusOptions::default().clock(Arc::new(clock.clone())),
        )
        .unwrap();
        let mut rx = open(&d, "bus0");
        tx.set_faults(FaultConfig::drop(1.0, 0).with_window(10_000_000, 20_000_000))
            .unwrap();
        for (t, i) in [(0, 0), (10_000_000, 1), (15_000_000, 2), (20_000_000, 3)] {
            clock.set_ns(t);
            tx.send(&frame(0x100, i)).unwrap();
        }
        let got = drain(&mut rx);
        assert_eq!(got.iter().map(counter_of).collect::<Vec<_>>(), vec![0, 3]);
        assert_eq!(
            got.iter().map(|f| f.timestamp_ns).collect::<Vec<_>>(),
            vec![0, 20_000_000]
        );
    }
    d.finish();
}

// ---------------------------------------------------------------- cross-process

const ROLE_ENV: &str = "VBUS_TEST_ROLE";

/// A child in `role` (the test binary re-run as `xproc_child`).
fn kid(role: &str, env: &[(&str, String)]) -> Kid {
    let mut e = vec![(ROLE_ENV, role.to_string())];
    e.extend_from_slice(env);
    Kid::spawn("xproc_child", "VBUS ", &e)
}

fn env(k: &str) -> String {
    std::env::var(k).unwrap_or_default()
}
fn env_u64(k: &str) -> u64 {
    env(k).parse().unwrap_or(0)
}

/// The child side: does nothing unless started by a cross-process test.
#[test]
fn xproc_child() {
    let Ok(role) = std::env::var(ROLE_ENV) else {
        return;
    };
    let go = Arc::new(AtomicBool::new(false));
    let stop = Arc::new(AtomicBool::new(false));
    {
        let (go, stop) = (Arc::clone(&go), Arc::clone(&stop));
        std::thread::spawn(move || {
            for line in std::io::stdin().lock().lines().map_while(Result::ok) {
                match line.trim() {
                    "GO" => go.store(true, Ordering::Release),
                    "STOP" => stop.store(true, Ordering::Release),
                    _ => {}
                }
            }
            stop.store(true, Ordering::Release);
        });
    }
    // Returns on GO; exits the child if the parent went away (stdin closed) or said STOP.
    let wait_go = || {
        while !go.load(Ordering::Acquire) {
            if stop.load(Ordering::Acquire) {
                std::process::exit(3);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    let opts = VbusOptions::default()
        .queue_frames(env_u64("VBUS_QUEUE").max(16))
        .node_name(role.clone());
    let mut bus = VirtualBus::open(&env("VBUS_DOMAIN"), &env("VBUS_BUS"), opts).unwrap();
    println!("VBUS READY id={}", bus.endpoint_id());
    match role.as_str() {
        "recv" => {
            let expect = env_u64("VBUS_EXPECT") as usize;
            let (mut all, mut wo0, mut wo1) = (FNV0, FNV0, FNV0);
            let (mut count, mut foreign, mut switches) = (0u64, 0u64, 0u64);
            let mut next = [0u32; 2];
            let mut order_ok = 1;
            let mut last_id = None;
            wait_go();
            while (count as usize) < expect && !stop.load(Ordering::Acquire) {
                let Some(f) = bus.recv_timeout(Duration::from_millis(50)).unwrap() else {
                    continue;
                };
                let k = match f.raw_id() {
                    0x100 => 0usize,
                    0x101 => 1,
                    _ => {
                        foreign += 1;
                        continue;
                    }
                };
                count += 1;
                let c = counter_of(&f);
                if c != next[k] {
                    order_ok = 0;
                }
                next[k] = c + 1;
                let x = (k as u64) << 32 | u64::from(c);
                all = fnv(all, x);
                if k != 0 {
                    wo0 = fnv(wo0, x);
                }
                if k != 1 {
                    wo1 = fnv(wo1, x);
                }
                if last_id.is_some_and(|l| l != k) {
                    switches += 1;
                }
                last_id = Some(k);
            }
            println!(
                "VBUS RESULT count={count} lost={} foreign={foreign} order_ok={order_ok} \
                 all={all} wo0={wo0} wo1={wo1} switches={switches}",
                bus.stats().rx_lost
            );
        }
        "send" => {
            let k = env_u64("VBUS_SENDER") as u16;
            let n = env_u64("VBUS_N") as u32;
            let mut digest = FNV0;
            let (mut got, mut self_echo) = (0u32, 0u64);
            let take = |f: CanFrame, digest: &mut u64, got: &mut u32, self_echo: &mut u64| {
                if f.raw_id() == u32::from(0x100 + k) {
                    *self_echo += 1;
                } else if f.raw_id() == u32::from(0x100 + (1 - k)) {
                    *got += 1;
                    *digest = fnv(*digest, u64::from(1 - k) << 32 | u64::from(counter_of(&f)));
                }
            };
            wait_go();
            for i in 0..n {
                bus.send(&frame(0x100 + k, i)).unwrap();
                if i % 8 == 0 {
                    std::thread::sleep(Duration::from_micros(20));
                }
                while let Some(f) = bus.try_recv().unwrap() {
                    take(f, &mut digest, &mut got, &mut self_echo);
                }
            }
            while got < n && !stop.load(Ordering::Acquire) {
                if let Some(f) = bus.recv_timeout(Duration::from_millis(50)).unwrap() {
                    take(f, &mut digest, &mut got, &mut self_echo);
                }
            }
            println!(
                "VBUS RESULT sent={} got={got} self_echo={self_echo} digest={digest} lost={}",
                bus.stats().tx_frames,
                bus.stats().rx_lost
            );
        }
        "isolate" => {
            wait_go();
            for i in 0..100 {
                bus.send(&frame(0x7FF, i)).unwrap();
            }
            let mut count = 0u64;
            while !stop.load(Ordering::Acquire) {
                if bus
                    .recv_timeout(Duration::from_millis(20))
                    .unwrap()
                    .is_some()
                {
                    count += 1;
                }
            }
            println!("VBUS RESULT count={count}");
        }
        "slow" => {
            wait_go();
            let got = drain(&mut bus);
            println!(
                "VBUS RESULT count={} lost={} first={} last={}",
                got.len(),
                bus.stats().rx_lost,
                got.first().map(counter_of).unwrap_or(u32::MAX),
                got.last().map(counter_of).unwrap_or(u32::MAX)
            );
        }
        "crash" => {
            bus.send(&frame(0x1, 0)).unwrap();
            std::process::abort();
        }
        other => panic!("unknown role {other}"),
    }
}

#[test]
fn xproc_fan_out_order_no_echo_isolation() {
    let d1 = Domain::new("xcore");
    let d2 = Domain::new("xcore2");
    let n = 2000u64;
    let base = |d: &Domain, bus: &str| {
        vec![
            ("VBUS_DOMAIN", d.name().to_owned()),
            ("VBUS_BUS", bus.to_owned()),
            ("VBUS_QUEUE", "8192".to_owned()),
            ("VBUS_N", n.to_string()),
            ("VBUS_EXPECT", (2 * n).to_string()),
        ]
    };
    let mut kids: Vec<Kid> = Vec::new();
    for _ in 0..2 {
        kids.push(kid("recv", &base(&d1, "bus0")));
    }
    for k in 0..2 {
        let mut e = base(&d1, "bus0");
        e.push(("VBUS_SENDER", k.to_string()));
        kids.push(kid("send", &e));
    }
    kids.push(kid("isolate", &base(&d1, "bus1")));
    kids.push(kid("isolate", &base(&d2, "bus0")));
    for k in &mut kids {
        k.expect("READY");
    }
    // Receivers first, so they are waiting when the senders start.
    for k in kids.iter_mut() {
        k.say("GO");
    }
    let r: Vec<_> = kids[..4].iter_mut().map(|k| k.result()).collect();
    for k in kids.iter_mut() {
        k.say("STOP");
    }
    let iso: Vec<_> = kids[4..].iter_mut().map(|k| k.result()).collect();
    for k in kids {
        k.wait();
    }
    let (r1, r2, s0, s1) = (&r[0], &r[1], &r[2], &r[3]);
    eprintln!("receivers {r1:?} {r2:?}\nsenders {s0:?} {s1:?}\nisolated {iso:?}");
    for rx in [r1, r2] {
        assert_eq!(rx["count"], 2 * n, "fan-out: every frame to every receiver");
        assert_eq!(rx["lost"], 0);
        assert_eq!(rx["foreign"], 0, "frames from another bus or domain");
        assert_eq!(rx["order_ok"], 1, "per-sender order");
    }
    assert_eq!(
        r1["all"], r2["all"],
        "both receivers saw the same interleaving"
    );
    assert!(r1["switches"] >= 1);
    for (k, s) in [(0, s0), (1, s1)] {
        assert_eq!(s["sent"], n);
        assert_eq!(s["self_echo"], 0, "no self-echo");
        assert_eq!(s["got"], n, "the other sender's frames");
        assert_eq!(s["lost"], 0);
        assert_eq!(s["digest"], r1[if k == 0 { "wo0" } else { "wo1" }]);
    }
    for i in &iso {
        assert_eq!(i["count"], 0, "isolation");
    }
    d1.finish();
    d2.finish();
}

#[test]
fn xproc_slow_reader_loses_and_counts_exactly() {
    let d = Domain::new("xslow");
    let mut kid = kid(
        "slow",
        &[
            ("VBUS_DOMAIN", d.name().to_owned()),
            ("VBUS_BUS", "bus0".to_owned()),
            ("VBUS_QUEUE", "64".to_owned()),
        ],
    );
    kid.expect("READY");
    {
        let mut tx = open(&d, "bus0");
        assert_eq!(tx.queue_frames(), 64, "the child created the bus");
        let start = Instant::now();
        for i in 0..1000 {
            tx.send(&frame(0x100, i)).unwrap();
        }
        eprintln!("1000 sends to a stalled reader took {:?}", start.elapsed());
        kid.say("GO");
        let r = kid.result();
        kid.wait();
        assert_eq!(r["count"], 64);
        assert_eq!(r["lost"], 936);
        assert_eq!(r["first"], 936);
        assert_eq!(r["last"], 999);
    }
    d.finish();
}

#[test]
fn xproc_cleanup_after_a_crashed_endpoint() {
    let d = Domain::new("xcrash");
    let mut kid = kid(
        "crash",
        &[
            ("VBUS_DOMAIN", d.name().to_owned()),
            ("VBUS_BUS", "bus0".to_owned()),
            ("VBUS_QUEUE", "64".to_owned()),
        ],
    );
    kid.expect("READY");
    let status = kid.child_mut().wait().unwrap();
    assert!(!status.success());
    let r = cleanup_domain(d.name()).unwrap();
    eprintln!("{r:?}");
    assert_eq!(r.alive_nodes, 0);
    assert!(r.dead_nodes_removed >= 1, "{r:?}");
    assert_eq!(r.stale_buses_removed, 1, "{r:?}");
    // The bus comes back fresh.
    {
        let mut a = open(&d, "bus0");
        let mut b = open(&d, "bus0");
        a.send(&frame(0x1, 1)).unwrap();
        assert_eq!(drain(&mut b).len(), 1);
    }
    d.finish();
}
