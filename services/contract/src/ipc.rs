//! The one IPC helper of the rig: every process opens its iceoryx2 node ([`Domain`]) and every
//! topic's writer ([`Writer`]) and reader ([`Reader`]) through this module, so every service is
//! created with exactly its [`TopicSpec`]'s QoS and under the rig domain's own iceoryx2
//! configuration ([`rig_core::iceoryx2_config`]).
//!
//! # Design
//! - *Threading.* Nodes and ports are `ipc_threadsafe` (as `rig_can::vbus`): a [`Writer`] or
//!   [`Reader`] is `Send` and may move to a thread (the supervisor), at the cost of an
//!   uncontended mutex per operation (tens of ns, see `benches/ipc_hop.rs`).
//! - *Waking.* A subscriber cannot be waited on, so each topic is paired with an iceoryx2 event
//!   service of the *same name* (iceoryx2 keys services by name and messaging pattern). The
//!   writer notifies after every send; a reader sleeps in `ppoll` on its listener's file
//!   descriptor (nanosecond timeout, unlike the WaitSet which rounds up to whole ms) and
//!   drains the listener when it woke readable, before it re-checks, so it never spins (a
//!   notification left pending only makes the next sleep return once). [`wait_any`] waits on
//!   several readers and any other file descriptors (a CAN socket) at once.
//! - *Sequence numbers.* [`Writer::publish`] stamps `stamp.seq` with the writer's own running
//!   number (0, 1, 2, ...). A reader tracks the last number per publisher (iceoryx2's
//!   publisher id), so [`Reader::lost`] is exact also on topics with several writers and
//!   across writer restarts (a restarted writer is a new publisher).
//! - *Deadlines.* A reader measures the writer's silence against the CLOCK_MONOTONIC time of
//!   the last receipt ([`Reader::silent_for`], with [`TopicSpec::deadline_ns`]). The event
//!   service's own iceoryx2 deadline is not set: its notifier then fails (and logs) every late
//!   notification, which in lock-step runs is the normal case.
//! - *Lock-step.* [`LockstepRunner`] and [`LockstepClient`] over [`STEP_REQUEST`] and
//!   [`STEP_DONE`], event-woken on both sides. On one CPU the runner yields once after each
//!   request, so the woken participant runs at once and its answer finds the runner runnable
//!   (two context switches a phase, not three).

use std::fmt::Debug;
use std::os::fd::RawFd;
use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::messages::*;
use crate::topics::*;

impl IpcError {
    /// `true` for a failure that the same call may not meet again a moment later: a node
    /// listing interrupted by a signal, or one that met a node being removed (iceoryx2's
    /// `InternalError`, seen while a stopping rig removes its files). Callers that poll
    /// (`rig down` waiting for a rig to go) list again on these and fail on the others.
    pub fn is_transient(&self) -> bool {
        use iceoryx2::node::NodeListFailure as F;
        matches!(
            self,
            IpcError::Nodes {
                source: F::InternalError | F::Interrupt,
                ..
            }
        )
    }
}

/// The iceoryx2 service type used for every node and port of the rig.
pub type Ipc = ipc_threadsafe::Service;

/// Errors of the IPC layer. Every variant names the domain, and the topic where one applies.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// The domain name is invalid or its iceoryx2 configuration could not be built.
    #[error("ipc {domain}: invalid domain: {source}")]
    Domain {
        /// Domain.
        domain: String,
        /// Cause.
        #[source]
        source: rig_core::DomainError,
    },
    /// Creating the iceoryx2 node failed.
    #[error("ipc {domain}: creating node {node:?} failed: {reason}")]
    Node {
        /// Domain.
        domain: String,
        /// Node name.
        node: String,
        /// Cause.
        reason: String,
    },
    /// Opening (or creating) a service or one of its ports failed.
    #[error("ipc {domain}/{topic}: open failed while {stage}: {reason}")]
    Open {
        /// Domain.
        domain: String,
        /// Topic (service name).
        topic: &'static str,
        /// What was being done.
        stage: &'static str,
        /// Cause.
        reason: String,
    },
    /// Publishing a sample failed (nothing was sent; the sequence number is not used up).
    #[error("ipc {domain}/{topic}: publish failed while {stage}: {reason}")]
    Publish {
        /// Domain.
        domain: String,
        /// Topic.
        topic: &'static str,
        /// `"loan"` or `"send"`.
        stage: &'static str,
        /// Cause.
        reason: String,
    },
    /// Receiving a sample failed.
    #[error("ipc {domain}/{topic}: receive failed: {reason}")]
    Receive {
        /// Domain.
        domain: String,
        /// Topic.
        topic: &'static str,
        /// Cause.
        reason: String,
    },
    /// Waiting for a sample failed (`ppoll` or draining the listener).
    #[error("ipc {domain}/{topic}: wait failed: {reason}")]
    Wait {
        /// Domain (empty for a plain file descriptor in [`wait_any`]).
        domain: String,
        /// Topic (empty for a plain file descriptor).
        topic: &'static str,
        /// Cause.
        reason: String,
    },
    /// Listing the domain's nodes failed.
    #[error("ipc {domain}: listing nodes failed: {source:?}")]
    Nodes {
        /// Domain.
        domain: String,
        /// iceoryx2's cause.
        #[source]
        source: iceoryx2::node::NodeListFailure,
    },
    /// [`wait_any`] was given more than [`MAX_WAITABLES`] objects.
    #[error("ipc: wait_any on {count} objects, at most {MAX_WAITABLES} are supported")]
    TooManyWaitables {
        /// How many were given.
        count: usize,
    },
    /// Not every participant of a lock-step phase answered in time.
    #[error(
        "ipc {domain}/{topic}: lock-step step {step} phase {phase}: no answer within {timeout:?} from {}",
        missing.join(", ")
    )]
    LockstepTimeout {
        /// Domain.
        domain: String,
        /// The STEP_DONE topic.
        topic: &'static str,
        /// Step index.
        step: u64,
        /// Phase.
        phase: u8,
        /// The timeout that passed.
        timeout: Duration,
        /// Names ([`ServiceId::name`]) of the services that did not answer.
        missing: Vec<&'static str>,
    },
    /// The lock-step runner's watch (see [`LockstepRunner::run_step_watched`]) ended a
    /// phase before its answers came: e.g. a participant's process died.
    #[error("ipc {domain}: lock-step step {step} phase {phase} abandoned: {reason}")]
    LockstepAborted {
        /// Domain.
        domain: String,
        /// Step index.
        step: u64,
        /// Phase.
        phase: u8,
        /// What the watch said.
        reason: String,
    },
    /// The lock-step runner did not see its participants connect in time.
    #[error("ipc {domain}: lock-step participants not connected within {timeout:?}: {reason}")]
    LockstepNotConnected {
        /// Domain.
        domain: String,
        /// The timeout that passed.
        timeout: Duration,
        /// What is missing.
        reason: String,
    },
    /// A lock-step phase beyond the topics there are.
    #[error("lock-step phase {phase} of {service}: phases are 0..{max}")]
    InvalidPhase {
        /// The phase asked for.
        phase: u8,
        /// Who asked.
        service: &'static str,
        /// The number of phases there are.
        max: usize,
    },
}

fn phase_topic(phase: u8, service: ServiceId) -> Result<Topic<StepRequest>, IpcError> {
    STEP_REQUEST_BY_PHASE
        .get(usize::from(phase))
        .copied()
        .ok_or(IpcError::InvalidPhase {
            phase,
            service: service.name(),
            max: STEP_REQUEST_BY_PHASE.len(),
        })
}

fn dbg(e: &dyn Debug) -> String {
    format!("{e:?}")
}

// ---------------------------------------------------------------- messages

/// A message that crosses a process boundary: every type of [`crate::messages`] that is
/// published on a topic. Gives [`Writer`] and [`Reader`] access to the [`Stamp`].
pub trait Stamped: ZeroCopySend + Copy + Debug + Send + 'static {
    /// The stamp, to set.
    fn stamp_mut(&mut self) -> &mut Stamp;
    /// The stamp.
    fn stamp(&self) -> Stamp;
}

macro_rules! stamped {
    ($($t:ty),* $(,)?) => {$(
        impl Stamped for $t {
            fn stamp_mut(&mut self) -> &mut Stamp {
                &mut self.stamp
            }
            fn stamp(&self) -> Stamp {
                self.stamp
            }
        }
    )*};
}

stamped!(
    SensorSample,
    MotorCommandRequest,
    MotorStatus,
    SafetyState,
    ImpedanceCommand,
    RigState,
    LoopTiming,
    StepRequest,
    StepDone,
    ServiceStatus,
    crate::safety::Fault,
    crate::safety::SafetyCommand,
    RigInfo,
    SupervisorBoard,
);

/// The service that answered with a [`StepDone`] (its `service` code), if known.
pub fn step_done_service(done: &StepDone) -> Option<ServiceId> {
    ServiceId::from_code(done.service)
}

// ---------------------------------------------------------------- domain

/// An iceoryx2 node of one process in one rig domain, with the domain's own configuration.
/// All writers and readers of the process are opened from it.
pub struct Domain {
    node: Node<Ipc>,
    config: iceoryx2::config::Config,
    name: String,
    node_name: String,
}

impl Debug for Domain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Domain")
            .field("name", &self.name)
            .field("node_name", &self.node_name)
            .finish_non_exhaustive()
    }
}

/// A node of a domain as [`Domain::list_nodes`] reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// iceoryx2's unique node id (hex).
    pub id: String,
    /// Node name (empty if its details could not be read).
    pub name: String,
    /// Process id (`None` if the details could not be read).
    pub pid: Option<i32>,
    /// `true`: its process is alive (a zombie, not yet reaped, counts as alive).
    pub alive: bool,
}

fn domain_config(domain: &str) -> Result<iceoryx2::config::Config, IpcError> {
    rig_core::iceoryx2_config(domain).map_err(|source| IpcError::Domain {
        domain: domain.into(),
        source,
    })
}

impl Domain {
    /// Creates this process's node `node_name` (shows in `iox2 node list`) in `domain`
    /// (1-16 characters of `[a-z0-9_-]`, rig-config's `MAX_DOMAIN_LEN`). iceoryx2's signal handling is disabled: processes
    /// handle SIGINT/SIGTERM themselves.
    pub fn open(domain: &str, node_name: &str) -> Result<Domain, IpcError> {
        let config = domain_config(domain)?;
        let node_err = |e: &dyn Debug| IpcError::Node {
            domain: domain.into(),
            node: node_name.into(),
            reason: dbg(e),
        };
        let name = NodeName::new(node_name).map_err(|e| node_err(&e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| node_err(&e))?;
        Ok(Domain {
            node,
            config,
            name: domain.into(),
            node_name: node_name.into(),
        })
    }

    /// The domain's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// This node's name.
    pub fn node_name(&self) -> &str {
        &self.node_name
    }

    /// Opens (creating if needed) the topic and its event service and a writer on it.
    pub fn writer<T: Stamped>(&self, topic: Topic<T>) -> Result<Writer<T>, IpcError> {
        let (service, event) = self.services(topic)?;
        let open_err = |stage, e: &dyn Debug| self.open_err(topic.spec.name, stage, e);
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| open_err("creating the publisher", &e))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| open_err("creating the notifier", &e))?;
        Ok(Writer {
            publisher,
            notifier,
            _service: service,
            _event: event,
            spec: topic.spec,
            domain: self.name.clone(),
            next_seq: 0,
            notify_failures: 0,
        })
    }

    /// Opens (creating if needed) the topic and its event service and a reader on it. The
    /// reader receives what is published after it opened, plus the topic's history.
    pub fn reader<T: Stamped>(&self, topic: Topic<T>) -> Result<Reader<T>, IpcError> {
        let (service, event) = self.services(topic)?;
        let open_err = |stage, e: &dyn Debug| self.open_err(topic.spec.name, stage, e);
        // The listener first: a notification for any sample after the subscriber exists
        // reaches it.
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| open_err("creating the listener", &e))?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| open_err("creating the subscriber", &e))?;
        Ok(Reader {
            subscriber,
            listener,
            service,
            _event: event,
            spec: topic.spec,
            domain: self.name.clone(),
            publishers: Vec::new(),
            lost: 0,
            received: 0,
            last_rx_ns: rig_core::monotonic_ns(),
            last_stamp: None,
        })
    }

    fn open_err(&self, topic: &'static str, stage: &'static str, e: &dyn Debug) -> IpcError {
        IpcError::Open {
            domain: self.name.clone(),
            topic,
            stage,
            reason: dbg(e),
        }
    }

    /// The pub/sub service with exactly the spec's QoS and its paired event service.
    fn services<T: Stamped>(&self, topic: Topic<T>) -> Result<ServicePair<T>, IpcError> {
        let spec = topic.spec;
        let open_err = |stage, e: &dyn Debug| self.open_err(spec.name, stage, e);
        let name = ServiceName::new(spec.name).map_err(|e| open_err("naming the service", &e))?;
        let max_nodes = spec.max_publishers + spec.max_subscribers;
        let service = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(spec.history)
            .subscriber_max_buffer_size(spec.subscriber_buffer)
            .enable_safe_overflow(true)
            .max_publishers(spec.max_publishers)
            .max_subscribers(spec.max_subscribers)
            .max_nodes(max_nodes)
            .open_or_create()
            .map_err(|e| open_err("opening the publish-subscribe service", &e))?;
        let event = self
            .node
            .service_builder(&name)
            .event()
            .max_notifiers(spec.max_publishers)
            .max_listeners(spec.max_subscribers)
            .max_nodes(max_nodes)
            .disable_notifier_created_event()
            .disable_notifier_dropped_event()
            .open_or_create()
            .map_err(|e| open_err("opening the event service", &e))?;
        Ok((service, event))
    }

    /// Every iceoryx2 node of this domain (this process's included), alive or dead.
    pub fn list_nodes(&self) -> Result<Vec<NodeInfo>, IpcError> {
        list_nodes_with(&self.name, &self.config)
    }

    /// [`Self::list_nodes`] without a node of one's own (for `rig status`).
    pub fn list_nodes_in(domain: &str) -> Result<Vec<NodeInfo>, IpcError> {
        let config = domain_config(domain)?;
        if !rig_core::domain_root(domain).exists() {
            return Ok(Vec::new());
        }
        list_nodes_with(domain, &config)
    }

    /// Removes the resources of the domain's dead nodes (processes that died without
    /// cleaning up) and their ports from every service; returns how many were removed.
    /// Nodes being cleaned up by another process are skipped.
    pub fn cleanup_dead_nodes(&self) -> usize {
        let state = self.node.try_cleanup_dead_nodes();
        if state.failed_cleanups > 0 {
            tracing::warn!(domain = %self.name, failed = state.failed_cleanups,
                "ipc: some dead nodes could not be cleaned up");
        }
        state.cleanups as usize
    }
}

/// A topic's publish-subscribe service and its paired event service.
type ServicePair<T> = (PubSubFactory<Ipc, T, ()>, EventFactory<Ipc>);

fn list_nodes_with(
    domain: &str,
    config: &iceoryx2::config::Config,
) -> Result<Vec<NodeInfo>, IpcError> {
    use iceoryx2::node::NodeView;
    let mut out = Vec::new();
    let info = |id: String, details: &Option<iceoryx2::node::NodeDetails>, alive| NodeInfo {
        id,
        name: details
            .as_ref()
            .map(|d| d.name().as_str().to_owned())
            .unwrap_or_default(),
        pid: details.as_ref().map(|d| d.process_id().value()),
        alive,
    };
    Node::<Ipc>::list(config, |state| {
        match &state {
            NodeState::Alive(v) => out.push(info(v.id().to_string(), v.details(), true)),
            NodeState::Dead(v) => out.push(info(v.id().to_string(), v.details(), false)),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|source| IpcError::Nodes {
        domain: domain.into(),
        source,
    })?;
    Ok(out)
}

// ---------------------------------------------------------------- writer

/// The writer of one topic: a publisher plus the notifier of the paired event service.
pub struct Writer<T: Stamped> {
    // Ports before their services: fields drop in declaration order.
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
    _service: PubSubFactory<Ipc, T, ()>,
    _event: EventFactory<Ipc>,
    spec: TopicSpec,
    domain: String,
    next_seq: u64,
    notify_failures: u64,
}

impl<T: Stamped> Debug for Writer<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Writer")
            .field("domain", &self.domain)
            .field("topic", &self.spec.name)
            .field("next_seq", &self.next_seq)
            .finish_non_exhaustive()
    }
}

impl<T: Stamped> Writer<T> {
    /// Sets `msg.stamp.seq` to this writer's next sequence number (from 0), sends the sample
    /// and wakes the topic's readers. Returns the sequence number used. `stamp.t_ns` is the
    /// caller's. Never blocks: a reader that falls behind loses its oldest samples.
    pub fn publish(&mut self, mut msg: T) -> Result<u64, IpcError> {
        let seq = self.next_seq;
        msg.stamp_mut().seq = seq;
        self.send(msg, true)?;
        self.next_seq += 1;
        Ok(seq)
    }

    /// Sends `msg` with the stamp as given (the lock-step runner's requests carry the step).
    pub(crate) fn publish_as_is(&mut self, msg: T) -> Result<(), IpcError> {
        self.send(msg, true)
    }

    /// [`Self::publish_as_is`] without waking the readers: they see it when they next look
    /// (the lock-step runner's log of every request, read by the recorder in its phase).
    pub(crate) fn publish_quietly(&mut self, msg: T) -> Result<(), IpcError> {
        self.send(msg, false)
    }

    fn send(&mut self, msg: T, wake: bool) -> Result<(), IpcError> {
        let err = |stage, e: &dyn Debug| IpcError::Publish {
            domain: self.domain.clone(),
            topic: self.spec.name,
            stage,
            reason: dbg(e),
        };
        let sample = self.publisher.loan_uninit().map_err(|e| err("loan", &e))?;
        sample
            .write_payload(msg)
            .send()
            .map_err(|e| err("send", &e))?;
        if !wake {
            return Ok(());
        }
        if let Err(e) = self.notifier.notify() {
            // The sample is out; readers that poll still see it. Warn once.
            if self.notify_failures == 0 {
                tracing::warn!(domain = %self.domain, topic = self.spec.name, error = ?e,
                    "ipc: waking readers failed");
            }
            self.notify_failures += 1;
        }
        Ok(())
    }

    /// Connects readers that joined since the last publish and hands them the topic's
    /// history (iceoryx2 does this only in a publish otherwise): a writer that publishes
    /// rarely, like the fault topic's edge-triggered writers, calls this every cycle so
    /// that a late reader (`rig status`) sees its last messages at once.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.publisher
            .update_connections()
            .map_err(|e| IpcError::Publish {
                domain: self.domain.clone(),
                topic: self.spec.name,
                stage: "update connections",
                reason: dbg(&e),
            })
    }

    /// The sequence number the next [`Self::publish`] uses (= messages published).
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Notifications that failed (the sample itself was sent).
    pub fn notify_failures(&self) -> u64 {
        self.notify_failures
    }

    /// The topic.
    pub fn spec(&self) -> &TopicSpec {
        &self.spec
    }

    /// Readers connected to the topic now (all processes).
    pub fn readers(&self) -> usize {
        self._service.dynamic_config().number_of_subscribers()
    }
}

// ---------------------------------------------------------------- reader

/// How many publishers a reader remembers sequence numbers of (dead ones are forgotten
/// oldest first).
const MAX_TRACKED_PUBLISHERS: usize = 64;

/// The reader of one topic: a subscriber plus a listener of the paired event service, with
/// loss accounting and the writer's silence.
pub struct Reader<T: Stamped> {
    subscriber: Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
    service: PubSubFactory<Ipc, T, ()>,
    _event: EventFactory<Ipc>,
    spec: TopicSpec,
    domain: String,
    /// Per publisher: the next sequence number expected.
    publishers: Vec<(UniquePublisherId, u64)>,
    lost: u64,
    received: u64,
    last_rx_ns: u64,
    last_stamp: Option<Stamp>,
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
            reason: dbg(&e),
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
                reason: dbg(&e),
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
                reason: format!("draining the listener: {e:?}"),
            })
    }

    /// Sleeps until a sample is available or `timeout` passed (nanosecond resolution plus
    /// the kernel's timer slack; zero checks once); returns whether a sample is available.
    /// Sleeps on the paired event in `ppoll`, never spins.
    pub fn wait(&mut self, timeout: Duration) -> Result<bool, IpcError> {
        Ok(wait_any(&[&*self], timeout)?.any())
    }
}

// ---------------------------------------------------------------- waiting on several

/// Most objects [`wait_any`] waits on at once.
pub const MAX_WAITABLES: usize = 64;

/// Something [`wait_any`] can sleep on: a file descriptor that becomes readable, and a check
/// whether it is ready.
pub trait Waitable {
    /// The descriptor to poll for `POLLIN`.
    fn poll_fd(&self) -> RawFd;
    /// Tells whether data is available now, consuming the pending wake-ups if `fd_readable`:
    /// the descriptor was reported readable (always `false` before the first sleep).
    fn check_ready(&self, fd_readable: bool) -> Result<bool, IpcError>;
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

/// A plain file descriptor (a CAN socket, a pipe, a timerfd) for [`wait_any`]: ready when
/// readable. Reading it is the caller's business.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FdWaitable(pub RawFd);

impl Waitable for FdWaitable {
    fn poll_fd(&self) -> RawFd {
        self.0
    }
    fn check_ready(&self, fd_readable: bool) -> Result<bool, IpcError> {
        Ok(fd_readable)
    }
}

/// Which of the objects given to [`wait_any`] are ready (bit i = object i).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadySet(pub u64);

impl ReadySet {
    /// Object `i` is ready.
    pub fn is_ready(self, i: usize) -> bool {
        i < 64 && self.0 & (1 << i) != 0
    }
    /// Any object is ready (`false`: the timeout passed).
    pub fn any(self) -> bool {
        self.0 != 0
    }
    /// Indices of the ready objects.
    pub fn iter(self) -> impl Iterator<Item = usize> {
        (0..64).filter(move |&i| self.is_ready(i))
    }
}

/// Sleeps until at least one of `items` is ready or `timeout` passed, in one `ppoll` over all
/// their descriptors (nanosecond timeout); returns which are ready (empty on timeout). If some
/// are ready at once, one non-blocking poll completes the set without sleeping; zero timeout
/// checks once. A signal (EINTR) only makes it re-check.
pub fn wait_any(items: &[&dyn Waitable], timeout: Duration) -> Result<ReadySet, IpcError> {
    if items.len() > MAX_WAITABLES {
        return Err(IpcError::TooManyWaitables { count: items.len() });
    }
    let mut fds = [libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    }; MAX_WAITABLES];
    for (pfd, w) in fds.iter_mut().zip(items) {
        pfd.fd = w.poll_fd();
    }
    let fds = &mut fds[..items.len()];
    let start = Instant::now();
    let mut readable = 0u64;
    let mut polled = false;
    loop {
        let mut ready = 0u64;
        for (i, w) in items.iter().enumerate() {
            if w.check_ready(readable & (1 << i) != 0)? {
                ready |= 1 << i;
            }
        }
        if ready != 0 {
            if !polled && items.len() > 1 {
                // Complete the set: plain descriptors only tell through a poll.
                readable = poll_fds(fds, Duration::ZERO)?.unwrap_or(0);
                polled = true;
                continue;
            }
            return Ok(ReadySet(ready));
        }
        let elapsed = start.elapsed();
        if elapsed >= timeout {
            return Ok(ReadySet(0));
        }
        // EINTR: re-check with nothing readable.
        readable = poll_fds(fds, timeout - elapsed)?.unwrap_or(0);
        polled = true;
    }
}

/// One `ppoll`: the readable mask, `None` on EINTR.
fn poll_fds(fds: &mut [libc::pollfd], timeout: Duration) -> Result<Option<u64>, IpcError> {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
        tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
    };
    for pfd in fds.iter_mut() {
        pfd.revents = 0;
    }
    // SAFETY: `fds` is a valid array of `fds.len()` pollfds, `ts` a valid timespec, and the
    // signal mask is not changed.
    let r = unsafe {
        libc::ppoll(
            fds.as_mut_ptr(),
            fds.len() as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
    if r < 0 {
        let e = std::io::Error::last_os_error();
        if e.raw_os_error() == Some(libc::EINTR) {
            return Ok(None);
        }
        return Err(IpcError::Wait {
            domain: String::new(),
            topic: "",
            reason: format!("ppoll: {e}"),
        });
    }
    let mut readable = 0u64;
    for (i, pfd) in fds.iter().enumerate() {
        if pfd.revents & libc::POLLNVAL != 0 {
            return Err(IpcError::Wait {
                domain: String::new(),
                topic: "",
                reason: format!("descriptor {} of object {i} is not open", pfd.fd),
            });
        }
        if pfd.revents & (libc::POLLIN | libc::POLLERR | libc::POLLHUP) != 0 {
            readable |= 1 << i;
        }
    }
    Ok(Some(readable))
}

// ---------------------------------------------------------------- lock-step

/// What [`LockstepRunner::run_step_watched`] asks while a phase waits: `Err(reason)` ends
/// the step.
pub type LockstepWatch<'a> = dyn FnMut() -> Result<(), String> + 'a;

/// A lock-step participant: a service and the phase it runs in.
pub type Participant = (ServiceId, u8);

/// The runner side of the lock-step protocol (the supervisor, or a test): for each step and
/// phase it publishes a [`StepRequest`] on the phase's topic of [`STEP_REQUEST_BY_PHASE`]
/// (which wakes only that phase's services) and, unwoken, on the log topic
/// [`STEP_REQUEST`], and waits, event-woken, until every participant of that phase answered
/// with a [`StepDone`] on [`STEP_DONE`].
///
/// Requests carry the step index in `stamp.seq` (all phases of a step share it) and the
/// simulated time in `stamp.t_ns`. A request not answered within the resend interval
/// (default 200 ms) is sent again; clients run each (step, phase) once and answer repeats.
pub struct LockstepRunner {
    requests: Writer<StepRequest>,
    /// Per phase (index = phase), for the phases that have participants.
    phase_requests: Vec<Option<Writer<StepRequest>>>,
    done: Reader<StepDone>,
    participants: Vec<Participant>,
    /// The distinct phases, ascending ([`Self::phases`]).
    phases: Vec<u8>,
    /// Per phase (index = phase): its participants' services, in participant order.
    expected: Vec<Vec<ServiceId>>,
    /// Per participant of the phase being run: not answered yet (reused, no allocation per
    /// phase).
    pending: Vec<bool>,
    /// This thread may run on one CPU only (`host.supervisor.lockstep_one_cpu`): after a
    /// request it yields the CPU to the woken participant once.
    one_cpu: bool,
    resend_after: Duration,
    domain: String,
}

impl Debug for LockstepRunner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LockstepRunner")
            .field("domain", &self.domain)
            .field("participants", &self.participants)
            .finish_non_exhaustive()
    }
}

impl LockstepRunner {
    /// Opens the runner's writers of [`STEP_REQUEST`] and of each participating phase's
    /// request topic, and its reader of [`STEP_DONE`].
    pub fn new(domain: &Domain, participants: &[Participant]) -> Result<Self, IpcError> {
        let done = domain.reader(STEP_DONE)?;
        let requests = domain.writer(STEP_REQUEST)?;
        let mut phase_requests: Vec<Option<Writer<StepRequest>>> = Vec::new();
        let mut expected: Vec<Vec<ServiceId>> = Vec::new();
        for &(service, phase) in participants {
            let topic = phase_topic(phase, service)?;
            let i = usize::from(phase);
            if phase_requests.len() <= i {
                phase_requests.resize_with(i + 1, || None);
                expected.resize_with(i + 1, Vec::new);
            }
            if phase_requests[i].is_none() {
                phase_requests[i] = Some(domain.writer(topic)?);
            }
            expected[i].push(service);
        }
        let mut phases: Vec<u8> = participants.iter().map(|&(_, ph)| ph).collect();
        phases.sort_unstable();
        phases.dedup();
        Ok(Self {
            requests,
            phase_requests,
            done,
            participants: participants.to_vec(),
            phases,
            pending: Vec::with_capacity(expected.iter().map(Vec::len).max().unwrap_or(0)),
            expected,
            one_cpu: on_one_cpu(),
            resend_after: Duration::from_millis(200),
            domain: domain.name().into(),
        })
    }

    /// Sets after how long an unanswered request is sent again (`None`: never).
    pub fn set_resend_after(&mut self, after: Option<Duration>) {
        self.resend_after = after.unwrap_or(Duration::MAX);
    }

    /// The participants.
    pub fn participants(&self) -> &[Participant] {
        &self.participants
    }

    /// The distinct phases of the participants, ascending.
    pub fn phases(&self) -> Vec<u8> {
        self.phases.clone()
    }

    /// Waits (polling every ms: start-up only) until every phase's request topic has at
    /// least as many readers as the phase has participants, and [`STEP_DONE`] as many
    /// writers as there are participants, so no first request is missed.
    pub fn wait_connected(&self, timeout: Duration) -> Result<(), IpcError> {
        let n = self.participants.len();
        let start = Instant::now();
        loop {
            let readers: usize = self
                .phase_requests
                .iter()
                .enumerate()
                .map(|(phase, w)| {
                    let want = self
                        .participants
                        .iter()
                        .filter(|&&(_, p)| usize::from(p) == phase)
                        .count();
                    w.as_ref().map_or(0, |w| w.readers().min(want))
                })
                .sum();
            let writers = self.done.writers();
            if readers >= n && writers >= n {
                return Ok(());
            }
            if start.elapsed() >= timeout {
                return Err(IpcError::LockstepNotConnected {
                    domain: self.domain.clone(),
                    timeout,
                    reason: format!(
                        "{readers} request readers and {writers} done writers of {n} participants"
                    ),
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Runs phase `phase` of step `step` at simulated time `t_ns`: publishes the request and
    /// waits until every participant of the phase answered. A phase without participants
    /// returns at once (the request is still published).
    pub fn run_phase(
        &mut self,
        step: u64,
        t_ns: u64,
        phase: u8,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        self.run(step, t_ns, phase, false, timeout)
    }

    /// [`Self::run_phase`] with the `last` flag: the participants finish after this phase.
    pub fn run_last_phase(
        &mut self,
        step: u64,
        t_ns: u64,
        phase: u8,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        self.run(step, t_ns, phase, true, timeout)
    }

    /// Runs every phase of step `step` in ascending order ([`Self::phases`]), each with
    /// `timeout`; with `last`, every phase's request carries the `last` flag.
    pub fn run_step(
        &mut self,
        step: u64,
        t_ns: u64,
        last: bool,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        for i in 0..self.phases.len() {
            self.run(step, t_ns, self.phases[i], last, timeout)?;
        }
        Ok(())
    }

    /// [`Self::run_step`], and while a phase waits longer than `every` for its answers,
    /// `watch` runs every `every`: an `Err(reason)` abandons the step
    /// ([`IpcError::LockstepAborted`]). The supervisor's watch looks for a participant that
    /// died, so a dead service ends the run within `every`, not after the phase timeout.
    pub fn run_step_watched(
        &mut self,
        step: u64,
        t_ns: u64,
        last: bool,
        timeout: Duration,
        every: Duration,
        watch: &mut LockstepWatch<'_>,
    ) -> Result<(), IpcError> {
        for i in 0..self.phases.len() {
            let phase = self.phases[i];
            self.run_watched(step, t_ns, phase, last, timeout, Some((every, &mut *watch)))?;
        }
        Ok(())
    }

    fn run(
        &mut self,
        step: u64,
        t_ns: u64,
        phase: u8,
        last: bool,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        self.run_watched(step, t_ns, phase, last, timeout, None)
    }

    fn run_watched(
        &mut self,
        step: u64,
        t_ns: u64,
        phase: u8,
        last: bool,
        timeout: Duration,
        mut watch: Option<(Duration, &mut LockstepWatch<'_>)>,
    ) -> Result<(), IpcError> {
        let expected: &[ServiceId] = self
            .expected
            .get(usize::from(phase))
            .map_or(&[], Vec::as_slice);
        let pending = &mut self.pending;
        pending.clear();
        pending.resize(expected.len(), true);
        let mut left_to_answer = expected.len();
        let req = StepRequest {
            stamp: Stamp { seq: step, t_ns },
            phase,
            last,
            reserved: [0; 6],
        };
        self.requests.publish_quietly(req)?;
        publish_to_phase(&mut self.phase_requests, req)?;
        if self.one_cpu && !expected.is_empty() {
            // On one CPU the woken participant waits for this thread to sleep. Yielding
            // once lets it run now, so its answer does not wake (and preempt) this thread
            // only for the participant to be switched in again to go to sleep: two
            // context switches a phase instead of three. Not a spin: one yield, then the
            // event-woken wait below.
            // SAFETY: sched_yield has no preconditions.
            unsafe { libc::sched_yield() };
        }
        // The clock is read only once the answers are not there at the first look (on one
        // CPU the participant often answers before the runner looks).
        let mut times: Option<(Instant, Instant, Instant)> = None;
        loop {
            while let Some(d) = self.done.try_take()? {
                if d.step != step || d.phase != phase {
                    continue;
                }
                if let Some(i) =
                    step_done_service(&d).and_then(|s| expected.iter().position(|&e| e == s))
                    && pending[i]
                {
                    pending[i] = false;
                    left_to_answer -= 1;
                }
            }
            if left_to_answer == 0 {
                return Ok(());
            }
            let now = Instant::now();
            let (start, sent_at, watched_at) = times.get_or_insert((now, now, now));
            let elapsed = now - *start;
            if elapsed >= timeout {
                return Err(IpcError::LockstepTimeout {
                    domain: self.domain.clone(),
                    topic: STEP_DONE.spec.name,
                    step,
                    phase,
                    timeout,
                    missing: expected
                        .iter()
                        .zip(pending.iter())
                        .filter(|&(_, &p)| p)
                        .map(|(s, _)| s.name())
                        .collect(),
                });
            }
            let mut left = timeout - elapsed;
            if let Some((every, watch)) = watch.as_mut() {
                let since_watch = now - *watched_at;
                if since_watch >= *every {
                    *watched_at = now;
                    if let Err(reason) = watch() {
                        return Err(IpcError::LockstepAborted {
                            domain: self.domain.clone(),
                            step,
                            phase,
                            reason,
                        });
                    }
                    continue;
                }
                left = left.min(*every - since_watch);
            }
            let since_send = now - *sent_at;
            if since_send >= self.resend_after {
                publish_to_phase(&mut self.phase_requests, req)?;
                *sent_at = now;
                continue;
            }
            let left = left.min(self.resend_after - since_send);
            self.done.wait(left)?;
        }
    }

    /// Answers lost by the runner's reader (should stay 0).
    pub fn lost_answers(&self) -> u64 {
        self.done.lost()
    }
}

/// Whether the calling thread's CPU affinity is a single CPU.
fn on_one_cpu() -> bool {
    // SAFETY: a zeroed cpu_set_t is valid; sched_getaffinity writes at most its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0
            && libc::CPU_COUNT(&set) == 1
    }
}

/// Publishes `req` on its phase's topic of `phase_requests` (waking the phase's services); a
/// phase without participants has no topic open and is skipped.
fn publish_to_phase(
    phase_requests: &mut [Option<Writer<StepRequest>>],
    req: StepRequest,
) -> Result<(), IpcError> {
    match phase_requests
        .get_mut(usize::from(req.phase))
        .and_then(Option::as_mut)
    {
        Some(w) => w.publish_as_is(req),
        None => Ok(()),
    }
}

/// The service side of the lock-step protocol: receives the requests for its phase and
/// answers them.
pub struct LockstepClient {
    requests: Reader<StepRequest>,
    done: Writer<StepDone>,
    service: ServiceId,
    phase: u8,
    /// The last (step, phase) handed out, and whether it was answered.
    last: Option<(StepRequest, bool)>,
}

impl Debug for LockstepClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LockstepClient")
            .field("service", &self.service)
            .field("phase", &self.phase)
            .finish_non_exhaustive()
    }
}

impl LockstepClient {
    /// Opens the client's reader of its phase's request topic ([`STEP_REQUEST_BY_PHASE`])
    /// and writer of [`STEP_DONE`] for `service`, which runs in `phase`.
    pub fn new(domain: &Domain, service: ServiceId, phase: u8) -> Result<Self, IpcError> {
        let requests = domain.reader(phase_topic(phase, service)?)?;
        let done = domain.writer(STEP_DONE)?;
        Ok(Self {
            requests,
            done,
            service,
            phase,
            last: None,
        })
    }

    /// The service.
    pub fn service(&self) -> ServiceId {
        self.service
    }

    /// The phase.
    pub fn phase(&self) -> u8 {
        self.phase
    }

    /// Waits at most `timeout` for the next request of this client's phase (event-woken);
    /// requests of other phases are skipped, and a repeat of the last request is answered
    /// again (if it was) but not handed out twice. The step index is `req.stamp.seq`.
    pub fn next_request(&mut self, timeout: Duration) -> Result<Option<StepRequest>, IpcError> {
        // The clock is read only when there is nothing at the first look.
        let mut start: Option<Instant> = None;
        loop {
            while let Some(r) = self.requests.try_take()? {
                if r.phase != self.phase {
                    continue;
                }
                if let Some((prev, answered)) = self.last
                    && prev.stamp == r.stamp
                    && prev.phase == r.phase
                {
                    if answered {
                        self.answer(&r)?;
                    }
                    continue;
                }
                self.last = Some((r, false));
                return Ok(Some(r));
            }
            let elapsed = start.get_or_insert_with(Instant::now).elapsed();
            if elapsed >= timeout {
                return Ok(None);
            }
            self.requests.wait(timeout - elapsed)?;
        }
    }

    /// Answers `req`: this service finished its phase of the step.
    pub fn done(&mut self, req: &StepRequest) -> Result<(), IpcError> {
        self.answer(req)?;
        if let Some((prev, answered)) = &mut self.last
            && prev.stamp == req.stamp
            && prev.phase == req.phase
        {
            *answered = true;
        }
        Ok(())
    }

    fn answer(&mut self, req: &StepRequest) -> Result<(), IpcError> {
        self.done
            .publish(StepDone {
                stamp: Stamp {
                    seq: 0,
                    t_ns: req.stamp.t_ns,
                },
                step: req.stamp.seq,
                phase: req.phase,
                service: self.service as u8,
                reserved: [0; 6],
            })
            .map(|_| ())
    }

    /// The reader of requests, for [`wait_any`] together with other inputs (then call
    /// [`Self::next_request`] with a zero timeout).
    pub fn waitable(&self) -> &dyn Waitable {
        &self.requests
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::node::NodeListFailure;

    #[test]
    fn only_an_interrupted_or_racing_node_listing_is_transient_and_the_cause_stays_a_value() {
        let nodes = |source| IpcError::Nodes {
            domain: "d".into(),
            source,
        };
        assert!(nodes(NodeListFailure::InternalError).is_transient());
        assert!(nodes(NodeListFailure::Interrupt).is_transient());
        assert!(!nodes(NodeListFailure::InsufficientPermissions).is_transient());
        let e = nodes(NodeListFailure::InternalError);
        assert_eq!(e.to_string(), "ipc d: listing nodes failed: InternalError");
        let source = std::error::Error::source(&e).map(ToString::to_string);
        assert_eq!(source.as_deref(), Some("NodeListFailure::InternalError"));
        let bad = domain_config("no.dots").unwrap_err();
        assert!(!bad.is_transient());
        assert!(
            matches!(
                &bad,
                IpcError::Domain {
                    source: rig_core::DomainError::InvalidName { .. },
                    ..
                }
            ),
            "{bad:?}"
        );
        assert!(bad.to_string().contains("invalid domain name"), "{bad}");
    }
}
