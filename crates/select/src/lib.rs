//! Tessera's selector: reads the committed score tables and the ledger, and spends a labeling
//! budget on regions of scenes with the strategies of Segal et al., "Just Label What You
//! Need" (§3.2 and the §4 baselines).
//!
//! # Design
//!
//! A selection job is a batch computation over three Parquet tables (`scenes`, `regions`,
//! `detections`, hive-partitioned by `model=<v>/date=<d>`) and the append-only ledger. It
//! runs in four steps, each its own module:
//!
//! 1. **Read** ([`Pool::load`], modules `files` and `read`). Only the columns the strategy
//!    [`Needs`] are projected, one parallel task per (file, row group). The pool is columnar
//!    and compact: scenes sorted by id; region scores in one dense `f32` array indexed
//!    `scene · H·W + cell` (the grid is uniform, so no region keys are stored); detections in
//!    CSR form with their class and touched cells. A strategy that needs no region scores
//!    never reads the regions table; only Core-Set loads embeddings. Every value used is
//!    validated (NaN or inf is a [`ReadError::NotFinite`] naming file, column and row).
//! 2. **Exclude** ([`Ledger`], [`Pool::exclude`]). Labeled regions are never selected again,
//!    their detections cost nothing again, their scenes are opened already; a fully labeled
//!    scene drops out.
//! 3. **Select** ([`Strategy`]: [`Fine`], [`Coarse`], [`RandomScenes`], [`RandomRegions`],
//!    [`LearnLoss`], [`CoreSet`], each its own configuration, listed once in
//!    [`StrategyConfig`]). Costs are estimated per set of regions of a scene, each
//!    detection counted once (`cost`); every strategy spends within the budget by the
//!    estimate, breaks ties by scene id then region index, and is deterministic for a seed.
//!    Budget cutoffs never sort all regions: the region greedy loads candidates in value
//!    bands found by a radix histogram, scene rankings are consumed through a partial sort.
//!    The result is checked independently ([`verify`]) before anything is written.
//! 4. **Write** ([`batch_of`], [`Summary`], [`write_batch`]). The batch's files — Parquet
//!    (`batches` table), JSONL with the same fields, and a JSON summary — are
//!    `tessera_store::tables::batches`'s, published as one unit.
//!
//! **Streaming** ([`select_streaming`], module `stream`). Above a pool size
//! ([`Execution`], default a million scenes; `tessera select --streaming` / `--in-memory`
//! force either) the job never holds the region scores of the whole pool: it reads the tables
//! scene group by scene group (a scenes file and the regions and detections files of the same
//! name, as the aggregator commits them), runs each strategy's own per-scene code on the group
//! (scene score, M-chunk cost, whole-scene value, random set cost) and keeps only those
//! summaries and the data of the best-ranked scenes; the strategy's own walk then runs on the
//! summaries, and any scene it opens beyond those kept is loaded by a further pass over just
//! its group, for its exact marginal costs and the fill phase. The batch is the
//! in-memory selector's, row for row. `fine` with M = 0 and Core-Set stay in memory.
//!
//! [`run`] does all four from a [`SelectConfig`]. A top-up after labels returned with true
//! costs (`--continue`) is the same call with the remaining budget: the ledger then holds
//! the first part of the batch, so it is excluded and its actors cost nothing.
//!
//! The selection itself is a pure function of the pool, budget, cost model and seed, so the
//! strategies are tested in memory ([`PoolBuilder`]) against brute force and reference
//! implementations, and end to end through Parquet.

mod config;
mod cost;
mod error;
mod files;
mod inputs;
mod ledger;
mod output;
mod pool;
mod read;
mod reserve;
mod run;
// The random streams are the core's (`tessera_core::rng`); strategies name them `crate::rng`.
pub(crate) use tessera_core::rng;
mod strategies;
mod stream;
#[cfg(any(test, feature = "testing"))]
pub mod testing;

pub use config::{
    Criterion, Execution, ExecutionMode, Level, SceneRanking, SelectConfig, StrategyConfig, UnknownStrategy,
};
pub use error::{
    Copies, ExcludeError, OutputError, ReadError, SelectConfigError, SelectError, StrategyError, StreamError,
};
pub use files::{Progress, ProgressEvent, no_progress};
pub use inputs::BatchInputs;
pub use ledger::{Exclusion, Ledger};
pub use output::{ActorsByClass, PoolStats, Summary, batch_of, write_batch, write_batch_at};
pub use pool::{Detections, Embeddings, Labeled, Needs, Pool, PoolBuilder, SceneKeys, SceneSpec, Scenes};
pub use read::{model_versions, model_versions_of};
pub use reserve::{
    Basis, Calibration, INITIAL, ReserveConfig, ReservePlan, normal_cdf, normal_quantile, selection_budget,
};
pub use run::{SelectOutcome, load_pool, run, select, select_with_reserve};
pub use strategies::{
    Coarse, CoreSet, Fine, LearnLoss, Pick, RandomRegions, RandomScenes, SelectContext, Selection, Strategy,
    StrategyParams, sq_dist, verify,
};
pub use stream::{StreamStats, Streamed, select_streaming, streamable};
pub use tessera_store::tables::{Batch, BatchFiles, BatchRow};
