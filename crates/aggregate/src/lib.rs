//! `tessera aggregate`: every scene message a worker publishes, scored into the `scenes`,
//! `regions` and `detections` tables and committed as Parquet, exactly once.
//!
//! # Design
//!
//! The aggregator is a long-running service, so the design is about what survives: a crash
//! at any instant must leave a dataset that every reader can open, and a restart followed by
//! workers re-publishing must leave every scene in it exactly once.
//!
//! * **Scoring** is the pure [`tessera_score::Scorer`], run on the sample where it lies in
//!   shared memory.
//! * **Tables** ([`ScoreTablesBuilder`]) turn a scored scene into rows of the three schemas of `schemas/`.
//! * **The dataset** ([`Dataset`]) keeps rows per hive partition (`model=<v>/date=<d>`,
//!   [`tessera_store::layout::Partition`]) and rolls them into files by scene count and by age. A commit writes the
//!   three tables' files under in-progress names, makes them durable, appends a record to the
//!   **commit log** ([`CommitLog`]) — the commit point — and only then renames them into
//!   place. Opening the dataset rolls recorded commits forward and deletes unrecorded
//!   in-progress files, so readers only ever see complete files of committed scenes.
//! * **Exactly once**: the commit log is the memory of which (scene id, model version) pairs
//!   are committed; a scene that arrives again — a restarted worker re-publishing, two workers
//!   overlapping — is dropped, also across aggregator restarts. The log also holds each
//!   scene's content hash ([`content_hash`]) and accepting worker: a copy with other content
//!   is a conflict, refused and logged with both workers, so a buggy or rogue worker cannot
//!   replace what was committed.
//! * **One writer per dataset**: opening it takes `_tessera/aggregate.lock` ([`LOCK_FILE`],
//!   `flock`, holding the PID); a second aggregator is refused naming the first's PID. The
//!   OS drops the lock with the process, so a killed aggregator leaves none behind.
//! * **A committed file that went missing** stops the dataset from opening
//!   ([`DatasetError::MissingFile`] names file and commit); [`Dataset::repair`]
//!   (`tessera aggregate --repair`) forgets such commits so that their scenes can be sent
//!   again.

pub mod ack;
mod commit_log;
mod content;
mod dataset;
mod keys;
mod scored;
mod service;
mod status;
mod tables;
mod writer;

pub use commit_log::{CommitLog, CommitLogError, CommitRecord, FileRecord, Forgotten, log_path};
pub use content::content_hash;
pub use dataset::{Added, Committed, Dataset, DatasetConfig, DatasetError, LOCK_FILE, Recovery, Repaired};
pub use keys::{Content, SceneKeys};
pub use scored::{DetectionFields, Recycler, ScoredScene};
pub use service::{AggregateConfig, AggregateError, Report, StopReason, run};
pub use status::{RATE_WINDOW, RecentRate, Status};
pub use tables::{ScoreBatches, ScoreTablesBuilder};
