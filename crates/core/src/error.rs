//! Error domains: who is to blame for an error, and therefore who should act on it.
//!
//! Every error type in Tessera implements [`ErrorDomain`]. A stage that serves many inputs
//! (the aggregator serving many workers) uses the domain to decide whether to count and skip
//! the input ([`Domain::User`] / [`Domain::External`]) or to stop ([`Domain::Internal`]).

/// Where an error comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Domain {
    /// The input or configuration given to Tessera is wrong; fix the input.
    User,
    /// A system Tessera depends on failed (disk, shared memory, a peer process).
    External,
    /// A Tessera invariant was broken: a bug.
    Internal,
}

/// Implemented by every Tessera error type.
pub trait ErrorDomain {
    /// The domain this error belongs to.
    fn domain(&self) -> Domain;
}
