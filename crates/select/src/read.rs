//! Loading a [`Pool`] from the aggregator's committed Parquet: `DIR/<table>/model=<v>/date=<d>/`,
//! from one dataset or several (one per aggregator host, [`Pool::load_datasets`]): their files
//! are read as one table each, and a scene present in two datasets is read once, from the
//! first dataset given, when both copies carry the same content hash.
//!
//! Three passes, each parallel over (file, row group) and each reading only the columns the
//! strategy needs:
//!
//! 1. **scenes** — identity, grid shape (must be uniform), extent (validated), and the
//!    embedding for Core-Set; sorted by `scene_id` (duplicates are an error);
//! 2. **detections** — `scene_id`, `class`, `cells` (validated: a known class, cells strictly
//!    ascending inside the grid), regrouped by scene;
//! 3. **regions** (only when a score is needed) — `scene_id`, `region_row`, `region_col` and
//!    the criterion's columns, scattered straight into the dense per-region score array.
//!    Every value is checked finite (NaN or inf → [`ReadError::NotFinite`] naming the file,
//!    column and row) and non-negative (entropies and predicted losses are ≥ 0; a negative
//!    one → [`ReadError::Invalid`], likewise named). Completeness (every scene has every region exactly once) is checked
//!    from the row count and an unwritten-slot sentinel; only when that fails is the table
//!    read again, sequentially, to name the offending row.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use arrow_array::types::{Float32Type, TimestampMicrosecondType, UInt16Type, UInt64Type};
use arrow_array::{Array, ListArray, RecordBatch, StringArray};
use tessera_core::geometry::GridShape;
use tessera_core::{ClassId, ClassVocabulary, Extent};
use tessera_schema::Table;

use crate::config::Criterion;
use tessera_store::layout;

use crate::error::{Copies, ReadError};
use crate::files::{self, BatchOrigin, OpenFile, Progress, column, finite, no_nulls};
use crate::pool::{Detections, Embeddings, Labeled, Needs, Pool, SceneKeys, Scenes};

/// The model versions present in `data_dir/scenes/model=<v>` partitions, sorted.
pub fn model_versions(data_dir: &Path) -> Result<Vec<String>, ReadError> {
    Ok(layout::partitions(&data_dir.join(layout::table_dir(Table::Scenes)), layout::MODEL_KEY)?
        .into_iter()
        .map(|(v, _)| v)
        .collect())
}

/// The model versions present in any of the datasets, sorted, each once.
pub fn model_versions_of(data_dirs: &[PathBuf]) -> Result<Vec<String>, ReadError> {
    let mut all = Vec::new();
    for dir in data_dirs {
        all.extend(model_versions(dir)?);
    }
    all.sort();
    all.dedup();
    Ok(all)
}

/// The committed files of `table` for `model` in every dataset, in dataset order, and the
/// dataset index of each. A dataset without any is an error naming it.
pub(crate) fn table_files(
    data_dirs: &[PathBuf],
    table: Table,
    model: &str,
) -> Result<(Vec<PathBuf>, Vec<u16>), ReadError> {
    let (mut out, mut dataset) = (Vec::new(), Vec::new());
    for (di, data_dir) in data_dirs.iter().enumerate() {
        let dir = data_dir.join(layout::table_dir(table));
        let before = out.len();
        for (v, path) in layout::partitions(&dir, layout::MODEL_KEY)? {
            if v == model {
                out.extend(layout::parquet_files_recursive(&path)?);
            }
        }
        if out.len() == before {
            return Err(ReadError::NoFiles { table: table.name(), dir: dir.join(format!("model={model}")) });
        }
        dataset.resize(out.len(), di as u16);
    }
    Ok((out, dataset))
}

/// Every dataset exists, and none is given twice.
fn check_datasets(data_dirs: &[PathBuf]) -> Result<(), ReadError> {
    if data_dirs.is_empty() {
        return Err(ReadError::MissingDataDir { dir: PathBuf::new() });
    }
    let mut seen: HashMap<PathBuf, &PathBuf> = HashMap::new();
    for dir in data_dirs {
        if !dir.is_dir() {
            return Err(ReadError::MissingDataDir { dir: dir.clone() });
        }
        let canonical = dir.canonicalize().unwrap_or_else(|_| dir.clone());
        if let Some(earlier) = seen.insert(canonical.clone(), dir) {
            return Err(ReadError::SameDataset {
                dir: canonical,
                first: earlier.clone(),
                second: dir.clone(),
            });
        }
    }
    Ok(())
}

fn invalid(origin: &BatchOrigin<'_>, column: &'static str, i: usize, detail: String) -> ReadError {
    ReadError::Invalid { path: origin.path.to_owned(), column, row: origin.first_row + i as u64, detail }
}

/// Scores are entropies and predicted losses: after [`finite`], refuses a negative one like
/// NaN (never clamped), naming file, column and row.
fn non_negative(values: &[f32], origin: &BatchOrigin<'_>, column: &'static str) -> Result<(), ReadError> {
    match values.iter().position(|&v| v < 0.0) {
        None => Ok(()),
        Some(i) => Err(invalid(
            origin,
            column,
            i,
            format!("value {} is negative (entropies and predicted losses are >= 0)", values[i]),
        )),
    }
}

/// Which dataset's copy of each scene the pool holds, and which dataset each file of a table
/// belongs to: a row of a scene is read only from the dataset whose copy was kept.
struct Owners<'a> {
    scene: &'a [u16],
    file: &'a [u16],
}

impl Owners<'_> {
    #[inline]
    fn keeps(&self, scene: u32, file: usize) -> bool {
        self.scene[scene as usize] == self.file[file]
    }
}

impl Pool {
    /// Loads the pool of one model version (`None`: the only one present) with what `needs`
    /// asks for. The ledger is applied afterwards with [`Pool::exclude`].
    pub fn load(
        data_dir: &Path,
        model_version: Option<&str>,
        needs: Needs,
        progress: Progress<'_>,
    ) -> Result<Pool, ReadError> {
        Self::load_datasets(&[data_dir.to_owned()], model_version, needs, progress)
    }

    /// Loads the pool of one model version from several datasets — one per aggregator, each
    /// holding the model version — as one pool. A (scene, model version) in two datasets is
    /// read once when both copies have the same content hash, and refused
    /// ([`ReadError::ConflictingScene`]) when they differ, naming both files; a copy without a
    /// recorded hash (a version-1 scenes table) makes that undecidable and is refused too
    /// ([`ReadError::UnverifiableDuplicate`]). The copy of the earliest dataset given is kept.
    pub fn load_datasets(
        data_dirs: &[PathBuf],
        model_version: Option<&str>,
        needs: Needs,
        progress: Progress<'_>,
    ) -> Result<Pool, ReadError> {
        let SceneTable { mut pool, owner, .. } =
            read_scene_table(data_dirs, model_version, needs.embeddings, progress)?;
        let model = pool.model_version.clone();
        let (paths, dataset) = table_files(data_dirs, Table::Detections, &model)?;
        pool.dets = read_detections(&paths, &dataset, &pool, &owner, None, progress)?;
        if let Some(criterion) = needs.scores {
            let (paths, dataset) = table_files(data_dirs, Table::Regions, &model)?;
            pool.scores = Some(read_regions(&paths, &dataset, &pool, &owner, None, criterion, progress)?);
            pool.criterion = Some(criterion);
        }
        pool.labeled = Labeled::new(pool.len(), pool.hw(), pool.dets.class.len());
        Ok(pool)
    }
}

/// The scenes table of a pool as read, before detections and regions (the streaming path
/// keeps only this in memory for the whole pool).
pub(crate) struct SceneTable {
    /// Scenes, index, grid, classes and datasets; no detections, scores or exclusion yet.
    pub pool: Pool,
    /// Which dataset's copy of each scene is kept.
    pub owner: Vec<u16>,
    /// The scenes file (index into `paths`) each scene was read from.
    pub file: Vec<u32>,
    /// The scenes table's files, in dataset order.
    pub paths: Vec<PathBuf>,
    /// The dataset of each of `paths`.
    pub dataset: Vec<u16>,
}

/// The model version `model_version` asks for among those of the datasets.
fn resolve_model(data_dirs: &[PathBuf], model_version: Option<&str>) -> Result<String, ReadError> {
    let available = model_versions_of(data_dirs)?;
    match model_version {
        Some(m) if available.iter().any(|v| v == m) => Ok(m.to_owned()),
        Some(m) => Err(ReadError::UnknownModel { requested: m.into(), available }),
        None if available.len() == 1 => Ok(available[0].clone()),
        None if available.is_empty() => {
            Err(ReadError::NoFiles { table: "scenes", dir: data_dirs[0].join("scenes") })
        }
        None => Err(ReadError::AmbiguousModel { available }),
    }
}

/// The number of scene rows of the model version `model_version` resolves to, from the
/// scenes files' footers (nothing else is read). Checks what [`read_scene_table`] checks
/// first, in its order, so a bad input gets the same error either way.
pub(crate) fn scene_count(data_dirs: &[PathBuf], model_version: Option<&str>) -> Result<u64, ReadError> {
    check_datasets(data_dirs)?;
    classes_of(data_dirs)?;
    let model = resolve_model(data_dirs, model_version)?;
    let (paths, _) = table_files(data_dirs, Table::Scenes, &model)?;
    Ok(files::total_rows(&files::open(Table::Scenes, &paths, &["scene_id"])?))
}

/// Checks the datasets, resolves the model version and reads the scenes table (pass 1 of
/// [`Pool::load_datasets`]).
pub(crate) fn read_scene_table(
    data_dirs: &[PathBuf],
    model_version: Option<&str>,
    embeddings: bool,
    progress: Progress<'_>,
) -> Result<SceneTable, ReadError> {
    check_datasets(data_dirs)?;
    let classes = classes_of(data_dirs)?;
    let model = resolve_model(data_dirs, model_version)?;
    let mut table = read_scenes(data_dirs, &model, embeddings, progress)?;
    table.pool.classes = classes;
    table.pool.datasets = data_dirs.to_vec();
    Ok(table)
}

/// The one class vocabulary of `data_dirs` (each dataset's `_tessera/classes.json`, the
/// default three without it); datasets with different ones are refused, naming both.
fn classes_of(data_dirs: &[PathBuf]) -> Result<ClassVocabulary, ReadError> {
    let first = tessera_store::dataset_classes(&data_dirs[0])?;
    for dir in &data_dirs[1..] {
        let other = tessera_store::dataset_classes(dir)?;
        let name = |d: &PathBuf| format!("dataset {}", d.display());
        first.agree(&name(&data_dirs[0]), &other, &name(dir))?;
    }
    Ok(first)
}

#[derive(Default)]
struct SceneChunk {
    id: Vec<u64>,
    log: Vec<u64>,
    ts: Vec<i64>,
    extent: Vec<[f32; 4]>,
    origin: Vec<(u32, u64)>,
    key: SceneKeys,
    /// Content hash per scene (0: the file has none, a version-1 table).
    hash: Vec<u64>,
    grid: Option<(GridShape, usize)>,
    emb: Vec<f32>,
    emb_dim: Option<usize>,
}

const EXTENT: [&str; 4] = ["extent_x_min", "extent_x_max", "extent_y_min", "extent_y_max"];

/// Columns added in version 2 of the scenes table, read when a file has them.
const SCENES_V2: [&str; 2] = ["scene_key", "content_hash"];

fn read_scenes(
    data_dirs: &[PathBuf],
    model: &str,
    embeddings: bool,
    progress: Progress<'_>,
) -> Result<SceneTable, ReadError> {
    let (paths, dataset) = table_files(data_dirs, Table::Scenes, model)?;
    let mut cols = vec!["scene_id", "model_version", "log_id", "timestamp", "grid_rows", "grid_cols"];
    cols.extend(EXTENT);
    if embeddings {
        cols.push("embedding");
    }
    let files = files::open_with_optional(Table::Scenes, &paths, &cols, &SCENES_V2)?;
    let chunks = files::scan("scenes", &files, progress, SceneChunk::default, |acc, o, b| {
        scene_batch(acc, o, b, model, embeddings)
    })?;
    let (pool, owner, file) = merge_scenes(model, &files, &dataset, chunks)?;
    Ok(SceneTable { pool, owner, file, paths, dataset })
}

fn scene_batch(
    acc: &mut SceneChunk,
    o: &BatchOrigin<'_>,
    b: &RecordBatch,
    model: &str,
    embeddings: bool,
) -> Result<(), ReadError> {
    let id = column::<UInt64Type>(b, o, "scene_id")?;
    let mv = b.column_by_name("model_version").and_then(|a| a.as_any().downcast_ref::<StringArray>());
    let mv =
        mv.ok_or_else(|| ReadError::MissingColumn { path: o.path.to_owned(), column: "model_version" })?;
    no_nulls(mv, o, "model_version")?;
    let log = column::<UInt64Type>(b, o, "log_id")?;
    let ts = column::<TimestampMicrosecondType>(b, o, "timestamp")?;
    let rows = column::<UInt16Type>(b, o, "grid_rows")?;
    let gcols = column::<UInt16Type>(b, o, "grid_cols")?;
    let mut ext = Vec::with_capacity(4);
    for name in EXTENT {
        let a = column::<Float32Type>(b, o, name)?;
        finite(a.values(), o, name)?;
        ext.push(a.values());
    }
    let [x0, x1, y0, y1] = [ext[0], ext[1], ext[2], ext[3]];
    let key = match b.column_by_name("scene_key") {
        None => None,
        Some(a) => Some(a.as_any().downcast_ref::<StringArray>().ok_or_else(|| ReadError::WrongType {
            path: o.path.to_owned(),
            column: "scene_key",
            found: a.data_type().to_string(),
            expected: "Utf8".into(),
        })?),
    };
    let hash = match b.column_by_name("content_hash") {
        None => None,
        Some(_) => Some(column::<UInt64Type>(b, o, "content_hash")?),
    };
    for i in 0..b.num_rows() {
        if mv.value(i) != model {
            let detail =
                format!("model_version {:?} disagrees with its partition model={model}", mv.value(i));
            return Err(invalid(o, "model_version", i, detail));
        }
        let shape = GridShape::new(rows.value(i) as u64, gcols.value(i) as u64)
            .map_err(|e| invalid(o, "grid_rows", i, e.to_string()))?;
        match acc.grid {
            None => acc.grid = Some((shape, o.file)),
            Some((g, _)) if g != shape => {
                return Err(ReadError::MixedGrids {
                    first: g,
                    first_path: o.path.to_owned(),
                    second: shape,
                    second_path: o.path.to_owned(),
                });
            }
            _ => {}
        }
        let e = [x0[i], x1[i], y0[i], y1[i]];
        Extent::new(e[0] as f64, e[1] as f64, e[2] as f64, e[3] as f64)
            .map_err(|err| invalid(o, "extent_x_min", i, err.to_string()))?;
        acc.id.push(id.value(i));
        acc.log.push(log.value(i));
        acc.ts.push(ts.value(i));
        acc.extent.push(e);
        acc.origin.push((o.file as u32, o.first_row + i as u64));
        acc.key.push(key.filter(|k| k.is_valid(i)).map_or("", |k| k.value(i)));
        acc.hash.push(hash.map_or(0, |h| h.value(i)));
    }
    if embeddings {
        let list = b.column_by_name("embedding").and_then(|a| a.as_any().downcast_ref::<ListArray>());
        let list =
            list.ok_or_else(|| ReadError::MissingColumn { path: o.path.to_owned(), column: "embedding" })?;
        no_nulls(list, o, "embedding")?;
        let values = list.values().as_any().downcast_ref::<arrow_array::Float32Array>().ok_or_else(|| {
            ReadError::WrongType {
                path: o.path.to_owned(),
                column: "embedding",
                found: list.values().data_type().to_string(),
                expected: "Float32".into(),
            }
        })?;
        let offsets = list.value_offsets();
        for i in 0..b.num_rows() {
            let (s, e) = (offsets[i] as usize, offsets[i + 1] as usize);
            let dim = *acc.emb_dim.get_or_insert(e - s);
            if e - s != dim || dim == 0 {
                return Err(ReadError::Embedding {
                    path: o.path.to_owned(),
                    row: o.first_row + i as u64,
                    scene_id: id.value(i),
                    found: e - s,
                    expected: dim.max(1),
                });
            }
            let v = &values.values()[s..e];
            if let Some(j) = v.iter().position(|x| !x.is_finite()) {
                return Err(ReadError::NotFinite {
                    path: o.path.to_owned(),
                    column: "embedding",
                    row: o.first_row + i as u64,
                    value: v[j] as f64,
                });
            }
            acc.emb.extend_from_slice(v);
        }
    }
    Ok(())
}

fn merge_scenes(
    model: &str,
    files: &[OpenFile],
    dataset: &[u16],
    chunks: Vec<SceneChunk>,
) -> Result<(Pool, Vec<u16>, Vec<u32>), ReadError> {
    let mut grid: Option<(GridShape, usize)> = None;
    let mut dim: Option<(usize, usize)> = None; // (dim, chunk)
    for (ci, c) in chunks.iter().enumerate() {
        if let Some((g, f)) = c.grid {
            match grid {
                None => grid = Some((g, f)),
                Some((g0, f0)) if g0 != g => {
                    return Err(ReadError::MixedGrids {
                        first: g0,
                        first_path: files[f0].path.clone(),
                        second: g,
                        second_path: files[f].path.clone(),
                    });
                }
                _ => {}
            }
        }
        if let Some(d) = c.emb_dim {
            match dim {
                None => dim = Some((d, ci)),
                Some((d0, _)) if d0 != d => {
                    let (f, row) = c.origin[0];
                    return Err(ReadError::Embedding {
                        path: files[f as usize].path.clone(),
                        row,
                        scene_id: c.id[0],
                        found: d,
                        expected: d0,
                    });
                }
                _ => {}
            }
        }
    }
    let grid = grid.map(|(g, _)| g).unwrap_or(GridShape::WHOLE_SCENE);
    let n: usize = chunks.iter().map(|c| c.id.len()).sum();
    let mut keyed: Vec<(u64, u32, u32)> = Vec::with_capacity(n); // (id, chunk, row in chunk)
    for (ci, c) in chunks.iter().enumerate() {
        keyed.extend(c.id.iter().enumerate().map(|(i, &id)| (id, ci as u32, i as u32)));
    }
    keyed.sort_unstable();
    let mut scenes = Scenes::default();
    let mut index = HashMap::with_capacity(n);
    let mut owner = Vec::with_capacity(n);
    let mut origin_file = Vec::with_capacity(n);
    let mut emb = dim.map(|(d, _)| Embeddings { dim: d, data: Vec::with_capacity(n * d) });
    for (k, &(id, ci, i)) in keyed.iter().enumerate() {
        let c = &chunks[ci as usize];
        let i = i as usize;
        let (f, row) = c.origin[i];
        if k > 0 && keyed[k - 1].0 == id {
            let (_, pc, pi) = keyed[k - 1];
            let prev = &chunks[pc as usize];
            let (pf, prow) = prev.origin[pi as usize];
            if dataset[pf as usize] == dataset[f as usize] {
                return Err(ReadError::DuplicateScene {
                    path: files[f as usize].path.clone(),
                    row,
                    scene_id: id,
                });
            }
            let copies = Box::new(Copies {
                scene_id: id,
                model_version: model.to_owned(),
                first: files[pf as usize].path.clone(),
                first_row: prow,
                first_hash: prev.hash[pi as usize],
                second: files[f as usize].path.clone(),
                second_row: row,
                second_hash: c.hash[i],
            });
            if copies.first_hash == 0 || copies.second_hash == 0 {
                return Err(ReadError::UnverifiableDuplicate(copies));
            }
            if copies.first_hash != copies.second_hash {
                return Err(ReadError::ConflictingScene(copies));
            }
            continue; // the same content: the first dataset's copy stands
        }
        index.insert(id, scenes.id.len() as u32);
        owner.push(dataset[f as usize]);
        origin_file.push(f);
        scenes.id.push(id);
        scenes.log.push(c.log[i]);
        scenes.timestamp.push(c.ts[i]);
        scenes.extent.push(c.extent[i]);
        scenes.key.push(c.key.get(i));
        if let Some(e) = &mut emb {
            e.data.extend_from_slice(&c.emb[i * e.dim..(i + 1) * e.dim]);
        }
    }
    let pool = Pool {
        model_version: model.to_owned(),
        datasets: Vec::new(),
        classes: ClassVocabulary::default(),
        grid,
        scenes,
        index,
        criterion: None,
        scores: None,
        dets: Detections::default(),
        embeddings: emb,
        labeled: Labeled::default(),
    };
    Ok((pool, owner, origin_file))
}

/// Scenes outside a pool whose rows are skipped rather than refused (the streaming path's
/// group pools: scenes whose kept copy is another dataset's).
pub(crate) type Foreign<'a> = Option<&'a (dyn Fn(u64) -> bool + Sync)>;

/// Run-length cached scene lookup: rows of one scene are usually consecutive.
struct SceneLookup<'p> {
    index: &'p HashMap<u64, u32>,
    foreign: Foreign<'p>,
    last: Option<(u64, Option<u32>)>,
}

impl<'p> SceneLookup<'p> {
    fn new(index: &'p HashMap<u64, u32>, foreign: Foreign<'p>) -> Self {
        Self { index, foreign, last: None }
    }

    /// The scene's index, `None` for a foreign scene (its rows are skipped).
    fn get(&mut self, id: u64, o: &BatchOrigin<'_>, i: usize) -> Result<Option<u32>, ReadError> {
        if let Some((l, s)) = self.last
            && l == id
        {
            return Ok(s);
        }
        let s = match self.index.get(&id) {
            Some(&s) => Some(s),
            None if self.foreign.is_some_and(|f| f(id)) => None,
            None => {
                return Err(ReadError::UnknownScene {
                    path: o.path.to_owned(),
                    row: o.first_row + i as u64,
                    scene_id: id,
                });
            }
        };
        self.last = Some((id, s));
        Ok(s)
    }
}

#[derive(Default)]
struct DetChunk {
    scene: Vec<u32>,
    class: Vec<ClassId>,
    cell_len: Vec<u32>,
    cells: Vec<u32>,
}

/// Reads the detections of `pool`'s scenes from `paths` (of datasets `dataset`), grouped by
/// scene; rows of `foreign` scenes are skipped.
pub(crate) fn read_detections(
    paths: &[PathBuf],
    dataset: &[u16],
    pool: &Pool,
    owner: &[u16],
    foreign: Foreign<'_>,
    progress: Progress<'_>,
) -> Result<Detections, ReadError> {
    let owners = Owners { scene: owner, file: dataset };
    let files = files::open(Table::Detections, paths, &["scene_id", "class", "cells"])?;
    let hw = pool.hw() as u32;
    let chunks = files::scan("detections", &files, progress, DetChunk::default, |acc, o, b| {
        let id = column::<UInt64Type>(b, o, "scene_id")?;
        let class = b
            .column_by_name("class")
            .ok_or_else(|| ReadError::MissingColumn { path: o.path.to_owned(), column: "class" })?;
        let list = b.column_by_name("cells").and_then(|a| a.as_any().downcast_ref::<ListArray>());
        let list =
            list.ok_or_else(|| ReadError::MissingColumn { path: o.path.to_owned(), column: "cells" })?;
        no_nulls(list, o, "cells")?;
        let values = list.values().as_any().downcast_ref::<arrow_array::UInt32Array>();
        let values = values.ok_or_else(|| ReadError::WrongType {
            path: o.path.to_owned(),
            column: "cells",
            found: list.values().data_type().to_string(),
            expected: "UInt32".into(),
        })?;
        let offsets = list.value_offsets();
        let mut lookup = SceneLookup::new(&pool.index, foreign);
        // Names (version 2): each distinct string looked up once per batch; codes (version
        // 1) through `class_of`.
        let names = class.as_any().downcast_ref::<arrow_array::StringArray>();
        let mut seen: Vec<(&str, ClassId)> = Vec::with_capacity(pool.classes.len());
        for i in 0..b.num_rows() {
            let Some(s) = lookup.get(id.value(i), o, i)? else { continue };
            if !owners.keeps(s, o.file) {
                continue; // another dataset's copy of the scene is read
            }
            acc.scene.push(s);
            let known = names.and_then(|n| {
                let name = n.value(i);
                seen.iter().find(|(k, _)| *k == name).map(|&(_, c)| c)
            });
            let c = match known {
                Some(c) => c,
                None => {
                    let c = tessera_store::class_of(class, i, &pool.classes)
                        .map_err(|e| invalid(o, "class", i, e))?;
                    if let Some(n) = names {
                        seen.push((n.value(i), c));
                    }
                    c
                }
            };
            acc.class.push(c);
            let cells = &values.values()[offsets[i] as usize..offsets[i + 1] as usize];
            if cells.iter().any(|&c| c >= hw) || cells.windows(2).any(|w| w[0] >= w[1]) {
                let detail = format!("cells {cells:?} must be strictly ascending and below H·W = {hw}");
                return Err(invalid(o, "cells", i, detail));
            }
            acc.cell_len.push(cells.len() as u32);
            acc.cells.extend_from_slice(cells);
        }
        Ok(())
    })?;
    // Regroup by scene (counting sort, stable in file order).
    let n = pool.len();
    let mut count = vec![0u32; n + 1];
    for c in &chunks {
        for &s in &c.scene {
            count[s as usize + 1] += 1;
        }
    }
    for s in 0..n {
        count[s + 1] += count[s];
    }
    let total = count[n] as usize;
    let mut slot = count.clone();
    let mut order = vec![(0u32, 0u32); total]; // (chunk, index in chunk) per final position
    let mut chunk_cell_start: Vec<Vec<u32>> = Vec::with_capacity(chunks.len());
    for (ci, c) in chunks.iter().enumerate() {
        let mut starts = Vec::with_capacity(c.cell_len.len());
        let mut acc = 0u32;
        for (j, &s) in c.scene.iter().enumerate() {
            order[slot[s as usize] as usize] = (ci as u32, j as u32);
            slot[s as usize] += 1;
            starts.push(acc);
            acc += c.cell_len[j];
        }
        chunk_cell_start.push(starts);
    }
    let mut dets = Detections {
        scene_off: count,
        class: Vec::with_capacity(total),
        cell_off: Vec::with_capacity(total + 1),
        cells: Vec::with_capacity(chunks.iter().map(|c| c.cells.len()).sum()),
    };
    dets.cell_off.push(0);
    for &(ci, j) in &order {
        let c = &chunks[ci as usize];
        let start = chunk_cell_start[ci as usize][j as usize] as usize;
        dets.class.push(c.class[j as usize]);
        dets.cells.extend_from_slice(&c.cells[start..start + c.cell_len[j as usize] as usize]);
        dets.cell_off.push(dets.cells.len() as u32);
    }
    Ok(dets)
}

/// Sentinel of an unwritten score slot: a NaN pattern, never a stored value (NaNs are refused).
/// Slots hold `bits ^ UNSET`, so zeroed memory (no initialising pass over the 40 M slots of
/// the paper-scale pool: the allocator hands out zero pages) reads back as unwritten.
const UNSET: u32 = u32::MAX;

/// `v` seen as atomics, for the scan's tasks to store into concurrently.
fn as_atomic(v: &mut [u32]) -> &[AtomicU32] {
    const _: () = assert!(align_of::<AtomicU32>() == align_of::<u32>());
    // SAFETY: `AtomicU32` has the size and bit validity of `u32` (std docs) and, checked
    // above, its alignment; the exclusive borrow of `v` lasts as long as the returned
    // slice, so no plain access overlaps the atomic ones.
    unsafe { &*(v as *mut [u32] as *const [AtomicU32]) }
}

fn score_columns(c: Criterion) -> Vec<&'static str> {
    match c {
        Criterion::Prediction => vec!["pred_entropy"],
        Criterion::Detection => vec!["det_entropy"],
        Criterion::Mix(_) => vec!["pred_entropy", "det_entropy"],
        Criterion::PredictedLoss => vec!["predicted_loss"],
    }
}

/// Reads the `criterion` score of every region of `pool`'s scenes from `paths` (of datasets
/// `dataset`) into the dense per-region array; rows of `foreign` scenes are skipped.
pub(crate) fn read_regions(
    paths: &[PathBuf],
    dataset: &[u16],
    pool: &Pool,
    owner: &[u16],
    foreign: Foreign<'_>,
    criterion: Criterion,
    progress: Progress<'_>,
) -> Result<Vec<f32>, ReadError> {
    let owners = Owners { scene: owner, file: dataset };
    let score_cols = score_columns(criterion);
    let mut cols = vec!["scene_id", "region_row", "region_col"];
    cols.extend(&score_cols);
    let files = files::open(Table::Regions, paths, &cols)?;
    let hw = pool.hw();
    let (h, w) = (pool.grid.rows(), pool.grid.cols());
    let mut raw = vec![0u32; pool.len() * hw];
    let slots = as_atomic(&mut raw);
    let weight = match criterion {
        Criterion::Mix(w) => w as f32,
        _ => 1.0,
    };
    let written = AtomicU64::new(0);
    files::scan(
        "regions",
        &files,
        progress,
        || (),
        |_, o, b| {
            let id = column::<UInt64Type>(b, o, "scene_id")?;
            let row = column::<UInt16Type>(b, o, "region_row")?;
            let col = column::<UInt16Type>(b, o, "region_col")?;
            let mut score_arrays = Vec::with_capacity(2);
            for &name in &score_cols {
                let a = column::<Float32Type>(b, o, name)?;
                finite(a.values(), o, name)?;
                non_negative(a.values(), o, name)?;
                score_arrays.push(a.values());
            }
            let mut lookup = SceneLookup::new(&pool.index, foreign);
            let mut kept = 0u64;
            for i in 0..b.num_rows() {
                let Some(s) = lookup.get(id.value(i), o, i)? else { continue };
                if !owners.keeps(s, o.file) {
                    continue; // another dataset's copy of the scene is read
                }
                kept += 1;
                let s = s as usize;
                let (r, c) = (row.value(i), col.value(i));
                if r >= h || c >= w {
                    let detail = format!("region ({r}, {c}) is outside the {h}x{w} grid");
                    return Err(invalid(o, "region_row", i, detail));
                }
                let v = match score_arrays.as_slice() {
                    [p, d] => weight * p[i] + (1.0 - weight) * d[i],
                    [x] => x[i],
                    _ => unreachable!("one or two score columns"),
                };
                slots[s * hw + r as usize * w as usize + c as usize]
                    .store(v.to_bits() ^ UNSET, Ordering::Relaxed);
            }
            written.fetch_add(kept, Ordering::Relaxed);
            Ok(())
        },
    )?;
    if let Some(pos) = raw.iter().position(|&b| b == 0) {
        let cell = pos % hw;
        return Err(ReadError::MissingRegion {
            scene_id: pool.scenes.id[pos / hw],
            region_row: (cell / w as usize) as u16,
            region_col: (cell % w as usize) as u16,
        });
    }
    if written.into_inner() != (pool.len() * hw) as u64 {
        return Err(find_duplicate_region(&files, pool, &owners));
    }
    Ok(raw.into_iter().map(|b| f32::from_bits(b ^ UNSET)).collect())
}

/// The slow path of an incomplete regions table: reads the keys again, in file order, and
/// names the first duplicate.
fn find_duplicate_region(files: &[OpenFile], pool: &Pool, owners: &Owners<'_>) -> ReadError {
    let hw = pool.hw();
    let w = pool.grid.cols() as usize;
    let seen = std::sync::Mutex::new(vec![false; pool.len() * hw]);
    let found = std::sync::Mutex::new(None);
    let _ = files::scan(
        "regions",
        files,
        &files::no_progress,
        || (),
        |_, o, b| {
            let id = column::<UInt64Type>(b, o, "scene_id")?;
            let row = column::<UInt16Type>(b, o, "region_row")?;
            let col = column::<UInt16Type>(b, o, "region_col")?;
            let mut seen = seen.lock().unwrap_or_else(|e| e.into_inner());
            for i in 0..b.num_rows() {
                let Some(&s) = pool.index.get(&id.value(i)) else { continue }; // foreign
                if !owners.keeps(s, o.file) {
                    continue;
                }
                let s = s as usize;
                let pos = s * hw + row.value(i) as usize * w + col.value(i) as usize;
                if std::mem::replace(&mut seen[pos], true) {
                    let mut f = found.lock().unwrap_or_else(|e| e.into_inner());
                    let key = (o.file, o.first_row + i as u64);
                    if f.as_ref().is_none_or(|(k, _): &((usize, u64), ReadError)| key < *k) {
                        *f = Some((
                            key,
                            ReadError::DuplicateRegion {
                                path: o.path.to_owned(),
                                row: key.1,
                                scene_id: id.value(i),
                                region_row: row.value(i),
                                region_col: col.value(i),
                            },
                        ));
                    }
                }
            }
            Ok(())
        },
    );
    let found = found.into_inner().unwrap_or_else(|e| e.into_inner());
    found.map(|(_, e)| e).unwrap_or_else(|| ReadError::Invalid {
        path: files.first().map(|f| f.path.clone()).unwrap_or_default(),
        column: "scene_id",
        row: 0,
        detail: "the regions table's row count does not match scenes × H·W".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn criterion_columns() {
        assert_eq!(score_columns(Criterion::Mix(0.5)), ["pred_entropy", "det_entropy"]);
        assert_eq!(score_columns(Criterion::PredictedLoss), ["predicted_loss"]);
    }
}
