//! The pool: the compact, columnar, in-memory form of the score tables a strategy works on.
//!
//! Scenes are sorted by `scene_id`, so a scene's index is also its tie-breaking rank. The
//! grid is uniform, so the regions need no key columns: region `cell` of scene `s` lives at
//! `s · H·W + cell` of one dense array (one `f32` per region: the criterion's score).
//! Detections are grouped by scene in CSR form, each with its class and the cells it touches.
//! Which parts are loaded is decided by [`Needs`]: a strategy that needs no region scores
//! (random, Core-Set) never reads the regions table, and only Core-Set loads embeddings.
//!
//! [`Labeled`] is the exclusion state from the ledger: a bit per region, a count per scene
//! (a scene with `H·W` labeled regions has dropped out) and a flag per detection (a detection
//! touching any labeled region of its scene has been returned already and costs nothing).

use std::collections::HashMap;

use tessera_core::geometry::GridShape;
use tessera_core::{ClassId, ClassVocabulary, Extent};

use crate::config::Criterion;

/// What a strategy needs loaded.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Needs {
    /// The region score of this criterion (reads the regions table).
    pub scores: Option<Criterion>,
    /// Scene embeddings (Core-Set).
    pub embeddings: bool,
}

/// Per-scene columns, indexed by scene index (sorted by `scene_id`).
#[derive(Debug, Clone, Default)]
pub struct Scenes {
    /// Scene ids, ascending.
    pub id: Vec<u64>,
    /// Drive log.
    pub log: Vec<u64>,
    /// Capture time, µs since the Unix epoch (UTC).
    pub timestamp: Vec<i64>,
    /// BEV extent `[x_min, x_max, y_min, y_max]` (m).
    pub extent: Vec<[f32; 4]>,
    /// Scene keys (`""`: none), in scene order.
    pub key: SceneKeys,
}

/// The scenes' keys, packed: one string buffer and each key's end.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SceneKeys {
    bytes: String,
    end: Vec<usize>,
}

impl SceneKeys {
    /// Appends the next scene's key (`""`: none).
    pub fn push(&mut self, key: &str) {
        self.bytes.push_str(key);
        self.end.push(self.bytes.len());
    }

    /// The key of scene `s` (`""`: none).
    pub fn get(&self, s: usize) -> &str {
        let start = if s == 0 { 0 } else { self.end[s - 1] };
        &self.bytes[start..self.end[s]]
    }

    /// Keys held.
    pub fn len(&self) -> usize {
        self.end.len()
    }

    /// Whether no key is held.
    pub fn is_empty(&self) -> bool {
        self.end.is_empty()
    }
}

/// Detections grouped by scene (CSR).
#[derive(Debug, Clone, Default)]
pub struct Detections {
    /// Scene `s` owns detections `scene_off[s]..scene_off[s + 1]`.
    pub scene_off: Vec<u32>,
    /// Class of each detection.
    pub class: Vec<ClassId>,
    /// Detection `d` touches cells `cells[cell_off[d]..cell_off[d + 1]]` (ascending).
    pub cell_off: Vec<u32>,
    /// Row-major cell indices.
    pub cells: Vec<u32>,
}

impl Detections {
    /// Detection index range of scene `s`.
    pub fn of_scene(&self, s: usize) -> std::ops::Range<usize> {
        self.scene_off[s] as usize..self.scene_off[s + 1] as usize
    }

    /// Cells touched by detection `d`.
    pub fn cells_of(&self, d: usize) -> &[u32] {
        &self.cells[self.cell_off[d] as usize..self.cell_off[d + 1] as usize]
    }
}

/// Scene embeddings, `dim` values per scene, row-major.
#[derive(Debug, Clone, Default)]
pub struct Embeddings {
    /// Length of every embedding (≥ 1).
    pub dim: usize,
    /// `dim` values per scene, in scene order.
    pub data: Vec<f32>,
}

impl Embeddings {
    /// The embedding of scene `s`.
    pub fn of(&self, s: usize) -> &[f32] {
        &self.data[s * self.dim..(s + 1) * self.dim]
    }
}

/// What the ledger says is labeled already, per pool region and detection.
#[derive(Debug, Clone, Default)]
pub struct Labeled {
    bits: Vec<u64>,
    per_scene: Vec<u32>,
    det: Vec<bool>,
}

impl Labeled {
    pub(crate) fn new(scenes: usize, hw: usize, dets: usize) -> Self {
        Self { bits: vec![0; (scenes * hw).div_ceil(64)], per_scene: vec![0; scenes], det: vec![false; dets] }
    }

    /// Whether region `pos = scene · H·W + cell` is labeled.
    pub fn region(&self, pos: usize) -> bool {
        self.bits[pos / 64] >> (pos % 64) & 1 == 1
    }

    /// Labeled regions of scene `s`.
    pub fn count(&self, s: usize) -> u32 {
        self.per_scene[s]
    }

    /// Whether detection `d` touches a labeled region (it costs nothing again).
    pub fn detection(&self, d: usize) -> bool {
        self.det[d]
    }

    /// Marks a region; returns whether it was newly marked.
    pub(crate) fn mark(&mut self, s: usize, pos: usize) -> bool {
        let (w, b) = (pos / 64, 1u64 << (pos % 64));
        if self.bits[w] & b != 0 {
            return false;
        }
        self.bits[w] |= b;
        self.per_scene[s] += 1;
        true
    }

    pub(crate) fn mark_detection(&mut self, d: usize) {
        self.det[d] = true;
    }
}

/// The unlabeled pool of one model version, ready for selection.
#[derive(Debug, Clone)]
pub struct Pool {
    pub(crate) model_version: String,
    pub(crate) datasets: Vec<std::path::PathBuf>,
    pub(crate) classes: ClassVocabulary,
    pub(crate) grid: GridShape,
    pub(crate) scenes: Scenes,
    pub(crate) index: HashMap<u64, u32>,
    pub(crate) criterion: Option<Criterion>,
    pub(crate) scores: Option<Vec<f32>>,
    pub(crate) dets: Detections,
    pub(crate) embeddings: Option<Embeddings>,
    pub(crate) labeled: Labeled,
}

impl Pool {
    /// The model version the scores come from.
    pub fn model_version(&self) -> &str {
        &self.model_version
    }

    /// The dataset directories the pool was read from, in the order given (empty for a
    /// pool built in memory).
    pub fn datasets(&self) -> &[std::path::PathBuf] {
        &self.datasets
    }

    /// The class vocabulary of the detections (every dataset combined has this one).
    pub fn classes(&self) -> &ClassVocabulary {
        &self.classes
    }

    /// The scene key of scene `s` (`""`: none).
    pub fn scene_key(&self, s: usize) -> &str {
        self.scenes.key.get(s)
    }

    /// The grid shape (uniform over the pool).
    pub fn grid(&self) -> GridShape {
        self.grid
    }

    /// Regions per scene, H·W.
    pub fn hw(&self) -> usize {
        self.grid.len()
    }

    /// Number of scenes.
    pub fn len(&self) -> usize {
        self.scenes.id.len()
    }

    /// Whether the pool has no scene.
    pub fn is_empty(&self) -> bool {
        self.scenes.id.is_empty()
    }

    /// Scene columns.
    pub fn scenes(&self) -> &Scenes {
        &self.scenes
    }

    /// The index of a scene id.
    pub fn scene_index(&self, scene_id: u64) -> Option<usize> {
        self.index.get(&scene_id).map(|&i| i as usize)
    }

    /// Detections.
    pub fn detections(&self) -> &Detections {
        &self.dets
    }

    /// Embeddings, when loaded.
    pub fn embeddings(&self) -> Option<&Embeddings> {
        self.embeddings.as_ref()
    }

    /// The criterion the region scores were loaded for, if any.
    pub fn criterion(&self) -> Option<Criterion> {
        self.criterion
    }

    /// The score of region `cell` of scene `s`, when scores were loaded.
    pub fn score(&self, s: usize, cell: usize) -> Option<f32> {
        self.scores.as_ref().map(|v| v[s * self.hw() + cell])
    }

    /// The scores of scene `s`'s regions, when loaded.
    pub fn scene_scores(&self, s: usize) -> Option<&[f32]> {
        let hw = self.hw();
        self.scores.as_ref().map(|v| &v[s * hw..(s + 1) * hw])
    }

    /// The exclusion state.
    pub fn labeled(&self) -> &Labeled {
        &self.labeled
    }

    /// Whether region `cell` of scene `s` is labeled already.
    pub fn is_labeled(&self, s: usize, cell: usize) -> bool {
        self.labeled.region(s * self.hw() + cell)
    }

    /// Whether scene `s` still has an unlabeled region.
    pub fn is_eligible(&self, s: usize) -> bool {
        (self.labeled.count(s) as usize) < self.hw()
    }

    /// Whether scene `s` was opened by an earlier batch (has a ledger row).
    pub fn is_opened(&self, s: usize) -> bool {
        self.labeled.count(s) > 0
    }

    /// The scene's extent (validated at load).
    pub fn extent(&self, s: usize) -> Extent {
        let [x0, x1, y0, y1] = self.scenes.extent[s];
        Extent::new(x0 as f64, x1 as f64, y0 as f64, y1 as f64).expect("extents are validated at load")
    }

    /// The extent of the scene with this id, if it is in the pool (what a batch's request
    /// needs of the pool).
    pub fn extent_of(&self, scene_id: u64) -> Option<Extent> {
        self.scene_index(scene_id).map(|s| self.extent(s))
    }

    /// Marks region `cell` of scene `s` labeled, and the detections touching it returned.
    /// (The ledger does this; tests and in-memory callers may too.)
    pub fn mark_labeled(&mut self, s: usize, cell: usize) {
        let hw = self.hw();
        if self.labeled.mark(s, s * hw + cell) {
            for d in self.dets.of_scene(s) {
                if self.dets.cells_of(d).binary_search(&(cell as u32)).is_ok() {
                    self.labeled.mark_detection(d);
                }
            }
        }
    }
}

/// One scene given to [`PoolBuilder`].
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSpec {
    /// Scene id.
    pub id: u64,
    /// Drive log.
    pub log: u64,
    /// Capture time (µs, UTC).
    pub timestamp: i64,
    /// Extent.
    pub extent: Extent,
    /// H·W region scores in row-major order, or `None` when the pool has no scores.
    pub scores: Option<Vec<f32>>,
    /// Detections: class and the cells touched (any order; deduplicated and sorted here).
    pub detections: Vec<(ClassId, Vec<u32>)>,
    /// Embedding, when the pool has embeddings.
    pub embedding: Option<Vec<f32>>,
}

/// Builds a pool in memory, for tests, benchmarks and callers that score in-process.
#[derive(Debug, Clone)]
pub struct PoolBuilder {
    model_version: String,
    grid: GridShape,
    criterion: Option<Criterion>,
    classes: ClassVocabulary,
    scenes: Vec<SceneSpec>,
}

impl PoolBuilder {
    /// An empty pool of `model_version` on `grid`; `criterion` names what the scores are
    /// (`None`: the pool has no region scores).
    pub fn new(model_version: &str, grid: GridShape, criterion: Option<Criterion>) -> Self {
        let classes = ClassVocabulary::default();
        Self { model_version: model_version.into(), grid, criterion, classes, scenes: Vec::new() }
    }

    /// The class vocabulary of the detections (default: [`ClassVocabulary::default`]).
    pub fn classes(&mut self, classes: ClassVocabulary) -> &mut Self {
        self.classes = classes;
        self
    }

    /// Adds a scene.
    pub fn scene(&mut self, scene: SceneSpec) -> &mut Self {
        self.scenes.push(scene);
        self
    }

    /// The pool. Panics on inconsistent input (duplicate ids, a score vector of the wrong
    /// length, a cell outside the grid, embeddings on some scenes only): this is a test and
    /// embedding API; data from files goes through [`Pool::load`], which returns errors.
    pub fn build(mut self) -> Pool {
        self.scenes.sort_by_key(|s| s.id);
        let hw = self.grid.len();
        let mut pool = Pool {
            model_version: self.model_version,
            datasets: Vec::new(),
            classes: self.classes,
            grid: self.grid,
            scenes: Scenes::default(),
            index: HashMap::new(),
            criterion: self.criterion,
            scores: self.criterion.map(|_| Vec::with_capacity(self.scenes.len() * hw)),
            dets: Detections { scene_off: vec![0], cell_off: vec![0], ..Default::default() },
            embeddings: None,
            labeled: Labeled::default(),
        };
        let dim = self.scenes.first().and_then(|s| s.embedding.as_ref()).map(|e| e.len());
        if let Some(dim) = dim {
            pool.embeddings = Some(Embeddings { dim, data: Vec::new() });
        }
        for (i, s) in self.scenes.into_iter().enumerate() {
            assert!(pool.index.insert(s.id, i as u32).is_none(), "duplicate scene id {}", s.id);
            let r = s.extent.rect();
            pool.scenes.id.push(s.id);
            pool.scenes.log.push(s.log);
            pool.scenes.timestamp.push(s.timestamp);
            pool.scenes.extent.push([r.x_min as f32, r.x_max as f32, r.y_min as f32, r.y_max as f32]);
            pool.scenes.key.push(""); // pools built in memory carry no keys
            match (&mut pool.scores, s.scores) {
                (Some(all), Some(v)) => {
                    assert_eq!(v.len(), hw, "scene {}: {} scores for {hw} regions", s.id, v.len());
                    assert!(v.iter().all(|x| x.is_finite()), "scene {}: non-finite score", s.id);
                    all.extend(v);
                }
                (None, None) => {}
                _ => panic!("scene {}: scores given for some scenes only", s.id),
            }
            for (class, mut cells) in s.detections {
                assert!(class.index() < pool.classes.len(), "scene {}: {class} outside the vocabulary", s.id);
                cells.sort_unstable();
                cells.dedup();
                assert!(cells.iter().all(|&c| (c as usize) < hw), "scene {}: cell outside grid", s.id);
                pool.dets.class.push(class);
                pool.dets.cells.extend(cells);
                pool.dets.cell_off.push(pool.dets.cells.len() as u32);
            }
            pool.dets.scene_off.push(pool.dets.class.len() as u32);
            match (&mut pool.embeddings, s.embedding) {
                (Some(e), Some(v)) => {
                    assert_eq!(v.len(), e.dim, "scene {}: embedding length", s.id);
                    e.data.extend(v);
                }
                (None, None) => {}
                _ => panic!("scene {}: embeddings given for some scenes only", s.id),
            }
        }
        pool.labeled = Labeled::new(pool.len(), hw, pool.dets.class.len());
        pool
    }
}

impl Pool {
    /// A pool of the scenes `picked` — `(pool, scene index)` pairs in ascending scene id —
    /// with their detections, exclusion state and (when `criterion` is given, which every
    /// part was loaded with) scores; model version, grid, classes and datasets are `like`'s
    /// (every part shares them). No embeddings. (The streaming path's group pools, and its
    /// pool of the scenes a walk opens.)
    pub(crate) fn gather<'a>(
        like: &Pool,
        criterion: Option<Criterion>,
        picked: impl IntoIterator<Item = (&'a Pool, usize)>,
    ) -> Pool {
        let hw = like.hw();
        let mut out = Pool {
            model_version: like.model_version.clone(),
            datasets: like.datasets.clone(),
            classes: like.classes,
            grid: like.grid,
            scenes: Scenes::default(),
            index: HashMap::new(),
            criterion,
            scores: criterion.map(|_| Vec::new()),
            dets: Detections { scene_off: vec![0], cell_off: vec![0], ..Default::default() },
            embeddings: None,
            labeled: Labeled::default(),
        };
        let (mut labeled_cells, mut returned) = (Vec::new(), Vec::new());
        for (p, s) in picked {
            let i = out.scenes.id.len();
            debug_assert!(out.scenes.id.last().is_none_or(|&last| last < p.scenes.id[s]), "ascending ids");
            out.index.insert(p.scenes.id[s], i as u32);
            out.scenes.id.push(p.scenes.id[s]);
            out.scenes.log.push(p.scenes.log[s]);
            out.scenes.timestamp.push(p.scenes.timestamp[s]);
            out.scenes.extent.push(p.scenes.extent[s]);
            out.scenes.key.push(p.scenes.key.get(s));
            if let Some(all) = &mut out.scores {
                all.extend_from_slice(p.scene_scores(s).expect("every part has scores"));
            }
            // A scenes-only pool (the streaming path's scenes table) has no detections or
            // exclusion state yet.
            let dets = if p.dets.scene_off.is_empty() { 0..0 } else { p.dets.of_scene(s) };
            for d in dets {
                out.dets.class.push(p.dets.class[d]);
                out.dets.cells.extend_from_slice(p.dets.cells_of(d));
                out.dets.cell_off.push(out.dets.cells.len() as u32);
                returned.push(p.labeled.detection(d));
            }
            out.dets.scene_off.push(out.dets.class.len() as u32);
            if !p.labeled.per_scene.is_empty() {
                labeled_cells.extend((0..hw).filter(|&c| p.is_labeled(s, c)).map(|c| (i, c)));
            }
        }
        out.labeled = Labeled::new(out.len(), hw, out.dets.class.len());
        for (i, c) in labeled_cells {
            out.labeled.mark(i, i * hw + c);
        }
        for (d, _) in returned.iter().enumerate().filter(|(_, r)| **r) {
            out.labeled.mark_detection(d);
        }
        out
    }
}
