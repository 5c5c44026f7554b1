//! The partial-supervision manifest (paper eq. 2 and 6): per labeled scene, which regions
//! are labeled, at the grid and at the anchor resolution.
//!
//! [`build`] turns the ledger's state into one [`ManifestRow`] per labeled scene; the table's
//! layout, its row type and its writer are `tessera_store::tables::manifest`'s (spec:
//! `schemas/tables/manifest.json`). The anchor cells come from [`Grid::anchor_cells`], so
//! the border rule is decided once, by the core.
//!
//! A trainer multiplies its per-anchor detection and background losses by `anchor_mask`,
//! and keeps only the labels of `track_ids`, then **sums** (not averages) over the scene.

use std::collections::{BTreeMap, BTreeSet};

use tessera_core::geometry::GridShape;
use tessera_core::{Domain, ErrorDomain, Extent, Grid};
pub use tessera_store::tables::ManifestRow;

use crate::ledger::LedgerState;

/// Why a manifest could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    /// No extent is known for a labeled scene.
    #[error("no extent known for labeled scene {scene_id}")]
    UnknownExtent {
        /// Scene.
        scene_id: u64,
    },
    /// A scene was labeled on two grid shapes.
    #[error("scene {scene_id} was labeled on grids {first} and {second}")]
    GridMismatch {
        /// Scene.
        scene_id: u64,
        /// One shape.
        first: GridShape,
        /// Another.
        second: GridShape,
    },
    /// The anchor map has no rows or columns.
    #[error("anchor map {rows}x{cols} must have at least one row and column")]
    EmptyAnchors {
        /// Rows.
        rows: u16,
        /// Columns.
        cols: u16,
    },
}

impl ErrorDomain for ManifestError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

/// Sets each row's scene key from `key_of` (`""` or `None`: no key), e.g.
/// `|id| pool.scene_index(id).map(|s| pool.scene_key(s))`.
pub fn set_scene_keys<'k>(rows: &mut [ManifestRow], key_of: impl Fn(u64) -> Option<&'k str>) {
    for r in rows {
        r.scene_key = key_of(r.scene_id).filter(|k| !k.is_empty()).map(str::to_owned);
    }
}

/// The manifest of everything in the ledger: one row per scene, ascending by id, without
/// scene keys ([`set_scene_keys`] adds them). Extents come from `extent_of`; the anchor map
/// is `anchor_rows × anchor_cols` over the extent.
pub fn build_manifest(
    state: &LedgerState,
    extent_of: impl Fn(u64) -> Option<Extent>,
    anchor_rows: u16,
    anchor_cols: u16,
) -> Result<Vec<ManifestRow>, ManifestError> {
    if anchor_rows == 0 || anchor_cols == 0 {
        return Err(ManifestError::EmptyAnchors { rows: anchor_rows, cols: anchor_cols });
    }
    let mut scenes: BTreeMap<u64, ManifestRow> = BTreeMap::new();
    let mut batches: BTreeMap<u64, BTreeSet<String>> = BTreeMap::new();
    for e in &state.entries {
        let row = match scenes.get_mut(&e.scene_id) {
            Some(r) => r,
            None => {
                let extent =
                    extent_of(e.scene_id).ok_or(ManifestError::UnknownExtent { scene_id: e.scene_id })?;
                let grid = Grid::new(extent, e.grid);
                let (rc, cc) = grid.anchor_cells(anchor_rows as u32, anchor_cols as u32);
                scenes.entry(e.scene_id).or_insert(ManifestRow {
                    scene_id: e.scene_id,
                    last_iteration: e.iteration,
                    grid,
                    region_mask: vec![0; grid.len()],
                    anchor_rows,
                    anchor_cols,
                    anchor_row_cell: rc,
                    anchor_col_cell: cc,
                    track_ids: Vec::new(),
                    batch_ids: Vec::new(),
                    scene_key: None,
                })
            }
        };
        if row.grid.shape() != e.grid {
            let (first, second) = (row.grid.shape(), e.grid);
            return Err(ManifestError::GridMismatch { scene_id: e.scene_id, first, second });
        }
        let i = row.grid.index(e.region).expect("ledger regions are checked against their grid");
        row.region_mask[i as usize] = 1;
        row.last_iteration = row.last_iteration.max(e.iteration);
        batches.entry(e.scene_id).or_default().insert(e.batch_id.clone());
    }
    let mut tracks: BTreeMap<u64, BTreeSet<u64>> = BTreeMap::new();
    for l in &state.labels {
        tracks.entry(l.scene_id).or_default().insert(l.track_id);
    }
    for (id, row) in scenes.iter_mut() {
        row.track_ids = tracks.remove(id).unwrap_or_default().into_iter().collect();
        row.batch_ids = batches.remove(id).unwrap_or_default().into_iter().collect();
    }
    Ok(scenes.into_values().collect())
}
