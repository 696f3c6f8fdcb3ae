//! The virtual CAN bus: a cross-process bus in shared memory with the semantics of a kernel
//! vcan, plus fault injection.
//!
//! # Semantics
//! Every endpoint ([`VirtualBus`]) on a named bus of a domain receives every frame sent by
//! every other endpoint, in one total send order that is the same for all receivers; an
//! endpoint does not receive its own frames unless [`VbusOptions::receive_own`]; frames are
//! timestamped by the sender's [`Clock`] when they enter the bus (so lock-step runs with a
//! simulated clock are deterministic); a reader that falls more than the bus's queue depth
//! behind loses the oldest frames, and [`BusStats::rx_lost`] counts them exactly; a reader
//! never blocks a sender.
//!
//! # Design
//! *Ordering.* iceoryx2 pub/sub keeps FIFO order per publisher, but a subscriber interleaves
//! several publishers in no defined order, so N publishers on one topic cannot give every
//! receiver the same order. The bus therefore is a single broadcast ring per bus in POSIX
//! shared memory (`/dev/shm/rig.<domain>.vbus.<bus>`): senders take a tiny cross-process spin
//! lock (a few stores, no system call inside; a holder that died is detected by pid and the
//! lock taken over), take the bus's next sequence number and write the frame into slot
//! `seq % depth` under a per-slot sequence lock. The sequence number *is* the total order,
//! and it is carried in the [`WireFrame`] (`bus_seq`). Each reader keeps a private cursor and
//! only reads shared memory, so it cannot slow a sender down; when it falls more than `depth`
//! frames behind, the slot versions tell it which sequence numbers were overwritten, so the
//! loss is measured (own frames skipped with `receive_own == false` are not counted).
//!
//! *Waking.* Each bus pairs the ring with an iceoryx2 event service `can/<bus>/wake` (in the
//! domain's iceoryx2 configuration, [`iceoryx2_config`]). A reader about to sleep registers
//! in a sleeper counter, re-checks the ring, and waits on its iceoryx2 `Listener`'s file
//! descriptor with `ppoll` (nanosecond timeout, so sub-millisecond [`CanBus::recv_timeout`]
//! works; the WaitSet would round up to whole ms and `Listener::timed_wait` to the kernel's
//! socket-timeout jiffies); senders notify only while the counter is non-zero, so a busy bus
//! with polling readers costs no system calls. The kernel's timer slack (50 µs by default)
//! still applies to short timeouts.
//!
//! *Queue depth.* The first endpoint (or [`BusFaults`] controller) that creates a bus fixes
//! its depth (`reader_queue_frames`, 16..=2^20); later openers share it
//! ([`VirtualBus::queue_frames`]). A bus holds at most 64 participants.
//!
//! *Faults* see [`fault`]: per-endpoint ([`VirtualBus::set_faults`]) and bus-wide
//! ([`BusFaults`], any process, at run time), applied on the sending side.
//!
//! *Lifetime.* The segment is removed when its last participant closes; [`cleanup_domain`]
//! removes what crashed processes left, [`remove_domain_files`] everything of a finished
//! domain.

mod domain;
pub mod fault;
mod ring;
mod wire;

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use rig_config::BusSection;

use crate::{BusError, BusErrorKind, BusStats, CanBus, CanFrame};
use rig_core::{Clock, MonotonicClock, iceoryx2_config};

pub use domain::{CleanupReport, cleanup_domain, remove_domain_files};
pub use fault::{BabbleConfig, Babbler, FaultConfig, FaultStats, SplitMix64};
pub use ring::MAX_PARTICIPANTS;
pub use wire::{FLAG_ERROR, FLAG_EXTENDED, FLAG_REMOTE, WireFrame};

use domain::{bus_shm_name, check_name};
use fault::{FaultState, Verdict};
use ring::{Read, Ring, Role};

/// Queue depth used when [`VbusOptions::reader_queue_frames`] is left at its default.
pub const DEFAULT_QUEUE_FRAMES: u64 = 1024;
/// Smallest accepted queue depth.
pub const MIN_QUEUE_FRAMES: u64 = 16;
/// Largest accepted queue depth.
pub const MAX_QUEUE_FRAMES: u64 = 1 << 20;

type Ipc = ipc_threadsafe::Service;

/// Errors of the virtual bus. Every variant names the domain and bus where it applies.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VbusError {
    /// The domain's iceoryx2 configuration cannot be built (rig-core).
    #[error(transparent)]
    Domain(#[from] rig_core::DomainError),
    /// A domain or bus name is not 1 to `max` characters of `[a-z0-9_-]`.
    #[error("vbus: invalid {what} name {value:?}: expected 1-{max} characters of [a-z0-9_-]")]
    InvalidName {
        /// `"domain"` or `"bus"`.
        what: &'static str,
        /// The longest allowed.
        max: usize,
        /// The rejected value (truncated).
        value: String,
    },
    /// An option is out of range.
    #[error("vbus {domain}/{bus}: invalid option {field}: {reason}")]
    InvalidOption {
        /// Domain.
        domain: String,
        /// Bus name.
        bus: String,
        /// Which option.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A fault configuration is invalid.
    #[error("vbus: invalid fault configuration, {field}: {reason}")]
    InvalidFault {
        /// Which field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Opening the endpoint failed (iceoryx2 node or event service, bus segment).
    #[error("vbus {domain}/{bus}: open failed while {stage}: {source}")]
    Open {
        /// Domain.
        domain: String,
        /// Bus name.
        bus: String,
        /// What was being done.
        stage: &'static str,
        /// iceoryx2's or the operating system's error.
        #[source]
        source: rig_core::Cause,
    },
    /// The bus already has [`MAX_PARTICIPANTS`] participants.
    #[error("vbus {domain}/{bus}: all {MAX_PARTICIPANTS} participant slots are taken")]
    Full {
        /// Domain.
        domain: String,
        /// Bus name.
        bus: String,
    },
    /// The bus segment was made by an incompatible build or is damaged.
    #[error("vbus {domain}/{bus}: incompatible bus segment: {reason}")]
    Incompatible {
        /// Domain.
        domain: String,
        /// Bus name.
        bus: String,
        /// What does not match.
        reason: String,
    },
    /// Waiting for frames failed.
    #[error("vbus {domain}/{bus}: receive failed while {stage}: {source}")]
    Recv {
        /// Domain.
        domain: String,
        /// Bus name.
        bus: String,
        /// `"ppoll"` or `"draining the listener"`.
        stage: &'static str,
        /// The operating system's or iceoryx2's error.
        #[source]
        source: rig_core::Cause,
    },
    /// Another operating-system or IPC failure.
    #[error("vbus {domain}/{bus}: {op}: {source}")]
    Io {
        /// Domain (empty if none applies).
        domain: String,
        /// Bus name (empty if none applies).
        bus: String,
        /// What was being done.
        op: &'static str,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A helper thread of the bus (the babbler) panicked.
    #[error("vbus: {op}: the thread panicked")]
    Panicked {
        /// What was being done.
        op: &'static str,
    },
    /// Cleaning up a domain failed.
    #[error("vbus {domain}: cleanup failed while {stage}: {source}")]
    Cleanup {
        /// Domain.
        domain: String,
        /// What was being done (`"listing nodes"`, `"opening bus segment <name>"`).
        stage: String,
        /// iceoryx2's or the operating system's error.
        #[source]
        source: rig_core::Cause,
    },
}

impl BusError for VbusError {
    fn kind(&self) -> BusErrorKind {
        match self {
            VbusError::InvalidName { .. }
            | VbusError::Domain(rig_core::DomainError::InvalidName { .. }) => {
                BusErrorKind::NotFound
            }
            VbusError::Domain(_) => BusErrorKind::Io,
            VbusError::InvalidOption { .. } | VbusError::InvalidFault { .. } => {
                BusErrorKind::Unsupported
            }
            VbusError::Incompatible { .. } => BusErrorKind::Protocol,
            VbusError::Open { .. }
            | VbusError::Full { .. }
            | VbusError::Recv { .. }
            | VbusError::Io { .. }
            | VbusError::Panicked { .. }
            | VbusError::Cleanup { .. } => BusErrorKind::Io,
        }
    }
}

/// How to open an endpoint. `Default`: no self-echo, [`DEFAULT_QUEUE_FRAMES`], CLOCK_MONOTONIC,
/// node name `"vbus"`, 2 s open timeout.
#[derive(Clone)]
pub struct VbusOptions {
    /// Receive this endpoint's own frames too (SocketCAN's `CAN_RAW_RECV_OWN_MSGS`).
    pub receive_own: bool,
    /// Depth of the bus queue in frames, if this endpoint creates the bus (16..=2^20).
    pub reader_queue_frames: u64,
    /// Timestamps frames at send.
    pub clock: Arc<dyn Clock>,
    /// iceoryx2 node name of the endpoint (shows in `iox2 node list`) and its name in the
    /// bus's participant table (first 32 bytes).
    pub node_name: String,
    /// How long to wait for a bus that another process is creating at the same moment.
    pub open_timeout: Duration,
}

impl Default for VbusOptions {
    fn default() -> Self {
        Self {
            receive_own: false,
            reader_queue_frames: DEFAULT_QUEUE_FRAMES,
            clock: Arc::new(MonotonicClock),
            node_name: "vbus".into(),
            open_timeout: Duration::from_secs(2),
        }
    }
}

impl std::fmt::Debug for VbusOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VbusOptions")
            .field("receive_own", &self.receive_own)
            .field("reader_queue_frames", &self.reader_queue_frames)
            .field("node_name", &self.node_name)
            .field("open_timeout", &self.open_timeout)
            .finish_non_exhaustive()
    }
}

impl VbusOptions {
    /// Sets [`Self::receive_own`].
    pub fn receive_own(mut self, on: bool) -> Self {
        self.receive_own = on;
        self
    }
    /// Sets [`Self::reader_queue_frames`].
    pub fn queue_frames(mut self, frames: u64) -> Self {
        self.reader_queue_frames = frames;
        self
    }
    /// Sets [`Self::clock`].
    pub fn clock(mut self, clock: Arc<dyn Clock>) -> Self {
        self.clock = clock;
        self
    }
    /// Sets [`Self::node_name`].
    pub fn node_name(mut self, name: impl Into<String>) -> Self {
        self.node_name = name.into();
        self
    }
}

/// A participant of a bus, as listed by [`BusFaults::participants`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Participant {
    /// Endpoint id (what [`FaultConfig::silenced_senders`] refers to).
    pub id: u64,
    /// Process id.
    pub pid: u32,
    /// Node name (first 32 bytes).
    pub name: String,
    /// `true` for a [`BusFaults`] controller, `false` for an endpoint.
    pub controller: bool,
}

fn ring_error(domain: &str, bus: &str, e: ring::RingError) -> VbusError {
    match e {
        ring::RingError::Full => VbusError::Full {
            domain: domain.into(),
            bus: bus.into(),
        },
        ring::RingError::Incompatible(reason) => VbusError::Incompatible {
            domain: domain.into(),
            bus: bus.into(),
            reason,
        },
        ring::RingError::Os(stage, source) => VbusError::Open {
            domain: domain.into(),
            bus: bus.into(),
            stage,
            source: rig_core::cause(source),
        },
        other @ ring::RingError::Timeout(_) => VbusError::Open {
            domain: domain.into(),
            bus: bus.into(),
            stage: "opening the bus segment",
            source: rig_core::cause(other),
        },
    }
}

fn check_queue(domain: &str, bus: &str, frames: u64) -> Result<(), VbusError> {
    if (MIN_QUEUE_FRAMES..=MAX_QUEUE_FRAMES).contains(&frames) {
        Ok(())
    } else {
        Err(VbusError::InvalidOption {
            domain: domain.into(),
            bus: bus.into(),
            field: "reader_queue_frames",
            reason: format!("{frames} is not in {MIN_QUEUE_FRAMES}..={MAX_QUEUE_FRAMES}"),
        })
    }
}

/// One endpoint on a virtual bus. Implements [`CanBus`]; `Send`, so it may move to a thread.
/// (A thin box: the endpoint's state lives on the heap, so enums of backends stay small.)
pub struct VirtualBus(Box<Inner>);

struct Inner {
    // Ports before the node: fields drop in declaration order.
    listener: Listener<Ipc>,
    notifier: Notifier<Ipc>,
    _event: iceoryx2::service::port_factory::event::PortFactory<Ipc>,
    _node: Node<Ipc>,
    ring: Ring,
    domain: String,
    bus: String,
    clock: Arc<dyn Clock>,
    receive_own: bool,
    cursor: u64,
    /// Sequence numbers of own frames at or after the cursor (only without receive_own).
    own_seqs: VecDeque<u64>,
    stats: BusStats,
    local_faults: FaultState,
    bus_faults: FaultState,
    bus_fault_version: u64,
    /// FNV-1a of the node name: mixed into the bus-wide faults' seed (stable across runs,
    /// unlike the endpoint id, which depends on the order processes open the bus).
    name_hash: u64,
    delayed: VecDeque<(u64, CanFrame)>,
    fault_stats: FaultStats,
}

impl std::fmt::Debug for VirtualBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = &self.0;
        f.debug_struct("VirtualBus")
            .field("domain", &s.domain)
            .field("bus", &s.bus)
            .field("endpoint_id", &s.ring.id())
            .field("cursor", &s.cursor)
            .field("stats", &s.stats)
            .finish_non_exhaustive()
    }
}

impl VirtualBus {
    /// Opens an endpoint on bus `bus` of `domain`, creating the bus if it does not exist.
    /// Frames sent before the endpoint opened are not delivered to it.
    pub fn open(domain: &str, bus: &str, options: VbusOptions) -> Result<Self, VbusError> {
        check_name("domain", domain)?;
        check_name("bus", bus)?;
        check_queue(domain, bus, options.reader_queue_frames)?;
        let open_err = |stage: &'static str, source: rig_core::Cause| VbusError::Open {
            domain: domain.into(),
            bus: bus.into(),
            stage,
            source,
        };
        let cfg = iceoryx2_config(domain)?;
        let node_name = NodeName::new(&options.node_name)
            .map_err(|e| open_err("naming the node", rig_core::cause(e)))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| open_err("creating the iceoryx2 node", rig_core::cause(e)))?;
        let service_name = ServiceName::new(&format!("can/{bus}/wake"))
            .map_err(|e| open_err("naming the event service", rig_core::cause(e)))?;
        let max = MAX_PARTICIPANTS;
        let event = node
            .service_builder(&service_name)
            .event()
            .max_listeners(max)
            .max_notifiers(max)
            .max_nodes(max)
            .disable_notifier_created_event()
            .disable_notifier_dropped_event()
            .open_or_create()
            .map_err(|e| open_err("opening the event service", rig_core::cause(e)))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| open_err("creating the listener", rig_core::cause(e)))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| open_err("creating the notifier", rig_core::cause(e)))?;
        let ring = Ring::attach(
            &bus_shm_name(domain, bus),
            options.reader_queue_frames,
            Role::Endpoint,
            &options.node_name,
            options.open_timeout,
        )
        .map_err(|e| ring_error(domain, bus, e))?;
        // The listener exists before the cursor is taken: no frame after it can be missed.
        let cursor = ring.head();
        Ok(Self(Box::new(Inner {
            listener,
            notifier,
            _event: event,
            _node: node,
            ring,
            domain: domain.into(),
            bus: bus.into(),
            clock: options.clock,
            receive_own: options.receive_own,
            cursor,
            own_seqs: VecDeque::new(),
            stats: BusStats::default(),
            local_faults: FaultState::new(FaultConfig::none(), 0),
            bus_faults: FaultState::new(FaultConfig::none(), 0),
            bus_fault_version: u64::MAX,
            name_hash: options
                .node_name
                .bytes()
                .fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
                    (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
                }),
            delayed: VecDeque::new(),
            fault_stats: FaultStats::default(),
        })))
    }

    /// Opens the bus a rig configuration names (`BusSection::Virtual`), with its
    /// `reader_queue_frames`; other backends are rejected.
    pub fn open_section(
        domain: &str,
        section: &BusSection,
        options: VbusOptions,
    ) -> Result<Self, VbusError> {
        match section {
            BusSection::Virtual {
                name,
                reader_queue_frames,
            } => Self::open(domain, name, options.queue_frames(*reader_queue_frames)),
            other => Err(VbusError::InvalidOption {
                domain: domain.into(),
                bus: String::new(),
                field: "backend",
                reason: format!("not a virtual bus: {other:?}"),
            }),
        }
    }

    /// This endpoint's id on the bus (unique per bus, from 1; the `sender` of its frames).
    pub fn endpoint_id(&self) -> u64 {
        self.0.ring.id()
    }

    /// The domain.
    pub fn domain(&self) -> &str {
        &self.0.domain
    }

    /// The bus name.
    pub fn bus_name(&self) -> &str {
        &self.0.bus
    }

    /// The bus's queue depth in frames (fixed by whoever created the bus).
    pub fn queue_frames(&self) -> u64 {
        self.0.ring.capacity()
    }

    /// Sets the faults applied to this endpoint's outgoing frames (replacing earlier ones;
    /// the random draws restart from the configuration's seed).
    pub fn set_faults(&mut self, config: FaultConfig) -> Result<(), VbusError> {
        config.validate()?;
        let seed = config.seed;
        self.0.local_faults = FaultState::new(config, seed);
        Ok(())
    }

    /// The faults of this endpoint.
    pub fn faults(&self) -> &FaultConfig {
        self.0.local_faults.config()
    }

    /// What the fault hooks did so far.
    pub fn fault_stats(&self) -> FaultStats {
        self.0.fault_stats
    }

    /// Frames held back by a delay fault, not yet on the bus.
    pub fn pending_delayed(&self) -> usize {
        self.0.delayed.len()
    }

    /// Puts delayed frames whose time has come on the bus (this also happens in every
    /// `send`, `recv_timeout` and `try_recv`); returns how many.
    pub fn flush_delayed(&mut self) -> usize {
        self.0.flush_delayed()
    }
}

impl Inner {
    fn flush_delayed(&mut self) -> usize {
        let now = self.clock.now_ns();
        self.release_due(now)
    }

    fn release_due(&mut self, now_ns: u64) -> usize {
        let mut n = 0;
        while self.delayed.front().is_some_and(|&(t, _)| t <= now_ns) {
            if let Some((_, f)) = self.delayed.pop_front() {
                self.publish_now(&f);
                n += 1;
            }
        }
        n
    }

    fn refresh_bus_faults(&mut self) {
        let v = self.ring.fault_version();
        if v == self.bus_fault_version {
            return;
        }
        if let Some((v, words)) = self.ring.read_faults() {
            let cfg = FaultConfig::from_words(&words).unwrap_or_default();
            // Independent, reproducible draws per sender (by node name: the same in every
            // run of the same processes).
            let seed = cfg.seed ^ SplitMix64::new(self.name_hash).next_u64();
            self.bus_faults = FaultState::new(cfg, seed);
            self.bus_fault_version = v;
        }
    }

    fn publish_now(&mut self, frame: &CanFrame) {
        let mut wire = WireFrame::from_frame(frame, self.clock.now_ns(), self.ring.id());
        let seq = self.ring.publish(&mut wire);
        self.stats.tx_frames += 1;
        if !self.receive_own {
            self.own_seqs.push_back(seq);
            if self.own_seqs.len() as u64 > self.ring.capacity() {
                // Not reading: account for what has certainly been overwritten by now.
                let head = self.ring.head();
                self.skip_to(head.saturating_sub(self.ring.capacity()));
            }
        }
        if self.ring.has_sleepers()
            && let Err(e) = self.notifier.notify()
        {
            tracing::warn!(domain = %self.domain, bus = %self.bus, error = ?e,
                "vbus: waking readers failed");
        }
    }

    /// Moves the cursor to `resume`, counting the skipped frames that were not our own.
    fn skip_to(&mut self, resume: u64) {
        if resume <= self.cursor {
            return;
        }
        let mut own = 0;
        while self.own_seqs.front().is_some_and(|&s| s < resume) {
            if self.own_seqs.pop_front().is_some_and(|s| s >= self.cursor) {
                own += 1;
            }
        }
        self.stats.rx_lost += (resume - self.cursor) - own;
        self.cursor = resume;
    }

    fn poll_one(&mut self) -> Option<CanFrame> {
        loop {
            match self.ring.read(self.cursor) {
                Read::Empty => return None,
                Read::Lost { resume } => self.skip_to(resume),
                Read::Frame(w) => {
                    let seq = self.cursor;
                    self.cursor += 1;
                    while self.own_seqs.front().is_some_and(|&s| s < seq) {
                        self.own_seqs.pop_front();
                    }
                    if self.own_seqs.front() == Some(&seq) {
                        self.own_seqs.pop_front();
                        continue;
                    }
                    if !self.receive_own && w.sender == self.ring.id() {
                        continue;
                    }
                    match w.to_frame() {
                        Some(f) => {
                            self.stats.rx_frames += 1;
                            return Some(f);
                        }
                        // Cannot come from a sender of this crate; count it as lost.
                        None => self.stats.rx_lost += 1,
                    }
                }
            }
        }
    }

    /// Sleeps until a notification, `timeout`, or a signal.
    fn wait_notified(&self, timeout: Duration) -> Result<(), VbusError> {
        // SAFETY: the descriptor belongs to the listener, which outlives this call; it is
        // only polled, never closed here.
        let fd = unsafe { self.listener.file_descriptor().native_handle() };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
            tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() != Some(libc::EINTR) {
                return Err(VbusError::Recv {
                    domain: self.domain.clone(),
                    bus: self.bus.clone(),
                    stage: "ppoll",
                    source: rig_core::cause(e),
                });
            }
        }
        if r > 0 {
            self.listener
                .try_wait(|_| {})
                .map_err(|e| VbusError::Recv {
                    domain: self.domain.clone(),
                    bus: self.bus.clone(),
                    stage: "draining the listener",
                    source: rig_core::cause(e),
                })?;
        }
        Ok(())
    }
}

impl Inner {
    /// Applies the fault hooks, then puts the frame on the bus (or holds it back if delayed).
    /// Never blocks on readers; a frame dropped by a fault counts in [`FaultStats`], not as
    /// an error.
    fn send(&mut self, frame: &CanFrame) -> Result<(), VbusError> {
        let now = self.clock.now_ns();
        self.release_due(now);
        self.refresh_bus_faults();
        let id = self.ring.id();
        let mut f = frame.with_timestamp(0);
        let mut delay_ns = 0u64;
        for state in [&mut self.local_faults, &mut self.bus_faults] {
            match state.apply(&mut f, id, now) {
                Verdict::Drop { silenced } => {
                    if silenced {
                        self.fault_stats.silenced += 1;
                    } else {
                        self.fault_stats.dropped += 1;
                    }
                    return Ok(());
                }
                Verdict::Pass {
                    delay_ns: d,
                    corrupted,
                } => {
                    delay_ns = delay_ns.saturating_add(d);
                    if corrupted {
                        self.fault_stats.corrupted += 1;
                    }
                }
            }
        }
        if delay_ns == 0 && self.delayed.is_empty() {
            self.publish_now(&f);
        } else {
            if delay_ns > 0 {
                self.fault_stats.delayed += 1;
            }
            // Behind frames still held back: queue too, so the send order is kept.
            self.delayed.push_back((now.saturating_add(delay_ns), f));
            self.release_due(now);
        }
        Ok(())
    }

    /// Waits at most `timeout` (nanosecond resolution, plus the kernel's timer slack) without
    /// polling: sleeps on the bus's iceoryx2 event. Zero polls once.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, VbusError> {
        self.flush_delayed();
        if let Some(f) = self.poll_one() {
            return Ok(Some(f));
        }
        if timeout.is_zero() {
            return Ok(None);
        }
        let start = Instant::now();
        loop {
            let elapsed = start.elapsed();
            if elapsed >= timeout {
                return Ok(self.poll_one());
            }
            let mut wait = timeout - elapsed;
            if let Some(&(t, _)) = self.delayed.front() {
                // Own delayed frames must go out on time: wake for them (at most 1 ms apart,
                // so a simulated clock moved by another thread is noticed).
                let until = Duration::from_nanos(t.saturating_sub(self.clock.now_ns()));
                wait = wait.min(until.clamp(Duration::from_micros(1), Duration::from_millis(1)));
            }
            self.ring.sleeper(true);
            let result = if self.ring.head() > self.cursor {
                Ok(())
            } else {
                self.wait_notified(wait)
            };
            self.ring.sleeper(false);
            result?;
            self.flush_delayed();
            if let Some(f) = self.poll_one() {
                return Ok(Some(f));
            }
        }
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, VbusError> {
        self.flush_delayed();
        Ok(self.poll_one())
    }

    fn stats(&self) -> BusStats {
        self.stats
    }
}

impl CanBus for VirtualBus {
    type Error = VbusError;

    /// Applies the fault hooks, then puts the frame on the bus (or holds it back if delayed).
    /// Never blocks on readers; a frame dropped by a fault counts in [`FaultStats`], not as
    /// an error.
    fn send(&mut self, frame: &CanFrame) -> Result<(), VbusError> {
        self.0.send(frame)
    }

    /// Waits at most `timeout` (nanosecond resolution, plus the kernel's timer slack) without
    /// polling: sleeps on the bus's iceoryx2 event. Zero polls once.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, VbusError> {
        self.0.recv_timeout(timeout)
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, VbusError> {
        self.0.try_recv()
    }

    fn stats(&self) -> BusStats {
        self.0.stats()
    }
}

/// The bus-wide fault injector: a handle any process (the supervisor, a test) opens on a bus
/// to set the faults every endpoint applies to its outgoing frames, at run time. It keeps the
/// bus alive while it exists (it is a participant, without iceoryx2 ports).
pub struct BusFaults {
    ring: Ring,
    domain: String,
    bus: String,
}

impl std::fmt::Debug for BusFaults {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BusFaults")
            .field("domain", &self.domain)
            .field("bus", &self.bus)
            .finish_non_exhaustive()
    }
}

impl BusFaults {
    /// Opens the fault control of bus `bus` in `domain`, creating the bus with depth
    /// `reader_queue_frames` if it does not exist yet.
    pub fn open(domain: &str, bus: &str, reader_queue_frames: u64) -> Result<Self, VbusError> {
        check_name("domain", domain)?;
        check_name("bus", bus)?;
        check_queue(domain, bus, reader_queue_frames)?;
        let ring = Ring::attach(
            &bus_shm_name(domain, bus),
            reader_queue_frames,
            Role::Controller,
            "fault-control",
            Duration::from_secs(2),
        )
        .map_err(|e| ring_error(domain, bus, e))?;
        Ok(Self {
            ring,
            domain: domain.into(),
            bus: bus.into(),
        })
    }

    /// Replaces the bus-wide faults; endpoints pick them up at their next send.
    pub fn set(&self, config: &FaultConfig) -> Result<(), VbusError> {
        config.validate()?;
        self.ring.write_faults(&config.to_words());
        Ok(())
    }

    /// Removes all bus-wide faults.
    pub fn clear(&self) {
        self.ring.write_faults(&FaultConfig::none().to_words());
    }

    /// The current bus-wide faults.
    pub fn get(&self) -> FaultConfig {
        self.ring
            .read_faults()
            .and_then(|(_, w)| FaultConfig::from_words(&w))
            .unwrap_or_default()
    }

    /// The bus's participants (endpoints and controllers) with their ids and processes.
    pub fn participants(&self) -> Vec<Participant> {
        self.ring
            .participants()
            .into_iter()
            .map(|p| Participant {
                id: p.id,
                pid: p.pid,
                name: p.name,
                controller: p.role == Role::Controller as u64,
            })
            .collect()
    }

    /// Next sequence number of the bus (frames sent on it so far).
    pub fn frames_sent(&self) -> u64 {
        self.ring.head()
    }
}
