//! Core-Set (Sener & Savarese 2018), k-center greedy on scene embeddings.
//!
//! Centres are the scenes with any labeled region (from the ledger); candidates are the
//! scenes with none. With no centre, one candidate drawn with the seed (stream `"coreset"`)
//! is the first centre, and is taken if it fits (its rows carry score 0). Then, repeatedly,
//! the candidate farthest from its nearest centre (squared Euclidean distance in `f32`,
//! [`sq_dist`]; ties by scene id) among those whose whole-scene cost still fits is taken, and
//! becomes a centre; a candidate whose cost no longer fits is dropped for good (the
//! remaining budget only shrinks). Rows carry the distance (not squared) at selection time.
//!
//! **Lazy evaluation** (exact). A candidate's running minimum distance only falls as centres
//! are added, so a value computed against the first `j` centres is an upper bound of its
//! true value. Candidates sit in a max-heap keyed by (running minimum, lower index first),
//! each remembering how many centres its value has seen. The top is popped; if its cost no
//! longer fits it is dropped for good; otherwise it catches up with the centres it has not
//! seen, and if it still ranks at least as high as the next key (an upper bound of every
//! other candidate) it *is* the farthest candidate — ties resolved by index exactly as a full
//! scan would — else it goes back into the heap with its new value. Picks and distances are
//! bit-identical to recomputing every distance every step (a `min` does not depend on the
//! order of its operands), but most candidates are never compared with most centres; a
//! catch-up stops as soon as the value falls below the next key.
//!
//! Time: one parallel pass against the initial centres, then at most O(N · k · d) and in
//! practice a small fraction of it (about a tenth at paper scale: 100,000 × 128, k = 1,000);
//! memory O(N).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::coarse::scene_totals;
use super::{SelectContext, Selection, Strategy, cost_cells, take_set, unlabeled_cells};
use crate::cost::Spend;
use crate::error::StrategyError;
use crate::pool::{Needs, Pool};
use crate::rng::Rng;

/// k-center greedy, and its configuration (`"name": "coreset"`, no parameters). See the
/// module docs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CoreSet;

/// A candidate in the heap: larger distance first, then the lower index (a full scan's
/// tie-break).
#[derive(Debug, Clone, Copy)]
struct Ranked {
    d: f32,
    i: u32,
}

impl Ord for Ranked {
    fn cmp(&self, other: &Self) -> Ordering {
        self.d.total_cmp(&other.d).then_with(|| other.i.cmp(&self.i))
    }
}

impl PartialOrd for Ranked {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl PartialEq for Ranked {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Ranked {}

/// Squared Euclidean distance, summed in eight lanes (a fixed order: the same bits wherever
/// it is called).
pub fn sq_dist(a: &[f32], b: &[f32]) -> f32 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            let d = x[l] - y[l];
            acc[l] += d * d;
        }
    }
    let mut tail = 0.0f32;
    for (x, y) in ra.iter().zip(rb) {
        let d = x - y;
        tail += d * d;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

impl Strategy for CoreSet {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn needs(&self) -> Needs {
        Needs { scores: None, embeddings: true }
    }

    fn select(&self, pool: &Pool, ctx: &SelectContext) -> Result<Selection, StrategyError> {
        let emb = pool
            .embeddings()
            .ok_or(StrategyError::MissingData { strategy: Self::NAME, what: "scene embeddings" })?;
        let cm = &ctx.cost_model;
        let cand: Vec<u32> = (0..pool.len() as u32).filter(|&s| !pool.is_opened(s as usize)).collect();
        let centres: Vec<u32> = (0..pool.len() as u32).filter(|&s| pool.is_opened(s as usize)).collect();
        let cost: Vec<f64> = cand.par_iter().map(|&s| scene_totals(pool, ctx, None, s as usize).1).collect();
        let mut sel = Selection::default();
        let mut spend = Spend::new(ctx.budget.get());
        let slack = 1e-9 * spend.budget.abs().max(1.0);
        let take = |i: usize, sel: &mut Selection, spend: &mut Spend, score: f64| {
            let s = cand[i] as usize;
            let cells = unlabeled_cells(pool, s);
            let costs = cost_cells(pool, cm, s, &cells);
            take_set(sel, spend, s, &cells, &costs, |_| score)
        };
        // Pool indices of the centres in the order they became centres.
        let mut centre_list: Vec<usize> = centres.iter().map(|&c| c as usize).collect();
        let mut first = None;
        if centres.is_empty() && !cand.is_empty() {
            let i = Rng::new(ctx.seed, "coreset", 0).below(cand.len() as u64) as usize;
            if spend.spent + cost[i] <= spend.budget + slack {
                take(i, &mut sel, &mut spend, 0.0);
            }
            centre_list.push(cand[i] as usize); // a centre even when it did not fit
            first = Some(i);
        }
        // One parallel pass against the centres known now; `seen[i]` is how many centres
        // `min_d[i]` accounts for.
        let mut min_d: Vec<f32> = cand
            .par_iter()
            .map(|&s| {
                centre_list
                    .iter()
                    .map(|&c| sq_dist(emb.of(s as usize), emb.of(c)))
                    .fold(f32::INFINITY, f32::min)
            })
            .collect();
        let mut seen = vec![centre_list.len() as u32; cand.len()];
        let mut heap: BinaryHeap<Ranked> = (0..cand.len())
            .filter(|&i| Some(i) != first)
            .map(|i| Ranked { d: min_d[i], i: i as u32 })
            .collect();
        while let Some(top) = heap.pop() {
            let i = top.i as usize;
            if spend.spent + cost[i] > spend.budget + slack {
                continue; // the remaining budget only shrinks: dropped for good
            }
            // Catch up with the unseen centres, but only until the value falls below the
            // next key: then another candidate may be farther, and this one goes back with
            // the (still upper-bound) value it has so far.
            let point = emb.of(cand[i] as usize);
            let next = heap.peek().copied();
            let mut d = min_d[i];
            let mut upto = seen[i] as usize;
            let mut beaten = false;
            while upto < centre_list.len() {
                d = d.min(sq_dist(point, emb.of(centre_list[upto])));
                upto += 1;
                if next.is_some_and(|n| n > (Ranked { d, i: top.i })) {
                    beaten = true;
                    break;
                }
            }
            (min_d[i], seen[i]) = (d, upto as u32);
            let current = Ranked { d, i: top.i };
            if beaten || next.is_some_and(|n| n > current) {
                heap.push(current); // someone else may be farther
                continue;
            }
            if take(i, &mut sel, &mut spend, (d as f64).sqrt()) {
                centre_list.push(cand[i] as usize);
            }
        }
        Ok(sel)
    }
}
