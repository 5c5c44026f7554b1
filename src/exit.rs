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
//!
//! The message ([`message`]) prints each cause once: many errors put their cause's text in
//! their own message *and* expose the cause as their `source`, so printing the chain as it is
//! repeated the same text two to four times (issue 15, item 10).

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
            tessera_transport::AckError,
            tessera_transport::replay::ReplayError,
        );
        if cause.downcast_ref::<std::io::Error>().is_some() {
            return Domain::External;
        }
    }
    Domain::User
}

/// The error's chain, outermost first, joined by `": "`, leaving out every cause whose text
/// the message already holds (an error that quotes its source and also exposes it).
pub fn message(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("reading parquet f.parquet: {source}")]
    struct Quotes {
        source: std::io::Error,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("opening the dataset")]
    struct Adds {
        #[source]
        source: Quotes,
    }

    /// Issue 15, item 10: `{:#}` printed "reading parquet f.parquet: bad magic: bad magic".
    #[test]
    fn issue_15_10_each_cause_is_printed_once() {
        let io = std::io::Error::other("bad magic");
        let e = anyhow::Error::new(Adds { source: Quotes { source: io } }).context("tessera select");
        assert_eq!(
            format!("{e:#}"),
            "tessera select: opening the dataset: reading parquet f.parquet: bad magic: bad magic"
        );
        assert_eq!(message(&e), "tessera select: opening the dataset: reading parquet f.parquet: bad magic");
        // A cause with new text is kept.
        let e = anyhow::anyhow!("the disk is full").context("committing");
        assert_eq!(message(&e), "committing: the disk is full");
    }
}
