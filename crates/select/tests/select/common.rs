//! Shared fixtures: temp dirs, random instances, a reference cost model and brute force.

use tessera_core::cost::ClassWeights;
use tessera_core::geometry::GridShape;
use tessera_core::rng::Rng;
use tessera_core::{ClassId, CostModel};
use tessera_select::testing::{self, DetectionRow, RegionScores, SceneRows};
use tessera_select::{Criterion, Ledger, Pool, Selection};
use tessera_store::tables::LedgerEntry;

pub use tessera_testkit::TempDir;

/// A random selection problem.
#[derive(Debug, Clone)]
pub struct Instance {
    pub grid: GridShape,
    pub scenes: Vec<SceneRows>,
    pub ledger: Vec<LedgerEntry>,
    pub cm: CostModel,
    pub budget: f64,
}

pub struct Shape {
    pub max_scenes: u64,
    pub max_side: u64,
    pub max_dets: u64,
    pub labeled: bool,
    pub overheads: bool,
}

pub const SMALL: Shape = Shape { max_scenes: 6, max_side: 3, max_dets: 6, labeled: true, overheads: true };

pub fn instance(seed: u64, shape: &Shape) -> Instance {
    let mut r = Rng::new(seed, "instance", 0);
    let rows = 1 + r.below(shape.max_side);
    let cols = 1 + r.below(shape.max_side);
    let grid = GridShape::new(rows, cols).unwrap();
    let hw = grid.len() as u64;
    let n = 1 + r.below(shape.max_scenes);
    let mut scenes = Vec::new();
    for i in 0..n {
        let mut dets = Vec::new();
        let mut regions = vec![RegionScores::default(); hw as usize];
        for reg in regions.iter_mut() {
            reg.det = if r.below(5) == 0 { 0.0 } else { r.below(3000) as f32 / 1000.0 };
        }
        for _ in 0..r.below(shape.max_dets + 1) {
            let class = ClassId::from_index(r.below(3) as usize).unwrap();
            let c0 = r.below(hw) as u32;
            let mut cells = vec![c0];
            if r.below(2) == 0 && (c0 % cols as u32) + 1 < cols as u32 {
                cells.push(c0 + 1);
            }
            if r.below(3) == 0 && c0 + (cols as u32) < hw as u32 {
                cells.push(c0 + cols as u32);
            }
            if r.below(10) == 0 {
                cells.clear();
            }
            cells.sort_unstable();
            let hp = r.below(1800) as f32 / 1000.0;
            let loss = r.below(1000) as f32 / 100.0;
            for &c in &cells {
                regions[c as usize].pred += hp;
                regions[c as usize].loss += loss;
            }
            dets.push(DetectionRow { class, cells });
        }
        scenes.push(SceneRows {
            scene_id: 1000 + 13 * i + r.below(13),
            log_id: i / 3,
            timestamp: 1_767_225_600_000_000 + i as i64 * 100_000,
            extent: [-50.0, 50.0, -40.0, 40.0],
            regions,
            detections: dets,
            embedding: (0..4).map(|_| r.below(2000) as f32 / 1000.0 - 1.0).collect(),
        });
    }
    // Shuffle the input order: the pool must sort by id.
    let k = scenes.len();
    r.partial_shuffle(&mut scenes, k);
    let mut ledger = Vec::new();
    if shape.labeled {
        let p = [0, 0, 10, 30][r.below(4) as usize];
        for (si, s) in scenes.iter().enumerate() {
            let full = r.below(8) == 0 && si > 0;
            for cell in 0..hw {
                if full || r.below(100) < p {
                    ledger.push(tessera_select::testing::labeled(
                        s.scene_id,
                        "v0",
                        grid,
                        tessera_core::RegionId { row: (cell / cols) as u16, col: (cell % cols) as u16 },
                    ));
                }
            }
        }
    }
    let pick = |r: &mut Rng, v: &[f64]| v[r.below(v.len() as u64) as usize];
    let cm = if shape.overheads {
        CostModel {
            per_actor: 1.0,
            class_weights: ClassWeights::from_pairs(&[
                ("vehicle", 1.0),
                ("pedestrian", pick(&mut r, &[0.5, 1.0, 2.0])),
                ("cyclist", pick(&mut r, &[0.0, 0.75, 1.0])),
            ])
            .unwrap(),
            per_region: pick(&mut r, &[0.0, 0.0, 0.25]),
            per_scene: pick(&mut r, &[0.0, 0.0, 1.0]),
            min_cost: pick(&mut r, &[1.0, 0.5]),
        }
    } else {
        CostModel::PAPER
    };
    let mut inst = Instance { grid, scenes, ledger, cm, budget: 0.0 };
    let total: f64 =
        (0..inst.scenes.len()).map(|s| inst.set_cost(s, &(0..hw as u32).collect::<Vec<_>>())).sum();
    inst.budget = (r.below(1200) as f64 / 1000.0) * total;
    inst
}

impl Instance {
    pub fn labeled(&self, s: usize, cell: u32) -> bool {
        let w = self.grid.cols() as u32;
        let id = self.scenes[s].scene_id;
        self.ledger
            .iter()
            .any(|l| l.scene_id == id && l.region.row as u32 == cell / w && l.region.col as u32 == cell % w)
    }

    pub fn opened(&self, s: usize) -> bool {
        self.ledger.iter().any(|l| l.scene_id == self.scenes[s].scene_id)
    }

    fn det_returned(&self, s: usize, d: &DetectionRow) -> bool {
        d.cells.iter().any(|&c| self.labeled(s, c))
    }

    /// Reference estimated cost of new cells `cells` (unlabeled) of input scene `s`.
    pub fn set_cost(&self, s: usize, cells: &[u32]) -> f64 {
        let cells: Vec<u32> = cells.iter().copied().filter(|&c| !self.labeled(s, c)).collect();
        if cells.is_empty() {
            return 0.0;
        }
        let cm = &self.cm;
        let mut cost = cells.len() as f64 * cm.per_region + if self.opened(s) { 0.0 } else { cm.per_scene };
        for d in &self.scenes[s].detections {
            if !self.det_returned(s, d) && d.cells.iter().any(|c| cells.contains(c)) {
                cost += cm.actor_cost(d.class);
            }
        }
        cost
    }

    /// New actors covered by `cells`, and the scene's unlabeled actors U.
    pub fn actors(&self, s: usize, cells: &[u32]) -> (u32, u32) {
        let mut new = 0;
        let mut total = 0;
        for d in &self.scenes[s].detections {
            if self.det_returned(s, d) || d.cells.is_empty() {
                continue;
            }
            total += 1;
            if d.cells.iter().any(|c| cells.contains(c)) {
                new += 1;
            }
        }
        (new, total)
    }

    pub fn input_index(&self, scene_id: u64) -> usize {
        self.scenes.iter().position(|s| s.scene_id == scene_id).unwrap()
    }

    pub fn pool(&self, criterion: Option<Criterion>, embeddings: bool) -> Pool {
        let mut pool = testing::pool("v1", self.grid, &self.scenes, criterion, embeddings);
        pool.exclude(&Ledger::from_entries(self.ledger.clone()), &tessera_select::no_progress).unwrap();
        pool
    }

    pub fn score(&self, criterion: Criterion, s: usize, cell: u32) -> f64 {
        testing::criterion_score(criterion, &self.scenes[s].regions[cell as usize]) as f64
    }
}

/// The selection grouped by input scene index: cells in selection order.
pub fn by_scene(inst: &Instance, pool: &Pool, sel: &Selection) -> Vec<(usize, Vec<u32>, f64)> {
    let mut out: Vec<(usize, Vec<u32>, f64)> = Vec::new();
    for p in &sel.picks {
        let id = pool.scenes().id[p.scene as usize];
        let s = inst.input_index(id);
        match out.iter_mut().find(|e| e.0 == s) {
            Some(e) => {
                e.1.push(p.cell);
                e.2 += p.est_cost;
            }
            None => out.push((s, vec![p.cell], p.est_cost)),
        }
    }
    out
}

/// Brute force of eq. 8: the best total score of a feasible set of unlabeled regions
/// (budget; every scene with a region covers ≥ min(M, U) new actors).
pub fn exhaustive(inst: &Instance, criterion: Criterion, m: u32) -> f64 {
    let hw = inst.grid.len() as u32;
    let items: Vec<(usize, u32)> = (0..inst.scenes.len())
        .flat_map(|s| (0..hw).map(move |c| (s, c)))
        .filter(|&(s, c)| !inst.labeled(s, c))
        .collect();
    assert!(items.len() <= 16, "instance too large for brute force");
    let mut best = 0.0f64;
    for mask in 0u32..(1 << items.len()) {
        let mut per_scene: Vec<Vec<u32>> = vec![Vec::new(); inst.scenes.len()];
        let mut score = 0.0;
        for (k, &(s, c)) in items.iter().enumerate() {
            if mask >> k & 1 == 1 {
                per_scene[s].push(c);
                score += inst.score(criterion, s, c);
            }
        }
        if score <= best {
            continue;
        }
        let mut cost = 0.0;
        let mut ok = true;
        for (s, cells) in per_scene.iter().enumerate() {
            if cells.is_empty() {
                continue;
            }
            cost += inst.set_cost(s, cells);
            let (new, u) = inst.actors(s, cells);
            if new < m.min(u) {
                ok = false;
                break;
            }
        }
        if ok && cost <= inst.budget + 1e-9 {
            best = score;
        }
    }
    best
}
