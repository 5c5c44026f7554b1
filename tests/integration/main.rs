//! End-to-end tests of the `tessera` binary: one entry point, one module per area.
//! Regression tests are named after the issue they pin (`issue_N_...`).

mod aggregate_ops;
mod batch_files;
mod demo;
mod edges;
mod learned;
mod multi_data;
mod pipeline;
mod readme;
mod scene_key;
mod schema_cli;
mod sim_cli;
mod transport_protocol;
mod util;
