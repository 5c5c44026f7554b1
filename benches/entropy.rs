//! The anchor-entropy kernel against the scalar f64 reference, per element, on one standard
//! anchor map (3 × 200 × 200 f32).

#![allow(missing_docs)] // criterion_group! generates undocumented items.

use criterion::{Criterion, Throughput, black_box, criterion_group, criterion_main};
use tessera_core::entropy::{binary_entropy_into, kernel_isa, reference};

const ANCHORS: usize = 3 * 200 * 200;

/// A map shaped like a detector's output: mostly near-zero background, some confident and
/// some uncertain anchors.
fn anchor_map() -> Vec<f32> {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    (0..ANCHORS)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let u = (state >> 40) as f32 / (1u64 << 24) as f32;
            if u < 0.9 { u * 1e-3 } else { u }
        })
        .collect()
}

fn entropy(c: &mut Criterion) {
    let probs = anchor_map();
    let mut out = vec![0.0f32; ANCHORS];
    let mut g = c.benchmark_group("anchor_entropy");
    g.throughput(Throughput::Elements(ANCHORS as u64));
    g.bench_function(format!("kernel/{}", kernel_isa()), |b| {
        b.iter(|| binary_entropy_into(black_box(&probs), black_box(&mut out)).unwrap())
    });
    g.bench_function("scalar_f64_reference", |b| {
        b.iter(|| {
            for (o, &p) in out.iter_mut().zip(black_box(&probs)) {
                *o = reference::binary_entropy(p as f64) as f32;
            }
        })
    });
    g.finish();
}

criterion_group!(benches, entropy);
criterion_main!(benches);
