use std::collections::BTreeMap;

use tessera_core::geometry::GridShape;
use tessera_core::{Action, ClassId, ClassVocabulary, Extent, Grid, RegionId, RotatedBox};
use tessera_store::LabelRow;
use tessera_store::tables::ledger::LedgerEntry;

use super::*;
use crate::input::{DetectionRow, SceneInput, StrategyInput};

fn entry(batch: &str, it: u32, scene: u64, row: u16, col: u16, est: f64, cost: f64) -> LedgerEntry {
    LedgerEntry {
        iteration: it,
        batch_id: batch.into(),
        strategy: "fine".into(),
        scene_id: scene,
        model_version: "m".into(),
        grid: GridShape::new(2, 2).unwrap(),
        region: RegionId { row, col },
        est_cost: est,
        true_cost: Some(cost),
        recorded_at: 0,
    }
}

fn label(batch: &str, scene: u64, track: u64, action: Action, speed: f32, class: &str) -> LabelRow {
    let class: ClassId = ClassVocabulary::DEFAULT.id(class).unwrap();
    LabelRow {
        scene_id: scene,
        log_id: None,
        batch_id: Some(batch.into()),
        region: Some(RegionId { row: 0, col: 0 }),
        track_id: track,
        class,
        bbox: RotatedBox::new(1.0, 1.0, 4.0, 2.0, 0.0).unwrap(),
        action: Some(action),
        speed: Some(speed),
        distance: Some(speed * 3.0),
        lidar_points: Some(track as u32 * 7),
        future: None,
    }
}

fn det(id: u32, h: f32, cells: Vec<u32>) -> DetectionRow {
    DetectionRow {
        det_id: id,
        class: "vehicle".into(),
        score: 0.9,
        bbox: RotatedBox::new(0.0, 0.0, 4.0, 2.0, 0.0).unwrap(),
        pred_entropy: h,
        cells,
    }
}

fn input() -> ReportInput {
    let grid = Grid::new(Extent::new(-10.0, 10.0, -10.0, 10.0).unwrap(), GridShape::new(2, 2).unwrap());
    // Scene 1: detection 0 (H 1.0) touches all four cells, detection 1 (H 0.5) cell 0 only;
    // region scores are the per-cell sums.
    let s1 = SceneInput {
        grid,
        scores: vec![1.5, 1.0, 1.0, 1.0],
        detections: vec![det(0, 1.0, vec![0, 1, 2, 3]), det(1, 0.5, vec![0])],
    };
    let s2 = SceneInput { grid, scores: vec![0.0, 0.0, 3.0, 0.0], detections: vec![det(0, 3.0, vec![2])] };
    let entries = vec![
        entry("b1", 1, 1, 0, 0, 2.0, 2.0),
        entry("b1", 1, 1, 0, 1, 1.0, 1.0),
        entry("b2", 2, 2, 1, 0, 1.0, 3.0),
    ];
    let labels = vec![
        label("b1", 1, 10, Action::Left, 5.0, "vehicle"),
        label("b1", 1, 10, Action::Left, 5.0, "vehicle"), // returned through a second region
        label("b1", 1, 11, Action::Stationary, 0.0, "pedestrian"),
        label("b2", 2, 20, Action::Right, 12.5, "vehicle"),
        label("b2", 2, 21, Action::Straight, 0.7, "cyclist"),
    ];
    let budgets = BTreeMap::from([(1, 3.0), (2, 2.0)]);
    ReportInput {
        strategies: vec![StrategyInput {
            name: "fine".into(),
            entries,
            labels,
            budgets,
            classes: ClassVocabulary::DEFAULT,
        }],
        scenes: BTreeMap::from([
            (1, s1),
            (2, s2),
            (3, SceneInput { grid, scores: vec![0.0; 4], detections: vec![] }),
        ]),
        truth: None,
        maps: None,
        experiment: None,
        classes: ClassVocabulary::DEFAULT,
    }
}

#[test]
fn histograms_count_distinct_actors_per_unit_of_cost() {
    let h = selection_histograms(&input());
    let by = |k: &str| h.iter().find(|x| x.key == k).unwrap();
    // Cost 6; actors 10 (left), 11 (stationary), 20 (right), 21 (straight): 10 counts once.
    let action = &by("action").series[0];
    assert_eq!(action.counts, [1, 1, 1, 1, 0]);
    assert_eq!(action.cost, 6.0);
    assert_eq!(action.per_cost, [1.0 / 6.0, 1.0 / 6.0, 1.0 / 6.0, 1.0 / 6.0, 0.0]);
    // Speeds 5.0, 0.0, 12.5, 0.7 into [0, .5, 2, 4, 6, 8, 10, 12, 14).
    assert_eq!(by("speed").series[0].counts, [1, 1, 0, 1, 0, 0, 0, 1, 0]);
    assert_eq!(by("class").bins, ["vehicle", "pedestrian", "cyclist"]);
    assert_eq!(by("class").series[0].counts, [2, 1, 1]);
    for hist in &h {
        assert_eq!(hist.series[0].counts.iter().sum::<u64>(), 4, "{}", hist.key);
    }
}

#[test]
fn comparison_counts_each_detection_once_and_keeps_the_per_region_sum_apart() {
    let r = &comparison(&input())[0];
    assert_eq!((r.actors, r.moving, r.turning, r.scenes, r.regions), (4, 3, 2, 2, 3));
    assert_eq!(r.cost, 6.0);
    // Distinct: scene 1 detections 0 and 1 (1.0 + 0.5) touch cells 0/1; scene 2 detection 0 (3.0).
    assert!((r.entropy_per_cost - 4.5 / 6.0).abs() < 1e-12);
    // Per region: 1.5 + 1.0 (scene 1) + 3.0 (scene 2): detection 0 of scene 1 counted twice.
    assert!((r.region_entropy_per_cost - 5.5 / 6.0).abs() < 1e-12);
    assert_eq!(r.turning_per_cost, 2.0 / 6.0);
    assert_eq!(r.budget, 5.0);
    // Iteration 2 spent 3 of 2.
    assert_eq!((r.overshoot, r.iterations_over), (1.0, 1));
}

#[test]
fn iterations_split_spend_scenes_and_new_actors() {
    let inp = input();
    let its = iterations(&inp.strategies[0], &class_names(&inp));
    assert_eq!(its.len(), 2);
    assert_eq!((its[0].estimated, its[0].cost, its[0].overshoot, its[0].scenes), (3.0, 3.0, 0.0, 1));
    assert_eq!(its[0].actors_by_class, [1, 1, 0]);
    assert_eq!((its[1].cost, its[1].overshoot, its[1].budget), (3.0, 1.0, Some(2.0)));
    assert_eq!(its[1].actors_by_class, [1, 0, 1]);
}

#[test]
fn sample_scenes_rank_by_selected_value_then_draw_with_the_seed() {
    let inp = input();
    // Scene 2's labeled region scores 3.0, scene 1's 1.5 + 1.0.
    let picks = sample_scenes(&inp, 1, 1, 7);
    assert_eq!(picks[0], (2, Pick::Valuable("fine".into())));
    assert_eq!(picks.len(), 2);
    assert_ne!(picks[1].0, 2);
    assert_eq!(picks, sample_scenes(&inp, 1, 1, 7), "seeded");
    assert_eq!(sample_scenes(&inp, 5, 5, 1).len(), 3, "no scene twice");
}
