//! Exit codes, routed on the failing error's [`Domain`], for schedulers and supervisors.
//!
//! | code | meaning | what to do |
//! |---|---|---|
//! | 0 | success (also: an identical rerun that had nothing to do) | — |
//! | 1 | the input or the request was refused ([`Domain::User`]) | fix the input; the same call fails the same way |
//! | 2 | the command line could not be parsed (clap) | fix the arguments |
//! | 3 | the file system, shared memory or a peer failed ([`Domain::External`]) | retrying may succeed |
//! | 70 | an internal error: a bug in Tessera ([`Domain::Internal`]) | report it |
//!
//! The domain is the first error in the chain that knows its own; errors the binary raises
//! itself about its arguments are the user's, a bare I/O error is external.

use std::process::ExitCode;

use tessera_core::{Domain, ErrorDomain};

/// The exit code of a failure of `domain`.
pub fn code(domain: Domain) -> ExitCode {
    ExitCode::from(match domain {
        Domain::User => 1,
        Domain::External => 3,
        Domain::Internal => 70,
    })
}

/// The domain of a failure: that of the outermost error in the chain that has one.
pub fn domain(e: &anyhow::Error) -> Domain {
    for cause in e.chain() {
        macro_rules! known {
            ($($t:ty),* $(,)?) => {
                $(if let Some(x) = cause.downcast_ref::<$t>() {
                    return x.domain();
                })*
            };
        }
        known!(
            tessera_active::ActiveError,
            tessera_aggregate::AggregateError,
            tessera_aggregate::DatasetError,
            tessera_core::BatchIdError,
            tessera_core::CostModelError,
            tessera_core::ExtentError,
            tessera_core::GridError,
            tessera_labels::GroundTruthError,
            tessera_labels::IngestError,
            tessera_labels::InitialError,
            tessera_labels::LedgerError,
            tessera_labels::ManifestError,
            tessera_labels::OracleError,
            tessera_labels::RequestError,
            tessera_message::LogError,
            tessera_select::SelectConfigError,
            tessera_select::SelectError,
            tessera_select::UnknownStrategy,
            tessera_sim::ExportError,
            tessera_sim::SimConfigError,
            tessera_sim::SimMessageError,
            tessera_store::StoreError,
            tessera_store::TableReadError,
            tessera_transport::TransportConfigError,
            tessera_transport::LoanError,
            tessera_transport::OpenError,
            tessera_transport::SendError,
            tessera_transport::replay::ReplayError,
        );
        if cause.downcast_ref::<std::io::Error>().is_some() {
            return Domain::External;
        }
    }
    Domain::User
}
