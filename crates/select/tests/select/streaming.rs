//! The streaming selector against the in-memory one: the same batch, row for row (scene,
//! region, the bits of every marginal cost and score), the same skip count, exclusion and pool
//! statistics — for every streamable strategy, over random datasets whose files interleave
//! scene ids, whose scenes span row groups, with a ledger and with costs that do not add up
//! exactly in floating point. And the layouts and strategies streaming refuses.

use std::path::Path;

use tessera_core::cost::ClassWeights;
use tessera_core::geometry::GridShape;
use tessera_core::rng::Rng;
use tessera_core::{Budget, CostModel};
use tessera_schema::Table;
use tessera_select::testing::{self, SceneRows};
use tessera_select::{
    Coarse, CoreSet, Criterion, Execution, ExecutionMode, Fine, LearnLoss, Ledger, Level, PoolStats,
    RandomRegions, RandomScenes, ReserveConfig, SceneRanking, SelectConfig, SelectContext, SelectError,
    StrategyConfig, StreamError, no_progress, select, select_streaming,
};
use tessera_store::{ParquetFile, WriteOptions, layout};

use crate::common::{Shape, TempDir, instance};

const MODEL: &str = "v0";

/// Writes `scenes` into `files` groups (a random subset each, in random order, so scene ids
/// interleave across files), `batch` scenes per write and `rows_per_group` rows per row group.
fn write_grouped(
    dir: &Path,
    grid: GridShape,
    scenes: &[SceneRows],
    files: usize,
    rows_per_group: usize,
    r: &mut Rng,
) {
    let mut assignment: Vec<Vec<SceneRows>> = vec![Vec::new(); files];
    for s in scenes {
        assignment[r.below(files as u64) as usize].push(s.clone());
    }
    let opts = WriteOptions { row_group_rows: rows_per_group, zstd_level: 1 };
    for (k, group) in assignment.iter().enumerate() {
        let partition = layout::Partition { model: MODEL.into(), date: format!("2026-01-0{}", 1 + k % 2) };
        let name = layout::part_file_name(k as u64);
        let path = |t: Table| dir.join(layout::table_dir(t)).join(partition.dir()).join(&name);
        let mut out: Vec<ParquetFile> = [Table::Scenes, Table::Regions, Table::Detections]
            .map(|t| ParquetFile::create(t, path(t), opts).unwrap())
            .into();
        for part in group.chunks(1 + r.below(3) as usize) {
            out[0].write(&testing::scenes_batch(MODEL, grid, part).unwrap()).unwrap();
            out[1].write(&testing::regions_batch(MODEL, grid, part).unwrap()).unwrap();
            out[2].write(&testing::detections_batch(MODEL, part).unwrap()).unwrap();
        }
        for f in out {
            f.commit().unwrap();
        }
    }
}

fn config(data: &Path, strategy: StrategyConfig, budget: f64, cm: CostModel, seed: u64) -> SelectConfig {
    SelectConfig {
        data_dir: data.to_owned(),
        more_data_dirs: Vec::new(),
        ledger_dir: Some(data.join("ledger")),
        out_dir: data.join("out"),
        model_version: None,
        budget: Budget::new(budget).unwrap(),
        strategy,
        seed,
        iteration: 1,
        batch_id: None,
        cost_model: cm,
        reserve: ReserveConfig::Off,
        execution: Execution { mode: ExecutionMode::Streaming, stream_above_scenes: 0 },
    }
}

/// Costs with tenths: their sums depend on the order of addition.
fn inexact_costs(r: &mut Rng) -> CostModel {
    let pick = |r: &mut Rng, v: &[f64]| v[r.below(v.len() as u64) as usize];
    CostModel {
        per_actor: pick(r, &[1.0, 0.7]),
        class_weights: ClassWeights::from_pairs(&[
            ("vehicle", 1.0),
            ("pedestrian", pick(r, &[0.3, 1.1])),
            ("cyclist", pick(r, &[0.0, 0.9])),
        ])
        .unwrap(),
        per_region: pick(r, &[0.0, 0.1, 0.3]),
        per_scene: pick(r, &[0.0, 0.7]),
        min_cost: pick(r, &[1.0, 0.1]),
    }
}

fn strategies(r: &mut Rng) -> Vec<StrategyConfig> {
    let m = 1 + r.below(5) as u32;
    let criterion = [Criterion::Prediction, Criterion::Detection, Criterion::Mix(0.3)][r.below(3) as usize];
    let mut v = Vec::new();
    for ranking in [SceneRanking::Score, SceneRanking::ChunkValue] {
        for fill in [true, false] {
            v.push(StrategyConfig::Fine(Fine { criterion, m, ranking, fill }));
        }
    }
    v.push(StrategyConfig::Coarse(Coarse { criterion }));
    v.push(StrategyConfig::RandomScenes(RandomScenes));
    v.push(StrategyConfig::RandomRegions(RandomRegions { density: [0.2, 0.5, 1.0][r.below(3) as usize] }));
    v.push(StrategyConfig::Learnloss(LearnLoss { level: Level::Scene, m }));
    v.push(StrategyConfig::Learnloss(LearnLoss { level: Level::Region, m }));
    v
}

type Row = (u64, u32, u64, u64);

#[test]
fn streaming_selects_the_in_memory_batch_row_for_row() {
    let shape = Shape { max_scenes: 60, max_side: 4, max_dets: 8, labeled: true, overheads: true };
    let mut checked = 0;
    let mut passes = [0u32; 4];
    for seed in 0..24 {
        let inst = instance(9000 + seed, &shape);
        let mut r = Rng::new(seed, "streaming-test", 0);
        let tmp = TempDir::new("select-streaming");
        let files = 1 + r.below(4) as usize;
        write_grouped(tmp.path(), inst.grid, &inst.scenes, files, 1 + r.below(40) as usize, &mut r);
        testing::write_ledger(&tmp.path().join("ledger"), "l0", &inst.ledger).unwrap();
        let ledger = Ledger::read(&tmp.path().join("ledger")).unwrap();
        let cm = if seed % 2 == 0 { inst.cm } else { inexact_costs(&mut r) };
        let full: f64 = inst.budget.max(1.0) * 2.0;
        for strategy in strategies(&mut r) {
            for budget in [full * 0.05, full * 0.3, full * 1.5] {
                let cfg = config(tmp.path(), strategy.clone(), budget, cm, seed);
                let ctx = SelectContext { budget: cfg.budget, cost_model: cm, seed };
                let (pool, exclusion) = tessera_select::load_pool(&cfg, &no_progress).unwrap();
                let mem = select(&pool, &cfg, &no_progress).unwrap();
                let rows = |p: &tessera_select::Pool, s: &tessera_select::Selection| -> Vec<Row> {
                    s.picks
                        .iter()
                        .map(|k| {
                            (p.scenes().id[k.scene as usize], k.cell, k.est_cost.to_bits(), k.score.to_bits())
                        })
                        .collect()
                };
                let st = select_streaming(&cfg, &ledger, &ctx, &no_progress).unwrap();
                let what = format!("seed {seed}, {strategy:?}, budget {budget}, {files} files");
                assert_eq!(rows(&st.pool, &st.selection), rows(&pool, &mem), "{what}");
                assert_eq!(st.selection.skipped, mem.skipped, "{what}: skipped");
                assert_eq!(st.exclusion, exclusion, "{what}: exclusion");
                let stats = PoolStats {
                    scenes: pool.len() as u64,
                    eligible_scenes: (0..pool.len()).filter(|&s| pool.is_eligible(s)).count() as u64,
                    regions: (pool.len() * pool.hw()) as u64,
                    detections: pool.detections().class.len() as u64,
                };
                assert_eq!(st.pool_stats, stats, "{what}: pool statistics");
                checked += usize::from(!mem.picks.is_empty());
                passes[st.stats.load_passes.min(3) as usize] += 1;
            }
        }
    }
    assert!(checked > 200, "only {checked} non-empty batches compared");
    eprintln!("load passes after the summaries: {passes:?} (0, 1, 2, 3+)");
}

#[test]
fn run_writes_the_same_batch_streaming_or_in_memory() {
    let shape = Shape { max_scenes: 40, max_side: 3, max_dets: 6, labeled: true, overheads: true };
    for seed in 0..4 {
        let inst = instance(7100 + seed, &shape);
        let mut r = Rng::new(seed, "streaming-run", 0);
        let tmp = TempDir::new("select-streaming-run");
        write_grouped(tmp.path(), inst.grid, &inst.scenes, 3, 1 + r.below(20) as usize, &mut r);
        testing::write_ledger(&tmp.path().join("ledger"), "l0", &inst.ledger).unwrap();
        for strategy in [StrategyConfig::default(), StrategyConfig::Coarse(Coarse::default())] {
            let mut outcomes = Vec::new();
            for mode in [ExecutionMode::InMemory, ExecutionMode::Streaming] {
                let mut cfg = config(tmp.path(), strategy.clone(), inst.budget.max(1.0), inst.cm, seed);
                cfg.out_dir = tmp.path().join(format!("out-{mode:?}"));
                cfg.reserve = ReserveConfig::default();
                cfg.execution.mode = mode;
                outcomes.push(tessera_select::run(&cfg, &no_progress).unwrap());
            }
            let (a, b) = (&outcomes[0], &outcomes[1]);
            assert_eq!(a.batch, b.batch, "seed {seed} {strategy:?}");
            let mut sb = b.summary.clone();
            sb.batch_id.clone_from(&a.summary.batch_id);
            assert_eq!(a.summary, sb, "seed {seed} {strategy:?}: the summaries agree");
        }
    }
}

#[test]
fn a_scene_whose_rows_are_in_another_file_is_refused() {
    let inst =
        instance(42, &Shape { max_scenes: 8, max_side: 2, max_dets: 3, labeled: false, overheads: false });
    let grid = inst.grid;
    let tmp = TempDir::new("select-streaming-split");
    let dir = tmp.path();
    let partition = layout::Partition { model: MODEL.into(), date: "2026-01-01".into() };
    let path = |t: Table, k: u64| {
        dir.join(layout::table_dir(t)).join(partition.dir()).join(layout::part_file_name(k))
    };
    let (first, rest) = inst.scenes.split_at(1);
    // All scenes in file 0's scenes table, but scene 0's regions and detections in file 1.
    let write = |t: Table, k: u64, batch: arrow_array::RecordBatch| {
        let mut f = ParquetFile::create(t, path(t, k), WriteOptions::default()).unwrap();
        f.write(&batch).unwrap();
        f.commit().unwrap();
    };
    write(Table::Scenes, 0, testing::scenes_batch(MODEL, grid, &inst.scenes).unwrap());
    write(Table::Regions, 0, testing::regions_batch(MODEL, grid, rest).unwrap());
    write(Table::Detections, 0, testing::detections_batch(MODEL, rest).unwrap());
    write(Table::Regions, 1, testing::regions_batch(MODEL, grid, first).unwrap());
    write(Table::Detections, 1, testing::detections_batch(MODEL, first).unwrap());
    let cfg = config(dir, StrategyConfig::default(), 10.0, CostModel::PAPER, 0);
    let ctx = SelectContext { budget: cfg.budget, cost_model: cfg.cost_model, seed: 0 };
    match select_streaming(&cfg, &Ledger::empty(), &ctx, &no_progress) {
        Err(StreamError::Ungrouped { path, missing: "scenes", .. }) => {
            assert!(path.ends_with(layout::part_file_name(1)), "{path:?}")
        }
        other => panic!("expected Ungrouped, got {other:?}"),
    }
    // With a scenes file 1 holding another scene, the rows are found outside their group.
    let extra = SceneRows { scene_id: 1, ..inst.scenes[0].clone() };
    write(Table::Scenes, 1, testing::scenes_batch(MODEL, grid, &[extra]).unwrap());
    match select_streaming(&cfg, &Ledger::empty(), &ctx, &no_progress) {
        Err(
            StreamError::SceneOutsideGroup { scene_id, .. } | StreamError::IncompleteScene { scene_id, .. },
        ) => {
            assert!(scene_id == first[0].scene_id || scene_id == 1, "{scene_id}")
        }
        other => panic!("expected a grouping error, got {other:?}"),
    }
    // The in-memory selector reads the layout (the extra scene aside, which has no regions).
    std::fs::remove_file(path(Table::Scenes, 1)).unwrap();
    let mut cfg = cfg;
    cfg.execution.mode = ExecutionMode::InMemory;
    tessera_select::load_pool(&cfg, &no_progress).expect("in memory, any layout");
}

#[test]
fn strategies_without_a_streaming_form_are_refused_when_forced_and_run_in_memory_otherwise() {
    let inst =
        instance(5, &Shape { max_scenes: 6, max_side: 2, max_dets: 3, labeled: false, overheads: false });
    let tmp = TempDir::new("select-streaming-refused");
    let mut r = Rng::new(5, "streaming-refused", 0);
    write_grouped(tmp.path(), inst.grid, &inst.scenes, 2, 100, &mut r);
    let m0 = StrategyConfig::Fine(Fine { m: 0, ..Fine::default() });
    for strategy in [m0, StrategyConfig::Coreset(CoreSet)] {
        let mut cfg = config(tmp.path(), strategy.clone(), 5.0, CostModel::PAPER, 0);
        cfg.ledger_dir = None;
        match tessera_select::run(&cfg, &no_progress) {
            Err(SelectError::Stream(e)) => match *e {
                StreamError::NotStreamable { strategy: name, .. } => assert_eq!(name, strategy.name()),
                e => panic!("{strategy:?}: expected NotStreamable, got {e:?}"),
            },
            other => panic!("{strategy:?}: expected NotStreamable, got {other:?}"),
        }
        cfg.execution.mode = ExecutionMode::Auto; // above the threshold of 0 scenes
        tessera_select::run(&cfg, &no_progress).expect("auto falls back to memory");
    }
}
