//! One error type per fallible operation: validating a config, opening a port, loaning,
//! sending, receiving. Each names what it was working on and carries a [`Domain`].

use std::time::Duration;

use tessera_core::{Domain, ErrorDomain};
use tessera_message::EncodeError;

/// A boxed iceoryx2 error (they are small `Copy` enums; boxing keeps our enums small and
/// is only paid on failure).
pub type Source = Box<dyn std::error::Error + Send + Sync + 'static>;

/// A [`crate::TransportConfig`] field is invalid.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransportConfigError {
    /// The pipeline name is empty, longer than 48 bytes, or not `[A-Za-z0-9_-]`.
    #[error("service {0:?} must be 1 to 48 characters of [A-Za-z0-9_-]")]
    Service(String),
    /// A count or duration that must be positive is 0.
    #[error("{field} must be positive")]
    Zero {
        /// The field.
        field: &'static str,
    },
    /// `max_slice_len` cannot hold even one section.
    #[error("max_slice_len {max_slice_len} is smaller than one 64-byte section")]
    SliceTooSmall {
        /// The value given.
        max_slice_len: usize,
    },
    /// `acks.unacked_bytes` cannot hold one scene of `max_slice_len` payload bytes.
    #[error(
        "acks.unacked_bytes {unacked_bytes} cannot hold one largest scene ({need} bytes: max_slice_len + header)"
    )]
    UnackedTooSmall {
        /// The value given.
        unacked_bytes: usize,
        /// Bytes of the largest scene with its header.
        need: usize,
    },
}

impl ErrorDomain for TransportConfigError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

/// Opening a publisher or subscriber failed.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The config is invalid.
    #[error("transport config: {0}")]
    Config(#[from] TransportConfigError),
    /// An iceoryx2 step failed: creating the node, opening a service (for example because
    /// a running process opened it with other options: `IncompatibleTypes`,
    /// `DoesNotSupportRequestedAmountOfPublishers`, `IncompatibleOverflowBehavior`), or
    /// creating a port (all publisher or subscriber slots taken).
    #[error("opening service {service:?}: {step} failed: {source}")]
    Iceoryx {
        /// The iceoryx2 service name.
        service: String,
        /// What was being done (`"node"`, `"publish-subscribe service"`, `"listener"` ...).
        step: &'static str,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// Every subscriber slot of the service is taken (iceoryx2
    /// `ExceedsMaxSupportedSubscribers`): another aggregator already subscribes to this
    /// pipeline. Stop it, or give this one another service name.
    #[error(
        "service {service:?} already has its {max_subscribers} subscriber(s): another aggregator is \
         subscribed to it (a pipeline has at most {max_subscribers}); stop that aggregator, or run this \
         one with another --service"
    )]
    SubscribersTaken {
        /// The iceoryx2 service name.
        service: String,
        /// The service's subscriber limit (`max_subscribers`).
        max_subscribers: usize,
    },
    /// This process may not use iceoryx2's files (iceoryx2 reports
    /// `NodeCreationFailure::InternalError` or `InsufficientPermissions`): they belong to
    /// another user, or are not readable, writable and searchable by this one.
    #[error(
        "opening service {service:?}: no permission to use iceoryx2's shared-memory files: {path} is \
         not accessible to this user ({problem}); run every process of the pipeline as the user (or a \
         member of the group) that owns {path}, or, if no iceoryx2 process runs, remove it so that it \
         is created again"
    )]
    PermissionDenied {
        /// The iceoryx2 service name.
        service: String,
        /// The first directory found inaccessible (the iceoryx2 root, its node or service
        /// directory, or the shared-memory directory), or the iceoryx2 root when iceoryx2
        /// itself reported insufficient permissions.
        path: String,
        /// What the access check found (`Permission denied (os error 13)`), or iceoryx2's
        /// own verdict.
        problem: String,
    },
}

impl ErrorDomain for OpenError {
    fn domain(&self) -> Domain {
        match self {
            OpenError::Config(_) => Domain::User,
            // A peer holds the service, or the shared memory is not this user's: like any other
            // shared-memory or file-system failure (an I/O `EACCES` is external too).
            OpenError::Iceoryx { .. }
            | OpenError::SubscribersTaken { .. }
            | OpenError::PermissionDenied { .. } => Domain::External,
        }
    }
}

/// Loaning a sample for a scene failed.
#[derive(Debug, thiserror::Error)]
pub enum LoanError {
    /// The metadata cannot be encoded (an invalid model version).
    #[error("scene {scene_id}: {source}")]
    Encode {
        /// The scene.
        scene_id: u64,
        /// Why.
        #[source]
        source: EncodeError,
    },
    /// The scene's payload is larger than the configured `max_slice_len`.
    #[error("scene {scene_id} needs {need} payload bytes, more than max_slice_len = {max_slice_len}")]
    TooLarge {
        /// The scene.
        scene_id: u64,
        /// Bytes the scene's dimensions need.
        need: usize,
        /// The configured limit.
        max_slice_len: usize,
    },
    /// All loans are taken: the caller holds too many unsent scenes (at most 2).
    #[error("scene {scene_id}: every loan of this publisher is taken (send or drop a scene first)")]
    ExceedsMaxLoans {
        /// The scene.
        scene_id: u64,
    },
    /// An already-encoded message ([`crate::LoanedBytes::finish`]) does not decode: it is
    /// refused before it is sent.
    #[error(transparent)]
    Invalid(#[from] tessera_message::DecodeError),
    /// Shared memory is exhausted or iceoryx2 failed internally.
    #[error("scene {scene_id}: shared-memory loan failed: {source}")]
    SharedMemory {
        /// The scene.
        scene_id: u64,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
}

impl ErrorDomain for LoanError {
    fn domain(&self) -> Domain {
        match self {
            LoanError::Encode { .. }
            | LoanError::Invalid(_)
            | LoanError::TooLarge { .. }
            | LoanError::ExceedsMaxLoans { .. } => Domain::User,
            LoanError::SharedMemory { .. } => Domain::External,
        }
    }
}

/// Sending a scene failed: it did not reach every subscriber. Never silent.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    /// No subscriber connected (and confirmed it) within the publish timeout; the scene was
    /// not sent.
    #[error("scene {scene_id} (sequence {sequence}): no subscriber connected within {waited:?}")]
    NoSubscriber {
        /// The scene.
        scene_id: u64,
        /// The sequence number it was given.
        sequence: u64,
        /// How long the publisher waited.
        waited: Duration,
    },
    /// A subscriber's buffer stayed full for the whole publish timeout (a stalled or killed
    /// aggregator). Dead nodes were cleaned up, so the next send does not wait on a dead one.
    #[error(
        "scene {scene_id} (sequence {sequence}): subscriber buffer full for {waited:?}, scene not delivered"
    )]
    Timeout {
        /// The scene.
        scene_id: u64,
        /// The sequence number it was given.
        sequence: u64,
        /// How long the send waited.
        waited: Duration,
    },
    /// The scene reached fewer subscribers than the service has (a subscriber that has not
    /// connected yet, or one that disappeared during the send).
    #[error(
        "scene {scene_id} (sequence {sequence}): delivered to {delivered} of {subscribers} subscriber(s)"
    )]
    NotDelivered {
        /// The scene.
        scene_id: u64,
        /// The sequence number it was given.
        sequence: u64,
        /// Subscribers that received it.
        delivered: usize,
        /// Subscribers of the service at the time of the send.
        subscribers: usize,
    },
    /// iceoryx2 failed (a corrupted connection, an internal error).
    #[error("scene {scene_id} (sequence {sequence}): send failed: {source}")]
    Iceoryx {
        /// The scene.
        scene_id: u64,
        /// The sequence number it was given.
        sequence: u64,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// With acknowledgements on: the buffer of unacknowledged scenes stayed full for the
    /// whole `acks.timeout_ms` (no aggregator committed them); the scene was not sent.
    #[error(
        "scene {scene_id}: {unacked} scenes ({bytes} bytes, limit {limit}) stayed unacknowledged for          {waited:?}; first: {first}"
    )]
    BufferFull {
        /// The scene.
        scene_id: u64,
        /// Scenes in the buffer.
        unacked: usize,
        /// Their bytes.
        bytes: usize,
        /// `acks.unacked_bytes`.
        limit: usize,
        /// How long the send waited.
        waited: Duration,
        /// The oldest unacknowledged scenes.
        first: String,
    },
    /// Resending a buffered scene could not loan a sample.
    #[error("resending a buffered scene: {0}")]
    Resend(#[from] LoanError),
    /// A buffered scene kept by reference could not be produced again for a resend (its log
    /// changed, or could not be read): it is not sent as something else.
    #[error("resending scene {scene_id}: {source}")]
    Reproduce {
        /// The scene.
        scene_id: u64,
        /// Why.
        #[source]
        source: crate::resend::ReproduceError,
    },
}

/// [`crate::ScenePublisher::wait_acked`] failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AckError {
    /// Acknowledgements are off for this publisher (`acks.enabled = false`): nothing can be
    /// waited for.
    #[error("acknowledgements are off for this publisher (acks.enabled = false)")]
    Disabled,
    /// Scenes stayed unacknowledged for the whole timeout (no aggregator committed them:
    /// none running, or it keeps failing), or some were refused.
    #[error(
        "{unacked} scene(s) unacknowledged after {waited:?}{}{}",
        list(", first", first_unacked), refused_text(*refused, first_refused)
    )]
    Incomplete {
        /// Scenes not acknowledged.
        unacked: usize,
        /// The oldest of them (up to 10).
        first_unacked: Vec<crate::SceneRef>,
        /// Scenes refused by the aggregator (a conflict, the scorer).
        refused: u64,
        /// The first of them (up to 10).
        first_refused: Vec<crate::SceneRef>,
        /// How long it waited.
        waited: Duration,
    },
    /// A scene kept by reference had to be resent and could not be produced again (its log
    /// changed, or could not be read): it stays unacknowledged.
    #[error("resending scene {scene_id}: {source}")]
    Reproduce {
        /// The scene.
        scene_id: u64,
        /// Why.
        #[source]
        source: crate::resend::ReproduceError,
    },
}

fn list(what: &str, scenes: &[crate::SceneRef]) -> String {
    if scenes.is_empty() {
        return String::new();
    }
    let names: Vec<String> = scenes.iter().map(|s| s.to_string()).collect();
    format!("{what}: {}", names.join(", "))
}

fn refused_text(refused: u64, first: &[crate::SceneRef]) -> String {
    match refused {
        0 => String::new(),
        n => format!("; {n} refused by the aggregator (a conflict or the scorer){}", list(", first", first)),
    }
}

impl ErrorDomain for AckError {
    fn domain(&self) -> Domain {
        match self {
            AckError::Disabled => Domain::User,
            AckError::Incomplete { .. } => Domain::External,
            AckError::Reproduce { source, .. } => source.domain(),
        }
    }
}

impl ErrorDomain for SendError {
    fn domain(&self) -> Domain {
        match self {
            SendError::Reproduce { source, .. } => source.domain(),
            _ => Domain::External,
        }
    }
}

/// The subscriber's receive loop failed (a failure of the transport itself; a bad
/// *message* is not an error of the loop but a [`crate::SceneEvent::Rejected`]).
#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    /// Setting up or running the WaitSet failed.
    #[error("service {service:?}: waitset: {source}")]
    WaitSet {
        /// The iceoryx2 service name.
        service: String,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// Receiving from the subscriber port failed.
    #[error("service {service:?}: receive failed: {source}")]
    Receive {
        /// The iceoryx2 service name.
        service: String,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
}

impl ErrorDomain for ReceiveError {
    fn domain(&self) -> Domain {
        Domain::External
    }
}
