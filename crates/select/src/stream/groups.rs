//! Scene groups: the scenes of one scenes file, with the regions and detections files of the
//! same name, loaded as a small [`Pool`] of their own.
//!
//! The aggregator commits a scene's rows of the three tables in one commit, into three files
//! of the same name (`<table>/model=<v>/date=<d>/part-<n>.parquet`), so a group holds every row
//! of its scenes. That is the assumption; data that breaks it is refused while it is read
//! ([`StreamError::SceneOutsideGroup`], [`StreamError::IncompleteScene`],
//! [`StreamError::Ungrouped`]), never selected from partially. Rows may span row groups.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use tessera_schema::Table;
use tessera_store::layout;
use tessera_store::tables::LedgerEntry;

use crate::config::Criterion;
use crate::error::{ExcludeError, ReadError, StreamError};
use crate::files::{Progress, ProgressEvent, no_progress};
use crate::ledger::{Exclusion, Ledger};
use crate::pool::{Labeled, Pool};
use crate::read::{SceneTable, read_detections, read_regions, table_files};

/// One scenes file and its scenes (pool indices, ascending).
pub(crate) struct Group {
    dataset: u16,
    /// Its scenes file (index into the scenes table's files).
    file: u32,
    regions: PathBuf,
    detections: PathBuf,
    /// The pool indices of its scenes (the dataset's copies), ascending.
    pub members: Vec<u32>,
}

/// The path of `path` (a file of `from`'s table in `data_dir`) in table `to`.
fn sibling(data_dir: &Path, from: Table, to: Table, path: &Path) -> PathBuf {
    let rel = path.strip_prefix(data_dir.join(layout::table_dir(from))).unwrap_or(path);
    data_dir.join(layout::table_dir(to)).join(rel)
}

/// The groups of a scenes table, in scenes-file order. Every regions (when `scores`) and
/// detections file must belong to one.
pub(crate) fn groups(table: &SceneTable, scores: bool) -> Result<Vec<Group>, StreamError> {
    let dirs = &table.pool.datasets;
    let model = &table.pool.model_version;
    let mut groups: Vec<Group> = table
        .paths
        .iter()
        .zip(&table.dataset)
        .enumerate()
        .map(|(f, (path, &d))| {
            let dir = &dirs[d as usize];
            Group {
                dataset: d,
                file: f as u32,
                regions: sibling(dir, Table::Scenes, Table::Regions, path),
                detections: sibling(dir, Table::Scenes, Table::Detections, path),
                members: Vec::new(),
            }
        })
        .collect();
    for (s, &f) in table.file.iter().enumerate() {
        groups[f as usize].members.push(s as u32);
    }
    let mut tables = vec![(Table::Detections, "detections")];
    if scores {
        tables.push((Table::Regions, "regions"));
    }
    for (t, name) in tables {
        let (paths, dataset) = table_files(dirs, t, model)?;
        let expected: HashSet<&Path> = groups
            .iter()
            .map(|g| if t == Table::Regions { g.regions.as_path() } else { g.detections.as_path() })
            .collect();
        for (path, &d) in paths.iter().zip(&dataset) {
            if !expected.contains(path.as_path()) {
                let scenes = sibling(&dirs[d as usize], t, Table::Scenes, path);
                return Err(StreamError::Ungrouped {
                    path: path.clone(),
                    missing: "scenes",
                    expected: scenes,
                });
            }
        }
        let found: HashSet<&Path> = paths.iter().map(PathBuf::as_path).collect();
        for (g, scenes) in groups.iter().zip(&table.paths) {
            let mine = if t == Table::Regions { &g.regions } else { &g.detections };
            if !g.members.is_empty() && !found.contains(mine.as_path()) {
                return Err(StreamError::Ungrouped {
                    path: scenes.clone(),
                    missing: name,
                    expected: mine.clone(),
                });
            }
        }
    }
    Ok(groups)
}

/// The ledger's rows by pool scene, checked and counted as [`Pool::exclude`] does.
pub(crate) struct LedgerIndex {
    by_scene: HashMap<u32, Vec<LedgerEntry>>,
}

impl LedgerIndex {
    /// Indexes `ledger` by the scenes of `pool` (a scenes-only pool): the exclusion it makes.
    pub fn new(
        pool: &Pool,
        ledger: &Ledger,
        progress: Progress<'_>,
    ) -> Result<(Self, Exclusion), ExcludeError> {
        let mut ex = Exclusion { rows: ledger.len() as u64, ..Default::default() };
        let mut by_scene: HashMap<u32, Vec<LedgerEntry>> = HashMap::new();
        for (path, row, e) in ledger.rows() {
            if (e.grid.rows(), e.grid.cols()) != (pool.grid().rows(), pool.grid().cols()) {
                return Err(ExcludeError::GridMismatch {
                    path: path.to_owned(),
                    row,
                    scene_id: e.scene_id,
                    found: e.grid,
                    pool: pool.grid(),
                });
            }
            match pool.scene_index(e.scene_id) {
                Some(s) => by_scene.entry(s as u32).or_default().push(e.clone()),
                None => ex.foreign_rows += 1,
            }
        }
        let w = pool.grid().cols() as usize;
        for entries in by_scene.values() {
            let mut cells: Vec<usize> =
                entries.iter().map(|e| e.region.row as usize * w + e.region.col as usize).collect();
            cells.sort_unstable();
            cells.dedup();
            ex.regions += cells.len() as u64;
            ex.scenes_opened += 1;
            ex.scenes_dropped += u64::from(cells.len() == pool.hw());
        }
        progress(ProgressEvent::Ledger { rows: ex.rows, excluded: ex.regions });
        Ok((Self { by_scene }, ex))
    }

    /// Whether pool scene `s` keeps an unlabeled region.
    pub fn eligible(&self, pool: &Pool, s: u32) -> bool {
        let Some(entries) = self.by_scene.get(&s) else { return true };
        let w = pool.grid().cols() as usize;
        let cells: HashSet<usize> =
            entries.iter().map(|e| e.region.row as usize * w + e.region.col as usize).collect();
        cells.len() < pool.hw()
    }

    fn of(&self, members: &[u32]) -> Ledger {
        Ledger::from_entries(members.iter().filter_map(|s| self.by_scene.get(s)).flatten().cloned().collect())
    }
}

/// What a group's loading read.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Read {
    /// Bytes of the files opened (their sizes).
    pub bytes: u64,
}

/// Loads group `g` — every scene of `members` (a subset of its members, ascending) with its
/// detections, the `criterion`'s region scores and the ledger applied — as a pool whose
/// scene `i` is pool scene `members[i]`.
pub(crate) fn load_group(
    table: &SceneTable,
    g: &Group,
    members: &[u32],
    criterion: Option<Criterion>,
    ledger: &LedgerIndex,
    read: &mut Read,
) -> Result<Pool, StreamError> {
    let all = &table.pool;
    let mut pool = Pool::gather(all, None, members.iter().map(|&s| (all, s as usize)));
    // Rows of the group's other scenes, and of scenes whose kept copy is another dataset's,
    // are skipped; a scene of this dataset from another group is refused below.
    let foreign: &(dyn Fn(u64) -> bool + Sync) = &|id: u64| {
        all.scene_index(id).is_some_and(|s| table.owner[s] != g.dataset || table.file[s] == g.file)
    };
    let owner = vec![g.dataset; pool.len()];
    let outside = |e: ReadError| match e {
        ReadError::UnknownScene { path, row, scene_id } if all.scene_index(scene_id).is_some() => {
            StreamError::SceneOutsideGroup { path, row, scene_id }
        }
        e => e.into(),
    };
    let size = |p: &Path| std::fs::metadata(p).map_or(0, |m| m.len());
    read.bytes += size(&g.detections);
    pool.dets = read_detections(
        std::slice::from_ref(&g.detections),
        &[g.dataset],
        &pool,
        &owner,
        Some(foreign),
        &no_progress,
    )
    .map_err(outside)?;
    if let Some(c) = criterion {
        read.bytes += size(&g.regions);
        let scores = read_regions(
            std::slice::from_ref(&g.regions),
            &[g.dataset],
            &pool,
            &owner,
            Some(foreign),
            c,
            &no_progress,
        )
        .map_err(|e| match e {
            ReadError::MissingRegion { scene_id, region_row, region_col } => {
                StreamError::IncompleteScene { path: g.regions.clone(), scene_id, region_row, region_col }
            }
            e => outside(e),
        })?;
        pool.scores = Some(scores);
        pool.criterion = Some(c);
    }
    pool.labeled = Labeled::new(pool.len(), pool.hw(), pool.dets.class.len());
    pool.exclude(&ledger.of(members), &no_progress)?;
    Ok(pool)
}
