//! Selection by streaming the score tables: the batch of the in-memory selector, row for row,
//! in memory that does not grow with the regions table.
//!
//! # Design
//!
//! The in-memory pool holds every region score (4 bytes × H·W per scene: 1.6 GB at a million
//! 20×20 scenes). Every streamable strategy splits into a *per-scene stage* — a function of
//! one scene's regions, detections and ledger rows — and a *walk* over per-scene summaries in
//! rank order that spends the budget. So:
//!
//! 1. **Scenes.** The scenes table is read whole (identity, extent, key and index),
//!    exactly as [`Pool::load`] reads it, and the ledger is indexed by scene.
//! 2. **Summaries** (one pass over the data). Scene group by scene group — one scenes file and
//!    the regions and detections files of the same name (module `groups`, the aggregator's
//!    layout; other layouts are refused with a typed error) — the group is loaded as a small
//!    [`Pool`], and the strategy's own per-scene code runs on it: `fine`'s scene key, cost
//!    floor and M-chunk cost ([`Fine::scene_key`]), the whole-scene value and cost of `coarse`
//!    and `learnloss`, the random strategies' set costs. Only the summaries are kept (40 bytes
//!    a scene for `fine`, 32 for the whole-scene walk, 20 for the random ones), and the data
//!    of the best-ranked scenes seen so far, up to 64 MiB (module `loaded`): those are the
//!    scenes the walk opens first.
//! 3. **Walk** (one thread), the strategy's own walk over the summaries ([`Resolve`]). A walk
//!    needs a scene's data only for the scenes it opens: their marginal costs are summed into
//!    the running spend in selection order (the bits of the batch's `est_cost` column), and the
//!    fill phase of `fine` runs the region greedy over them. The walk runs on the kept scenes;
//!    at a scene it opens that was not kept it goes on speculatively — charging the scene's
//!    summarised cost — and names it; a further pass over just those scenes' groups loads them
//!    and the walk runs again. It ends when a walk opens only loaded scenes, so its result is
//!    always the in-memory walk's (a rounding-level difference between the speculative and
//!    the exact spend only costs another pass).
//!
//! What stays in memory grows with the scene count, not the region count: the scenes table
//! (identity, extent, key, index), the summaries, the kept and opened scenes, one group at a
//! time, and the batch. Measured at 5,000,000 20×20 scenes (2 billion region rows), `fine`
//! peaks at 1.26 GiB (≈ 265 bytes a scene), so 4 GiB holds about 15 M scenes; the batch itself
//! is as large as the budget buys (with free regions — `per_region = 0` and scenes without
//! detections — that can be millions of rows). `fine` with M = 0 (a region greedy over every
//! region of the pool) and Core-Set (k-center over all embeddings) have no streaming form and
//! are refused ([`StreamError::NotStreamable`]).

mod groups;
mod loaded;

use std::collections::BTreeSet;
use std::sync::Mutex;

use rayon::prelude::*;

use crate::config::{Criterion, Level, SceneRanking, SelectConfig, StrategyConfig};
use crate::error::StreamError;
use crate::files::Progress;
use crate::ledger::{Exclusion, Ledger};
use crate::output::PoolStats;
use crate::pool::Pool;
use crate::read::{SceneTable, read_scene_table};
use crate::strategies::coarse::{WholeKey, walk_whole_scenes, whole_scene_key};
use crate::strategies::fine::{Plan, SceneKey, Scratch};
use crate::strategies::random::{SetCost, random_order, set_cost, walk_random};
use crate::strategies::{Fine, Missing, Resolve, SelectContext, Selection, Strategy};
use groups::{Group, LedgerIndex, Read, groups, load_group};
use loaded::{Keep, Loaded};

/// A strategy's streaming form.
#[derive(Debug, Clone, Copy)]
enum Form {
    /// `fine` with M > 0 (and `learnloss` at region level).
    Chunks(Fine),
    /// Whole scenes by value (`coarse`, `learnloss` at scene level).
    Whole,
    /// Random scenes at a density (1: `random-scenes`).
    Random(f64),
}

fn form(strategy: &StrategyConfig) -> Result<Form, StreamError> {
    let not = |why| Err(StreamError::NotStreamable { strategy: strategy.name(), why });
    match strategy {
        StrategyConfig::Fine(f) if f.m == 0 => not("M = 0 is a region greedy over every region of the pool"),
        StrategyConfig::Fine(f) => Ok(Form::Chunks(*f)),
        StrategyConfig::Coarse(_) => Ok(Form::Whole),
        StrategyConfig::RandomScenes(_) => Ok(Form::Random(1.0)),
        StrategyConfig::RandomRegions(r) => Ok(Form::Random(r.density)),
        StrategyConfig::Learnloss(l) => match l.level {
            Level::Scene => Ok(Form::Whole),
            Level::Region if l.m == 0 => not("M = 0 is a region greedy over every region of the pool"),
            Level::Region => Ok(Form::Chunks(Fine {
                criterion: Criterion::PredictedLoss,
                m: l.m,
                ranking: SceneRanking::Score,
                fill: true,
            })),
        },
        StrategyConfig::Coreset(_) => not("k-center greedy needs every scene embedding at once"),
    }
}

/// Whether `strategy` can be selected by streaming.
pub fn streamable(strategy: &StrategyConfig) -> bool {
    form(strategy).is_ok()
}

/// What the streaming path read and kept.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StreamStats {
    /// Scene groups (scenes files).
    pub groups: u64,
    /// Passes over groups after the summary pass (1 unless a walk met an unloaded scene).
    pub load_passes: u64,
    /// Bytes of the regions and detections files read, over every pass.
    pub bytes_read: u64,
    /// Bytes of the per-scene summaries the walk ran on.
    pub summary_bytes: u64,
    /// Scenes loaded for the exact walk.
    pub loaded_scenes: u64,
}

/// A streaming selection: the selection over `pool` (the scenes the walk opened, and
/// possibly a few more), the exclusion the ledger made, and the whole pool's statistics.
#[derive(Debug, Clone)]
pub struct Streamed {
    /// The loaded scenes: every pick's scene index is into this pool.
    pub pool: Pool,
    /// The selection.
    pub selection: Selection,
    /// What the ledger excluded.
    pub exclusion: Exclusion,
    /// The whole pool (not just `pool`).
    pub pool_stats: PoolStats,
    /// What was read and kept.
    pub stats: StreamStats,
}

/// The summaries of a strategy, by form.
enum Summaries {
    Chunks(Vec<SceneKey>),
    Whole(Vec<WholeKey>),
    /// Set costs indexed by pool scene, and the eligible scenes in the walk's random order.
    Random(Vec<SetCost>, Vec<u32>),
}

impl Summaries {
    fn bytes(&self) -> u64 {
        let b = match self {
            Summaries::Chunks(k) => std::mem::size_of_val(k.as_slice()),
            Summaries::Whole(k) => std::mem::size_of_val(k.as_slice()),
            Summaries::Random(c, e) => {
                std::mem::size_of_val(c.as_slice()) + std::mem::size_of_val(e.as_slice())
            }
        };
        b as u64
    }
}

/// Loads `config`'s pool by streaming and selects with `ctx` (its budget, cost model and seed:
/// the reserve's selection budget and charging model when the caller plans one). See the
/// module docs.
pub fn select_streaming(
    config: &SelectConfig,
    ledger: &Ledger,
    ctx: &SelectContext,
    progress: Progress<'_>,
) -> Result<Streamed, StreamError> {
    select_from(config, ledger, ctx, progress, BTreeSet::new(), loaded::KEEP_BYTES)
}

/// [`select_streaming`] with the pool scenes `needed` loaded before the first walk and
/// `keep_bytes` of scene data kept from pass 1 (tests start it from wrong guesses).
fn select_from(
    config: &SelectConfig,
    ledger: &Ledger,
    ctx: &SelectContext,
    progress: Progress<'_>,
    needed: BTreeSet<u32>,
    keep_bytes: usize,
) -> Result<Streamed, StreamError> {
    let form = form(&config.strategy)?;
    let criterion = config.strategy.needs().scores;
    let table = read_scene_table(&config.data_dirs(), config.model_version.as_deref(), false, progress)?;
    let groups = groups(&table, criterion.is_some())?;
    let (ledger, exclusion) = LedgerIndex::new(&table.pool, ledger, progress)?;
    let mut read = Read::default();
    let walker = Walker { table: &table, groups: &groups, form, criterion, ledger: &ledger, ctx };
    let mut keep = Keep::new(&table.pool, criterion, form, keep_bytes);
    let (mut summaries, detections) = summarise(&walker, &mut keep, &mut read)?;
    let all = &table.pool;
    let eligible = (0..all.len() as u32).filter(|&s| ledger.eligible(all, s)).count() as u64;
    let pool_stats = PoolStats {
        scenes: all.len() as u64,
        eligible_scenes: eligible,
        regions: (all.len() * all.hw()) as u64,
        detections,
    };
    let mut stats =
        StreamStats { groups: groups.len() as u64, summary_bytes: summaries.bytes(), ..Default::default() };
    progress(crate::files::ProgressEvent::Selecting { strategy: config.strategy.name() });
    let kept = keep.into_loaded(&table.pool);
    let (loaded, selection, load_passes) = walker.exact(&mut summaries, kept, needed, &mut read)?;
    stats.load_passes = load_passes;
    stats.bytes_read = read.bytes;
    stats.loaded_scenes = loaded.pool.len() as u64;
    Ok(Streamed { pool: loaded.pool, selection, exclusion, pool_stats, stats })
}

/// Everything the passes and the walks work from.
#[derive(Clone, Copy)]
struct Walker<'a> {
    table: &'a SceneTable,
    groups: &'a [Group],
    form: Form,
    criterion: Option<Criterion>,
    ledger: &'a LedgerIndex,
    ctx: &'a SelectContext,
}

impl Walker<'_> {
    /// Walks `summaries` until a walk opens only loaded scenes, starting from `loaded` (the
    /// scenes kept in pass 1) and `needed` loaded too; returns the loaded scenes, the
    /// selection over them and the number of load passes. (Each walk reorders the summaries
    /// in place; the next reuses their sorted prefix.)
    fn exact(
        &self,
        summaries: &mut Summaries,
        mut loaded: Loaded,
        needed: BTreeSet<u32>,
        read: &mut Read,
    ) -> Result<(Loaded, Selection, u64), StreamError> {
        let mut passes = 0;
        if !needed.is_empty() {
            passes += 1;
            loaded = loaded.extend(self, &needed, read)?;
        }
        loop {
            let missed = Mutex::new(Vec::new());
            let src = Speculate { loaded: &loaded, missed: &missed };
            let selection =
                walk(summaries, self.form, &src, self.ctx).expect("a speculative walk does not stop");
            let missed = missed.into_inner().unwrap_or_else(|e| e.into_inner());
            if missed.is_empty() {
                let selection = match (self.form, selection) {
                    (Form::Chunks(fine), Walk::Chunks(w)) => loaded.fill(&fine, self.ctx, w),
                    (_, Walk::Plain(sel)) => loaded.localise(sel),
                    (_, Walk::Chunks(_)) => unreachable!("only chunk walks leave chunks"),
                };
                return Ok((loaded, selection, passes));
            }
            passes += 1;
            loaded = loaded.extend(self, &missed.into_iter().collect(), read)?;
        }
    }
}

/// Pass 1: every group's summaries, the pool's detection count, and the scenes whose data
/// is kept for the walk (`keep`).
fn summarise(w: &Walker<'_>, keep: &mut Keep, read: &mut Read) -> Result<(Summaries, u64), StreamError> {
    let Walker { table, groups, form, criterion, ledger, ctx } = *w;
    let n = table.pool.len();
    let eligible = (0..n as u32).filter(|&s| ledger.eligible(&table.pool, s)).count();
    let mut out = match form {
        // Sized up front: growing by doubling would hold up to twice the summaries.
        Form::Chunks(_) => Summaries::Chunks(Vec::with_capacity(eligible)),
        Form::Whole => Summaries::Whole(Vec::with_capacity(eligible)),
        Form::Random(_) => {
            Summaries::Random(vec![SetCost { cost: 0.0, terms: 0 }; n], Vec::with_capacity(eligible))
        }
    };
    let mut detections = 0u64;
    for g in groups.iter().filter(|g| !g.members.is_empty()) {
        let pool = load_group(table, g, &g.members, criterion, ledger, read)?;
        detections += pool.detections().class.len() as u64;
        let local: Vec<usize> = (0..pool.len()).filter(|&i| pool.is_eligible(i)).collect();
        let global = |i: usize| g.members[i];
        let start = match &out {
            Summaries::Chunks(k) => k.len(),
            Summaries::Whole(k) => k.len(),
            Summaries::Random(..) => 0,
        };
        match (&mut out, form) {
            (Summaries::Chunks(keys), Form::Chunks(fine)) => {
                let scores = pool.scores.as_deref().expect("loaded with scores");
                // The in-memory walk is lazy for the Score ranking: scores read from files are
                // never negative (the reader refuses them), which is its other condition.
                let plan = if fine.ranking == SceneRanking::Score { Plan::Known } else { Plan::Built };
                let cm = &ctx.cost_model;
                keys.par_extend(local.par_iter().map_init(Scratch::default, |scratch, &i| {
                    let mut k = fine.scene_key(&pool, cm, scores, i, plan, scratch);
                    k.scene = global(i);
                    k
                }));
            }
            (Summaries::Whole(keys), Form::Whole) => {
                let scores = pool.scores.as_deref().expect("loaded with scores");
                keys.par_extend(local.par_iter().map(|&i| {
                    let mut k = whole_scene_key(&pool, ctx, scores, i);
                    k.1 = global(i);
                    k
                }));
            }
            (Summaries::Random(costs, eligible), Form::Random(density)) => {
                let got: Vec<SetCost> = local.par_iter().map(|&i| set_cost(&pool, ctx, density, i)).collect();
                for (&i, c) in local.iter().zip(got) {
                    costs[global(i) as usize] = c;
                }
                eligible.extend(local.iter().map(|&i| global(i)));
            }
            _ => unreachable!("summaries are made for their form"),
        }
        let ranks: Vec<(f64, u32)> = match &out {
            Summaries::Chunks(k) => k[start..].iter().map(|k| (k.key, k.scene)).collect(),
            Summaries::Whole(k) => k[start..].iter().map(|k| (k.0, k.1)).collect(),
            Summaries::Random(..) => Vec::new(),
        };
        keep.offer(&pool, &local, &ranks);
    }
    if let Summaries::Random(_, eligible) = &mut out {
        eligible.sort_unstable();
        *eligible = random_order(ctx.seed, std::mem::take(eligible));
    }
    Ok((out, detections))
}

/// A walk's result before the fill.
enum Walk {
    Chunks(crate::strategies::fine::Walked),
    Plain(Selection),
}

fn walk(
    summaries: &mut Summaries,
    form: Form,
    src: &impl Resolve,
    ctx: &SelectContext,
) -> Result<Walk, Missing> {
    Ok(match (summaries, form) {
        (Summaries::Chunks(keys), Form::Chunks(fine)) => Walk::Chunks(fine.walk_chunks(keys, src, ctx)?),
        (Summaries::Whole(keys), Form::Whole) => Walk::Plain(walk_whole_scenes(keys, src, ctx)?),
        (Summaries::Random(costs, order), Form::Random(density)) => {
            Walk::Plain(walk_random(order, src, ctx, density, |s| costs[s as usize])?)
        }
        _ => unreachable!("summaries are made for their form"),
    })
}

/// The loaded scenes, and a record of every other scene the walk opens (charged its
/// summarised cost, so the walk goes on as it would).
struct Speculate<'a> {
    loaded: &'a Loaded,
    missed: &'a Mutex<Vec<u32>>,
}

impl Resolve for Speculate<'_> {
    fn resolve(&self, s: u32) -> Option<(&Pool, usize)> {
        self.loaded.local.get(&s).map(|&i| (&self.loaded.pool, i as usize))
    }

    fn miss(&self, s: u32) -> Result<(), Missing> {
        self.missed.lock().unwrap_or_else(|e| e.into_inner()).push(s);
        Ok(())
    }
}

#[cfg(test)]
mod tests;
