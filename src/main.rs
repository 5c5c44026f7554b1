//! `tessera`: the command line. Glue only — every subcommand parses its arguments and calls
//! a library crate.

mod active_loop;
mod cli;
mod commands;
mod progress;

fn main() -> std::process::ExitCode {
    cli::run()
}
