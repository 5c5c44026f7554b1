//! `tessera export`: hand a batch to a labeling tool (Label Studio, CVAT, Segments.ai).

use std::collections::BTreeSet;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use tessera_handoff::{Tool, cvat, files, label_studio, segments};
use tessera_store::tables::SceneMaps;

/// A labeling tool's format (`--format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Label Studio JSON tasks (one per scene, a BEV image, predictions).
    LabelStudio,
    /// CVAT: a Datumaro point-cloud dataset with `ignore` cuboids outside the regions.
    Cvat,
    /// Segments.ai point-cloud samples, one per requested region (its `bounds`).
    Segments,
}

impl Format {
    /// The tool.
    pub fn tool(self) -> Tool {
        match self {
            Format::LabelStudio => Tool::LabelStudio,
            Format::Cvat => Tool::Cvat,
            Format::Segments => Tool::Segments,
        }
    }
}

/// Write a batch as a labeling tool's tasks: the requested regions, the scene key, and the
/// model's detections inside the regions as pre-annotations (docs/labeling-tools.md).
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The batch (`<batch_id>.parquet` written by `tessera select`; a path, or an object
    /// store URI `s3://BUCKET/PREFIX/<batch_id>.parquet`).
    #[arg(long)]
    batch: PathBuf,
    /// The scored dataset(s) the batch was selected from (scene extents, detections).
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// The tool.
    #[arg(long, value_enum)]
    format: Format,
    /// Map directory (the `map` table, as `tessera sim` writes to OUT/map): Label Studio's
    /// task images then draw each scene's streets. It must cover every scene of the batch.
    /// Only for `--format label-studio` (CVAT and Segments.ai tasks carry no image).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Output directory (created; files already there with the same contents are kept), or
    /// an object store prefix (`s3://BUCKET/PREFIX`, e.g. the bucket a labeling tool's cloud
    /// storage imports from).
    #[arg(long)]
    out: PathBuf,
}

/// Runs `tessera export`.
pub fn run(args: ExportArgs) -> Result<()> {
    let (request, classes) = super::labels::request(&args.batch, &args.data)?;
    let scenes: BTreeSet<u64> = request.scenes.iter().map(|s| s.scene_id).collect();
    let detections = files::read_detections(&args.data, &request.model_version, &classes, &scenes)
        .context("reading the detections of the batch's scenes")?;
    if args.map.is_some() && args.format != Format::LabelStudio {
        anyhow::bail!(
            "--map is drawn into Label Studio's task images; {} tasks carry no image (leave --map out)",
            args.format.tool().name()
        );
    }
    let maps = match &args.map {
        Some(dir) => {
            let maps =
                SceneMaps::read_dir(dir, Some(&scenes)).context("reading the map of the batch's scenes")?;
            maps.require(scenes.iter().copied()).context("reading the map of the batch's scenes")?;
            Some(maps)
        }
        None => None,
    };
    let out = match args.format {
        Format::LabelStudio => label_studio::export(&request, &detections, maps.as_ref(), &classes),
        Format::Cvat => cvat::export(&request, &detections, &classes),
        Format::Segments => segments::export(&request, &detections, &classes),
    };
    let done = files::write_export_at(&args.out, &out)?;
    let what = format!(
        "{} regions of {} scenes of batch {}",
        request.region_count(),
        request.scenes.len(),
        request.batch_id
    );
    if done.written == 0 {
        eprintln!(
            "export: {} export of {what} is already in {} ({} files, unchanged)",
            args.format.tool().name(),
            args.out.display(),
            done.unchanged
        );
    } else {
        eprintln!(
            "export: {} export of {what}: {} files written, {} unchanged -> {}",
            args.format.tool().name(),
            done.written,
            done.unchanged,
            args.out.display()
        );
    }
    Ok(())
}
