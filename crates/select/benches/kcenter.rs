//! k-center greedy (Core-Set) at paper scale: 100,000 scenes × 128-d `f32` embeddings,
//! k = 1,000 centres.
//!
//! `cargo bench -p tessera-select --bench kcenter -- --warm-up-time 1 --measurement-time 20`
//!
//! * `kcenter/coreset_select` — the real code path: [`CoreSet::select`] (the public
//!   [`Strategy`] API) on an in-memory [`Pool`] built once outside the timing. Each scene is
//!   a 1 × 1 grid with no detections, the cost model charges 1 per opened scene and the
//!   budget is 1,000, so exactly k = 1,000 scenes are picked: the seeded first centre, then
//!   999 farthest-first picks. Timed: the candidate/cost set-up, the k passes over all
//!   100,000 embeddings (each updates the running minimum with the newest centre and finds
//!   the farthest fitting candidate; the k-th pass finds that nothing fits any more) and
//!   the 1,000 batch rows. Throughput is point–centre distances, N · k = 10⁸.
//! * `kcenter/one_pass` — the floor of one such pass: [`sq_dist`] of every embedding to one
//!   centre folded into a running minimum and an argmax, on the same rayon pool (×1,000 is
//!   the floor of the whole run).
//!
//! **Picks for a peer.** With `TESSERA_KCENTER_DUMP=DIR` the binary benchmarks nothing: it
//! writes `DIR/embeddings.f32` (N · d little-endian `f32`, row-major, scene order) and
//! `DIR/picks.json` (`n`, `d`, `k`, `seed`, the scene ids and the picks: pool index in
//! selection order and the pick's distance as Tessera reports it, `sqrt` of the `f32`
//! squared distance in `f64`), which `benches/peers/kcenter_numpy.py` checks against. It also
//! times `TESSERA_KCENTER_RUNS` selections (default 1) outside criterion, recorded as
//! `select_s`, for interleaving with the peer on a busy machine.

#![allow(missing_docs)] // criterion_group! generates undocumented items.
#![allow(clippy::print_stdout)]

use std::path::Path;
use std::time::Instant;

use criterion::{Criterion, Throughput, black_box, criterion_group};
use rayon::prelude::*;
use tessera_core::geometry::GridShape;
use tessera_core::rng::Rng;
use tessera_core::{Budget, CostModel, Extent};
use tessera_select::sq_dist;
use tessera_select::{CoreSet, Pool, PoolBuilder, SceneSpec, SelectContext, Selection, Strategy};

const N: usize = 100_000;
const D: usize = 128;
const K: usize = 1_000;
const SEED: u64 = 1;
const FIRST_ID: u64 = 10_000_000;

/// Scene `i`'s embedding: uniform in [-1, 1) with 24 random bits per value, from a SplitMix64
/// stream keyed by the scene (deterministic; continuous, so exact distance ties are rare).
fn embedding(i: usize) -> Vec<f32> {
    let mut r = Rng::new(7, "kcenter-bench", i as u64);
    (0..D).map(|_| (r.next_u64() >> 40) as f32 * (2.0 / 16_777_216.0) - 1.0).collect()
}

fn pool() -> Pool {
    let mut b = PoolBuilder::new("bench-kcenter", GridShape::new(1, 1).unwrap(), None);
    let extent = Extent::new(-50.0, 50.0, -50.0, 50.0).unwrap();
    let embeddings: Vec<Vec<f32>> = (0..N).into_par_iter().map(embedding).collect();
    for (i, e) in embeddings.into_iter().enumerate() {
        b.scene(SceneSpec {
            id: FIRST_ID + i as u64,
            log: 0,
            timestamp: 0,
            extent,
            scores: None,
            detections: Vec::new(),
            embedding: Some(e),
        });
    }
    b.build()
}

/// One cost unit per opened scene, a budget of k units: exactly k whole scenes fit.
fn context() -> SelectContext {
    SelectContext {
        budget: Budget::new(K as f64).unwrap(),
        cost_model: CostModel { per_scene: 1.0, ..CostModel::PAPER },
        seed: SEED,
    }
}

fn select(pool: &Pool, ctx: &SelectContext) -> Selection {
    let sel = CoreSet.select(pool, ctx).unwrap();
    assert_eq!(sel.picks.len(), K, "the budget must admit exactly k scenes");
    sel
}

fn dump(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let t = Instant::now();
    let pool = pool();
    let emb = pool.embeddings().unwrap();
    let bytes: Vec<u8> = emb.data.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(dir.join("embeddings.f32"), bytes).unwrap();
    let runs: usize = std::env::var("TESSERA_KCENTER_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(1);
    let mut select_s = Vec::new();
    let mut sel = Selection::default();
    for _ in 0..runs.max(1) {
        let t_sel = Instant::now();
        sel = select(&pool, &context());
        select_s.push(t_sel.elapsed().as_secs_f64());
    }
    let picks: Vec<u32> = sel.picks.iter().map(|p| p.scene).collect();
    let dist: Vec<f64> = sel.picks.iter().map(|p| p.score).collect();
    let json = serde_json::json!({
        "n": N,
        "d": D,
        "k": K,
        "seed": SEED,
        "first_scene_id": FIRST_ID,
        "scene_ids": "first_scene_id + index",
        "picks": picks,
        "dist": dist,
        "select_s": select_s,
        "threads": rayon::current_num_threads(),
    });
    std::fs::write(dir.join("picks.json"), serde_json::to_vec(&json).unwrap()).unwrap();
    let runs: Vec<String> = select_s.iter().map(|s| format!("{s:.3}")).collect();
    println!(
        "wrote {} ({N} x {D} f32) and picks.json ({K} picks; select runs [{}] s) in {:.1} s",
        dir.join("embeddings.f32").display(),
        runs.join(", "),
        t.elapsed().as_secs_f64()
    );
}

fn kcenter(c: &mut Criterion) {
    let pool = pool();
    let ctx = context();
    let sel = select(&pool, &ctx);
    let mut g = c.benchmark_group("kcenter");
    g.sample_size(10);
    g.throughput(Throughput::Elements((N * K) as u64));
    g.bench_function(format!("coreset_select/{N}x{D}/k{K}"), |b| {
        b.iter(|| black_box(select(black_box(&pool), &ctx)))
    });

    let emb = pool.embeddings().unwrap();
    let centre = emb.of(sel.picks[1].scene as usize).to_vec();
    let mut min_d = vec![f32::INFINITY; N];
    g.throughput(Throughput::Elements(N as u64));
    g.bench_function(format!("one_pass/{N}x{D}"), |b| {
        b.iter(|| {
            min_d
                .par_iter_mut()
                .enumerate()
                .with_min_len(1024)
                .map(|(i, d)| {
                    *d = d.min(sq_dist(emb.of(i), black_box(&centre)));
                    (*d, i)
                })
                .reduce_with(|a, b| if b.0 > a.0 || (b.0 == a.0 && b.1 < a.1) { b } else { a })
        })
    });
    g.finish();
}

criterion_group!(benches, kcenter);

fn main() {
    if let Some(dir) = std::env::var_os("TESSERA_KCENTER_DUMP") {
        dump(Path::new(&dir));
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
