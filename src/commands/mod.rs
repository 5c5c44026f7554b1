//! One module per subcommand: argument structs and the call into the library crates.

pub mod aggregate;
pub mod config;
pub mod demo;
pub mod experiment;
pub mod export;
pub mod follow;
pub mod labels;
pub mod loop_cmd;
pub mod report;
pub mod schema;
pub mod select;
pub mod sim;
pub mod worker;
pub mod worker_model;
