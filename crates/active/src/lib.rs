//! Tessera's active-learning loop: one iteration of the paper's Algorithm 1 for a strategy —
//! select under the budget, answer with the simulated oracle, learn the true cost, record it
//! in the ledger, top up with what the true cost left — and the top-up rule itself.
//!
//! # Design
//!
//! **The ledger is the loop's memory.** What an iteration has spent, and so what is left to
//! top up, is read from the ledger ([`IterationSpent::of`] on a
//! [`tessera_labels::LedgerState`]), never kept in a counter of its own: true costs where
//! labels returned, estimates where they are still out. `tessera select --continue`
//! (annotators' labels, returned days later) and `tessera loop` / `tessera demo` (the
//! simulated oracle, answering at once) apply the same rule, [`IterationSpent::remaining`]:
//! a top-up is worth selecting while at least `min(min_cost, 1)` of the budget is left.
//!
//! **A library, not the binary.** [`run_iteration`] and [`label_initial_set`] are the
//! paper's loop over the selector ([`tessera_select::run`]) and the labels crate (oracle,
//! ingest, ledger); the binary only parses arguments, prints and runs the retraining
//! command. Errors are typed ([`ActiveError`]), each keeping the domain of its cause.

mod error;
mod iteration;
mod spent;

pub use error::ActiveError;
pub use iteration::{IterationReport, LoopContext, MAX_PARTS, label_initial_set, run_iteration};
pub use spent::IterationSpent;
