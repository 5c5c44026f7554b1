//! The protocol: for every seed, every method's initial set and N iterations (re-scoring the
//! pool with the current model where the method reads it, selecting, labeling, retraining
//! on the ledger's labels, evaluating on the fixed test set), then the density experiment.

use std::path::Path;

use serde::Serialize;
use tessera_core::CostModel;
use tessera_labels::LedgerDir;
use tessera_learn::{EvalReport, LEARNED_MODEL_VERSION, MtpModel, TrainReport, TrainingSet, evaluate, train};
use tessera_select::{Needs, Pool, StrategyConfig, no_progress};

use crate::ExperimentError;
use crate::config::{ExperimentConfig, Method};
use crate::iteration::{Labeling, labeled};
use crate::world::{PoolOutputs, World};

/// One trained model's evaluation: a point of a learning curve or of the density table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResultRow {
    /// `"active"` (the comparison of methods) or `"density"` (§4.1).
    pub experiment: &'static str,
    /// Method key (`random-regions` in the density experiment).
    pub method: &'static str,
    /// Labeling density r of the density experiment (0 in the comparison).
    pub density: f64,
    /// Seed.
    pub seed: u64,
    /// Iteration (0 = the initial set).
    pub iteration: u32,
    /// Actors labeled so far.
    pub labeled_actors: u64,
    /// Of which moving (simulator ground truth).
    pub labeled_moving: u64,
    /// Scenes with a labeled region.
    pub labeled_scenes: u64,
    /// Labeled regions.
    pub labeled_regions: u64,
    /// True cost spent so far.
    pub cost: f64,
    /// Test-set metrics.
    pub eval: EvalReport,
    /// The training run.
    pub train_seconds: f64,
    /// Training throughput (labeled actors × epochs per second).
    pub actor_epochs_per_second: f64,
    /// Seconds spent re-scoring the pool before this iteration's selection.
    pub score_seconds: f64,
}

/// Runs the experiment under `work` (scratch: ledgers, batches, scored pools); `progress`
/// hears one line per trained model. With `checkpoints`, every method's last model of every
/// seed is saved there as `<method>-seed<seed>.safetensors` (for `tessera worker model`).
pub fn run(
    config: &ExperimentConfig,
    work: &Path,
    checkpoints: Option<&Path>,
    progress: &mut dyn FnMut(&ResultRow),
) -> Result<Vec<ResultRow>, ExperimentError> {
    config.validate()?;
    let world = World::new(config.world_seed, config.pool_scenes, config.test_scenes)?;
    let sim = world.sim.config();
    let anchors = (sim.anchor_rows as u16, sim.anchor_cols as u16);
    // Random methods read no scores; their pool is scored once by an untrained model, so no
    // simulated uncertainty is read anywhere in the experiment.
    let base_dir = work.join("pool-untrained");
    let base_version = format!("{LEARNED_MODEL_VERSION}-untrained");
    let untrained = MtpModel::new(config.train.train_config(0).model, 0)?;
    world.score_pool(PoolOutputs::Model(&untrained), &base_dir, &base_version)?;
    let no_scores = Needs { scores: None, embeddings: false };
    let base = Pool::load(&base_dir, Some(&base_version), no_scores, &no_progress)?;
    let ctx = Ctx { config, world: &world, base: &base, base_dir: &base_dir, anchors };
    let mut rows = Vec::new();
    for &seed in &config.seeds {
        for &method in &config.methods {
            let model = ctx.method(work, method, seed, &mut |r| {
                progress(&r);
                rows.push(r);
            })?;
            if let Some(dir) = checkpoints {
                std::fs::create_dir_all(dir)
                    .map_err(|e| ExperimentError::Io { path: dir.to_owned(), source: e })?;
                tessera_learn::checkpoint::save(
                    &model,
                    &dir.join(format!("{}-seed{seed}.safetensors", method.key())),
                )?;
            }
        }
        for &r in &config.densities {
            let row = ctx.density(work, r, seed)?;
            progress(&row);
            rows.push(row);
        }
    }
    Ok(rows)
}

struct Ctx<'a> {
    config: &'a ExperimentConfig,
    world: &'a World,
    base: &'a Pool,
    base_dir: &'a Path,
    anchors: (u16, u16),
}

impl Ctx<'_> {
    fn labeling<'b>(
        &'b self,
        ledger: &'b LedgerDir,
        dir: &Path,
        strategy: StrategyConfig,
        seed: u64,
    ) -> Labeling<'b> {
        Labeling {
            dataset: self.base_dir,
            pool: self.base,
            truth: &self.world.truth,
            ledger,
            batches: dir.join("batches"),
            strategy,
            seed,
            cost_model: CostModel::PAPER,
        }
    }

    fn method(
        &self,
        work: &Path,
        method: Method,
        seed: u64,
        emit: &mut dyn FnMut(ResultRow),
    ) -> Result<MtpModel, ExperimentError> {
        let c = self.config;
        let dir = work.join(method.key()).join(format!("seed{seed}"));
        let (ledger, _) = LedgerDir::open(dir.join("ledger"))?;
        let base = self.labeling(&ledger, &dir, method.strategy(c.m), seed);
        base.initial(c.initial_actors)?;
        let (mut model, row) = self.train_eval("active", method.key(), 0.0, seed, 0, &ledger, 0.0)?;
        emit(row);
        for it in 1..=c.iterations {
            let mut score_seconds = 0.0;
            if method.reads_model() {
                let ds = dir.join(format!("pool-it{it}"));
                // Message model versions hold 32 bytes: a hash names the (method, seed, iteration).
                let mut h = std::hash::DefaultHasher::new();
                std::hash::Hash::hash(&(method.key(), seed, it), &mut h);
                let version = format!("mtp-{:016x}", std::hash::Hasher::finish(&h));
                let outputs = match method {
                    Method::FineGrainedRandomScores => {
                        PoolOutputs::RandomScores(&model, seed * 1_000 + it as u64)
                    }
                    _ => PoolOutputs::Model(&model),
                };
                score_seconds = self.world.score_pool(outputs, &ds, &version)?;
                let pool =
                    Pool::load(&ds, Some(&version), Needs { scores: None, embeddings: false }, &no_progress)?;
                let lab = Labeling { dataset: &ds, pool: &pool, ..base.clone_parts() };
                lab.iterate(it, c.budget)?;
                std::fs::remove_dir_all(&ds)
                    .map_err(|e| ExperimentError::Io { path: ds.clone(), source: e })?;
            } else {
                base.iterate(it, c.budget)?;
            }
            let (m, row) = self.train_eval("active", method.key(), 0.0, seed, it, &ledger, score_seconds)?;
            model = m;
            emit(row);
        }
        Ok(model)
    }

    fn density(&self, work: &Path, r: f64, seed: u64) -> Result<ResultRow, ExperimentError> {
        let dir = work.join("density").join(format!("r{r:.4}-seed{seed}"));
        let (ledger, _) = LedgerDir::open(dir.join("ledger"))?;
        let lab = self.labeling(
            &ledger,
            &dir,
            StrategyConfig::RandomRegions(tessera_select::RandomRegions { density: r }),
            seed,
        );
        lab.iterate(1, self.config.total_budget())?;
        Ok(self.train_eval("density", "random-regions", r, seed, 1, &ledger, 0.0)?.1)
    }

    #[allow(clippy::too_many_arguments)]
    fn train_eval(
        &self,
        experiment: &'static str,
        method: &'static str,
        density: f64,
        seed: u64,
        iteration: u32,
        ledger: &LedgerDir,
        score_seconds: f64,
    ) -> Result<(MtpModel, ResultRow), ExperimentError> {
        let l = labeled(ledger, self.base, self.anchors)?;
        let set = TrainingSet::from_samples(|id| self.world.samples_of(id), &l.tracks)?;
        // Paired across methods: the same initial weights and batch stream for a seed and
        // iteration.
        let (model, report): (MtpModel, TrainReport) =
            train(&set, &self.config.train.train_config(seed.wrapping_mul(1_000) + iteration as u64))?;
        let eval = evaluate(&model, &self.world.test_samples)?;
        let labeled_actors: u64 = l.tracks.values().map(|t| t.len() as u64).sum();
        let labeled_moving = l
            .tracks
            .iter()
            .flat_map(|(&s, ts)| ts.iter().map(move |&t| (s, t)))
            .filter(|&(s, t)| {
                self.world.pool[s as usize].actors.iter().any(|a| a.track_id == t && a.action.is_moving())
            })
            .count() as u64;
        let row = ResultRow {
            experiment,
            method,
            density,
            seed,
            iteration,
            labeled_actors,
            labeled_moving,
            labeled_scenes: l.tracks.len() as u64,
            labeled_regions: l.regions as u64,
            cost: l.cost,
            eval,
            train_seconds: report.seconds,
            actor_epochs_per_second: report.actor_epochs_per_second(),
            score_seconds,
        };
        Ok((model, row))
    }
}

impl<'a> Labeling<'a> {
    /// The parts of a labeling that stay across iterations (the dataset is replaced).
    fn clone_parts(&self) -> Labeling<'a> {
        Labeling {
            dataset: self.dataset,
            pool: self.pool,
            truth: self.truth,
            ledger: self.ledger,
            batches: self.batches.clone(),
            strategy: self.strategy.clone(),
            seed: self.seed,
            cost_model: self.cost_model,
        }
    }
}
