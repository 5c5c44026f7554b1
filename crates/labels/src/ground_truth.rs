//! The ground truth the simulated oracle answers from: every actor of every scene.
//!
//! A scene is *covered* when the ground truth knows all its actors — possibly none. Rows
//! cover their scene; a scene without actors is covered only when declared (in memory with
//! [`GroundTruth::cover`], on disk by the directory's coverage declarations,
//! `tessera_store::tables::coverage`), so the oracle can tell "no actors" from "not known"
//! and refuses to answer for scenes it does not cover. A missing directory, or one with
//! neither labels nor declarations, is an error, never an empty truth.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use tessera_core::{Domain, ErrorDomain};
use tessera_store::tables::read_coverage;
use tessera_store::{LabelReadError, LabelRow, TableReadError, layout, read_parquet};

/// Full-scene labels, by scene.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GroundTruth {
    scenes: BTreeMap<u64, Vec<LabelRow>>,
}

/// Why a ground-truth pool could not be read.
#[derive(Debug, thiserror::Error)]
pub enum GroundTruthError {
    /// A file could not be read.
    #[error(transparent)]
    File(#[from] TableReadError),
    /// A row is not a valid label.
    #[error("{path}: {source}")]
    Row {
        /// The file.
        path: PathBuf,
        /// The row and problem.
        source: LabelReadError,
    },
    /// The ground-truth directory does not exist.
    #[error("ground truth {0}: no such directory")]
    Missing(PathBuf),
    /// The directory holds no labels file and declares no scene.
    #[error("ground truth {0}: no labels files (*.parquet) and no coverage declaration (_coverage-*.json)")]
    Empty(PathBuf),
    /// Scenes that must be covered are not.
    #[error("the ground truth does not cover {count} of the scenes asked for, the first: {first:?}")]
    Uncovered {
        /// How many are not covered.
        count: usize,
        /// The first of them (at most 5), ascending.
        first: Vec<u64>,
    },
    /// The same actor appears twice in one scene.
    #[error("{path}: scene {scene_id} has track {track_id} twice")]
    DuplicateActor {
        /// The file.
        path: PathBuf,
        /// Scene.
        scene_id: u64,
        /// Track.
        track_id: u64,
    },
}

impl ErrorDomain for GroundTruthError {
    fn domain(&self) -> Domain {
        match self {
            GroundTruthError::File(e) => e.domain(),
            _ => Domain::User,
        }
    }
}

impl GroundTruth {
    /// Ground truth from rows (their `batch_id` and `region` are ignored).
    pub fn from_rows(rows: impl IntoIterator<Item = LabelRow>) -> Self {
        let mut g = Self::default();
        for r in rows {
            g.scenes.entry(r.scene_id).or_default().push(r);
        }
        g
    }

    /// Declares scenes covered (all their actors are known, possibly none).
    pub fn cover(&mut self, scene_ids: impl IntoIterator<Item = u64>) -> &mut Self {
        for id in scene_ids {
            self.scenes.entry(id).or_default();
        }
        self
    }

    /// Reads every visible `*.parquet` file of `dir` (the `labels` table, as `tessera sim`
    /// writes to `OUT/labels/`) and its coverage declarations, keeping only the scenes in
    /// `only` when given; classes become ids of `classes` (a class not in it is an error).
    pub fn read_dir(
        dir: &Path,
        only: Option<&BTreeSet<u64>>,
        classes: &tessera_core::ClassVocabulary,
    ) -> Result<Self, GroundTruthError> {
        if !dir.is_dir() {
            return Err(GroundTruthError::Missing(dir.to_owned()));
        }
        let files = layout::parquet_files(dir)?;
        let declared = read_coverage(dir)?;
        if files.is_empty() && declared.scenes.is_empty() {
            return Err(GroundTruthError::Empty(dir.to_owned()));
        }
        let mut g = Self::default();
        g.cover(declared.ids().filter(|id| only.is_none_or(|o| o.contains(id))));
        for path in files {
            let mut seen = BTreeSet::new();
            for batch in read_parquet(&path)? {
                let rows = LabelRow::from_batch(&batch, classes)
                    .map_err(|source| GroundTruthError::Row { path: path.clone(), source })?;
                for r in rows {
                    if only.is_some_and(|o| !o.contains(&r.scene_id)) {
                        continue;
                    }
                    if !seen.insert((r.scene_id, r.track_id)) {
                        let (scene_id, track_id) = (r.scene_id, r.track_id);
                        return Err(GroundTruthError::DuplicateActor { path, scene_id, track_id });
                    }
                    g.scenes.entry(r.scene_id).or_default().push(r);
                }
            }
        }
        Ok(g)
    }

    /// Refuses unless every scene of `scene_ids` is covered, naming the first missing.
    pub fn require(&self, scene_ids: impl IntoIterator<Item = u64>) -> Result<(), GroundTruthError> {
        let mut missing: Vec<u64> =
            scene_ids.into_iter().filter(|id| !self.scenes.contains_key(id)).collect();
        if missing.is_empty() {
            return Ok(());
        }
        missing.sort_unstable();
        missing.dedup();
        let count = missing.len();
        missing.truncate(5);
        Err(GroundTruthError::Uncovered { count, first: missing })
    }

    /// The actors of a covered scene; `None` when the scene is not covered.
    pub fn scene(&self, scene_id: u64) -> Option<&[LabelRow]> {
        self.scenes.get(&scene_id).map(Vec::as_slice)
    }

    /// Covered scene ids, ascending.
    pub fn scene_ids(&self) -> impl Iterator<Item = u64> + '_ {
        self.scenes.keys().copied()
    }

    /// Actors over all scenes.
    pub fn actors(&self) -> usize {
        self.scenes.values().map(Vec::len).sum()
    }
}
