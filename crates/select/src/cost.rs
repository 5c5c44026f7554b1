//! Estimated cost of sets of regions: each detection counted once per scene.
//!
//! The estimated cost of a set `R` of new regions of one scene is
//!
//! ```text
//! C(R) = per_scene · [R ≠ ∅ and the scene was not opened before]
//!      + per_region · |R|
//!      + Σ actor_cost(class d)  over detections d touching some region of R
//!                                and no region labeled before
//! ```
//!
//! A detection straddling several selected regions is counted once (the annotators return
//! the actor once), and a detection touching an already-labeled region costs nothing (it was
//! returned already). Selection adds regions one at a time; the **marginal** cost of a region
//! is `C(R ∪ {r}) − C(R)`: its overheads plus the detections it touches that are not counted
//! yet. Marginal costs only fall as regions are added, and they sum to `C(R)`; the batch
//! records each region's marginal cost in selection order (the first region of a newly
//! opened scene carries `per_scene`).
//!
//! Sums are formed in a fixed order (detections in scene order), so every path that computes
//! a region's cost — the per-scene state [`SceneCoster`], the whole-scene scatter
//! [`initial_actor_costs`] — gives the same bits, and a cost is monotone under removal of
//! terms (all terms are non-negative), which the lazy greedy relies on.

use tessera_core::CostModel;

use crate::pool::Pool;

/// The running spend of a selection against its budget. Spend is accumulated region by
/// region in selection order, exactly as the batch's `est_cost` column sums, so "fits" here
/// means the batch's total never exceeds the budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spend {
    /// The budget.
    pub budget: f64,
    /// Spent so far.
    pub spent: f64,
}

impl Spend {
    /// Nothing spent yet.
    pub fn new(budget: f64) -> Self {
        Self { budget, spent: 0.0 }
    }

    /// What spending `costs` in order would bring the total to, if within budget.
    pub fn try_spend(&self, costs: impl IntoIterator<Item = f64>) -> Option<f64> {
        let total = costs.into_iter().fold(self.spent, |s, c| s + c);
        (total <= self.budget).then_some(total)
    }

    /// What is left.
    pub fn remaining(&self) -> f64 {
        self.budget - self.spent
    }
}

/// The fixed overhead of one more region of a scene: `per_region`, plus `per_scene` when the
/// scene is not opened yet.
pub fn overhead(cm: &CostModel, opened: bool) -> f64 {
    if opened { cm.per_region } else { cm.per_region + cm.per_scene }
}

/// Adds into `out[cell]` (which the caller zeroes, length H·W) the actor cost of the
/// not-yet-returned detections touching each cell of scene `s`.
pub fn initial_actor_costs(pool: &Pool, cm: &CostModel, s: usize, out: &mut [f64]) {
    let dets = pool.detections();
    for d in dets.of_scene(s) {
        if pool.labeled().detection(d) {
            continue;
        }
        let c = cm.actor_cost(dets.class[d]);
        for &cell in dets.cells_of(d) {
            out[cell as usize] += c;
        }
    }
}

/// The selection state of one scene: which regions this batch selected, which detections are
/// counted (returned before, or touched by a selected region), and the marginal cost of
/// every region.
#[derive(Debug, Clone)]
pub struct SceneCoster {
    scene: u32,
    /// `(cell, local detection)` pairs sorted by cell, then detection.
    pairs: Vec<(u32, u32)>,
    det_cost: Vec<f64>,
    counted: Vec<bool>,
    selected: Vec<u64>,
    opened: bool,
    new_actors: u32,
    unlabeled_actors: u32,
    new_regions: u32,
    hw: u32,
}

impl SceneCoster {
    /// The state of scene `s` before this batch.
    pub fn new(pool: &Pool, cm: &CostModel, s: usize) -> Self {
        let dets = pool.detections();
        let range = dets.of_scene(s);
        let first = range.start;
        let mut pairs = Vec::new();
        let mut det_cost = Vec::with_capacity(range.len());
        let mut counted = Vec::with_capacity(range.len());
        let mut unlabeled_actors = 0;
        for d in range {
            det_cost.push(cm.actor_cost(dets.class[d]));
            let labeled = pool.labeled().detection(d);
            counted.push(labeled);
            let cells = dets.cells_of(d);
            if !labeled && !cells.is_empty() {
                unlabeled_actors += 1;
            }
            pairs.extend(cells.iter().map(|&c| (c, (d - first) as u32)));
        }
        pairs.sort_unstable();
        let hw = pool.hw();
        Self {
            scene: s as u32,
            pairs,
            det_cost,
            counted,
            selected: vec![0; hw.div_ceil(64)],
            opened: pool.is_opened(s),
            new_actors: 0,
            unlabeled_actors,
            new_regions: 0,
            hw: hw as u32,
        }
    }

    /// The scene index.
    pub fn scene(&self) -> usize {
        self.scene as usize
    }

    fn dets_of(&self, cell: u32) -> &[(u32, u32)] {
        let lo = self.pairs.partition_point(|&(c, _)| c < cell);
        let hi = lo + self.pairs[lo..].partition_point(|&(c, _)| c == cell);
        &self.pairs[lo..hi]
    }

    /// Actor cost of the detections touching `cell` that are not counted yet.
    pub fn actor_cost(&self, cell: u32) -> f64 {
        let mut sum = 0.0;
        for &(_, d) in self.dets_of(cell) {
            if !self.counted[d as usize] {
                sum += self.det_cost[d as usize];
            }
        }
        sum
    }

    /// Detections touching `cell` that are not counted yet.
    pub fn uncounted(&self, cell: u32) -> u32 {
        self.dets_of(cell).iter().filter(|&&(_, d)| !self.counted[d as usize]).count() as u32
    }

    /// Marginal cost of adding `cell` now.
    pub fn marginal(&self, cm: &CostModel, cell: u32) -> f64 {
        overhead(cm, self.opened) + self.actor_cost(cell)
    }

    /// Whether this batch selected `cell`.
    pub fn is_selected(&self, cell: u32) -> bool {
        self.selected[cell as usize / 64] >> (cell % 64) & 1 == 1
    }

    /// Whether `cell` may still be selected (not labeled before, not selected now).
    pub fn selectable(&self, pool: &Pool, cell: u32) -> bool {
        !self.is_selected(cell) && !pool.is_labeled(self.scene as usize, cell as usize)
    }

    /// Whether the scene is opened (by an earlier batch, or by a region of this one).
    pub fn opened(&self) -> bool {
        self.opened
    }

    /// Distinct detections newly counted by this batch's regions (the M of the paper).
    pub fn new_actors(&self) -> u32 {
        self.new_actors
    }

    /// Detections of the scene not returned before that touch some region: the most this
    /// scene can contribute towards M.
    pub fn unlabeled_actors(&self) -> u32 {
        self.unlabeled_actors
    }

    /// Selects `cell` and returns its marginal cost. `affected` is called with every cell
    /// whose actor cost fell (cells touched by a newly counted detection, `cell` included).
    pub fn select(&mut self, cm: &CostModel, cell: u32, mut affected: impl FnMut(u32)) -> f64 {
        debug_assert!(!self.is_selected(cell));
        let marginal = self.marginal(cm, cell);
        self.selected[cell as usize / 64] |= 1 << (cell % 64);
        self.opened = true;
        self.new_regions += 1;
        let lo = self.pairs.partition_point(|&(c, _)| c < cell);
        let mut k = lo;
        while k < self.pairs.len() && self.pairs[k].0 == cell {
            let d = self.pairs[k].1 as usize;
            if !self.counted[d] {
                self.counted[d] = true;
                self.new_actors += 1;
                for &(c, dd) in &self.pairs {
                    if dd as usize == d {
                        affected(c);
                    }
                }
            }
            k += 1;
        }
        marginal
    }

    /// The cells touched by some detection of the scene, ascending, each once.
    pub fn touched_cells(&self) -> impl Iterator<Item = u32> + '_ {
        let mut last = None;
        self.pairs.iter().filter_map(move |&(c, _)| {
            let new = last != Some(c);
            last = Some(c);
            new.then_some(c)
        })
    }

    /// Actor costs of every cell into `out` (length H·W, overwritten).
    pub fn actor_costs_into(&self, out: &mut [f64]) {
        out.fill(0.0);
        for &(c, d) in &self.pairs {
            if !self.counted[d as usize] {
                out[c as usize] += self.det_cost[d as usize];
            }
        }
    }

    /// Not-yet-counted detections touching every cell into `out` (length H·W, overwritten).
    pub fn uncounted_into(&self, out: &mut [u32]) {
        out.fill(0);
        for &(c, d) in &self.pairs {
            if !self.counted[d as usize] {
                out[c as usize] += 1;
            }
        }
    }

    /// Grid cells of the scene, H·W.
    pub fn hw(&self) -> u32 {
        self.hw
    }
}
