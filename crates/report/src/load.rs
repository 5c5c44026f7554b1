//! The loading edge: reads the dataset, the ledgers (with their returned labels and batch
//! summaries), the ground truth and an experiment's results into a [`ReportInput`](crate::ReportInput).

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, UInt32Type, UInt64Type};
use arrow_array::{Array, RecordBatch};
use tessera_core::{ClassVocabulary, Grid, RotatedBox};
use tessera_labels::GroundTruth;
use tessera_schema::Table;
use tessera_select::{Criterion, Needs, Pool, Summary, no_progress};
use tessera_store::tables::SceneMaps;
use tessera_store::tables::ledger::{LABELS_SUBDIR, read_ledger_dir};
use tessera_store::{LabelRow, layout, read_parquet, read_rows};

use crate::input::{DetectionRow, ExperimentRow, SceneInput, StrategyInput};

/// Why the report's inputs could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The score tables could not be read.
    #[error("reading the dataset: {0}")]
    Pool(#[from] tessera_select::ReadError),
    /// A table file could not be read or decoded.
    #[error(transparent)]
    Table(#[from] tessera_store::TableReadError),
    /// A `--ledger` directory does not exist.
    #[error("ledger directory {0} does not exist")]
    MissingLedger(PathBuf),
    /// A ledger holds no labeled region: there is nothing to report about it.
    #[error("ledger {0} holds no labeled region (no committed batch-*.parquet)")]
    EmptyLedger(PathBuf),
    /// A ledger row has no true cost: its labels never came back, so spend per cost is
    /// undefined.
    #[error("ledger {path}: batch {batch} has no true cost (labels not returned)")]
    NoTrueCost {
        /// The ledger.
        path: PathBuf,
        /// The batch.
        batch: String,
    },
    /// A ledger names a scene the dataset does not have.
    #[error("ledger {path}: scene {scene} is not in the dataset")]
    UnknownScene {
        /// The ledger.
        path: PathBuf,
        /// The scene.
        scene: u64,
    },
    /// Two `--ledger` directories hold the same strategy.
    #[error("ledgers {first} and {second} both hold strategy {strategy}")]
    DuplicateStrategy {
        /// The strategy.
        strategy: String,
        /// The first ledger.
        first: PathBuf,
        /// The second ledger.
        second: PathBuf,
    },
    /// A batch summary could not be read.
    #[error("batch summary {path}: {problem}")]
    Summary {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The ground truth could not be read.
    #[error("ground truth: {0}")]
    Truth(#[from] tessera_labels::GroundTruthError),
    /// The map could not be read, or does not cover a scene the views draw.
    #[error("map: {0}")]
    Map(#[from] tessera_store::tables::MapReadError),
    /// The experiment directory has no `results.parquet`, or it is malformed.
    #[error("experiment results {path}: {problem}")]
    Experiment {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

/// The pool of `data` (one model version): every scene's grid and region scores (no
/// detections yet: [`detections`] adds those of the scenes drawn), and the model version.
pub fn pool(data: &[PathBuf]) -> Result<(BTreeMap<u64, SceneInput>, String, ClassVocabulary), LoadError> {
    let needs = Needs { scores: Some(Criterion::Prediction), embeddings: false };
    let pool = Pool::load_datasets(data, None, needs, &no_progress)?;
    let mut scenes = BTreeMap::new();
    for (s, &id) in pool.scenes().id.iter().enumerate() {
        let grid = Grid::new(pool.extent(s), pool.grid());
        let scores = pool.scene_scores(s).map(<[f32]>::to_vec).unwrap_or_default();
        scenes.insert(id, SceneInput { grid, scores, detections: Vec::new() });
    }
    Ok((scenes, pool.model_version().to_owned(), *pool.classes()))
}

/// Adds to `scenes` the detections (of `model`) of the scenes in `wanted`, each once however
/// many datasets hold it.
pub fn detections(
    data: &[PathBuf],
    model: &str,
    classes: &ClassVocabulary,
    scenes: &mut BTreeMap<u64, SceneInput>,
    wanted: &BTreeSet<u64>,
) -> Result<(), LoadError> {
    let mut seen = HashSet::new();
    for dir in data {
        for path in layout::parquet_files_recursive(&dir.join(layout::table_dir(Table::Detections)))? {
            for (scene, det) in read_detections(&path, model, classes, wanted)? {
                if let Some(s) = scenes.get_mut(&scene)
                    && seen.insert((scene, det.det_id))
                {
                    s.detections.push(det);
                }
            }
        }
    }
    Ok(())
}

fn read_detections(
    path: &Path,
    model: &str,
    classes: &ClassVocabulary,
    wanted: &BTreeSet<u64>,
) -> Result<Vec<(u64, DetectionRow)>, LoadError> {
    Ok(read_rows(path, |c, out| {
        let (scene, mv, det) =
            (c.prim::<UInt64Type>("scene_id")?, c.string("model_version")?, c.prim::<UInt32Type>("det_id")?);
        let (class, score, h) = (
            c.batch().column_by_name("class").ok_or_else(|| c.invalid(0, "the class column is missing"))?,
            c.prim::<Float32Type>("score")?,
            c.prim::<Float32Type>("pred_entropy")?,
        );
        let geo: Vec<_> = ["x", "y", "length", "width", "heading"]
            .into_iter()
            .map(|n| c.prim::<Float32Type>(n))
            .collect::<Result<_, _>>()?;
        let cells = c.list("cells", true)?;
        for i in 0..c.len() {
            if mv.value(i) != model || !wanted.contains(&scene.value(i)) {
                continue;
            }
            let bbox = RotatedBox::new(
                geo[0].value(i),
                geo[1].value(i),
                geo[2].value(i),
                geo[3].value(i),
                geo[4].value(i),
            )
            .map_err(|e| c.invalid(i, e.to_string()))?;
            let class = tessera_store::tables::labels::class_of(class.as_ref(), i, classes)
                .map_err(|e| c.invalid(i, e))?;
            let cells = c.list_values::<UInt32Type>(cells, "cells", i)?.values().to_vec();
            out.push((
                scene.value(i),
                DetectionRow {
                    det_id: det.value(i),
                    class: classes.name(class).to_owned(),
                    score: score.value(i),
                    bbox,
                    pred_entropy: h.value(i),
                    cells,
                },
            ));
        }
        Ok(())
    })?)
}

/// One ledger directory: its rows, returned labels (`_labels/`) and, from the batch
/// summaries in `<ledger>/../batches/` when that exists (the layout `tessera loop` and
/// `tessera demo` write), each iteration's budget (the largest of its batches' budgets: the
/// first batch gets the iteration's, top-ups what remained).
pub fn ledger(
    dir: &Path,
    scenes: &BTreeMap<u64, SceneInput>,
    classes: &ClassVocabulary,
) -> Result<StrategyInput, LoadError> {
    if !dir.is_dir() {
        return Err(LoadError::MissingLedger(dir.to_owned()));
    }
    let entries: Vec<_> = read_ledger_dir(dir)?.into_iter().flat_map(|f| f.entries).collect();
    let Some(first) = entries.first() else { return Err(LoadError::EmptyLedger(dir.to_owned())) };
    let name = first.strategy.clone();
    for e in &entries {
        if e.true_cost.is_none() {
            return Err(LoadError::NoTrueCost { path: dir.to_owned(), batch: e.batch_id.clone() });
        }
        if !scenes.contains_key(&e.scene_id) {
            return Err(LoadError::UnknownScene { path: dir.to_owned(), scene: e.scene_id });
        }
    }
    let mut labels = Vec::new();
    for path in layout::parquet_files(&dir.join(LABELS_SUBDIR))? {
        labels.extend(tessera_store::tables::labels::read_labels(&path, classes)?);
    }
    let mut budgets: BTreeMap<u32, f64> = BTreeMap::new();
    let batches = dir.parent().map(|p| p.join("batches"));
    if let Some(batches) = batches.filter(|b| b.is_dir()) {
        let ids: BTreeSet<&str> = entries.iter().map(|e| e.batch_id.as_str()).collect();
        for id in ids {
            let path = batches.join(format!("{id}.summary.json"));
            let Ok(bytes) = std::fs::read(&path) else { continue };
            let s: Summary = serde_json::from_slice(&bytes)
                .map_err(|e| LoadError::Summary { path: path.clone(), problem: e.to_string() })?;
            let b = budgets.entry(s.iteration).or_insert(s.budget);
            *b = b.max(s.budget);
        }
    }
    Ok(StrategyInput { name, entries, labels, budgets, classes: *classes })
}

/// Every strategy of `dirs`, refusing two ledgers of one strategy.
pub fn ledgers(
    dirs: &[PathBuf],
    scenes: &BTreeMap<u64, SceneInput>,
    classes: &ClassVocabulary,
) -> Result<Vec<StrategyInput>, LoadError> {
    let mut out: Vec<(StrategyInput, &PathBuf)> = Vec::new();
    for dir in dirs {
        let s = ledger(dir, scenes, classes)?;
        if let Some((_, first)) = out.iter().find(|(o, _)| o.name == s.name) {
            return Err(LoadError::DuplicateStrategy {
                strategy: s.name,
                first: (*first).clone(),
                second: dir.clone(),
            });
        }
        out.push((s, dir));
    }
    Ok(out.into_iter().map(|(s, _)| s).collect())
}

/// The ground truth of `only` from `dir` (the `labels` table as `tessera sim` writes it).
pub fn truth(
    dir: &Path,
    only: &BTreeSet<u64>,
    classes: &ClassVocabulary,
) -> Result<BTreeMap<u64, Vec<LabelRow>>, LoadError> {
    let g = GroundTruth::read_dir(dir, Some(only), classes)?;
    Ok(only.iter().map(|&id| (id, g.scene(id).map(<[LabelRow]>::to_vec).unwrap_or_default())).collect())
}

/// The rows of `<dir>/results.parquet` (what `tessera experiment` writes).
pub fn experiment(dir: &Path) -> Result<Vec<ExperimentRow>, LoadError> {
    let path = dir.join("results.parquet");
    let bad = |problem: String| LoadError::Experiment { path: path.clone(), problem };
    if !path.is_file() {
        return Err(bad("missing (is this the --out of `tessera experiment`?)".into()));
    }
    let mut rows = Vec::new();
    for batch in read_parquet(&path)? {
        experiment_rows(&batch, &mut rows).map_err(bad)?;
    }
    if rows.is_empty() {
        return Err(bad("holds no row".into()));
    }
    Ok(rows)
}

fn experiment_rows(b: &RecordBatch, out: &mut Vec<ExperimentRow>) -> Result<(), String> {
    let col = |name: &str| b.column_by_name(name).ok_or_else(|| format!("no column {name}"));
    let string = |name: &str| col(name)?.as_string_opt::<i32>().cloned().ok_or(format!("{name} is not utf8"));
    let (experiment, method) = (string("experiment")?, string("method")?);
    let seed = col("seed")?.as_primitive_opt::<UInt64Type>().cloned().ok_or("seed is not uint64")?;
    let iteration =
        col("iteration")?.as_primitive_opt::<UInt32Type>().cloned().ok_or("iteration is not uint32")?;
    let actors = col("labeled_actors")?
        .as_primitive_opt::<UInt64Type>()
        .cloned()
        .ok_or("labeled_actors is not uint64")?;
    let floats: Vec<(String, _)> = b
        .schema()
        .fields()
        .iter()
        .zip(b.columns())
        .filter_map(|(f, c)| c.as_primitive_opt::<Float64Type>().map(|a| (f.name().clone(), a.clone())))
        .collect();
    for i in 0..b.num_rows() {
        let mut values = BTreeMap::new();
        for (name, a) in &floats {
            let v = a.value(i);
            if a.is_valid(i) && !v.is_finite() && !name.ends_with("_ade") {
                return Err(format!("row {i}: {name} is {v}"));
            }
            values.insert(name.clone(), v);
        }
        out.push(ExperimentRow {
            experiment: experiment.value(i).to_owned(),
            method: method.value(i).to_owned(),
            seed: seed.value(i),
            iteration: iteration.value(i),
            labeled_actors: actors.value(i),
            values,
        });
    }
    Ok(())
}

/// Where a report's inputs are, and which scenes its views show.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sources {
    /// Dataset directories (score tables; several are read as one pool).
    pub data: Vec<PathBuf>,
    /// Ledger directories, one per strategy.
    pub ledgers: Vec<PathBuf>,
    /// Ground-truth directory (the `labels` table), for the views.
    pub truth: Option<PathBuf>,
    /// Map directory (the `map` table), for the views.
    pub map: Option<PathBuf>,
    /// An experiment's output directory (`results.parquet`).
    pub experiment: Option<PathBuf>,
    /// Most valuable scenes to view.
    pub top_scenes: usize,
    /// Random scenes to view.
    pub random_scenes: usize,
    /// Seed of the random scenes.
    pub seed: u64,
}

/// Why the sources do not describe a report.
#[derive(Debug, thiserror::Error)]
pub enum SourcesError {
    /// Neither ledgers nor an experiment: nothing to report.
    #[error("nothing to report: give --data with at least one --ledger, or --experiment")]
    Nothing,
    /// Ledgers without the dataset they were selected from.
    #[error("--ledger needs --data (the dataset the ledgers' regions were selected from)")]
    LedgersWithoutData,
    /// Reading failed.
    #[error(transparent)]
    Load(#[from] LoadError),
}

/// Reads everything `sources` names: the input and the scenes the views show.
pub fn input(sources: &Sources) -> Result<(crate::ReportInput, Vec<(u64, crate::Pick)>), SourcesError> {
    if sources.ledgers.is_empty() && sources.experiment.is_none() {
        return Err(SourcesError::Nothing);
    }
    if !sources.ledgers.is_empty() && sources.data.is_empty() {
        return Err(SourcesError::LedgersWithoutData);
    }
    let (scenes, model, classes) = if sources.ledgers.is_empty() {
        (BTreeMap::new(), String::new(), ClassVocabulary::default())
    } else {
        pool(&sources.data)?
    };
    let strategies = ledgers(&sources.ledgers, &scenes, &classes)?;
    let experiment = sources.experiment.as_deref().map(experiment).transpose()?;
    let mut input = crate::ReportInput { strategies, scenes, truth: None, maps: None, experiment, classes };
    let views = crate::stats::sample_scenes(&input, sources.top_scenes, sources.random_scenes, sources.seed);
    // Detections only where they are drawn or counted: the labeled scenes and the views.
    let mut wanted: BTreeSet<u64> =
        input.strategies.iter().flat_map(|s| s.entries.iter().map(|e| e.scene_id)).collect();
    wanted.extend(views.iter().map(|v| v.0));
    detections(&sources.data, &model, &classes, &mut input.scenes, &wanted)?;
    let drawn: BTreeSet<u64> = views.iter().map(|v| v.0).collect();
    if let Some(dir) = &sources.truth
        && !drawn.is_empty()
    {
        input.truth = Some(truth(dir, &drawn, &classes)?);
    }
    if let Some(dir) = &sources.map
        && !drawn.is_empty()
    {
        let maps = SceneMaps::read_dir(dir, Some(&drawn)).map_err(LoadError::Map)?;
        maps.require(drawn.iter().copied()).map_err(LoadError::Map)?;
        input.maps = Some(maps);
    }
    Ok((input, views))
}
