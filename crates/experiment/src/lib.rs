//! Tessera's **closed-loop experiment** (issue 17): the paper's protocol (§4, Table 1, §4.1)
//! scaled to one machine, with a model Tessera trains in the loop.
//!
//! # Design
//!
//! * **Everything real except the world.** Scenes, detections, labels (the oracle) are
//!   simulated (`tessera-sim`); the predictor is learned (`tessera-learn`) and is the only
//!   source of the uncertainty, predicted loss and embeddings that selection reads. Each
//!   iteration re-scores the pool with the current model through the simulator's message
//!   writer, `tessera_score` and `tessera_aggregate`'s Parquet dataset; selection is
//!   `tessera_select::run` on that dataset; the simulated oracle answers, the ledger records
//!   true costs (`tessera_labels`), and the model is retrained from scratch (budgeted) on the
//!   ledger's labels through the manifest ([`iteration`]).
//! * **The protocol** ([`run`](fn@run)): per seed and method, an initial set of equal cost (whole
//!   scenes for scene-level methods, a quarter of each scene's regions for region-level
//!   ones), N iterations of budget B, evaluation after each on one fixed, fully labeled
//!   test set of other scenes; then random regions at each density r with the same total
//!   budget (§4.1). The uninformative control is Fine-Grained on random mixture weights.
//! * **Paired seeds.** For a seed, every method starts from the same world and trains with
//!   the same initial weights and batch stream per iteration, so differences between methods
//!   are differences of the labels they bought.
//! * **Reported as measured** ([`report`]): Parquet rows per trained model and a Markdown page
//!   with mean ± standard deviation over seeds. Nothing asserts which method wins.

pub mod config;
pub mod iteration;
pub mod report;
pub mod run;
pub mod world;

use std::path::PathBuf;

pub use config::{ExperimentConfig, Method, TrainSettings};
pub use run::{ResultRow, run};
pub use world::{PoolOutputs, World};

/// Why the experiment failed.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A configuration value is invalid.
    #[error("experiment config {field} = {value} is invalid")]
    Config {
        /// Field.
        field: &'static str,
        /// Value.
        value: String,
    },
    /// The simulator refused its configuration.
    #[error(transparent)]
    Sim(#[from] tessera_sim::SimConfigError),
    /// Writing a simulated message failed.
    #[error(transparent)]
    Message(#[from] tessera_sim::SimMessageError),
    /// A message did not decode.
    #[error(transparent)]
    Decode(#[from] tessera_message::DecodeError),
    /// Scoring failed.
    #[error(transparent)]
    Score(#[from] tessera_score::ScoreError),
    /// The scored dataset failed.
    #[error(transparent)]
    Dataset(#[from] tessera_aggregate::DatasetError),
    /// Selection failed.
    #[error(transparent)]
    Select(#[from] tessera_select::SelectError),
    /// Reading a scored pool failed.
    #[error(transparent)]
    Read(#[from] tessera_select::ReadError),
    /// The budget is invalid.
    #[error(transparent)]
    Budget(#[from] tessera_core::cost::CostModelError),
    /// An iteration or the initial set failed (`tessera-active`).
    #[error(transparent)]
    Active(#[from] tessera_active::ActiveError),
    /// Building a request failed.
    #[error(transparent)]
    Request(#[from] tessera_labels::RequestError),
    /// The oracle failed.
    #[error(transparent)]
    Oracle(#[from] tessera_labels::OracleError),
    /// Ingesting labels failed.
    #[error(transparent)]
    Ingest(#[from] tessera_labels::IngestError),
    /// The ledger failed.
    #[error(transparent)]
    Ledger(#[from] tessera_labels::LedgerError),
    /// The initial set failed.
    #[error(transparent)]
    Initial(#[from] tessera_labels::InitialError),
    /// The manifest failed.
    #[error(transparent)]
    Manifest(#[from] tessera_labels::ManifestError),
    /// Learning failed.
    #[error(transparent)]
    Learn(#[from] tessera_learn::LearnError),
    /// Building the results table failed.
    #[error("results table: {0}")]
    Arrow(#[from] arrow_schema::ArrowError),
    /// Writing the results file failed.
    #[error("results file: {0}")]
    Parquet(#[from] parquet::errors::ParquetError),
    /// A file operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// Path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}
