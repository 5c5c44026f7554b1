//! `tessera`: the command line. Glue only — every subcommand parses its arguments and calls
//! a library crate.

mod args;
mod cli;
mod commands;
mod exit;
mod progress;
mod publish;

fn main() -> std::process::ExitCode {
    cli::run()
}

/// Library warnings (refused messages, lost scenes, failed connections) go to stderr.
/// `TESSERA_LOG` filters them in `tracing`'s `EnvFilter` syntax, e.g.
/// `TESSERA_LOG=tessera_transport=debug`.
///
/// `--log-format text` (the default): human lines, warnings at `warn` and above.
/// `--log-format json`: one JSON object per line (`timestamp`, `level`, `target`, `fields`
/// with `message` and the event's fields), and the default filter is `warn,tessera=info`, so
/// that the binary's own lines (an aggregator's status, its stop summary) come as events
/// too instead of plain text.
fn logging(format: cli::LogFormat) {
    let default = match format {
        cli::LogFormat::Text => "warn",
        cli::LogFormat::Json => "warn,tessera=info",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_env("TESSERA_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let fmt = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    match format {
        cli::LogFormat::Text => fmt.with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr())).init(),
        cli::LogFormat::Json => fmt.json().with_ansi(false).with_current_span(false).init(),
    }
}
