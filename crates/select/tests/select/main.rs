//! Tests of the selector crate.

mod common;
mod datasets;
mod exhaustive;
mod parquet;
mod properties;
mod reserve;
mod strategies;
mod streaming;
