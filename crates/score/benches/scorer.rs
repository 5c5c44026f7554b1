//! The scorer's hot path, one standard scene (3 × 200 × 200 anchors, 150 detections) on the
//! 20 × 20 grid, and the same with a fourth anchor class: the per-scene time, median of
//! rounds.
//!
//! ```text
//! cargo bench -p tessera-score --bench scorer -- [--rounds N] [--scenes N]
//! ```
//!
//! A plain binary (no criterion): it prints one human line and one JSON line per case
//! (`{"bench":"scorer",…}`). Written for the class-vocabulary change (issue 16.3), to compare
//! the scorer before and after `ActorClass` became an index into a configured vocabulary.

#![allow(clippy::print_stdout)]

use std::time::Instant;

use tessera_core::geometry::GridShape;
use tessera_core::{ClassId, CostModel, Extent, LogId, RotatedBox, SceneId};
use tessera_message::{Detection, OwnedMessage, SceneDims, SceneMeta, decode};
use tessera_score::{SceneScores, Scorer};

fn class(i: usize, classes: usize) -> ClassId {
    ClassId::from_index(i % classes).expect("fewer than MAX_CLASSES")
}

/// SplitMix64: a deterministic stream of anchor probabilities and boxes.
fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

fn unit(x: u64) -> f32 {
    (mix(x) >> 40) as f32 / (1u64 << 24) as f32
}

fn scene(classes: u16) -> OwnedMessage {
    let dims = SceneDims { anchor_classes: classes, ..SceneDims::STANDARD };
    let meta = SceneMeta {
        worker_id: 1,
        sequence: 0,
        scene_id: SceneId(1),
        log_id: LogId(1),
        timestamp_us: 0,
        model_version: "bench".into(),
        extent: Extent::centred(50.0).expect("extent"),
    };
    OwnedMessage::encode(&meta, dims, |enc| {
        for (i, a) in enc.anchors_mut().iter_mut().enumerate() {
            *a = unit(i as u64) * unit(i as u64 ^ 0xabc);
        }
        for i in 0..dims.num_detections as usize {
            let f = |k: u64| unit(((i as u64) << 8) | k);
            let w = [0.3, 0.2, 0.2, 0.1, 0.1, 0.1];
            let d = Detection {
                class: class(i, classes as usize),
                score: f(1),
                bbox: RotatedBox::new(
                    f(2) * 90.0 - 45.0,
                    f(3) * 90.0 - 45.0,
                    1.0 + f(4) * 5.0,
                    0.5 + f(5) * 2.0,
                    f(6),
                )
                .expect("box"),
                predicted_loss: f(7),
                mixture_weights: w.to_vec(),
            };
            enc.set_detection(i as u32, &d)?;
        }
        Ok(())
    })
    .expect("the scene encodes")
}

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut rounds, mut scenes) = (15usize, 200usize);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--rounds" => rounds = args.next().and_then(|v| v.parse().ok()).expect("--rounds N"),
            "--scenes" => scenes = args.next().and_then(|v| v.parse().ok()).expect("--scenes N"),
            "--bench" => {}
            other => panic!("unknown argument {other:?}"),
        }
    }
    for classes in [3u16, 4] {
        let msg = scene(classes);
        let view = decode(&msg.header, msg.payload()).expect("decodes");
        let grid = GridShape::new(20, 20).expect("grid");
        let mut scorer = Scorer::new(grid, CostModel::PAPER);
        let mut out = SceneScores::empty();
        scorer.score_into(&view, &mut out).expect("scores"); // warm up
        let mut per_scene: Vec<f64> = (0..rounds)
            .map(|_| {
                let start = Instant::now();
                for _ in 0..scenes {
                    scorer.score_into(std::hint::black_box(&view), &mut out).expect("scores");
                }
                start.elapsed().as_secs_f64() / scenes as f64
            })
            .collect();
        per_scene.sort_by(f64::total_cmp);
        let median = per_scene[rounds / 2];
        println!(
            "scorer: {classes} classes x 200 x 200 anchors, 150 detections, 20x20 grid: median {:.1} µs/scene over {rounds} rounds of {scenes}",
            median * 1e6
        );
        println!(
            "{{\"bench\":\"scorer\",\"classes\":{classes},\"median_us\":{:.2},\"rounds\":{rounds},\"scenes\":{scenes}}}",
            median * 1e6
        );
    }
}
