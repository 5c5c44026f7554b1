//! End-to-end tests of the `tessera` binary: one entry point, one module per area.
//! Regression tests are named after the issue they pin (`issue_N_...`).

mod acks;
mod aggregate_ops;
mod analytics;
mod batch_files;
mod classes;
mod config;
mod demo;
mod deploy;
mod edges;
mod follow;
mod labeltools;
mod learned;
mod metrics;
mod multi_data;
mod pipeline;
mod readme;
mod remote_batches;
mod report;
mod scene_key;
mod schema_cli;
mod sim_cli;
mod transport_protocol;
mod util;
