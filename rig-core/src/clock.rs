//! Where timestamps come from. Real-time runs use CLOCK_MONOTONIC; lock-step runs hand every
//! endpoint the same simulated clock, so frame timestamps (and everything derived from them)
//! are deterministic.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A source of nanosecond timestamps.
pub trait Clock: Send + Sync {
    /// Now, in ns.
    fn now_ns(&self) -> u64;

    /// `true` for simulated time (a lock-step run), which the kernel's own timestamps know
    /// nothing of: a SocketCAN endpoint on such a clock stamps received frames with it
    /// (rig-can's `SocketCanOptions::receive_clock`, set by `AnyBus::open`).
    fn is_simulated(&self) -> bool {
        false
    }

    /// Waits until this clock reads `deadline_ns` (returns at once if it does already). On
    /// CLOCK_MONOTONIC the thread sleeps ([`sleep_until_ns`]); simulated time jumps there.
    fn sleep_until_ns(&self, deadline_ns: u64);
}

/// CLOCK_MONOTONIC, the kernel's clock for SocketCAN timestamps and iceoryx2 deadlines.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }
    fn sleep_until_ns(&self, deadline_ns: u64) {
        sleep_until_ns(deadline_ns);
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

/// A clock that only moves when told to (set, advanced, or slept on): simulated time for
/// lock-step runs in one process.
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
    fn is_simulated(&self) -> bool {
        true
    }
    /// Simulated sleep: the clock jumps to `deadline_ns` unless it is past it already.
    fn sleep_until_ns(&self, deadline_ns: u64) {
        self.0.fetch_max(deadline_ns, Ordering::AcqRel);
    }
}

/// What one [`Ticker::wait`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The deadline this tick was due at (ns on the ticker's clock).
    pub deadline_ns: u64,
    /// How late the wake-up was, ns (0 if on time).
    pub lateness_ns: u64,
    /// Whole periods that were skipped before this tick because the thread woke too late.
    pub skipped: u64,
}

/// An absolute-deadline periodic timer on a [`Clock`] (CLOCK_MONOTONIC unless told otherwise)
/// with an explicit missed-tick policy: **skip and count**. After a stall (this VM pauses for
/// tens of ms now and then) the next deadline is the first one still in the future; the
/// missed periods are counted, never delivered as a burst (`next = max(next + P, now)`
/// rounded to the period grid).
#[derive(Debug, Clone)]
pub struct Ticker<C: Clock = MonotonicClock> {
    clock: C,
    period_ns: u64,
    next_ns: u64,
    skipped_total: u64,
    ticks: u64,
}

impl Ticker<MonotonicClock> {
    /// A ticker on CLOCK_MONOTONIC whose first deadline is one period from now. A zero
    /// period is taken as 1 ns.
    pub fn new(period: std::time::Duration) -> Self {
        Self::on(MonotonicClock, period)
    }
}

impl<C: Clock> Ticker<C> {
    /// A ticker on `clock` whose first deadline is one period from its now. A zero period is
    /// taken as 1 ns.
    pub fn on(clock: C, period: std::time::Duration) -> Self {
        let period_ns = u64::try_from(period.as_nanos()).unwrap_or(u64::MAX).max(1);
        let next_ns = clock.now_ns().saturating_add(period_ns);
        Self {
            clock,
            period_ns,
            next_ns,
            skipped_total: 0,
            ticks: 0,
        }
    }

    /// Waits until the next deadline (on CLOCK_MONOTONIC: clock_nanosleep with TIMER_ABSTIME,
    /// so lateness never accumulates) and schedules the one after it.
    pub fn wait(&mut self) -> Tick {
        self.clock.sleep_until_ns(self.next_ns);
        let now = self.clock.now_ns();
        let deadline = self.next_ns;
        let lateness = now.saturating_sub(deadline);
        let skipped = lateness / self.period_ns;
        self.next_ns = deadline.saturating_add((skipped + 1).saturating_mul(self.period_ns));
        self.skipped_total += skipped;
        self.ticks += 1;
        Tick {
            deadline_ns: deadline,
            lateness_ns: lateness,
            skipped,
        }
    }

    /// The timer's period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Periods skipped since the start.
    pub fn skipped_total(&self) -> u64 {
        self.skipped_total
    }

    /// Ticks delivered since the start.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (returns at once if it has).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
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

    #[test]
    fn ticker_skips_and_counts_missed_periods_instead_of_bursting() {
        let mut t = Ticker::new(std::time::Duration::from_millis(1));
        t.wait();
        // Stall for ~5.5 periods: the next wait must not return five times at once.
        std::thread::sleep(std::time::Duration::from_micros(5_500));
        let tick = t.wait();
        assert!(tick.skipped >= 4, "{tick:?}");
        assert!(t.skipped_total() >= tick.skipped);
        // The next deadline lies in the future and on the period grid of the first one.
        let next = t.wait();
        assert_eq!((next.deadline_ns - tick.deadline_ns) % t.period_ns(), 0);
        assert!(next.deadline_ns > tick.deadline_ns);
        assert_eq!(t.ticks(), 3);
    }

    #[test]
    fn a_ticker_on_a_sim_clock_moves_the_simulated_time_and_skips_what_the_clock_jumped_over() {
        let clock = SimClock::new(1_000);
        let mut t = Ticker::on(clock.clone(), std::time::Duration::from_micros(1));
        let a = t.wait();
        assert_eq!((a.deadline_ns, a.lateness_ns, a.skipped), (2_000, 0, 0));
        assert_eq!(clock.now_ns(), 2_000);
        // The clock's owner moves it 3.5 periods on: the ticker skips the two deadlines it
        // jumped over (4 and 5 µs) and stays on its grid.
        clock.advance_ns(3_500);
        let b = t.wait();
        assert_eq!((b.deadline_ns, b.lateness_ns, b.skipped), (3_000, 2_500, 2));
        let c = t.wait();
        assert_eq!((c.deadline_ns, c.lateness_ns, c.skipped), (6_000, 0, 0));
        assert_eq!(clock.now_ns(), 6_000);
        assert_eq!((t.ticks(), t.skipped_total()), (3, 2));
    }
}
