//! [`Reader`]: the reader of one topic, with loss accounting, the writer's silence and
//! waiting (it is a [`Waitable`]).

use std::fmt::Debug;
use std::os::fd::RawFd;
use std::time::Duration;

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::{Ipc, IpcError, Stamped, Waitable, wait_any};
use crate::messages::Stamp;
use crate::topics::TopicSpec;

/// How many publishers a reader remembers sequence numbers of (dead ones are forgotten
/// oldest first).
const MAX_TRACKED_PUBLISHERS: usize = 64;

/// The reader of one topic: a subscriber plus a listener of the paired event service, with
/// loss accounting and the writer's silence.
pub struct Reader<T: Stamped> {
    pub(super) subscriber: Subscriber<Ipc, T, ()>,
    pub(super) listener: Listener<Ipc>,
    pub(super) service: PubSubFactory<Ipc, T, ()>,
    pub(super) _event: EventFactory<Ipc>,
    pub(super) spec: TopicSpec,
    pub(super) domain: String,
    /// Per publisher: the next sequence number expected.
    pub(super) publishers: Vec<(UniquePublisherId, u64)>,
    pub(super) lost: u64,
    pub(super) received: u64,
    pub(super) last_rx_ns: u64,
    pub(super) last_stamp: Option<Stamp>,
}

impl<T: Stamped> Debug for Reader<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reader")
            .field("domain", &self.domain)
            .field("topic", &self.spec.name)
            .field("received", &self.received)
            .field("lost", &self.lost)
            .finish_non_exhaustive()
    }
}

impl<T: Stamped> Reader<T> {
    /// The next sample in publication order (per writer), or `None` if there is none.
    pub fn try_take(&mut self) -> Result<Option<T>, IpcError> {
        let sample = self.subscriber.receive().map_err(|e| IpcError::Receive {
            domain: self.domain.clone(),
            topic: self.spec.name,
            source: rig_core::cause(e),
        })?;
        let Some(sample) = sample else {
            return Ok(None);
        };
        let msg = *sample.payload();
        let origin = sample.header().publisher_id();
        drop(sample);
        self.account(origin, msg.stamp());
        Ok(Some(msg))
    }

    fn account(&mut self, origin: UniquePublisherId, stamp: Stamp) {
        self.received += 1;
        self.last_rx_ns = rig_core::monotonic_ns();
        self.last_stamp = Some(stamp);
        let next = stamp.seq.saturating_add(1);
        match self.publishers.iter_mut().find(|(id, _)| *id == origin) {
            Some((_, expected)) => {
                if stamp.seq > *expected {
                    self.lost += stamp.seq - *expected;
                }
                // A repeated number (the lock-step runner's phases of one step) is no loss.
                *expected = (*expected).max(next);
            }
            None => {
                if self.publishers.len() >= MAX_TRACKED_PUBLISHERS {
                    self.publishers.remove(0);
                }
                self.publishers.push((origin, next));
            }
        }
    }

    /// Takes everything available and returns the newest sample (older ones count as
    /// received, not lost).
    pub fn latest(&mut self) -> Result<Option<T>, IpcError> {
        let mut last = None;
        while let Some(m) = self.try_take()? {
            last = Some(m);
        }
        Ok(last)
    }

    /// Takes everything available, in order, calling `f` for each; returns how many.
    pub fn drain(&mut self, mut f: impl FnMut(T)) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(m) = self.try_take()? {
            f(m);
            n += 1;
        }
        Ok(n)
    }

    /// Whether a sample is available now (without taking it).
    pub fn has_data(&self) -> Result<bool, IpcError> {
        self.subscriber
            .has_samples()
            .map_err(|e| IpcError::Receive {
                domain: self.domain.clone(),
                topic: self.spec.name,
                source: rig_core::cause(e),
            })
    }

    /// Samples lost: the sum of the gaps in each writer's sequence numbers, counted from the
    /// first sample received of that writer (samples a writer sent before that are not
    /// known to the reader). Exact when the reader falls more than the topic's
    /// `subscriber_buffer` behind and the oldest samples are overwritten.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Samples taken so far.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// The stamp of the last sample taken.
    pub fn last_stamp(&self) -> Option<Stamp> {
        self.last_stamp
    }

    /// CLOCK_MONOTONIC time (ns) of the last sample taken, or of the reader's creation.
    pub fn last_receive_ns(&self) -> u64 {
        self.last_rx_ns
    }

    /// `Some(silence)` if nothing was taken for longer than the topic's deadline
    /// ([`TopicSpec::deadline_ns`]; never for 0), measured from the last receipt (or the
    /// reader's creation) to `now_ns` (CLOCK_MONOTONIC, [`rig_core::monotonic_ns`]).
    pub fn silent_for(&self, now_ns: u64) -> Option<Duration> {
        if self.spec.deadline_ns == 0 {
            return None;
        }
        let silence = now_ns.saturating_sub(self.last_rx_ns);
        (silence > self.spec.deadline_ns).then(|| Duration::from_nanos(silence))
    }

    /// [`Self::silent_for`] now.
    pub fn silent(&self) -> Option<Duration> {
        self.silent_for(rig_core::monotonic_ns())
    }

    /// Writers connected to the topic now (all processes).
    pub fn writers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The topic.
    pub fn spec(&self) -> &TopicSpec {
        &self.spec
    }

    /// The listener's file descriptor: readable when a writer published since the listener
    /// was last drained. Only poll it; use [`Waitable::check_ready`] (or [`Self::wait`],
    /// [`wait_any`]) to drain it, or it stays readable.
    pub fn raw_fd(&self) -> RawFd {
        // SAFETY: the descriptor belongs to the listener, which lives as long as `self`;
        // callers only poll it.
        unsafe { self.listener.file_descriptor().native_handle() }
    }

    fn drain_listener(&self) -> Result<(), IpcError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| IpcError::Wait {
                domain: self.domain.clone(),
                topic: self.spec.name,
                stage: "draining the listener",
                source: rig_core::cause(e),
            })
    }

    /// Sleeps until a sample is available or `timeout` passed (nanosecond resolution plus
    /// the kernel's timer slack; zero checks once); returns whether a sample is available.
    /// Sleeps on the paired event in `ppoll`, never spins.
    pub fn wait(&mut self, timeout: Duration) -> Result<bool, IpcError> {
        Ok(wait_any(&[&*self], timeout)?.any())
    }
}

impl<T: Stamped> Waitable for Reader<T> {
    fn poll_fd(&self) -> RawFd {
        self.raw_fd()
    }

    /// Drains the listener only when its descriptor was reported readable (a drain is two
    /// `recvfrom`s when nothing is pending), then checks for samples (shared memory only).
    /// A notification left pending makes the next sleep return at once; it is drained then,
    /// and the sleep repeated: no wake-up is lost and none spins.
    fn check_ready(&self, fd_readable: bool) -> Result<bool, IpcError> {
        if fd_readable {
            self.drain_listener()?;
        }
        self.has_data()
    }
}
