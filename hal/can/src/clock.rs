//! Where timestamps come from. Real-time runs use CLOCK_MONOTONIC; lock-step runs hand every
//! endpoint the same simulated clock, so frame timestamps (and everything derived from them)
//! are deterministic.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A source of nanosecond timestamps.
pub trait Clock: Send + Sync {
    /// Now, in ns.
    fn now_ns(&self) -> u64;
}

/// CLOCK_MONOTONIC, the kernel's clock for SocketCAN timestamps and iceoryx2 deadlines.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }
}

/// CLOCK_MONOTONIC in ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64).saturating_mul(1_000_000_000) + ts.tv_nsec as u64
}

/// A clock that only moves when told to: simulated time for lock-step runs in one process.
/// Clones share the same time.
#[derive(Debug, Clone, Default)]
pub struct SimClock(Arc<AtomicU64>);

impl SimClock {
    /// A simulated clock at `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self(Arc::new(AtomicU64::new(start_ns)))
    }
    /// Sets the simulated time.
    pub fn set_ns(&self, t_ns: u64) {
        self.0.store(t_ns, Ordering::Release);
    }
    /// Advances the simulated time by `dt_ns`.
    pub fn advance_ns(&self, dt_ns: u64) {
        self.0.fetch_add(dt_ns, Ordering::AcqRel);
    }
}

impl Clock for SimClock {
    fn now_ns(&self) -> u64 {
        self.0.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_does_not_go_back() {
        let a = MonotonicClock.now_ns();
        let b = MonotonicClock.now_ns();
        assert!(a > 0 && b >= a);
    }

    #[test]
    fn sim_clock_moves_only_when_told_and_clones_share_time() {
        let c = SimClock::new(5);
        let d = c.clone();
        assert_eq!(d.now_ns(), 5);
        c.advance_ns(1_000_000);
        assert_eq!(d.now_ns(), 1_000_005);
        d.set_ns(42);
        assert_eq!(c.now_ns(), 42);
    }
}
