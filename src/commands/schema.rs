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

/// One printable table: a score or selection table of `tessera-schema`, or the
/// partial-supervision manifest, whose spec lives with its writer in `tessera-labels`.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Listed {
    Table(Table),
    Manifest,
}

impl Listed {
    fn all() -> Vec<Listed> {
        Table::ALL.into_iter().map(Listed::Table).chain([Listed::Manifest]).collect()
    }

    fn name(self) -> &'static str {
        match self {
            Listed::Table(t) => t.name(),
            Listed::Manifest => "manifest",
        }
    }

    fn text(self, format: SchemaFormat) -> String {
        use tessera_labels::manifest;
        match (self, format) {
            (Listed::Table(t), SchemaFormat::Markdown) => t.spec().to_markdown(),
            (Listed::Table(t), SchemaFormat::Json) => t.spec_json().to_owned(),
            (Listed::Table(t), SchemaFormat::Arrow) => format!("{:#?}\n", t.schema()),
            (Listed::Manifest, SchemaFormat::Markdown) => manifest::spec().to_markdown(),
            (Listed::Manifest, SchemaFormat::Json) => manifest::SPEC_JSON.to_owned(),
            (Listed::Manifest, SchemaFormat::Arrow) => format!("{:#?}\n", manifest::schema()),
        }
    }
}

/// Runs `tessera schema`.
pub fn run(args: SchemaArgs) -> Result<()> {
    let all = Listed::all();
    let tables: Vec<Listed> = match args.table.as_deref() {
        None => all,
        Some(name) => match all.iter().find(|t| t.name() == name) {
            Some(&t) => vec![t],
            None => {
                let known: Vec<&str> = all.iter().map(|t| t.name()).collect();
                bail!("unknown table {name:?}; tables are: {}", known.join(", "));
            }
        },
    };
    let mut out = std::io::stdout().lock();
    for t in tables {
        let text = t.text(args.format);
        match writeln!(out, "{text}") {
            // A closed pipe (`tessera schema | head`) is the reader's choice, not an error.
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => return Ok(()),
            other => other.context("writing to stdout")?,
        }
    }
    Ok(())
}
