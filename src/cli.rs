//! Argument parsing and dispatch to the subcommands.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::OnceLock;

use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};

use crate::commands;

/// Tessera decides what to label in perception-and-prediction datasets: it scores regions of
/// scenes by model uncertainty and selects budgeted labeling batches (Segal et al., "Just
/// Label What You Need").
#[derive(Debug, Parser)]
#[command(name = "tessera", version, about, long_about = None)]
struct Cli {
    /// The configuration file, tessera.toml (before the command: `tessera --config FILE
    /// aggregate ...`); default: the file named by TESSERA_CONFIG, else the embedded
    /// defaults. The environment (TESSERA_<SECTION>__<KEY>) overrides it and the command's
    /// flags override both; `tessera config default` prints every key.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
    /// Log lines on stderr: `text` for people, `json` for a log collector (one JSON object
    /// per line; the aggregator's status and summary lines become events too).
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
}

/// How log lines are written (`--log-format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line.
    Json,
}

static LOG_FORMAT: OnceLock<LogFormat> = OnceLock::new();

/// Whether `--log-format json` was given: then a command reports through `tracing` events
/// (with fields) what it would otherwise print as a line.
pub fn json_logs() -> bool {
    LOG_FORMAT.get() == Some(&LogFormat::Json)
}

#[derive(Debug, Subcommand)]
enum Command {
    Schema(commands::schema::SchemaArgs),
    Sim(commands::sim::SimArgs),
    Worker(commands::worker::WorkerArgs),
    Aggregate(commands::aggregate::AggregateArgs),
    Select(commands::select::SelectArgs),
    Oracle(commands::labels::OracleArgs),
    Labels(commands::labels::LabelsArgs),
    Loop(commands::loop_cmd::LoopArgs),
    Demo(commands::demo::DemoArgs),
    Experiment(commands::experiment::ExperimentArgs),
    Export(commands::export::ExportArgs),
    Report(commands::report::ReportArgs),
    Config(commands::config::ConfigArgs),
}

/// Parses the command line, runs it, and turns errors into a message and the exit code of
/// their domain ([`crate::exit`]).
pub fn run() -> ExitCode {
    let cli = Cli::parse();
    LOG_FORMAT.get_or_init(|| cli.log_format);
    crate::logging(cli.log_format);
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if json_logs() {
                tracing::error!(target: "tessera", "{}", crate::exit::message(&e));
            } else {
                eprintln!("tessera: error: {}", crate::exit::message(&e));
            }
            crate::exit::code(crate::exit::domain(&e))
        }
    }
}

/// Runs the command; those with settings first load the configuration (and fail on any
/// problem in it), the others never read it.
fn dispatch(cli: Cli) -> Result<()> {
    let settings = || crate::args::load_config(cli.config.as_deref());
    match cli.command {
        Command::Schema(args) => commands::schema::run(args),
        Command::Sim(args) => commands::sim::run(args),
        Command::Worker(args) => commands::worker::run(args, settings()?.config()),
        Command::Aggregate(args) => commands::aggregate::run(args, settings()?.config()),
        Command::Select(args) => commands::select::run(args, settings()?.config()),
        Command::Oracle(args) => commands::labels::run_oracle(args),
        Command::Labels(args) => commands::labels::run(args, settings()?.config()),
        Command::Loop(args) => commands::loop_cmd::run(args, settings()?.config()),
        Command::Demo(args) => commands::demo::run(args, &settings()?),
        Command::Experiment(args) => commands::experiment::run(args),
        Command::Export(args) => commands::export::run(args),
        Command::Report(args) => commands::report::run(args),
        Command::Config(args) => commands::config::run(args, cli.config.as_deref()),
    }
}
