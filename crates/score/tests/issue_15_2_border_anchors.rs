//! Issue 15, item 2: the scorer and its reference put an anchor whose centre lies exactly on a
//! region border in the higher region, on an extent where rounding the centre in metres
//! did not.

use tessera_core::geometry::GridShape;
use tessera_core::{CostModel, Extent, LogId, SceneId};
use tessera_message::{OwnedMessage, SceneDims, SceneMeta, decode};
use tessera_score::{Scorer, reference};

#[test]
fn issue_15_2_scorer_sums_a_border_anchor_row_into_the_higher_region_row() {
    let extent = Extent::new(-50.0, 50.0, -74.09874725341797, -26.3153133392334).unwrap();
    let dims = SceneDims {
        anchor_classes: 3,
        anchor_rows: 30,
        anchor_cols: 30,
        mixture_modes: 1,
        num_detections: 0,
        det_embedding_dim: 0,
        scene_embedding_dim: 0,
    };
    let meta = SceneMeta {
        worker_id: 1,
        sequence: 0,
        scene_id: SceneId(5),
        log_id: LogId(1),
        timestamp_us: 0,
        model_version: "sim".into(),
        extent,
    };
    // Only anchor row 13 of class 0 is uncertain (p = ½, H_D = ln 2); every other anchor is
    // certain (H_D = 0). Its centre is at the fraction 27/60 = 9/20 of the extent: the
    // border between region rows 8 and 9.
    let msg = OwnedMessage::encode(&meta, dims, |enc| {
        let a = enc.anchors_mut();
        a.fill(0.0);
        a[13 * 30..14 * 30].fill(0.5);
        Ok(())
    })
    .unwrap();
    let view = decode(&msg.header, msg.payload()).unwrap();
    let shape = GridShape::new(20, 20).unwrap();
    let fast = Scorer::new(shape, CostModel::PAPER).score(&view).unwrap();
    let slow = reference::score(&view, shape, &CostModel::PAPER);
    let ln2 = std::f64::consts::LN_2;
    for row in 0..20usize {
        for col in 0..20usize {
            let i = row * 20 + col;
            // 30 anchor columns on 20 region columns: columns 1, 4, 7, … are on borders and go
            // up, so region column `col` holds anchor columns `c` with ⌊(2c + 1)/3⌋ = col.
            let in_col = (0..30).filter(|c| (2 * c + 1) / 3 == col).count() as f64;
            let expect = if row == 9 { in_col * ln2 } else { 0.0 };
            assert!((slow.det_entropy_by_class[0][i] - expect).abs() < 1e-9, "reference ({row}, {col})");
            assert!(
                (fast.det_entropy_by_class[0][i] as f64 - expect).abs() < 1e-4,
                "scorer ({row}, {col}): {} vs {expect}",
                fast.det_entropy_by_class[0][i]
            );
        }
    }
}
