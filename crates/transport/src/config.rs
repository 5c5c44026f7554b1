//! The one place the iceoryx2 service options come from.
//!
//! iceoryx2 treats the options of `open_or_create` as *requirements* when the service exists
//! and as the *settings* when the call creates it, and an opener that passes no options opens
//! any service silently. Whoever comes first therefore decides, and a process with other
//! options fails later (or, worse, a service created with iceoryx2's defaults — safe overflow
//! on — loses scenes silently). So every Tessera process derives its options from a
//! [`TransportConfig`] through [`TransportConfig::service_options`], and the Python worker
//! mirrors both (`python/tessera_worker/config.py`, checked against this file by the tests).
//! `schemas/transport.md` specifies all of it for publishers in any language (its constants,
//! `transport` in `schemas/prediction-message.json`, are checked against this file too).

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::error::TransportConfigError;

/// What a publisher does when the subscriber's buffer is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Overflow {
    /// Wait (up to [`TransportConfig::publish_timeout_ms`]) until the subscriber frees a slot;
    /// a slow aggregator slows the workers down and no scene is lost. iceoryx2 safe overflow off.
    #[default]
    Backpressure,
    /// Overwrite the oldest unread scene (iceoryx2 safe overflow on). The subscriber's
    /// sequence tracking reports every scene lost this way as a gap. Only on explicit request.
    DropOldest,
}

/// How every Tessera process opens the prediction transport. All fields have defaults
/// (`{}` is a valid config); unknown fields are refused.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TransportConfig {
    /// Pipeline name, default `"tessera"`: the iceoryx2 file prefix is `"<service>_"` and
    /// the services are named `"<service>/predictions"`, so pipelines on one host do not
    /// collide. 1 to 48 characters of `[A-Za-z0-9_-]`.
    pub service: String,
    /// Workers that may publish at once, default 16.
    pub max_publishers: usize,
    /// Subscribers (aggregators) at once, default 1. Keep 1: a Python worker resends a
    /// scene that did not reach every subscriber, which duplicates it at the ones it reached.
    pub max_subscribers: usize,
    /// Scenes queued per subscriber before publishers wait, default 8.
    pub subscriber_buffer: usize,
    /// Received scenes a subscriber may hold at once (being scored on other threads),
    /// default 8 (iceoryx2 `subscriber_max_borrowed_samples`).
    pub max_in_flight: usize,
    /// Largest payload in bytes, default 1 MiB: the standard scene (3 × 200 × 200 anchors,
    /// 150 detections, K = 6, 128-d embedding) is 489,536 bytes. Each publisher preallocates
    /// about `max_subscribers × (subscriber_buffer + max_in_flight) + 2` slots of this size.
    pub max_slice_len: usize,
    /// Full-buffer behaviour, default [`Overflow::Backpressure`].
    pub overflow: Overflow,
    /// Longest a send waits for a full subscriber buffer or for a first subscriber, in
    /// milliseconds, default 30,000. Then the send fails with a typed error.
    pub publish_timeout_ms: u64,
    /// Subscriber tick in milliseconds, default 500: dead-node cleanup, reconnection, and an
    /// idle event for the caller.
    pub tick_ms: u64,
    // ---- commit acknowledgements (h-acks): begin ----
    /// Commit acknowledgements (`schemas/transport.md`, "Acknowledgements"): off by default
    /// in the library; the `tessera` commands turn them on (`--no-acks` turns them off).
    pub acks: AckConfig,
    // ---- commit acknowledgements (h-acks): end ----
}

// ---- commit acknowledgements (h-acks): begin ----
/// How acknowledgements of durable commits flow back from the aggregator to the workers.
/// All fields have defaults; unknown fields are refused.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AckConfig {
    /// Whether this process takes part: an aggregator publishes acknowledgements after every
    /// durable commit; a publisher keeps every scene until it is acknowledged, resends it
    /// when an aggregator (re)appears, and [`crate::ScenePublisher::wait_acked`] waits for
    /// them. Default `false` in the library.
    pub enabled: bool,
    /// A publisher's buffer of scenes sent but not acknowledged, in the bytes it holds
    /// ([`crate::UNACKED_ENTRY_BYTES`] per scene, plus the payload of each scene kept as a copy:
    /// see [`crate::resend`]), default 512 MiB (about 1,090 copied standard scenes). When it
    /// is full, sending waits for acknowledgements (back-pressure, never loss); past half of
    /// it the publisher asks the aggregator to commit early.
    pub unacked_bytes: usize,
    /// A scene still unacknowledged this long after its last send is sent again (an
    /// acknowledgement lost to the ack service's overflow), in milliseconds, default 60,000.
    /// A new aggregator instance triggers a resend of everything at once.
    pub resend_ms: u64,
    /// Longest a publisher waits for room in its buffer, and `wait_acked`'s default, in
    /// milliseconds, default 120,000.
    pub timeout_ms: u64,
    /// Acknowledgement messages queued per worker, default 16; the oldest is overwritten
    /// when a worker does not read them (safe overflow on: the aggregator never waits).
    pub buffer: usize,
}

impl Default for AckConfig {
    fn default() -> Self {
        Self { enabled: false, unacked_bytes: 512 << 20, resend_ms: 60_000, timeout_ms: 120_000, buffer: 16 }
    }
}

impl AckConfig {
    /// [`Self::timeout_ms`] as a duration.
    pub fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }

    /// [`Self::resend_ms`] as a duration.
    pub fn resend_interval(&self) -> Duration {
        Duration::from_millis(self.resend_ms)
    }
}

/// Entries of one acknowledgement message at most (more are split over several messages).
pub const ACK_MAX_ENTRIES: usize = 1024;
/// Bytes of an acknowledgement message's header.
pub const ACK_HEADER_LEN: usize = 32;
/// Bytes of one acknowledgement entry.
pub const ACK_ENTRY_LEN: usize = 40;
// ---- commit acknowledgements (h-acks): end ----

impl Default for TransportConfig {
    fn default() -> Self {
        Self {
            service: "tessera".into(),
            max_publishers: 16,
            max_subscribers: 1,
            subscriber_buffer: 8,
            max_in_flight: 8,
            max_slice_len: 1 << 20,
            overflow: Overflow::Backpressure,
            publish_timeout_ms: 30_000,
            tick_ms: 500,
            acks: AckConfig::default(),
        }
    }
}

/// Event ids on the event service (all ≤ iceoryx2's default `event_id_max_value`, 255).
pub mod event_ids {
    /// A publisher sent a scene.
    pub const SENT: usize = 1;
    /// A publisher (its notifier) was created: subscribers connect to it at once.
    pub const PUBLISHER_CREATED: usize = 2;
    /// A publisher was dropped.
    pub const PUBLISHER_DROPPED: usize = 3;
    /// A publisher died (reported once some process ran the dead-node cleanup).
    pub const PUBLISHER_DEAD: usize = 4;
    /// On the `connected` service: a subscriber has just updated its connections, so every
    /// publisher registered before that is connected to it.
    pub const CONNECTED: usize = 1;
    // ---- commit acknowledgements (h-acks) ----
    /// A publisher waits for acknowledgements (its buffer is half full, or it is finishing):
    /// the aggregator commits what it holds now instead of at the next roll.
    pub const COMMIT_REQUESTED: usize = 5;
}

/// The exact iceoryx2 options every process passes, derived from a [`TransportConfig`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ServiceOptions {
    /// `global.prefix` of the iceoryx2 config.
    pub prefix: String,
    /// Name of the publish-subscribe and of the event service.
    pub service_name: String,
    /// Name of the event service on which subscribers confirm their connections
    /// (subscribers notify, publishers listen).
    pub connected_service_name: String,
    /// User-header type name.
    pub header_type_name: &'static str,
    /// Payload alignment (64: every section is cache-line aligned and read in place).
    pub payload_alignment: usize,
    /// `max_publishers`.
    pub max_publishers: usize,
    /// `max_subscribers`.
    pub max_subscribers: usize,
    /// `subscriber_max_buffer_size`.
    pub subscriber_max_buffer_size: usize,
    /// `subscriber_max_borrowed_samples`.
    pub subscriber_max_borrowed_samples: usize,
    /// `history_size` (0: a late subscriber does not get old scenes).
    pub history_size: usize,
    /// `enable_safe_overflow`.
    pub enable_safe_overflow: bool,
    /// `max_nodes` of both services.
    pub max_nodes: usize,
    /// Event `max_notifiers` (one per publisher).
    pub max_notifiers: usize,
    /// Event `max_listeners` (one per subscriber).
    pub max_listeners: usize,
    /// Event ids: sent, publisher created, dropped, dead.
    pub event_ids: [usize; 4],
    /// Publisher `initial_max_slice_len` (allocation strategy static).
    pub max_slice_len: usize,
    /// Publisher `max_loaned_samples`.
    pub max_loaned_samples: usize,
    // ---- commit acknowledgements (h-acks): begin ----
    /// Name of the acknowledgement publish-subscribe service (the aggregator publishes,
    /// workers subscribe; payload `[u8]`, no user header).
    pub ack_service_name: String,
    /// Its `max_publishers` (one per aggregator: `max_subscribers`).
    pub ack_max_publishers: usize,
    /// Its `max_subscribers` (one per worker: `max_publishers`).
    pub ack_max_subscribers: usize,
    /// Its `subscriber_max_buffer_size` ([`AckConfig::buffer`]).
    pub ack_subscriber_max_buffer_size: usize,
    /// Its `subscriber_max_borrowed_samples`.
    pub ack_subscriber_max_borrowed_samples: usize,
    /// Its `history_size` (0).
    pub ack_history_size: usize,
    /// Its `enable_safe_overflow` (true: the aggregator never waits for a worker).
    pub ack_enable_safe_overflow: bool,
    /// Its publisher's `initial_max_slice_len` (header + [`ACK_MAX_ENTRIES`] entries).
    pub ack_max_slice_len: usize,
    // ---- commit acknowledgements (h-acks): end ----
}

impl TransportConfig {
    /// [`Self::publish_timeout_ms`] as a duration.
    pub fn publish_timeout(&self) -> Duration {
        Duration::from_millis(self.publish_timeout_ms)
    }

    /// [`Self::tick_ms`] as a duration.
    pub fn tick(&self) -> Duration {
        Duration::from_millis(self.tick_ms)
    }

    /// A config for pipeline `service` with every other field at its default.
    pub fn for_service(service: impl Into<String>) -> Self {
        Self { service: service.into(), ..Self::default() }
    }

    /// Checks every field; each open calls it. The first of [`Self::problems`].
    pub fn validate(&self) -> Result<(), TransportConfigError> {
        match self.problems().into_iter().next() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Every problem of this config, in field order (empty when it is valid), so that a
    /// config file's check can report them all at once.
    pub fn problems(&self) -> Vec<TransportConfigError> {
        let mut problems = Vec::new();
        let s = &self.service;
        let ok = (1..=48).contains(&s.len())
            && s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !ok {
            problems.push(TransportConfigError::Service(s.clone()));
        }
        let counts = [
            ("max_publishers", self.max_publishers as u64),
            ("max_subscribers", self.max_subscribers as u64),
            ("subscriber_buffer", self.subscriber_buffer as u64),
            ("max_in_flight", self.max_in_flight as u64),
            ("publish_timeout_ms", self.publish_timeout_ms),
            ("tick_ms", self.tick_ms),
            ("acks.resend_ms", self.acks.resend_ms),
            ("acks.timeout_ms", self.acks.timeout_ms),
            ("acks.buffer", self.acks.buffer as u64),
        ];
        for (field, _) in counts.iter().filter(|(_, v)| *v == 0) {
            problems.push(TransportConfigError::Zero { field });
        }
        if self.max_slice_len < tessera_message::SECTION_ALIGN {
            problems.push(TransportConfigError::SliceTooSmall { max_slice_len: self.max_slice_len });
        }
        let one = self.max_slice_len + tessera_message::HEADER_SIZE;
        if self.acks.unacked_bytes < one {
            problems.push(TransportConfigError::UnackedTooSmall {
                unacked_bytes: self.acks.unacked_bytes,
                need: one,
            });
        }
        problems
    }

    /// The iceoryx2 options this config stands for.
    pub fn service_options(&self) -> ServiceOptions {
        use event_ids::*;
        ServiceOptions {
            prefix: format!("{}_", self.service),
            service_name: format!("{}/predictions", self.service),
            connected_service_name: format!("{}/predictions/connected", self.service),
            header_type_name: tessera_message::HEADER_TYPE_NAME,
            payload_alignment: tessera_message::SECTION_ALIGN,
            max_publishers: self.max_publishers,
            max_subscribers: self.max_subscribers,
            subscriber_max_buffer_size: self.subscriber_buffer,
            subscriber_max_borrowed_samples: self.max_in_flight,
            history_size: 0,
            enable_safe_overflow: self.overflow == Overflow::DropOldest,
            max_nodes: self.max_publishers + self.max_subscribers + 2,
            max_notifiers: self.max_publishers,
            max_listeners: self.max_subscribers,
            event_ids: [SENT, PUBLISHER_CREATED, PUBLISHER_DROPPED, PUBLISHER_DEAD],
            max_slice_len: self.max_slice_len,
            max_loaned_samples: 2,
            ack_service_name: format!("{}/predictions/acks", self.service),
            ack_max_publishers: self.max_subscribers,
            ack_max_subscribers: self.max_publishers,
            ack_subscriber_max_buffer_size: self.acks.buffer,
            ack_subscriber_max_borrowed_samples: 2,
            ack_history_size: 0,
            ack_enable_safe_overflow: true,
            ack_max_slice_len: ACK_HEADER_LEN + ACK_MAX_ENTRIES * ACK_ENTRY_LEN,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_fit_the_standard_scene() {
        let c = TransportConfig::default();
        c.validate().unwrap();
        let need = tessera_message::Layout::of(&tessera_message::SceneDims::STANDARD).payload_len;
        assert_eq!(need, 489_536);
        assert!(c.max_slice_len >= 2 * need);
        assert!(!c.service_options().enable_safe_overflow);
        assert_eq!(c.service_options().service_name, "tessera/predictions");
    }

    #[test]
    fn validation_names_the_field() {
        let bad = TransportConfig { service: "a/b".into(), ..Default::default() };
        assert_eq!(bad.validate(), Err(TransportConfigError::Service("a/b".into())));
        let bad = TransportConfig { subscriber_buffer: 0, ..Default::default() };
        assert_eq!(bad.validate(), Err(TransportConfigError::Zero { field: "subscriber_buffer" }));
        let bad = TransportConfig { max_slice_len: 8, ..Default::default() };
        assert_eq!(bad.validate(), Err(TransportConfigError::SliceTooSmall { max_slice_len: 8 }));
    }

    #[test]
    fn problems_lists_every_bad_field() {
        let bad =
            TransportConfig { service: String::new(), tick_ms: 0, max_slice_len: 1, ..Default::default() };
        assert_eq!(
            bad.problems(),
            vec![
                TransportConfigError::Service(String::new()),
                TransportConfigError::Zero { field: "tick_ms" },
                TransportConfigError::SliceTooSmall { max_slice_len: 1 },
            ]
        );
    }
}
