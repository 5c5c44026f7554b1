//! `tessera oracle` and `tessera labels ingest`: answering a batch, and recording what came
//! back in the ledger with its true cost.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use tessera_config::Config;
use tessera_core::ClassVocabulary;
use tessera_labels::{
    EMPTY_REGIONS_KEY, GroundTruth, IngestOptions, LedgerDir, Recorded, Request, empty_regions_value,
    from_answer, oracle_answer, read_returned,
};
use tessera_schema::Table;
use tessera_select::{Needs, Pool, no_progress};
use tessera_store::tables::read_committed_batch_at;
use tessera_store::{LabelsBuilder, ParquetFile, WriteOptions};

use crate::args::load_cost_model;

/// The simulated labeling oracle: every ground-truth actor whose box has any part inside a
/// requested region (the paper's experimental protocol, run without annotators).
#[derive(Debug, Args)]
pub struct OracleArgs {
    /// The batch (`<batch_id>.parquet` written by `tessera select`; a path, or an object
    /// store URI `s3://BUCKET/PREFIX/<batch_id>.parquet`).
    #[arg(long)]
    batch: PathBuf,
    /// Ground-truth labels of the pool (a directory of `labels` Parquet files, e.g. `tessera sim`'s OUT/labels).
    #[arg(long)]
    truth: PathBuf,
    /// The scored dataset(s) the batch was selected from (for the scenes' extents): every
    /// `--data` the selection was given.
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Where to write the returned labels (Parquet, the `labels` table).
    #[arg(long)]
    out: PathBuf,
}

/// Record returned labels.
#[derive(Debug, Args)]
pub struct LabelsArgs {
    #[command(subcommand)]
    command: LabelsCommand,
}

#[derive(Debug, Subcommand)]
enum LabelsCommand {
    /// Record the labels returned for a batch in the ledger, with its true cost (actors
    /// touching several labeled regions of a scene counted once). Re-ingesting the same
    /// batch changes nothing.
    Ingest {
        /// The batch the labels answer.
        #[arg(long)]
        batch: PathBuf,
        /// The returned labels (`*.parquet` in the `labels` schema, or `*.jsonl`), or with
        /// `--format` a labeling tool's export.
        #[arg(long)]
        labels: PathBuf,
        /// Read `--labels` as this tool's export (Label Studio JSON export, CVAT's Datumaro
        /// JSON, a Segments.ai release; docs/labeling-tools.md) instead of a labels file.
        #[arg(long, value_enum)]
        format: Option<crate::commands::export::Format>,
        /// The ledger directory.
        #[arg(long)]
        ledger: PathBuf,
        /// The scored dataset(s) the batch was selected from (for the scenes' extents): every
        /// `--data` the selection was given.
        #[arg(long, required = true)]
        data: Vec<PathBuf>,
        /// Cost model (JSON; replaces `[cost]` of the configuration, whose default is 1 per
        /// actor).
        #[arg(long)]
        cost_model: Option<PathBuf>,
        /// Every requested region the file lists no label for was inspected and holds no
        /// actor. Without it, such a region must be declared empty in the file (a JSONL
        /// `{"empty": true, …}` record, or the Parquet metadata key `tessera.empty_regions`,
        /// which `tessera oracle` writes) or the file is refused.
        #[arg(long)]
        unlisted_empty: bool,
        /// How far (metres) a returned box may lie outside the region it was returned through.
        #[arg(long, default_value_t = tessera_labels::DEFAULT_REGION_MARGIN_M)]
        region_margin: f64,
    },
}

/// The request of a batch file, with scene extents from the datasets it was selected from,
/// and the datasets' class vocabulary.
pub(crate) fn request(batch: &Path, data: &[PathBuf]) -> Result<(Request, ClassVocabulary)> {
    let batch =
        read_committed_batch_at(batch).with_context(|| format!("reading batch {}", batch.display()))?;
    let needs = Needs { scores: None, embeddings: false };
    let pool =
        Pool::load_datasets(data, Some(&batch.model_version), needs, &no_progress).with_context(|| {
            let names: Vec<String> = data.iter().map(|d| d.display().to_string()).collect();
            format!("reading the dataset {}", names.join(", "))
        })?;
    Ok((Request::from_batch(&batch, |id| pool.extent_of(id))?, *pool.classes()))
}

/// Reads a labeling tool's export as the answers to `request`.
fn tool_export(
    path: &Path,
    format: crate::commands::export::Format,
    request: &Request,
    options: &IngestOptions,
) -> Result<tessera_labels::Returned> {
    use crate::commands::export::Format;
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(match format {
        Format::LabelStudio => tessera_handoff::label_studio::import(path, &text, request, options)?,
        Format::Cvat => tessera_handoff::cvat::import(path, &text, request, options)?,
        Format::Segments => tessera_handoff::segments::import(path, &text, request, options)?,
    })
}

/// Runs `tessera oracle`.
pub fn run_oracle(args: OracleArgs) -> Result<()> {
    let (request, classes) = request(&args.batch, &args.data)?;
    let ids = request.scenes.iter().map(|s| s.scene_id).collect();
    let truth = GroundTruth::read_dir(&args.truth, Some(&ids), &classes)?;
    let answer = oracle_answer(&request, &truth)?;
    let mut builder = LabelsBuilder::new(classes);
    answer.rows.iter().for_each(|r| builder.push(r));
    // The oracle answers every requested region: one it returned nothing through is empty,
    // and the file says so (`tessera labels ingest` refuses silence).
    let answered = from_answer(&answer, &request, &classes)?;
    let metadata = [(EMPTY_REGIONS_KEY.to_owned(), empty_regions_value(&answered.empty_regions))].into();
    let mut file =
        ParquetFile::create_with_metadata(Table::Labels, &args.out, WriteOptions::default(), metadata)?;
    file.write(&builder.finish()?)?;
    let committed = file.commit()?;
    eprintln!(
        "oracle: {} labels ({} distinct actors) for {} regions ({} empty) of batch {} -> {}",
        answer.rows.len(),
        answer.unique().len(),
        request.region_count(),
        answered.empty_regions.len(),
        request.batch_id,
        committed.path.display()
    );
    Ok(())
}

/// Runs `tessera labels ...` with the configuration `cfg` (`[cost]`).
pub fn run(args: LabelsArgs, cfg: &Config) -> Result<()> {
    match args.command {
        LabelsCommand::Ingest {
            batch,
            labels,
            format,
            ledger,
            data,
            cost_model,
            unlisted_empty,
            region_margin,
        } => {
            if !(region_margin.is_finite() && region_margin >= 0.0) {
                anyhow::bail!("--region-margin must be a finite number of metres >= 0, got {region_margin}");
            }
            let (request, classes) = request(&batch, &data)?;
            cfg.classes()?.agree("the configuration ([classes] names)", &classes, "the dataset")?;
            let options = IngestOptions { region_margin_m: region_margin, unlisted_empty, classes };
            let returned = match format {
                None => read_returned(&labels, &request, &options)?,
                Some(f) => tool_export(&labels, f, &request, &options)?,
            };
            for field in &returned.ignored_fields {
                eprintln!("labels: ignored unknown field {field:?} in {}", labels.display());
            }
            let cost_model = load_cost_model(cost_model.as_ref(), cfg)?;
            let (dir, cleaned) = LedgerDir::open(&ledger)?;
            let dir = dir.with_classes(classes);
            if cleaned > 0 {
                eprintln!("labels: removed {cleaned} leftovers of an interrupted ingest");
            }
            match dir.ingest(&request, &returned, &cost_model, tessera_labels::now_us())? {
                Recorded::Appended { ledger, cost, .. } => eprintln!(
                    "labels: batch {} recorded: true cost {:.2} (estimated {:.2}), {} actors returned, {} already labeled, {} of {} regions empty -> {}",
                    request.batch_id,
                    cost.total,
                    cost.estimated,
                    cost.returned_actors,
                    cost.relabeled_actors,
                    returned.empty_regions.len(),
                    request.region_count(),
                    ledger.display()
                ),
                Recorded::AlreadyIngested { ledger } => {
                    eprintln!(
                        "labels: batch {} was already ingested ({}); nothing changed",
                        request.batch_id,
                        ledger.display()
                    )
                }
            }
            Ok(())
        }
    }
}
