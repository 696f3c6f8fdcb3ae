//! [`Domain`]: a process's iceoryx2 node in a rig domain, opening writers and readers and
//! listing the domain's nodes ([`NodeInfo`]).

use std::fmt::Debug;

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::{Ipc, IpcError, Reader, Stamped, Writer};
use crate::topics::Topic;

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

pub(super) fn domain_config(domain: &str) -> Result<iceoryx2::config::Config, IpcError> {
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
        let node_err = |source: rig_core::Cause| IpcError::Node {
            domain: domain.into(),
            node: node_name.into(),
            source,
        };
        let name = NodeName::new(node_name).map_err(|e| node_err(rig_core::cause(e)))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| node_err(rig_core::cause(e)))?;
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
        let topic_name = topic.spec.name;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| self.open_err(topic_name, "creating the publisher", e))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| self.open_err(topic_name, "creating the notifier", e))?;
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
        let topic_name = topic.spec.name;
        // The listener first: a notification for any sample after the subscriber exists
        // reaches it.
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| self.open_err(topic_name, "creating the listener", e))?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| self.open_err(topic_name, "creating the subscriber", e))?;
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

    fn open_err(
        &self,
        topic: &'static str,
        stage: &'static str,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> IpcError {
        IpcError::Open {
            domain: self.name.clone(),
            topic,
            stage,
            source: rig_core::cause(e),
        }
    }

    /// The pub/sub service with exactly the spec's QoS and its paired event service.
    fn services<T: Stamped>(&self, topic: Topic<T>) -> Result<ServicePair<T>, IpcError> {
        let spec = topic.spec;
        let topic_name = spec.name;
        let name = ServiceName::new(spec.name)
            .map_err(|e| self.open_err(topic_name, "naming the service", e))?;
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
            .map_err(|e| self.open_err(topic_name, "opening the publish-subscribe service", e))?;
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
            .map_err(|e| self.open_err(topic_name, "opening the event service", e))?;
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
