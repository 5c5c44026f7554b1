//! The figures' numbers, computed from a [`ReportInput`]: the selection statistics, the
//! per-iteration spend, the comparison table, and which scenes the views show.

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};

use serde::Serialize;
use tessera_core::rng::Rng;
use tessera_store::LabelRow;

use crate::hist::{
    DISTANCE_EDGES, Histogram, LIDAR_EDGES, SPEED_EDGES, Series, count_categorical, count_numeric,
    numeric_labels,
};
use crate::input::{ReportInput, SceneInput, StrategyInput};

/// The high-level actions, in the labels table's code order.
pub const ACTIONS: [&str; 5] = ["stationary", "straight", "left", "right", "u_turn"];

/// The distinct actors (scene, track) a strategy's ledger returned, each once (its first row).
pub fn distinct_actors(s: &StrategyInput) -> Vec<&LabelRow> {
    let mut seen = HashSet::new();
    s.labels.iter().filter(|r| seen.insert((r.scene_id, r.track_id))).collect()
}

/// The strategy's true cost, summed over its ledger.
pub fn true_cost(s: &StrategyInput) -> f64 {
    s.entries.iter().filter_map(|e| e.true_cost).sum()
}

fn action_name(r: &LabelRow) -> &'static str {
    r.action.map_or("unknown", |a| a.name())
}

/// The class names present in any ledger, in code order of the labels' classes.
pub fn class_names(input: &ReportInput) -> Vec<String> {
    let mut classes: BTreeMap<u8, String> = BTreeMap::new();
    for s in &input.strategies {
        for r in &s.labels {
            classes.entry(r.class.code()).or_insert_with(|| s.classes.name(r.class).to_owned());
        }
    }
    classes.into_values().collect()
}

/// The selection-statistics histograms: labeled actors by action, speed, distance to the
/// SDV, LiDAR points and class, per strategy, per unit of cost.
pub fn selection_histograms(input: &ReportInput) -> Vec<Histogram> {
    let classes = class_names(input);
    let actions: Vec<String> = ACTIONS.map(String::from).to_vec();
    let numeric =
        |key: &str, title: &str, edges: &[f64], unit: &str, f: fn(&LabelRow) -> Option<f32>| Histogram {
            key: key.into(),
            title: title.into(),
            bins: numeric_labels(edges, unit),
            series: input
                .strategies
                .iter()
                .map(|s| {
                    let values = distinct_actors(s).into_iter().filter_map(f).map(f64::from);
                    Series::new(&s.name, count_numeric(values, edges), true_cost(s))
                })
                .collect(),
        };
    let categorical = |key: &str, title: &str, bins: &[String], f: &dyn Fn(&LabelRow) -> String| Histogram {
        key: key.into(),
        title: title.into(),
        bins: bins.to_vec(),
        series: input
            .strategies
            .iter()
            .map(|s| {
                let names: Vec<String> = distinct_actors(s).into_iter().map(f).collect();
                Series::new(&s.name, count_categorical(names.iter().map(String::as_str), bins), true_cost(s))
            })
            .collect(),
    };
    vec![
        categorical("action", "high-level action", &actions, &|r| action_name(r).to_owned()),
        numeric("speed", "speed", &SPEED_EDGES, " m/s", |r| r.speed),
        numeric("distance", "distance to the SDV", &DISTANCE_EDGES, " m", |r| r.distance),
        numeric("lidar", "LiDAR points (simulated counts)", &LIDAR_EDGES, "", |r| {
            r.lidar_points.map(|n| n as f32)
        }),
        categorical("class", "class", &classes, &|r| input.classes.name(r.class).to_owned()),
    ]
}

/// One iteration of one strategy.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IterationStat {
    /// Iteration.
    pub iteration: u32,
    /// Batches (the first and its top-ups).
    pub batches: u32,
    /// The iteration's budget, when the batch summaries were found.
    pub budget: Option<f64>,
    /// The model's estimate of what was selected.
    pub estimated: f64,
    /// True cost spent.
    pub cost: f64,
    /// `max(0, cost − budget)` (0 without a budget).
    pub overshoot: f64,
    /// Scenes with a region labeled in this iteration (the sparsity effect: a region-level
    /// strategy touches many, a scene-level one few).
    pub scenes: u64,
    /// Actors first returned in this iteration, per class (in [`class_names`] order).
    pub actors_by_class: Vec<u64>,
}

/// Each iteration of `s`, in order.
pub fn iterations(s: &StrategyInput, classes: &[String]) -> Vec<IterationStat> {
    /// One iteration's batches, estimate, true cost and scenes.
    #[derive(Default)]
    struct Acc<'a> {
        batches: BTreeSet<&'a str>,
        estimated: f64,
        cost: f64,
        scenes: BTreeSet<u64>,
    }
    let mut by_it: BTreeMap<u32, Acc<'_>> = BTreeMap::new();
    for e in &s.entries {
        let it = by_it.entry(e.iteration).or_default();
        it.batches.insert(&e.batch_id);
        it.estimated += e.est_cost;
        it.cost += e.true_cost.unwrap_or(0.0);
        it.scenes.insert(e.scene_id);
    }
    let iteration_of: HashMap<&str, u32> =
        s.entries.iter().map(|e| (e.batch_id.as_str(), e.iteration)).collect();
    let mut first: HashMap<(u64, u64), (u32, &str)> = HashMap::new();
    for r in &s.labels {
        let Some(&it) = r.batch_id.as_deref().and_then(|b| iteration_of.get(b)) else { continue };
        let slot = first.entry((r.scene_id, r.track_id)).or_insert((it, s.classes.name(r.class)));
        if it < slot.0 {
            *slot = (it, s.classes.name(r.class));
        }
    }
    by_it
        .into_iter()
        .map(|(iteration, Acc { batches, estimated, cost, scenes })| {
            let budget = s.budgets.get(&iteration).copied();
            let actors_by_class = classes
                .iter()
                .map(|c| first.values().filter(|(it, name)| *it == iteration && name == c).count() as u64)
                .collect();
            IterationStat {
                iteration,
                batches: batches.len() as u32,
                budget,
                estimated,
                cost,
                overshoot: budget.map_or(0.0, |b| (cost - b).max(0.0)),
                scenes: scenes.len() as u64,
                actors_by_class,
            }
        })
        .collect()
}

/// One row of the comparison table (`tessera demo` prints it and writes it to
/// `comparison.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ComparisonRow {
    /// Strategy.
    pub strategy: String,
    /// Distinct actors labeled.
    pub actors: u64,
    /// Of which not stationary.
    pub moving: u64,
    /// Of which turning (action left or right).
    pub turning: u64,
    /// Scenes touched.
    pub scenes: u64,
    /// Regions labeled.
    pub regions: u64,
    /// True cost spent.
    pub cost: f64,
    /// Budget given (all iterations; 0 when no summary told it).
    pub budget: f64,
    /// Overshoot summed over the iterations (each `max(0, true cost − budget)`).
    pub overshoot: f64,
    /// Iterations whose true cost exceeded the budget.
    pub iterations_over: u32,
    /// Each iteration's spend.
    pub iterations: Vec<IterationStat>,
    /// Share of labeled actors that move.
    pub moving_share: f64,
    /// Moving actors per unit of cost.
    pub moving_per_cost: f64,
    /// Turning actors per unit of cost.
    pub turning_per_cost: f64,
    /// H_P of the distinct detections touching a labeled region, each counted once, per unit
    /// of cost.
    pub entropy_per_cost: f64,
    /// The labeled regions' scores summed, per unit of cost: a detection counts once per
    /// labeled region it touches (what `entropy_per_cost` was before; it favours whole
    /// scenes, whose regions share their detections).
    pub region_entropy_per_cost: f64,
}

/// The comparison row of each strategy.
pub fn comparison(input: &ReportInput) -> Vec<ComparisonRow> {
    let classes = class_names(input);
    input.strategies.iter().map(|s| comparison_row(s, &input.scenes, &classes)).collect()
}

fn comparison_row(
    s: &StrategyInput,
    scenes: &BTreeMap<u64, SceneInput>,
    classes: &[String],
) -> ComparisonRow {
    let actors = distinct_actors(s);
    let moving = actors.iter().filter(|r| r.action.is_some_and(|a| a.is_moving())).count() as u64;
    let turning = actors.iter().filter(|r| matches!(action_name(r), "left" | "right")).count() as u64;
    let regions: BTreeSet<(u64, u32)> = s
        .entries
        .iter()
        .map(|e| (e.scene_id, e.region.row as u32 * e.grid.cols() as u32 + e.region.col as u32))
        .collect();
    let scene_ids: BTreeSet<u64> = regions.iter().map(|r| r.0).collect();
    let cost = true_cost(s);
    let region_entropy: f64 = regions
        .iter()
        .filter_map(|&(scene, cell)| scenes.get(&scene)?.scores.get(cell as usize).map(|&v| f64::from(v)))
        .sum();
    let entropy: f64 = scene_ids
        .iter()
        .filter_map(|id| scenes.get(id).map(|sc| (id, sc)))
        .flat_map(|(id, sc)| {
            sc.detections
                .iter()
                .filter(|d| d.cells.iter().any(|c| regions.contains(&(*id, *c))))
                .map(|d| f64::from(d.pred_entropy))
        })
        .sum();
    let iterations = iterations(s, classes);
    let per = |x: f64| if cost > 0.0 { x / cost } else { 0.0 };
    ComparisonRow {
        strategy: s.name.clone(),
        actors: actors.len() as u64,
        moving,
        turning,
        scenes: scene_ids.len() as u64,
        regions: regions.len() as u64,
        cost,
        budget: iterations.iter().filter_map(|i| i.budget).sum(),
        overshoot: iterations.iter().map(|i| i.overshoot).sum(),
        iterations_over: iterations.iter().filter(|i| i.overshoot > 0.0).count() as u32,
        iterations,
        moving_share: if actors.is_empty() { 0.0 } else { moving as f64 / actors.len() as f64 },
        moving_per_cost: per(moving as f64),
        turning_per_cost: per(turning as f64),
        entropy_per_cost: per(entropy),
        region_entropy_per_cost: per(region_entropy),
    }
}

/// Why a scene is shown.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Pick {
    /// Among the most valuable by this strategy's selection.
    Valuable(String),
    /// Drawn at random (seeded) from the pool.
    Random,
}

/// The scenes the views show: for each strategy in turn, the `top` scenes whose regions it
/// labeled score highest in sum (a scene already picked is skipped), then `random` other
/// scenes drawn from the pool with `seed`.
pub fn sample_scenes(input: &ReportInput, top: usize, random: usize, seed: u64) -> Vec<(u64, Pick)> {
    let mut out: Vec<(u64, Pick)> = Vec::new();
    for s in &input.strategies {
        let mut value: BTreeMap<u64, f64> = BTreeMap::new();
        let mut seen = BTreeSet::new();
        for e in &s.entries {
            let cell = e.region.row as usize * e.grid.cols() as usize + e.region.col as usize;
            if seen.insert((e.scene_id, cell))
                && let Some(v) = input.scenes.get(&e.scene_id).and_then(|sc| sc.scores.get(cell))
            {
                *value.entry(e.scene_id).or_default() += f64::from(*v);
            }
        }
        let mut ranked: Vec<(u64, f64)> = value.into_iter().collect();
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let new: Vec<u64> =
            ranked.iter().map(|r| r.0).filter(|id| !out.iter().any(|(o, _)| o == id)).take(top).collect();
        out.extend(new.into_iter().map(|id| (id, Pick::Valuable(s.name.clone()))));
    }
    let mut rest: Vec<u64> =
        input.scenes.keys().copied().filter(|id| !out.iter().any(|(o, _)| o == id)).collect();
    let k = random.min(rest.len());
    Rng::new(seed, "report-views", 0).partial_shuffle(&mut rest, k);
    out.extend(rest[..k].iter().map(|&id| (id, Pick::Random)));
    out
}

#[cfg(test)]
#[path = "stats_tests.rs"]
mod tests;
