//! Region-level lazy greedy: repeatedly take the region of highest current value that fits.
//!
//! Used by `fine` with M = 0 (over every scene) and by its fill phase (over the scenes the
//! batch opened). A region's value is `score / max(marginal cost, min_cost)`; marginal costs
//! only fall as regions are added (a detection counted by one region makes its neighbours
//! cheaper; a scene's first region carries `per_scene`), so values only rise.
//!
//! **No sort of all regions.** The candidates are loaded into a max-heap in *bands* of value:
//! a radix histogram of the current values (top 16 bits of the `f64`, weighted by cost) finds
//! the threshold `lo` above which the fitting candidates cost about twice the remaining
//! budget, and only the regions with value in `[lo, hi)` are pushed. Invariant: every
//! selectable region that fits and whose current value is ≥ `hi` (the lowest band loaded) has
//! a heap entry with its current value — a region whose value rises (its cost fell) is
//! pushed again if it reaches `hi`; a band loads current values. So the heap's top is the
//! global best while the heap is non-empty; when it empties, the next band is loaded, until
//! the band reaches `-∞`. Entries whose value is below the region's current value are stale
//! and skipped. A popped region that does not fit is dropped (its cost can only fall through
//! a change, which pushes it again).
//!
//! Ties: value descending, then scene index ascending, then cell ascending.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use rayon::prelude::*;
use tessera_core::CostModel;

use super::{Pick, Selection};
use crate::cost::{SceneCoster, Spend, initial_actor_costs, overhead};
use crate::pool::Pool;

#[derive(Debug, Clone, Copy)]
struct Entry {
    value: f64,
    scene: u32,
    cell: u32,
}

impl PartialEq for Entry {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        self.value.total_cmp(&o.value).then(o.scene.cmp(&self.scene)).then(o.cell.cmp(&self.cell))
    }
}

const BUCKETS: usize = 1 << 15;
/// At most this many entries per band, so that free regions cannot flood the heap at once.
const MAX_BAND: u64 = 1 << 22;
const SCENES_PER_TASK: usize = 512;

fn bucket(v: f64) -> usize {
    ((v.to_bits() >> 48) as usize).min(BUCKETS - 1)
}

/// The region-level greedy over a pool, with the per-scene states of the scenes it touched.
pub(crate) struct RegionGreedy<'p> {
    pub pool: &'p Pool,
    pub cm: &'p CostModel,
    pub scores: &'p [f32],
    pub states: HashMap<u32, SceneCoster>,
}

impl RegionGreedy<'_> {
    /// Calls `f(cell, value, marginal)` for every candidate of scene `s` that fits `spend`
    /// and has a positive score.
    fn candidates(&self, s: usize, spend: Spend, scratch: &mut Vec<f64>, mut f: impl FnMut(u32, f64, f64)) {
        let (pool, cm) = (self.pool, self.cm);
        if !pool.is_eligible(s) {
            return;
        }
        let hw = pool.hw();
        scratch.clear();
        scratch.resize(hw, 0.0);
        let state = self.states.get(&(s as u32));
        let opened = match state {
            Some(st) => {
                st.actor_costs_into(scratch);
                st.opened()
            }
            None => {
                initial_actor_costs(pool, cm, s, scratch);
                pool.is_opened(s)
            }
        };
        let ov = overhead(cm, opened);
        let scores = &self.scores[s * hw..(s + 1) * hw];
        for (c, &score) in scores.iter().enumerate() {
            if score <= 0.0 || pool.is_labeled(s, c) || state.is_some_and(|st| st.is_selected(c as u32)) {
                continue;
            }
            let m = ov + scratch[c];
            if spend.spent + m > spend.budget {
                continue;
            }
            f(c as u32, cm.value(score as f64, m), m);
        }
    }

    /// The lower end of the next band below `hi`.
    fn threshold(&self, scope: &[u32], hi: f64, spend: Spend) -> f64 {
        let hist = scope
            .par_chunks(SCENES_PER_TASK)
            .map(|chunk| {
                let mut h = vec![(0.0f64, 0u64); BUCKETS];
                let mut scratch = Vec::new();
                for &s in chunk {
                    self.candidates(s as usize, spend, &mut scratch, |_, v, m| {
                        if v < hi {
                            let b = &mut h[bucket(v)];
                            b.0 += m;
                            b.1 += 1;
                        }
                    });
                }
                h
            })
            .reduce(
                || vec![(0.0, 0); BUCKETS],
                |mut a, b| {
                    for (x, y) in a.iter_mut().zip(b) {
                        x.0 += y.0;
                        x.1 += y.1;
                    }
                    a
                },
            );
        let target = 2.0 * spend.remaining();
        let (mut weight, mut count) = (0.0, 0u64);
        for k in (0..BUCKETS).rev() {
            weight += hist[k].0;
            count += hist[k].1;
            if (weight > target || count >= MAX_BAND) && k > 0 {
                return f64::from_bits((k as u64) << 48);
            }
        }
        f64::NEG_INFINITY
    }

    fn load(&self, scope: &[u32], lo: f64, hi: f64, spend: Spend) -> Vec<Entry> {
        scope
            .par_chunks(SCENES_PER_TASK)
            .flat_map_iter(|chunk| {
                let mut out = Vec::new();
                let mut scratch = Vec::new();
                for &s in chunk {
                    self.candidates(s as usize, spend, &mut scratch, |cell, value, _| {
                        if value >= lo && value < hi {
                            out.push(Entry { value, scene: s, cell });
                        }
                    });
                }
                out
            })
            .collect()
    }

    /// Runs the greedy over the scenes of `scope` (ascending indices).
    pub fn run(&mut self, scope: &[u32], spend: &mut Spend, sel: &mut Selection) {
        let (pool, cm, scores) = (self.pool, self.cm, self.scores);
        let hw = pool.hw();
        let mut heap: BinaryHeap<Entry> = BinaryHeap::new();
        let mut hi = f64::INFINITY;
        let mut affected = Vec::new();
        loop {
            let Some(e) = heap.pop() else {
                if hi == f64::NEG_INFINITY {
                    break;
                }
                let lo = self.threshold(scope, hi, *spend);
                heap = BinaryHeap::from(self.load(scope, lo, hi, *spend));
                hi = lo;
                continue;
            };
            let st =
                self.states.entry(e.scene).or_insert_with(|| SceneCoster::new(pool, cm, e.scene as usize));
            if !st.selectable(pool, e.cell) {
                continue;
            }
            let s = e.scene as usize;
            let m = st.marginal(cm, e.cell);
            let score = scores[s * hw + e.cell as usize] as f64;
            if cm.value(score, m) > e.value {
                continue; // stale: a newer entry carries the current value
            }
            if spend.spent + m > spend.budget {
                sel.skipped += 1;
                continue;
            }
            let was_opened = st.opened();
            affected.clear();
            st.select(cm, e.cell, |c| affected.push(c));
            spend.spent += m;
            sel.picks.push(Pick { scene: e.scene, cell: e.cell, est_cost: m, score });
            if !was_opened && cm.per_scene > 0.0 {
                affected.clear();
                affected.extend(0..hw as u32);
            }
            affected.sort_unstable();
            affected.dedup();
            for &c in &affected {
                let sc = scores[s * hw + c as usize];
                if sc <= 0.0 || !st.selectable(pool, c) {
                    continue;
                }
                let m = st.marginal(cm, c);
                let value = cm.value(sc as f64, m);
                if spend.spent + m <= spend.budget && value >= hi {
                    heap.push(Entry { value, scene: e.scene, cell: c });
                }
            }
        }
    }
}
