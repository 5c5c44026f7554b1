//! Region scoring of the standard scene (3 × 200 × 200 anchors, 150 detections, K = 6,
//! 20 × 20 grid) beside its two floors, in one run:
//!
//! * `floor/read_pass` — one pass reading the anchor bytes (memory bandwidth);
//! * `floor/entropy_kernel` — the bare vectorised entropy kernel over the same anchors;
//! * `score/one_core` — the full scorer (entropies, per-region sums, detections, cells);
//! * `score/two_cores` — 64 distinct scenes scored on a rayon pool, per scene.
//!
//! Scoring is bound by `ln`, so the target is `score/one_core` within 1.3× of the kernel.

#![allow(missing_docs)] // criterion_group! generates undocumented items.

use criterion::{BatchSize, Criterion, Throughput, black_box, criterion_group, criterion_main};
use rayon::prelude::*;
use tessera_core::CostModel;
use tessera_core::entropy::{binary_entropy_into, kernel_isa};
use tessera_core::geometry::GridShape;
use tessera_message::{OwnedMessage, SceneDims, decode};
use tessera_score::Scorer;
use tessera_sim::{SimConfig, Simulator};

/// Standard scenes built from simulated ones: the simulator's anchor map and its busiest
/// scenes' detections, cycled to exactly 150.
fn standard_scenes(n: usize) -> Vec<OwnedMessage> {
    let sim = Simulator::new(SimConfig::default(), 3).unwrap();
    let busy: Vec<_> =
        (0..20_000).map(|i| sim.scene(i)).filter(|s| s.outputs.detections.len() >= 60).take(n).collect();
    busy.iter()
        .map(|scene| {
            let dims = SceneDims { num_detections: 150, ..SceneDims::STANDARD };
            let meta = scene.message_meta(sim.config(), 0, 0, "bench");
            OwnedMessage::encode(&meta, dims, |enc| {
                scene.fill_anchor_map(enc.anchors_mut()).unwrap();
                let dets = &scene.outputs.detections;
                for i in 0..150u32 {
                    let det = dets[i as usize % dets.len()].to_message();
                    enc.set_detection(i, &det)?;
                }
                enc.scene_embedding_mut().copy_from_slice(&scene.outputs.scene_embedding);
                Ok(())
            })
            .unwrap()
        })
        .collect()
}

fn scoring(c: &mut Criterion) {
    let scenes = standard_scenes(64);
    let one = &scenes[0];
    let view = decode(&one.header, one.payload()).unwrap();
    let mut g = c.benchmark_group("standard_scene");
    g.throughput(Throughput::Elements(1));
    g.bench_function("floor/read_pass", |b| {
        b.iter(|| black_box(view.anchors).iter().fold(0u32, |acc, p| acc ^ p.to_bits()))
    });
    let mut out = vec![0.0f32; view.anchors.len()];
    g.bench_function(format!("floor/entropy_kernel/{}", kernel_isa()), |b| {
        b.iter(|| binary_entropy_into(black_box(view.anchors), &mut out).unwrap())
    });
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let mut scores = scorer.score(&view).unwrap();
    g.bench_function("score/one_core", |b| {
        b.iter(|| scorer.score_into(black_box(&view), &mut scores).unwrap())
    });
    // The same anchors without detections: how the time splits between anchors and actors.
    let mut bare_header = one.header;
    (bare_header.num_detections, bare_header.detections_len, bare_header.detections_offset) = (0, 0, 0);
    let bare = decode(&bare_header, one.payload()).unwrap();
    g.bench_function("score/one_core_anchors_only", |b| {
        b.iter(|| scorer.score_into(black_box(&bare), &mut scores).unwrap())
    });
    g.finish();

    let mut g = c.benchmark_group("standard_scene_batch");
    g.throughput(Throughput::Elements(scenes.len() as u64));
    g.bench_function(format!("score/{}_threads", rayon::current_num_threads()), |b| {
        b.iter_batched(
            || (),
            |()| {
                scenes.par_iter().for_each_init(
                    || Scorer::new(GridShape::PAPER, CostModel::PAPER),
                    |scorer, m| {
                        let v = decode(&m.header, m.payload()).unwrap();
                        black_box(scorer.score(&v).unwrap());
                    },
                )
            },
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

criterion_group!(benches, scoring);
criterion_main!(benches);
