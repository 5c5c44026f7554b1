//! `tessera`: the command line. Glue only — every subcommand parses its arguments and calls
//! a library crate.

mod args;
mod cli;
mod commands;
mod exit;
mod progress;
mod publish;

fn main() -> std::process::ExitCode {
    logging();
    cli::run()
}

/// Library warnings (refused messages, lost scenes, failed connections) go to stderr.
/// `TESSERA_LOG` filters them in `tracing`'s `EnvFilter` syntax (default `warn`), e.g.
/// `TESSERA_LOG=tessera_transport=debug`.
fn logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("TESSERA_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi).init();
}
