//! [`Writer`]: the writer of one topic.

use std::fmt::Debug;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::{Ipc, IpcError, Stamped};
use crate::topics::TopicSpec;

/// The writer of one topic: a publisher plus the notifier of the paired event service.
pub struct Writer<T: Stamped> {
    // Ports before their services: fields drop in declaration order.
    pub(super) publisher: Publisher<Ipc, T, ()>,
    pub(super) notifier: Notifier<Ipc>,
    pub(super) _service: PubSubFactory<Ipc, T, ()>,
    pub(super) _event: EventFactory<Ipc>,
    pub(super) spec: TopicSpec,
    pub(super) domain: String,
    pub(super) next_seq: u64,
    pub(super) notify_failures: u64,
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
        let err = |stage, source| IpcError::Publish {
            domain: self.domain.clone(),
            topic: self.spec.name,
            stage,
            source,
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| err("loan", rig_core::cause(e)))?;
        sample
            .write_payload(msg)
            .send()
            .map_err(|e| err("send", rig_core::cause(e)))?;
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
                source: rig_core::cause(e),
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
