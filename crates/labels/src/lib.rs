//! Tessera's labels stage: what happens between a batch leaving the selector and the
//! trainer receiving its partial supervision (paper §3, Algorithm 1 lines "label" and
//! eq. 1, 2, 5, 6).
//!
//! # Design
//!
//! A batch's life here is a chain of small steps, each a module with its own error type:
//!
//! 1. **Request** ([`Request`], `request`): the selector's batch
//!    ([`Batch`](tessera_store::tables::Batch)) plus each scene's extent becomes, per scene, the grid over that extent and the
//!    requested regions (sorted, deduplicated, bounds checked against the grid).
//! 2. **Oracle** ([`oracle_answer`], pure): the simulated annotators return every actor of
//!    the [`GroundTruth`] whose box has *any part* inside a requested region — exactly
//!    [`cells_touched`](tessera_core::geometry::cells_touched), the rule the scores and the
//!    cost estimates use — one row per (actor, region it came through).
//! 3. **Ingest** ([`read_returned`], `ingest`, `jsonl`): real annotation teams return
//!    Parquet (`labels` table) or JSONL; every row is validated (finite numbers, known
//!    codes, positive sizes, the right batch, a requested region, a box near that region),
//!    errors naming file, row/line and field; every requested region must be labeled or
//!    declared empty ([`IngestOptions`]).
//! 4. **True cost** ([`true_cost`], `cost`): the cost model over the actors that came back,
//!    each actor once per scene, nothing again for actors and scenes earlier batches labeled;
//!    per region, the cost of the actors first attributed to it (lowest region index).
//! 5. **Ledger** ([`LedgerDir`], `ledger`): one Parquet file of `ledger` rows per batch
//!    (named by batch id, so a re-ingest is a verified no-op), plus the batch's labels,
//!    both committed atomically; the row types and files are `tessera_store::tables`'s, which
//!    the selector reads too.
//! 6. **Manifest** ([`build_manifest`]): per labeled scene the labeled-region mask and what the
//!    trainer needs to expand it to the anchor resolution, so losses are applied only inside
//!    labeled regions (eq. 6); `python/tessera_manifest` reads it.
//!
//! The initial labeled set `X_L^(0)` ([`initial_set`]) is just another batch (iteration 0,
//! strategy `"initial"`) that goes through the same oracle and ledger.
//!
//! Everything is deterministic: requests are sorted, the oracle's rows are ordered, random
//! choices come from seeded streams, and the only clock (`recorded_at`) is a parameter.

mod answered;
mod cost;
mod ground_truth;
mod ingest;
mod initial;
mod ledger;
mod manifest;
mod oracle;
mod request;

pub use answered::{DEFAULT_REGION_MARGIN_M, EMPTY_REGIONS_KEY, IngestOptions, empty_regions_value};
pub use cost::{PriorLabels, RegionCost, TrueCost, true_cost};
pub use ground_truth::{GroundTruth, GroundTruthError};
pub use ingest::{IngestError, Location, Returned, from_answer, read_returned, validate_rows};
pub use initial::{InitialConfig, InitialError, InitialMode, InitialScene, InitialSet, initial_set};
pub use ledger::{IterationSpend, LedgerDir, LedgerError, LedgerState, Recorded, ledger_entries, now_us};
pub use manifest::{ManifestError, ManifestRow, build_manifest, set_scene_keys};
pub use oracle::{Answer, OracleError, oracle_answer};
pub use request::{BOUNDS_TOLERANCE_M, Request, RequestError, RequestedRegion, SceneRequest};
