//! The fast scorer against the scalar reference on random scenes and grids.

use proptest::prelude::*;
use proptest::strategy::ValueTree;
use tessera_core::geometry::GridShape;
use tessera_core::{ClassId, CostModel, Extent, LogId, RotatedBox, SceneId};
use tessera_message::{Detection, OwnedMessage, SceneDims, SceneMeta, decode};
use tessera_score::{Scorer, reference};

fn meta(extent: Extent) -> SceneMeta {
    SceneMeta {
        worker_id: 1,
        sequence: 9,
        scene_id: SceneId(77),
        log_id: LogId(3),
        timestamp_us: 0,
        model_version: "sim".into(),
        extent,
    }
}

#[derive(Debug, Clone)]
struct Case {
    extent: Extent,
    dims: SceneDims,
    anchors: Vec<f32>,
    dets: Vec<Detection>,
    shape: GridShape,
}

fn arb_case() -> impl Strategy<Value = Case> {
    (1u16..60, 1u16..60, 1u16..8, 0usize..40, 1u64..25, 1u64..25, -60.0..-10.0f64, 20.0..120.0f64)
        .prop_flat_map(|(rows, cols, k, n, gr, gc, x0, w)| {
            let extent = Extent::new(x0, x0 + w, x0 * 0.7, x0 * 0.7 + w * 0.8).unwrap();
            let anchors = prop::collection::vec(
                prop_oneof![3 => 0.0..=1.0f32, 1 => Just(0.0f32), 1 => Just(1.0f32), 1 => 0.0..1e-3f32],
                3 * rows as usize * cols as usize,
            );
            let det = (
                0usize..3,
                0.0..=1.0f32,
                -70.0..70.0f32,
                -70.0..70.0f32,
                0.5..15.0f32,
                0.3..4.0f32,
                -4.0..4.0f32,
                0.0..3.0f32,
                prop::collection::vec(0.01..1.0f32, k as usize),
            )
                .prop_map(|(c, score, x, y, l, wd, h, loss, raw)| {
                    let sum: f32 = raw.iter().sum();
                    Detection {
                        class: ClassId::from_index(c).unwrap(),
                        score,
                        bbox: RotatedBox::new(x, y, l, wd, h).unwrap(),
                        predicted_loss: loss,
                        mixture_weights: raw.iter().map(|w| w / sum).collect(),
                    }
                });
            (Just((extent, rows, cols, k, gr, gc)), anchors, prop::collection::vec(det, n))
        })
        .prop_map(|((extent, rows, cols, k, gr, gc), anchors, dets)| Case {
            extent,
            dims: SceneDims {
                anchor_classes: 3,
                anchor_rows: rows,
                anchor_cols: cols,
                mixture_modes: k,
                num_detections: dets.len() as u32,
                det_embedding_dim: 0,
                scene_embedding_dim: 0,
            },
            anchors,
            dets,
            shape: GridShape::new(gr, gc).unwrap(),
        })
}

fn encode(case: &Case) -> OwnedMessage {
    OwnedMessage::encode(&meta(case.extent), case.dims, |enc| {
        enc.anchors_mut().copy_from_slice(&case.anchors);
        for (i, d) in case.dets.iter().enumerate() {
            enc.set_detection(i as u32, d)?;
        }
        Ok(())
    })
    .unwrap()
}

fn close(a: f64, b: f64, what: &str) -> Result<(), TestCaseError> {
    let tol = 1e-3 + 1e-4 * b.abs();
    prop_assert!((a - b).abs() <= tol, "{what}: fast {a} vs reference {b}");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn fast_scorer_agrees_with_the_reference(case in arb_case()) {
        let msg = encode(&case);
        let view = decode(&msg.header, msg.payload()).unwrap();
        let cost = CostModel { per_actor: 1.5, ..CostModel::PAPER };
        let fast = Scorer::new(case.shape, cost).score(&view).unwrap();
        let slow = reference::score(&view, case.shape, &cost);
        for i in 0..case.shape.len() {
            for c in 0..3 {
                close(fast.det_entropy_by_class[c][i] as f64, slow.det_entropy_by_class[c][i], "det_entropy by class")?;
            }
            let total: f64 = (0..3).map(|c| slow.det_entropy_by_class[c][i]).sum();
            close(fast.det_entropy[i] as f64, total, "det_entropy")?;
            close(fast.pred_entropy[i] as f64, slow.pred_entropy[i], "pred_entropy")?;
            prop_assert_eq!(fast.est_actors[i], slow.est_actors[i]);
            close(fast.est_cost[i] as f64, slow.est_cost[i], "est_cost")?;
            close(fast.predicted_loss[i] as f64, slow.predicted_loss[i], "predicted_loss")?;
        }
        close(fast.totals.det_entropy, slow.total_det_entropy, "total det_entropy")?;
        close(fast.totals.pred_entropy, slow.total_pred_entropy, "total pred_entropy")?;
        prop_assert!((fast.totals.est_cost - 1.5 * case.dets.len() as f64).abs() < 1e-9);
        for (i, d) in case.dets.iter().enumerate() {
            let expect: Vec<u32> = tessera_core::geometry::cells_touched(&d.bbox, &fast.grid)
                .into_iter().map(|r| fast.grid.index(r).unwrap()).collect();
            prop_assert_eq!(fast.detection_cells(i), &expect[..]);
            prop_assert_eq!(fast.detections[i].centre, fast.grid.cell_of(d.bbox.x() as f64, d.bbox.y() as f64));
        }
    }

    /// H = W = 1: the single region's scores are the scene's totals.
    #[test]
    fn whole_scene_grid_gives_the_totals(mut case in arb_case()) {
        case.shape = GridShape::WHOLE_SCENE;
        let msg = encode(&case);
        let view = decode(&msg.header, msg.payload()).unwrap();
        let s = Scorer::new(case.shape, CostModel::PAPER).score(&view).unwrap();
        close(s.det_entropy[0] as f64, s.totals.det_entropy, "det")?;
        let inside = s.detections.iter().filter(|d| !d.cells.is_empty()).count();
        prop_assert_eq!(s.est_actors[0] as usize, inside);
    }
}

#[test]
fn an_invalid_anchor_names_scene_class_and_index() {
    let case = Case {
        extent: Extent::default(),
        dims: SceneDims {
            anchor_classes: 3,
            anchor_rows: 10,
            anchor_cols: 10,
            mixture_modes: 1,
            num_detections: 0,
            det_embedding_dim: 0,
            scene_embedding_dim: 0,
        },
        anchors: (0..300).map(|i| if i == 100 + 37 { f32::NAN } else { 0.1 }).collect(),
        dets: vec![],
        shape: GridShape::PAPER,
    };
    let msg = encode(&case);
    let view = decode(&msg.header, msg.payload()).unwrap();
    let err = Scorer::new(GridShape::PAPER, CostModel::PAPER).score(&view).unwrap_err();
    assert_eq!((err.scene_id, err.class), (77, 1));
    assert!(matches!(err.source, tessera_core::ProbabilityError::NotFinite { index: 37, .. }), "{err}");
}

#[test]
fn a_scorer_reused_across_geometries_matches_fresh_ones() {
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    for _ in 0..8 {
        let case = arb_case().new_tree(&mut runner).unwrap().current();
        let msg = encode(&case);
        let view = decode(&msg.header, msg.payload()).unwrap();
        let reused = scorer.score(&view).unwrap();
        let fresh = Scorer::new(GridShape::PAPER, CostModel::PAPER).score(&view).unwrap();
        assert_eq!(reused, fresh);
    }
}
