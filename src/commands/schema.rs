//! `tessera schema`: print the specs of `schemas/`.

use std::io::Write;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use tessera_schema::Table;

/// Print the schema of a table Tessera reads or writes (all tables without an argument).
#[derive(Debug, Args)]
pub struct SchemaArgs {
    /// Table name: scenes, regions, detections, labels, ledger, batches, manifest.
    table: Option<String>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = SchemaFormat::Markdown)]
    format: SchemaFormat,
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

fn text(table: Table, format: SchemaFormat) -> String {
    match format {
        SchemaFormat::Markdown => table.spec().to_markdown(),
        SchemaFormat::Json => table.spec_json().to_owned(),
        SchemaFormat::Arrow => format!("{:#?}\n", table.schema()),
    }
}

/// Runs `tessera schema`.
pub fn run(args: SchemaArgs) -> Result<()> {
    let tables: Vec<Table> = match args.table.as_deref() {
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
        let text = text(t, args.format);
        match writeln!(out, "{text}") {
            // A closed pipe (`tessera schema | head`) is the reader's choice, not an error.
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => return Ok(()),
            other => other.context("writing to stdout")?,
        }
    }
    Ok(())
}
