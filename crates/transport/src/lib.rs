//! Tessera's zero-copy transport: inference workers publish per-scene prediction messages
//! to the aggregator over iceoryx2 shared memory.
//!
//! # Design
//!
//! **The model writes into shared memory, and the aggregator scores it there.** A worker
//! loans a sample sized for the scene ([`ScenePublisher::loan`]), the model writes its anchor
//! map, detections and embeddings into it through the message crate's
//! [`tessera_message::SceneEncoder`], and [`FilledScene::send`] passes only an offset to the
//! aggregator. The aggregator's [`SceneSubscriber`] validates each message once
//! ([`tessera_message::decode`]) and hands out a [`ReceivedScene`] that still lives in shared
//! memory and is `Send`, so scoring happens on a thread pool without a copy.
//!
//! **No silent loss.** iceoryx2's default is to overwrite the oldest unread sample; Tessera
//! turns that off ([`Overflow::Backpressure`]): a slow aggregator makes workers wait, bounded
//! by [`TransportConfig::publish_timeout_ms`], after which the send fails with a typed
//! [`SendError`]. A send that reaches no subscriber, or fewer than exist, is an error too.
//! Every header carries a per-worker sequence number, and the subscriber's
//! [`SequenceTracker`] reports gaps, duplicates and restarts.
//!
//! **One way to open the service.** iceoryx2 lets the first opener of a service decide its
//! options, so every process — Rust and the Python worker (`python/tessera_worker`) — derives
//! them from [`TransportConfig::service_options`]; the tests check that Python's mirror
//! agrees.
//!
//! **Crashes are expected.** A killed worker leaves its resources behind; the subscriber
//! removes dead nodes on every tick and keeps serving the others. A publisher blocked on a
//! killed subscriber gives up after the timeout and cleans up, so the next send does not
//! wait on the dead one.
//!
//! The typestate `LoanedScene` → `FilledScene` makes "send a sample whose header was never
//! written" a compile error (see [`publisher`]).
//!
//! **Durable means acknowledged.** With [`AckConfig::enabled`], the aggregator tells every
//! worker, after each durable commit, which of its scenes are committed ([`ack`], a second,
//! lossy service); the publisher keeps every scene until then, bounded in bytes, resends
//! what a killed aggregator lost, and [`ScenePublisher::wait_acked`] waits for the last one
//! ([`acked`]). It keeps a *reference* to produce a scene again (a log record, a simulator's
//! seeded index) where the worker can, and a copy only where it cannot ([`resend`]).
//!
//! A worker that replays prediction logs instead of running a model is part of the transport
//! too ([`replay`]): it reads each record straight into its loan and knows which failures
//! skip a record, which skip the rest of a log and which stop.

pub mod ack;
pub mod acked;
mod config;
mod error;
pub mod publisher;
mod read_loan;
pub mod replay;
pub mod resend;
mod sequence;
mod service;
mod subscriber;
pub mod synthetic;
mod unacked;

pub use ack::{AckEntry, AckPublisher, AckStatus};
pub use acked::AckReport;
pub use config::{
    ACK_ENTRY_LEN, ACK_HEADER_LEN, ACK_MAX_ENTRIES, AckConfig, Overflow, ServiceOptions, TransportConfig,
    event_ids,
};
pub use error::{AckError, LoanError, OpenError, ReceiveError, SendError, Source, TransportConfigError};
pub use publisher::{FilledScene, LoanedBytes, LoanedScene, ScenePublisher, SendReport};
pub use read_loan::ReadLoanError;
pub use resend::{ReproduceError, Resend, SceneSource};
pub use sequence::{SequenceCounts, SequenceEvent, SequenceTracker};
pub use service::{Ipc, termination_requested};
pub use subscriber::{ReceivedScene, RunOutcome, SceneEvent, SceneSubscriber, SubscriberStats};
pub use unacked::{AckCounts, SceneRef, UNACKED_ENTRY_BYTES};
