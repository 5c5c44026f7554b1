//! Tests of the labels stage: oracle vs brute force, ingest validation, true cost, the
//! ledger's atomicity and idempotence, a two-iteration loop with the selector, the manifest
//! and its Python reader.

mod common;
mod ingest;
mod ledger;
mod manifest;
mod mini_loop;
mod oracle;
