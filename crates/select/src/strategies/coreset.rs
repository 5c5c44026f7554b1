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
//! Time O(N · k · d) for N candidates, k centres (initial and picked), d dimensions; memory
//! O(N): each candidate keeps only its running distance to the nearest centre, updated with
//! the newest centre in the same parallel pass that finds the next farthest candidate.

use rayon::prelude::*;

use super::coarse::scene_totals;
use super::{SelectContext, Selection, Strategy, cost_cells, take_set, unlabeled_cells};
use crate::cost::Spend;
use crate::error::StrategyError;
use crate::pool::{Needs, Pool};
use crate::rng::Rng;

/// k-center greedy. See the [module docs](self).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CoreSet;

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
        "coreset"
    }

    fn needs(&self) -> Needs {
        Needs { scores: None, embeddings: true }
    }

    fn select(&self, pool: &Pool, ctx: &SelectContext) -> Result<Selection, StrategyError> {
        let emb = pool
            .embeddings()
            .ok_or(StrategyError::MissingData { strategy: "coreset", what: "scene embeddings" })?;
        let cm = &ctx.cost_model;
        let cand: Vec<u32> = (0..pool.len() as u32).filter(|&s| !pool.is_opened(s as usize)).collect();
        let centres: Vec<u32> = (0..pool.len() as u32).filter(|&s| pool.is_opened(s as usize)).collect();
        let cost: Vec<f64> = cand.par_iter().map(|&s| scene_totals(pool, ctx, None, s as usize).1).collect();
        let mut min_d: Vec<f32> = cand
            .par_iter()
            .map(|&s| {
                centres
                    .iter()
                    .map(|&c| sq_dist(emb.of(s as usize), emb.of(c as usize)))
                    .fold(f32::INFINITY, f32::min)
            })
            .collect();
        let mut active = vec![true; cand.len()];
        let mut sel = Selection::default();
        let mut spend = Spend::new(ctx.budget.get());
        let slack = 1e-9 * spend.budget.abs().max(1.0);
        let take = |i: usize, sel: &mut Selection, spend: &mut Spend, score: f64| {
            let s = cand[i] as usize;
            let cells = unlabeled_cells(pool, s);
            let costs = cost_cells(pool, cm, s, &cells);
            take_set(sel, spend, s, &cells, &costs, |_| score)
        };
        let mut last: Option<usize> = None;
        if centres.is_empty() && !cand.is_empty() {
            let i = Rng::new(ctx.seed, "coreset", 0).below(cand.len() as u64) as usize;
            if spend.spent + cost[i] <= spend.budget + slack {
                take(i, &mut sel, &mut spend, 0.0);
            }
            active[i] = false;
            last = Some(i);
        }
        loop {
            let (spent, budget) = (spend.spent, spend.budget);
            let centre = last.map(|i| emb.of(cand[i] as usize));
            let best = min_d
                .par_iter_mut()
                .zip(active.par_iter_mut())
                .enumerate()
                .with_min_len(1024)
                .filter_map(|(i, (d, act))| {
                    if !*act {
                        return None;
                    }
                    if let Some(c) = centre {
                        *d = d.min(sq_dist(emb.of(cand[i] as usize), c));
                    }
                    if spent + cost[i] > budget + slack {
                        *act = false;
                        return None;
                    }
                    Some((*d, i))
                })
                .reduce_with(|a, b| if b.0 > a.0 || (b.0 == a.0 && b.1 < a.1) { b } else { a });
            let Some((d, i)) = best else { break };
            active[i] = false;
            if take(i, &mut sel, &mut spend, (d as f64).sqrt()) {
                last = Some(i);
            } else {
                last = None;
            }
        }
        Ok(sel)
    }
}
