//! [`IpcError`], the errors of the IPC layer.

use std::time::Duration;

use super::MAX_WAITABLES;
#[cfg(doc)]
use super::{LockstepRunner, wait_any};
#[cfg(doc)]
use crate::messages::ServiceId;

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

/// Errors of the IPC layer. Every variant names the domain, and the topic where one applies.
#[derive(Debug, thiserror::Error)]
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
    #[error("ipc {domain}: creating node {node:?} failed: {source}")]
    Node {
        /// Domain.
        domain: String,
        /// Node name.
        node: String,
        /// iceoryx2's error.
        #[source]
        source: rig_core::Cause,
    },
    /// Opening (or creating) a service or one of its ports failed.
    #[error("ipc {domain}/{topic}: open failed while {stage}: {source}")]
    Open {
        /// Domain.
        domain: String,
        /// Topic (service name).
        topic: &'static str,
        /// What was being done.
        stage: &'static str,
        /// iceoryx2's error.
        #[source]
        source: rig_core::Cause,
    },
    /// Publishing a sample failed (nothing was sent; the sequence number is not used up).
    #[error("ipc {domain}/{topic}: publish failed while {stage}: {source}")]
    Publish {
        /// Domain.
        domain: String,
        /// Topic.
        topic: &'static str,
        /// `"loan"`, `"send"` or `"update connections"`.
        stage: &'static str,
        /// iceoryx2's error.
        #[source]
        source: rig_core::Cause,
    },
    /// Receiving a sample failed.
    #[error("ipc {domain}/{topic}: receive failed: {source}")]
    Receive {
        /// Domain.
        domain: String,
        /// Topic.
        topic: &'static str,
        /// iceoryx2's error.
        #[source]
        source: rig_core::Cause,
    },
    /// Waiting for a sample failed (`ppoll` or draining the listener).
    #[error("ipc {domain}/{topic}: wait failed while {stage}: {source}")]
    Wait {
        /// Domain (empty for a plain file descriptor in [`wait_any`]).
        domain: String,
        /// Topic (empty for a plain file descriptor).
        topic: &'static str,
        /// `"ppoll"` or `"draining the listener"`.
        stage: &'static str,
        /// The operating system's or iceoryx2's error.
        #[source]
        source: rig_core::Cause,
    },
    /// [`wait_any`] was given a file descriptor that is not open.
    #[error("ipc: wait on descriptor {fd} (object {index}) that is not open")]
    NotOpen {
        /// The descriptor.
        fd: i32,
        /// Its position among the waited-on objects.
        index: usize,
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
    #[error(
        "ipc {domain}: lock-step participants not connected within {timeout:?}: \
         {readers} request readers and {writers} done writers of {participants} participants"
    )]
    LockstepNotConnected {
        /// Domain.
        domain: String,
        /// The timeout that passed.
        timeout: Duration,
        /// Request readers connected (summed over the phases' topics).
        readers: usize,
        /// Done writers connected.
        writers: usize,
        /// Participants expected.
        participants: usize,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::domain::domain_config;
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
