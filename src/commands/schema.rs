//! `tessera schema`: print the specs of `schemas/`.

use std::io::Write;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use tessera_schema::{Table, TableSpec};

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

/// One printable table: the score and selection tables of `tessera-schema`, and the
/// partial-supervision manifest, whose spec lives with its writer in `tessera-labels`.
struct Listed {
    name: &'static str,
    spec: &'static TableSpec,
    json: &'static str,
    /// The Arrow schema, pretty-printed.
    arrow: String,
}

fn listed() -> Vec<Listed> {
    let mut all: Vec<Listed> = Table::ALL
        .iter()
        .map(|&t| Listed {
            name: t.name(),
            spec: t.spec(),
            json: t.spec_json(),
            arrow: format!("{:#?}", t.schema()),
        })
        .collect();
    use tessera_labels::manifest;
    all.push(Listed {
        name: "manifest",
        spec: manifest::spec(),
        json: manifest::SPEC_JSON,
        arrow: format!("{:#?}", manifest::schema()),
    });
    all
}

/// Runs `tessera schema`.
pub fn run(args: SchemaArgs) -> Result<()> {
    let mut tables = listed();
    if let Some(name) = args.table.as_deref() {
        if !tables.iter().any(|t| t.name == name) {
            let known: Vec<&str> = tables.iter().map(|t| t.name).collect();
            bail!("unknown table {name:?}; tables are: {}", known.join(", "));
        }
        tables.retain(|t| t.name == name);
    }
    let mut out = std::io::stdout().lock();
    for t in tables {
        let text = match args.format {
            SchemaFormat::Markdown => t.spec.to_markdown(),
            SchemaFormat::Json => t.json.to_owned(),
            SchemaFormat::Arrow => t.arrow + "\n",
        };
        match writeln!(out, "{text}") {
            // A closed pipe (`tessera schema | head`) is the reader's choice, not an error.
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => return Ok(()),
            other => other.context("writing to stdout")?,
        }
    }
    Ok(())
}
