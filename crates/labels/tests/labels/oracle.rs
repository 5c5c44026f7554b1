//! The oracle against brute force, and the true cost's deduplication.

use std::collections::{BTreeMap, BTreeSet};

use proptest::prelude::*;
use tessera_core::geometry::GridShape;
use tessera_core::{ClassId, CostModel, Extent, Grid, RegionId, RotatedBox};
use tessera_labels::{
    GroundTruth, GroundTruthError, OracleError, PriorLabels, from_answer, oracle_answer, true_cost,
};
use tessera_store::LabelRow;

use tessera_testkit::sampled_cells;

use crate::common::{actor, random_actors, request, rid};

const STEP: f64 = 0.05;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// For every actor and requested region: sampled ⊆ returned ⊆ sampled(box grown by 2·step),
    /// every row carries the batch and its region, and the unique view has each actor once
    /// through its lowest-index region.
    #[test]
    fn oracle_returns_every_actor_with_any_part_inside(
        seed in any::<u64>(),
        rows in 1u64..12,
        cols in 1u64..12,
        x0 in -60.0..0.0f64, w in 10.0..120.0f64, y0 in -60.0..0.0f64, h in 10.0..120.0f64,
        mask_bits in any::<u64>(),
    ) {
        let extent = Extent::new(x0, x0 + w, y0, y0 + h).unwrap();
        let shape = GridShape::new(rows, cols).unwrap();
        let grid = Grid::new(extent, shape);
        let actors = random_actors(seed, 5, extent, 40);
        let requested: Vec<RegionId> =
            grid.regions().enumerate().filter(|(i, _)| mask_bits >> (i % 64) & 1 == 1).map(|(_, r)| r).collect();
        prop_assume!(!requested.is_empty());
        let req = request("b1", 1, shape, extent, &[(5, requested.clone())]);
        let truth = GroundTruth::from_rows(actors.clone());
        let answer = oracle_answer(&req, &truth).unwrap();
        let got: BTreeSet<(u64, RegionId)> = answer.rows.iter().map(|r| (r.track_id, r.region.unwrap())).collect();
        prop_assert_eq!(got.len(), answer.rows.len(), "a (track, region) pair twice");
        let req_set: BTreeSet<RegionId> = requested.iter().copied().collect();
        for a in &actors {
            let inner = sampled_cells(&a.bbox, &grid, STEP);
            let grown = RotatedBox::new(a.bbox.x(), a.bbox.y(), a.bbox.length() + 4.0 * STEP as f32,
                a.bbox.width() + 4.0 * STEP as f32, a.bbox.heading()).unwrap();
            let outer = sampled_cells(&grown, &grid, STEP);
            for r in &req_set {
                let returned = got.contains(&(a.track_id, *r));
                if inner.contains(r) { prop_assert!(returned, "track {} missed in {r}", a.track_id); }
                if returned { prop_assert!(outer.contains(r), "track {} returned in {r} it does not touch", a.track_id); }
            }
        }
        for r in &answer.rows {
            prop_assert_eq!(r.batch_id.as_deref(), Some("b1"));
        }
        let unique = answer.unique();
        let mut lowest: BTreeMap<u64, RegionId> = BTreeMap::new();
        for (t, r) in &got { lowest.entry(*t).and_modify(|l| *l = (*l).min(*r)).or_insert(*r); }
        prop_assert_eq!(unique.len(), lowest.len());
        for u in &unique { prop_assert_eq!(u.region, Some(lowest[&u.track_id])); }
    }
}

#[test]
fn unknown_scenes_are_refused() {
    let e = Extent::default();
    let req = request("b", 1, GridShape::PAPER, e, &[(9, vec![rid(0, 0)])]);
    assert!(matches!(
        oracle_answer(&req, &GroundTruth::default()),
        Err(OracleError::UnknownScene { scene_id: 9, .. })
    ));
    let mut g = GroundTruth::default();
    g.cover([9]);
    assert!(oracle_answer(&req, &g).unwrap().rows.is_empty());
}

fn straddler() -> LabelRow {
    // [−1, 1] × [1, 2] on the paper grid straddles columns 9 and 10 of row 10.
    actor(1, 7, ClassId::from_index(0).unwrap(), RotatedBox::new(0.0, 1.5, 2.0, 1.0, 0.0).unwrap())
}

#[test]
fn an_actor_straddling_two_requested_regions_is_returned_twice_and_costs_once() {
    let e = Extent::default();
    let cm = CostModel { per_region: 0.25, per_scene: 2.0, ..CostModel::PAPER };
    let inside =
        actor(1, 8, ClassId::from_index(1).unwrap(), RotatedBox::new(3.0, 3.0, 0.5, 0.5, 0.0).unwrap());
    let truth = GroundTruth::from_rows([straddler(), inside]);
    let req = request("b", 1, GridShape::PAPER, e, &[(1, vec![rid(10, 9), rid(10, 10)])]);
    let answer = oracle_answer(&req, &truth).unwrap();
    assert_eq!(answer.rows.iter().filter(|r| r.track_id == 7).count(), 2);
    let returned = from_answer(&answer, &req, &Default::default()).unwrap();
    let c = true_cost(&req, &returned, &cm, &PriorLabels::none());
    assert_eq!(c.returned_actors, 2);
    assert_eq!(c.counts.total_actors(), 2);
    assert_eq!(c.total, 2.0 + 2.0 * 0.25 + 2.0);
    // Attribution: the straddler to (10, 9), the lowest index; the other to (10, 10).
    assert_eq!(c.regions[0].actors, 1);
    assert_eq!(c.regions[0].true_cost, 1.0 + 0.25 + 2.0);
    assert_eq!(c.regions[1].true_cost, 1.0 + 0.25);
    let sum: f64 = c.regions.iter().map(|r| r.true_cost).sum();
    assert!((sum - c.total).abs() < 1e-12);
}

#[test]
fn an_actor_labeled_by_an_earlier_batch_is_returned_again_but_costs_nothing() {
    let e = Extent::default();
    let truth = GroundTruth::from_rows([straddler()]);
    let first = request("b1", 1, GridShape::PAPER, e, &[(1, vec![rid(10, 9)])]);
    let second = request("b2", 2, GridShape::PAPER, e, &[(1, vec![rid(10, 10)])]);
    let r2 = from_answer(&oracle_answer(&second, &truth).unwrap(), &second, &Default::default()).unwrap();
    assert_eq!(r2.rows.len(), 1, "the oracle returns the actor again");
    let cm = CostModel { per_scene: 5.0, ..CostModel::PAPER };
    let prior = PriorLabels { actors: [(1, 7)].into(), opened: [1].into() };
    let c = true_cost(&second, &r2, &cm, &prior);
    assert_eq!((c.total, c.relabeled_actors), (0.0, 1));
    // Without the prior (a contract paying for re-drawing) it costs again, and the scene too.
    assert_eq!(true_cost(&second, &r2, &cm, &PriorLabels::none()).total, 6.0);
    let _ = first;
}

#[test]
fn issue_15_4_a_missing_or_empty_ground_truth_is_refused_not_read_as_no_actors() {
    let d = crate::common::TempDir::new("issue-15-4");
    let missing = d.path().join("does-not-exist");
    assert!(
        matches!(GroundTruth::read_dir(&missing, None, &Default::default()), Err(GroundTruthError::Missing(p)) if p == missing)
    );
    let empty = d.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(matches!(
        GroundTruth::read_dir(&empty, None, &Default::default()),
        Err(GroundTruthError::Empty(_))
    ));
    // Asking for scenes no longer declares them covered.
    let only: std::collections::BTreeSet<u64> = [3, 4].into();
    tessera_store::tables::write_coverage(&empty, 3, 4).unwrap();
    let g = GroundTruth::read_dir(&empty, Some(&only), &Default::default()).unwrap();
    assert_eq!(g.scene(3), Some(&[][..]), "declared and empty");
    assert_eq!(g.scene(4), None, "asked for, not declared");
    match g.require([9, 4, 3, 7, 8, 6, 5, 10]) {
        Err(GroundTruthError::Uncovered { count, first }) => {
            assert_eq!((count, first), (7, vec![4, 5, 6, 7, 8]));
        }
        other => panic!("{other:?}"),
    }
    g.require([3]).unwrap();
}
