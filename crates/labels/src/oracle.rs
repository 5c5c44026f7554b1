//! The simulated oracle (paper eq. 5): for each requested region, every actor whose box has
//! **any part** inside it.
//!
//! "Any part inside" is [`Grid::cells_touched`](tessera_core::Grid::cells_touched) — the same
//! rule the region scores and the estimated costs use — applied on the grid over the scene's
//! own extent. An actor straddling several requested regions is returned once *through each*
//! of them (one [`LabelRow`] per (actor, region), `batch_id` and `region` set), as a labeling
//! tool that serves regions independently would; [`Answer::unique`] is the deduplicated view,
//! each actor once per scene, attributed to its lowest-index requested region. Pure: no I/O.

use std::collections::BTreeSet;

use tessera_core::{Domain, ErrorDomain, RegionId};
use tessera_store::LabelRow;

use crate::ground_truth::GroundTruth;
use crate::request::Request;

/// The labels returned for a request.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Answer {
    /// One row per (actor, requested region it touches), ordered by scene id, region index,
    /// track id.
    pub rows: Vec<LabelRow>,
}

/// Why the oracle could not answer.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OracleError {
    /// The ground truth does not cover a requested scene.
    #[error("batch {batch_id}: the ground truth does not cover scene {scene_id}")]
    UnknownScene {
        /// Batch.
        batch_id: String,
        /// Scene.
        scene_id: u64,
    },
}

impl ErrorDomain for OracleError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

/// Answers `request` from `truth`. See the module docs.
pub fn oracle_answer(request: &Request, truth: &GroundTruth) -> Result<Answer, OracleError> {
    let mut rows = Vec::new();
    let mut touched: Vec<RegionId> = Vec::new();
    for s in &request.scenes {
        let actors = truth.scene(s.scene_id).ok_or_else(|| OracleError::UnknownScene {
            batch_id: request.batch_id.clone(),
            scene_id: s.scene_id,
        })?;
        let mut scene_rows: Vec<(u32, LabelRow)> = Vec::new();
        for a in actors {
            s.grid.cells_touched(&a.bbox, &mut touched);
            for &region in &touched {
                if let Some(p) = s.position(region) {
                    let mut row = a.clone();
                    row.batch_id = Some(request.batch_id.clone());
                    row.region = Some(region);
                    row.log_id = row.log_id.or(Some(s.log_id));
                    scene_rows.push((s.regions[p].index, row));
                }
            }
        }
        scene_rows.sort_by_key(|(i, r)| (*i, r.track_id));
        rows.extend(scene_rows.into_iter().map(|(_, r)| r));
    }
    Ok(Answer { rows })
}

impl Answer {
    /// Each actor once per scene, with `region` set to the lowest-index requested region
    /// it came through; ordered by scene id, then track id.
    pub fn unique(&self) -> Vec<LabelRow> {
        unique(&self.rows)
    }
}

/// The deduplicated view of returned rows (see [`Answer::unique`]): rows are kept in
/// (scene, track) order, the first occurrence in (scene, region index) order winning.
pub fn unique(rows: &[LabelRow]) -> Vec<LabelRow> {
    let mut seen = BTreeSet::new();
    let mut out: Vec<LabelRow> = Vec::new();
    let mut sorted: Vec<&LabelRow> = rows.iter().collect();
    sorted.sort_by_key(|r| (r.scene_id, r.region, r.track_id));
    for r in sorted {
        if seen.insert((r.scene_id, r.track_id)) {
            out.push(r.clone());
        }
    }
    out.sort_by_key(|r| (r.scene_id, r.track_id));
    out
}
