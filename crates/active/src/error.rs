//! What can stop an iteration.

use tessera_core::{CostModelError, Domain, ErrorDomain};
use tessera_labels::{IngestError, InitialError, LedgerError, OracleError, RequestError};
use tessera_select::SelectError;

/// An iteration (or the initial set) could not be selected, labeled or recorded.
#[derive(Debug, thiserror::Error)]
pub enum ActiveError {
    /// What is left of the budget is not a budget (the configured budget is negative or not
    /// finite).
    #[error(transparent)]
    Budget(#[from] CostModelError),
    /// The selector failed for the strategy.
    #[error("{strategy}: selecting")]
    Select {
        /// The strategy's name.
        strategy: &'static str,
        /// Why.
        #[source]
        source: SelectError,
    },
    /// A batch could not be turned into a labeling request (a scene missing from the pool).
    #[error(transparent)]
    Request(#[from] RequestError),
    /// The simulated oracle could not answer (a requested scene without ground truth).
    #[error(transparent)]
    Oracle(#[from] OracleError),
    /// The oracle's answer is not valid returned labels.
    #[error(transparent)]
    Ingest(#[from] IngestError),
    /// The ledger could not be read or appended to.
    #[error(transparent)]
    Ledger(#[from] LedgerError),
    /// The initial labeled set could not be drawn.
    #[error(transparent)]
    Initial(#[from] InitialError),
}

impl ErrorDomain for ActiveError {
    fn domain(&self) -> Domain {
        match self {
            ActiveError::Budget(e) => e.domain(),
            ActiveError::Select { source, .. } => source.domain(),
            ActiveError::Request(e) => e.domain(),
            ActiveError::Oracle(e) => e.domain(),
            ActiveError::Ingest(e) => e.domain(),
            ActiveError::Ledger(e) => e.domain(),
            ActiveError::Initial(e) => e.domain(),
        }
    }
}
