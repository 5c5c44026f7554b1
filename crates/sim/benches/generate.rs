//! Simulated-scene throughput: scenes per second with and without rendering the anchor map.
//!
//! `cargo bench -p tessera-sim --bench generate -- --warm-up-time 1 --measurement-time 3`

#![allow(missing_docs)] // criterion_group! generates undocumented items.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use tessera_sim::{SimConfig, Simulator};

const SCENES: u64 = 64;

fn generate(c: &mut Criterion) {
    let sim = Simulator::new(SimConfig::default(), 1).expect("default config is valid");
    let mut group = c.benchmark_group("sim");
    group.throughput(Throughput::Elements(SCENES));
    let mut first = 0u64;
    group.bench_function("scenes_without_anchor_maps", |b| {
        b.iter(|| {
            first += SCENES;
            for s in sim.scenes(first..first + SCENES) {
                black_box(&s);
            }
        })
    });
    let mut map = vec![0.0f32; sim.anchor_map_len()];
    group.bench_function("scenes_with_anchor_maps", |b| {
        b.iter(|| {
            first += SCENES;
            for s in sim.scenes(first..first + SCENES) {
                s.fill_anchor_map(&mut map).expect("buffer sized from the simulator");
                black_box(&map);
            }
        })
    });
    // The anchor map alone, for one busy scene (the "standard scene" has ~150 detections).
    let busy =
        (0..5_000).map(|i| sim.scene(i)).max_by_key(|s| s.outputs.detections.len()).expect("non-empty range");
    group.throughput(Throughput::Elements(1));
    group.bench_function(
        format!("anchor_map_busiest_scene_{}_detections", busy.outputs.detections.len()),
        |b| b.iter(|| busy.fill_anchor_map(black_box(&mut map)).expect("sized")),
    );
    group.finish();
}

criterion_group!(benches, generate);
criterion_main!(benches);
