//! Argument parsing and dispatch to the library crates.

use std::io::Write;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use tessera_schema::Table;

/// Tessera decides what to label in perception-and-prediction datasets: it scores regions of
/// scenes by model uncertainty and selects budgeted labeling batches (Segal et al., "Just
/// Label What You Need").
#[derive(Debug, Parser)]
#[command(name = "tessera", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the schema of a table Tessera reads or writes (all tables without an argument).
    Schema {
        /// Table name: scenes, regions, detections, labels, ledger, batches.
        table: Option<String>,
        /// Output format.
        #[arg(long, value_enum, default_value_t = SchemaFormat::Markdown)]
        format: SchemaFormat,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum SchemaFormat {
    /// Human-readable field tables with units.
    Markdown,
    /// The machine-readable spec, as in `schemas/tables/`.
    Json,
    /// The Arrow schema the Rust side writes.
    Arrow,
}

/// Parses the command line, runs it, and turns errors into a message and exit code 1.
pub fn run() -> ExitCode {
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tessera: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Schema { table, format } => schema(table.as_deref(), format),
    }
}

fn schema(table: Option<&str>, format: SchemaFormat) -> Result<()> {
    let tables = match table {
        None => Table::ALL.to_vec(),
        Some(name) => match Table::from_name(name) {
            Some(t) => vec![t],
            None => {
                let known: Vec<&str> = Table::ALL.iter().map(|t| t.name()).collect();
                bail!("unknown table {name:?}; tables are: {}", known.join(", "));
            }
        },
    };
    let mut out = std::io::stdout().lock();
    for t in tables {
        let text = match format {
            SchemaFormat::Markdown => t.spec().to_markdown(),
            SchemaFormat::Json => t.spec_json().to_owned(),
            SchemaFormat::Arrow => format!("{:#?}\n", t.schema()),
        };
        match writeln!(out, "{text}") {
            // A closed pipe (`tessera schema | head`) is the reader's choice, not an error.
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => return Ok(()),
            other => other.context("writing to stdout")?,
        }
    }
    Ok(())
}
