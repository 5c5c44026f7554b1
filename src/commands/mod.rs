//! One module per subcommand: argument structs and the call into the library crates.

pub mod schema;
pub mod sim;
