//! End to end through Parquet: round trip, batch files, bad input.

use std::path::Path;
use std::sync::Arc;

use arrow_array::{Array, RecordBatch};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tessera_core::geometry::GridShape;
use tessera_core::{Budget, CostModel};
use tessera_schema::Table;
use tessera_select::testing::{self, SceneRows};
use tessera_select::{
    Coarse, CoreSet, Criterion, ExcludeError, Fine, LearnLoss, Level, RandomRegions, RandomScenes, ReadError,
    ReserveConfig, SceneRanking, SelectConfig, SelectError, Strategy, StrategyConfig, no_progress, run,
};

use crate::common::{SMALL, TempDir, instance};

fn write(dir: &Path, model: &str, date: &str, grid: GridShape, scenes: &[SceneRows], files: usize) {
    let s = scenes.to_vec();
    testing::write_dataset(dir, model, date, grid, files, s.len(), 2, |i| s[i].clone()).unwrap();
}

fn config(data: &Path, out: &Path, strategy: StrategyConfig, budget: f64) -> SelectConfig {
    SelectConfig {
        data_dir: data.to_owned(),
        more_data_dirs: Vec::new(),
        ledger_dir: Some(data.join("ledger")),
        out_dir: out.to_owned(),
        model_version: None,
        budget: Budget::new(budget).unwrap(),
        strategy,
        seed: 3,
        iteration: 1,
        batch_id: None,
        cost_model: CostModel::PAPER,
        // These tests are about the round trip of the selection, not the reserve.
        reserve: ReserveConfig::Off,
        execution: Default::default(),
    }
}

fn read_all(path: &Path) -> RecordBatch {
    let f = std::fs::File::open(path).unwrap();
    let reader = ParquetRecordBatchReaderBuilder::try_new(f).unwrap().build().unwrap();
    let batches: Vec<RecordBatch> = reader.map(|b| b.unwrap()).collect();
    arrow_select_concat(&batches)
}

fn arrow_select_concat(batches: &[RecordBatch]) -> RecordBatch {
    // Small files: at most one batch each.
    assert!(batches.len() <= 1);
    batches.first().cloned().unwrap_or_else(|| RecordBatch::new_empty(Table::Batches.schema()))
}

#[test]
fn parquet_round_trip_matches_the_in_memory_selection() {
    let strategies = [
        StrategyConfig::Fine(Fine {
            criterion: Criterion::Prediction,
            m: 3,
            ranking: SceneRanking::Score,
            fill: true,
        }),
        StrategyConfig::Fine(Fine {
            criterion: Criterion::Mix(0.25),
            m: 0,
            ranking: SceneRanking::Score,
            fill: true,
        }),
        StrategyConfig::Coarse(Coarse { criterion: Criterion::Detection }),
        StrategyConfig::RandomRegions(RandomRegions { density: 0.5 }),
        StrategyConfig::Learnloss(LearnLoss { level: Level::Scene, m: 5 }),
        StrategyConfig::Coreset(CoreSet),
    ];
    for seed in 0..12 {
        let inst = instance(seed, &SMALL);
        let tmp = TempDir::new("roundtrip");
        let data = tmp.path().join("data");
        write(&data, "v1", "2026-01-01", inst.grid, &inst.scenes, 1 + seed as usize % 3);
        std::fs::create_dir_all(data.join("ledger")).unwrap();
        testing::write_ledger(&data.join("ledger"), "iter0", &inst.ledger).unwrap();
        // Hidden files are never read.
        std::fs::write(data.join("regions/model=v1/date=2026-01-01/.inprogress-1-x.parquet"), b"junk")
            .unwrap();
        std::fs::create_dir_all(data.join("scenes/model=v1/_tessera")).unwrap();
        std::fs::write(data.join("scenes/model=v1/_tessera/log.parquet"), b"junk").unwrap();
        std::fs::write(data.join("ledger/_tmp.parquet"), b"junk").unwrap();
        for strategy in &strategies {
            let mut cfg = config(&data, &tmp.path().join("out"), strategy.clone(), inst.budget);
            cfg.cost_model = inst.cm;
            let out = run(&cfg, &no_progress).unwrap();
            // The same selection in memory.
            let s = strategy;
            let pool = inst.pool(s.needs().scores, s.needs().embeddings);
            let ctx =
                tessera_select::SelectContext { budget: cfg.budget, cost_model: inst.cm, seed: cfg.seed };
            let sel = s.select(&pool, &ctx).unwrap();
            let w = inst.grid.cols() as u32;
            let want: Vec<(u64, u16, u16, f64)> = sel
                .picks
                .iter()
                .map(|p| {
                    (pool.scenes().id[p.scene as usize], (p.cell / w) as u16, (p.cell % w) as u16, p.est_cost)
                })
                .collect();
            let got: Vec<(u64, u16, u16, f64)> =
                out.batch.rows.iter().map(|r| (r.scene_id, r.region_row, r.region_col, r.est_cost)).collect();
            assert_eq!(got, want, "seed {seed} {strategy:?}");
            // Files.
            let pq = read_all(&out.files.parquet);
            assert_eq!(pq.schema().fields(), Table::Batches.schema().fields());
            assert_eq!(pq.num_rows(), got.len());
            let jsonl = std::fs::read_to_string(&out.files.jsonl).unwrap();
            assert_eq!(jsonl.lines().count(), got.len());
            for line in jsonl.lines() {
                let v: serde_json::Value = serde_json::from_str(line).unwrap();
                let keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
                let schema = Table::Batches.schema();
                let mut names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
                names.sort_unstable();
                let mut keys = keys.clone();
                keys.sort_unstable();
                assert_eq!(keys, names);
            }
            let summary: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&out.files.summary).unwrap()).unwrap();
            assert_eq!(summary["regions"].as_u64().unwrap() as usize, got.len());
            assert!(out.summary.estimated_spend <= inst.budget);
            assert!(!out.summary.to_string().is_empty());
            // Batches are never overwritten: an identical rerun finds this one, writes nothing.
            let again = run(&cfg, &no_progress).unwrap();
            assert!(again.rerun && again.batch == out.batch, "seed {seed} {strategy:?}");
        }
    }
}

#[test]
fn a_top_up_after_labels_returned_excludes_the_first_part() {
    let inst = instance(11, &crate::common::Shape { max_scenes: 20, max_dets: 8, labeled: false, ..SMALL });
    let tmp = TempDir::new("continue");
    let data = tmp.path().join("data");
    write(&data, "v1", "2026-01-01", inst.grid, &inst.scenes, 2);
    let strategy = StrategyConfig::Fine(Fine {
        criterion: Criterion::Prediction,
        m: 2,
        ranking: SceneRanking::Score,
        fill: true,
    });
    let first = run(&config(&data, &tmp.path().join("out"), strategy.clone(), 10.0), &no_progress).unwrap();
    // Labels of the first half came back: the ledger records them.
    let half = &first.batch.rows[..first.batch.rows.len() / 2];
    let rows: Vec<_> =
        half.iter().map(|r| testing::labeled(r.scene_id, "v1", inst.grid, r.region())).collect();
    std::fs::create_dir_all(data.join("ledger")).unwrap();
    testing::write_ledger(&data.join("ledger"), "iter1-part1", &rows).unwrap();
    let mut cfg = config(&data, &tmp.path().join("out"), strategy, 4.0);
    cfg.batch_id = Some("topup-1".into());
    let second = run(&cfg, &no_progress).unwrap();
    assert_eq!(second.summary.exclusion.regions, rows.len() as u64);
    for r in &second.batch.rows {
        assert!(!half.iter().any(|h| (h.scene_id, h.region_row, h.region_col) == (r.scene_id, r.region_row, r.region_col)));
    }
    assert!(second.summary.estimated_spend <= 4.0);
}

fn dataset(tmp: &TempDir, model: &str) -> std::path::PathBuf {
    let inst = instance(5, &crate::common::Shape { max_scenes: 4, labeled: false, ..SMALL });
    let data = tmp.path().join("data");
    write(&data, model, "2026-01-01", inst.grid, &inst.scenes, 1);
    data
}

fn load_err(data: &Path, model: Option<&str>, criterion: Criterion) -> ReadError {
    let needs = tessera_select::Needs { scores: Some(criterion), embeddings: false };
    tessera_select::Pool::load(data, model, needs, &no_progress).unwrap_err()
}

#[test]
fn a_nan_score_names_file_column_and_row() {
    let tmp = TempDir::new("nan");
    let mut inst = instance(2, &crate::common::Shape { max_scenes: 3, labeled: false, ..SMALL });
    let hw = inst.grid.len();
    inst.scenes.sort_by_key(|s| s.scene_id);
    inst.scenes[1].regions[hw - 1].pred = f32::NAN;
    let data = tmp.path().join("data");
    write(&data, "v1", "2026-01-01", inst.grid, &inst.scenes, 1);
    match load_err(&data, None, Criterion::Prediction) {
        ReadError::NotFinite { path, column, row, .. } => {
            assert!(path.ends_with("regions/model=v1/date=2026-01-01/part-00000000.parquet"), "{path:?}");
            assert_eq!(column, "pred_entropy");
            assert_eq!(row, (2 * hw - 1) as u64);
        }
        e => panic!("{e}"),
    }
    // The detection-entropy criterion does not read the bad column.
    let needs = tessera_select::Needs { scores: Some(Criterion::Detection), embeddings: false };
    tessera_select::Pool::load(&data, None, needs, &no_progress).unwrap();
}

#[test]
fn a_missing_column_is_named() {
    let tmp = TempDir::new("missing");
    let data = dataset(&tmp, "v1");
    // Replace the regions file by one without pred_entropy.
    let dir = data.join("regions/model=v1/date=2026-01-01");
    let path = dir.join("part-00000000.parquet");
    let full = read_all(&path);
    let keep: Vec<usize> =
        (0..full.num_columns()).filter(|&i| full.schema().field(i).name() != "pred_entropy").collect();
    let reduced = full.project(&keep).unwrap();
    std::fs::remove_file(&path).unwrap();
    let f = std::fs::File::create(&path).unwrap();
    let mut w =
        parquet::arrow::ArrowWriter::try_new(f, Arc::new(reduced.schema().as_ref().clone()), None).unwrap();
    w.write(&reduced).unwrap();
    w.close().unwrap();
    match load_err(&data, None, Criterion::Prediction) {
        ReadError::MissingColumn { path: p, column } => {
            assert_eq!(p, path);
            assert_eq!(column, "pred_entropy");
        }
        e => panic!("{e}"),
    }
}

#[test]
fn mixed_grid_shapes_are_refused() {
    let tmp = TempDir::new("grids");
    let data = tmp.path().join("data");
    let a = instance(1, &crate::common::Shape { max_scenes: 2, labeled: false, ..SMALL });
    let mut b = instance(2, &crate::common::Shape { max_scenes: 2, labeled: false, ..SMALL });
    let mut k = 0;
    while b.grid == a.grid {
        k += 1;
        b = instance(2 + k, &crate::common::Shape { max_scenes: 2, labeled: false, ..SMALL });
    }
    for s in &mut b.scenes {
        s.scene_id += 1_000_000;
    }
    write(&data, "v1", "2026-01-01", a.grid, &a.scenes, 1);
    write(&data, "v1", "2026-01-02", b.grid, &b.scenes, 1);
    let e = load_err(&data, None, Criterion::Prediction);
    assert!(matches!(e, ReadError::MixedGrids { .. }), "{e}");
    assert!(
        e.to_string().contains(&a.grid.to_string()) && e.to_string().contains(&b.grid.to_string()),
        "{e}"
    );
}

#[test]
fn model_versions_are_chosen_or_refused() {
    let tmp = TempDir::new("models");
    let data = dataset(&tmp, "v1");
    match load_err(&data, Some("v2"), Criterion::Prediction) {
        ReadError::UnknownModel { requested, available } => {
            assert_eq!(requested, "v2");
            assert_eq!(available, ["v1"]);
        }
        e => panic!("{e}"),
    }
    let inst = instance(6, &crate::common::Shape { max_scenes: 2, labeled: false, ..SMALL });
    write(&data, "v2", "2026-01-01", inst.grid, &inst.scenes, 1);
    assert!(matches!(load_err(&data, None, Criterion::Prediction), ReadError::AmbiguousModel { .. }));
    let needs = tessera_select::Needs { scores: Some(Criterion::Prediction), embeddings: false };
    let pool = tessera_select::Pool::load(&data, Some("v2"), needs, &no_progress).unwrap();
    assert_eq!(pool.model_version(), "v2");
    assert_eq!(pool.len(), inst.scenes.len());
}

#[test]
fn a_ledger_row_on_another_grid_is_refused() {
    let tmp = TempDir::new("ledger-grid");
    let data = dataset(&tmp, "v1");
    let mut cfg = config(&data, &tmp.path().join("out"), StrategyConfig::RandomScenes(RandomScenes), 5.0);
    let ledger = data.join("ledger");
    std::fs::create_dir_all(&ledger).unwrap();
    let row =
        testing::labeled(1, "v1", GridShape::new(7, 9).unwrap(), tessera_core::RegionId { row: 0, col: 0 });
    testing::write_ledger(&ledger, "bad", &[row]).unwrap();
    cfg.ledger_dir = Some(ledger);
    match run(&cfg, &no_progress) {
        Err(SelectError::Ledger(ExcludeError::GridMismatch { found, row, .. })) => {
            assert_eq!(found.to_string(), "7x9");
            assert_eq!(row, 0);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn missing_and_duplicate_regions_are_named() {
    let tmp = TempDir::new("dup");
    let data = dataset(&tmp, "v1");
    let dir = data.join("regions/model=v1/date=2026-01-01");
    let path = dir.join("part-00000000.parquet");
    let full = read_all(&path);
    // Drop the last row: a region is missing.
    std::fs::remove_file(&path).unwrap();
    let short = full.slice(0, full.num_rows() - 1);
    let mut f = tessera_store::ParquetFile::create(Table::Regions, &path, Default::default()).unwrap();
    f.write(&short).unwrap();
    f.commit().unwrap();
    assert!(matches!(load_err(&data, None, Criterion::Prediction), ReadError::MissingRegion { .. }));
    // Add the first row again in another file: a duplicate.
    std::fs::remove_file(&path).unwrap();
    let mut f = tessera_store::ParquetFile::create(Table::Regions, &path, Default::default()).unwrap();
    f.write(&full).unwrap();
    f.commit().unwrap();
    let mut f =
        tessera_store::ParquetFile::create(Table::Regions, dir.join("part-9999.parquet"), Default::default())
            .unwrap();
    f.write(&full.slice(0, 1)).unwrap();
    f.commit().unwrap();
    let e = load_err(&data, None, Criterion::Prediction);
    assert!(matches!(e, ReadError::DuplicateRegion { region_row: 0, region_col: 0, .. }), "{e}");
    let _ = full.column(0).len();
}

#[test]
fn configuration_refuses_unknown_fields_and_bad_ranges() {
    let ok = r#"{"data_dir": "d", "out_dir": "o", "budget": 100, "strategy": {"name": "fine", "m": 3, "criterion": {"mix": 0.5}}}"#;
    let cfg: SelectConfig = serde_json::from_str(ok).unwrap();
    assert_eq!(
        cfg.strategy,
        StrategyConfig::Fine(Fine {
            criterion: Criterion::Mix(0.5),
            m: 3,
            ranking: SceneRanking::Score,
            fill: true
        })
    );
    cfg.validate().unwrap();
    let typo = r#"{"data_dir": "d", "out_dir": "o", "budget": 100, "strategy": {"name": "fine", "mm": 3}}"#;
    assert!(serde_json::from_str::<SelectConfig>(typo).unwrap_err().to_string().contains("mm"));
    let top = r#"{"data_dir": "d", "out_dir": "o", "budget": 100, "seeed": 1}"#;
    assert!(serde_json::from_str::<SelectConfig>(top).is_err());
    let neg = r#"{"data_dir": "d", "out_dir": "o", "budget": -1}"#;
    assert!(serde_json::from_str::<SelectConfig>(neg).is_err());
    let dens = r#"{"data_dir": "d", "out_dir": "o", "budget": 1, "strategy": {"name": "random-regions", "density": 0}}"#;
    let cfg: SelectConfig = serde_json::from_str(dens).unwrap();
    assert!(cfg.validate().unwrap_err().to_string().contains("density"));
    let mix = r#"{"data_dir": "d", "out_dir": "o", "budget": 1, "strategy": {"name": "coarse", "criterion": {"mix": 2}}}"#;
    let cfg: SelectConfig = serde_json::from_str(mix).unwrap();
    assert!(cfg.validate().is_err());
}

fn fine() -> StrategyConfig {
    StrategyConfig::Fine(Fine { m: 2, ..Fine::default() })
}

#[test]
fn issue_15_8_the_default_batch_id_follows_everything_that_determines_the_batch() {
    let tmp = TempDir::new("issue-15-8-ids");
    let data = dataset(&tmp, "v1");
    let out = tmp.path().join("out");
    let id = |cfg: &SelectConfig| run(cfg, &no_progress).unwrap().batch.batch_id;
    let base = config(&data, &out, fine(), 5.0);
    let grid = run(&base, &no_progress).unwrap().batch.grid;
    let first = id(&base);
    assert_eq!(id(&base), first, "the same inputs give the same id");
    let mut ids = std::collections::BTreeSet::from([first.clone()]);
    for budget in [6.0, 50.0, 1e300] {
        assert!(ids.insert(id(&config(&data, &out, fine(), budget))), "budget {budget}");
    }
    let mut seeded = base.clone();
    seeded.seed = 4;
    assert!(ids.insert(id(&seeded)), "seed");
    let m3 = config(&data, &out, StrategyConfig::Fine(Fine { m: 3, ..Fine::default() }), 5.0);
    assert!(ids.insert(id(&m3)), "a strategy parameter");
    // A committed ledger file changes the ledger's state, and with it the id.
    std::fs::create_dir_all(data.join("ledger")).unwrap();
    let row = testing::labeled(u64::MAX, "v1", grid, tessera_core::RegionId { row: 0, col: 0 });
    testing::write_ledger(&data.join("ledger"), "initial", &[row]).unwrap();
    assert!(ids.insert(id(&base)), "the ledger");
    assert!(first.starts_with("fine-it1-"), "{first}");
}

#[test]
fn issue_15_8_an_identical_rerun_is_a_no_op() {
    let tmp = TempDir::new("issue-15-8-rerun");
    let data = dataset(&tmp, "v1");
    let cfg = config(&data, &tmp.path().join("out"), fine(), 5.0);
    let first = run(&cfg, &no_progress).unwrap();
    assert!(!first.rerun);
    let stamp = |p: &Path| (std::fs::read(p).unwrap(), std::fs::metadata(p).unwrap().modified().unwrap());
    let before: Vec<_> = first.files.all().into_iter().map(|p| stamp(p)).collect();
    let again = run(&cfg, &no_progress).unwrap();
    assert!(again.rerun, "the second run finds the batch written");
    assert_eq!((&again.batch, &again.summary), (&first.batch, &first.summary));
    let after: Vec<_> = first.files.all().into_iter().map(|p| stamp(p)).collect();
    assert_eq!(before, after, "nothing rewritten");
}

#[test]
fn issue_15_8_a_clashing_batch_id_is_refused_naming_what_differs() {
    let tmp = TempDir::new("issue-15-8-clash");
    let data = dataset(&tmp, "v1");
    let out = tmp.path().join("out");
    let mut cfg = config(&data, &out, fine(), 5.0);
    cfg.batch_id = Some("mine".into());
    run(&cfg, &no_progress).unwrap();
    cfg.budget = Budget::new(6.0).unwrap();
    cfg.seed = 9;
    match run(&cfg, &no_progress) {
        Err(SelectError::Clash { batch_id, fields, .. }) => {
            assert_eq!(batch_id, "mine");
            assert_eq!(fields, ["budget", "seed"]);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn issue_15_7_a_batch_without_its_summary_was_never_committed() {
    let tmp = TempDir::new("issue-15-7");
    let data = dataset(&tmp, "v1");
    let out = tmp.path().join("out");
    let cfg = config(&data, &out, fine(), 5.0);
    let first = run(&cfg, &no_progress).unwrap();
    // What a kill between publishing the Parquet file and the summary leaves, plus the
    // in-progress file of a writer that no longer runs (no process has this id).
    std::fs::remove_file(&first.files.summary).unwrap();
    let name = first.files.jsonl.file_name().unwrap().to_string_lossy().into_owned();
    let stale = out.join(format!("{}999999999-{name}.tmp", tessera_store::IN_PROGRESS_PREFIX));
    std::fs::write(&stale, b"half a batch").unwrap();
    let refused = tessera_store::tables::read_committed_batch(&first.files.parquet).unwrap_err();
    assert!(matches!(refused, tessera_store::TableReadError::Incomplete { .. }), "{refused}");
    let again = run(&cfg, &no_progress).unwrap();
    assert!(!again.rerun, "an uncommitted batch is selected again");
    assert!(again.files.is_complete());
    assert!(!stale.exists(), "the killed writer's file is removed");
    assert_eq!(again.batch, first.batch);
    assert_eq!(tessera_store::tables::read_committed_batch(&again.files.parquet).unwrap(), first.batch);
}

/// Issue 15, item 10: a negative entropy (or predicted loss) is refused like NaN, never
/// clamped, naming file, column and row; only the columns the criterion reads are checked.
#[test]
fn issue_15_10_a_negative_score_names_file_column_and_row() {
    let tmp = TempDir::new("negative");
    let mut inst = instance(2, &crate::common::Shape { max_scenes: 3, labeled: false, ..SMALL });
    let hw = inst.grid.len();
    inst.scenes.sort_by_key(|s| s.scene_id);
    inst.scenes[1].regions[3].pred = -3.0;
    let data = tmp.path().join("data");
    write(&data, "v1", "2026-01-01", inst.grid, &inst.scenes, 1);
    for criterion in [Criterion::Prediction, Criterion::Mix(0.5)] {
        match load_err(&data, None, criterion) {
            ReadError::Invalid { path, column, row, detail } => {
                assert!(path.ends_with("regions/model=v1/date=2026-01-01/part-00000000.parquet"), "{path:?}");
                assert_eq!(column, "pred_entropy");
                assert_eq!(row, (hw + 3) as u64);
                assert!(detail.contains("-3") && detail.contains("negative"), "{detail}");
            }
            e => panic!("{e}"),
        }
    }
    let needs = tessera_select::Needs { scores: Some(Criterion::Detection), embeddings: false };
    tessera_select::Pool::load(&data, None, needs, &no_progress).unwrap();
}

/// Issue 15, item 10: a `--data` directory that does not exist is named as missing, not as
/// holding no committed files.
#[test]
fn issue_15_10_a_missing_data_directory_is_named() {
    let tmp = TempDir::new("missing-data");
    let data = tmp.path().join("no-such-dir");
    let err = load_err(&data, None, Criterion::Prediction);
    assert!(matches!(&err, ReadError::MissingDataDir { dir } if dir == &data), "{err}");
    let text = err.to_string();
    assert!(text.contains("no-such-dir") && text.contains("does not exist"), "{text}");
}
