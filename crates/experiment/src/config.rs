//! The experiment's configuration (a JSON file; every field has the documented default).

use serde::{Deserialize, Serialize};
use tessera_learn::{ModelConfig, TrainConfig};
use tessera_select::{
    Coarse, CoreSet, Criterion, Fine, LearnLoss, Level, RandomRegions, RandomScenes, SceneRanking,
    StrategyConfig,
};

use crate::ExperimentError;

/// A selection method of the comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Whole scenes at random.
    RandomScenes,
    /// Random scenes, a quarter of each (r = 1/4).
    RandomRegions,
    /// Whole scenes by prediction entropy per cost.
    CoarseGrained,
    /// Whole scenes by the LearnLoss head's predicted loss per cost.
    Learnloss,
    /// k-center greedy on the model's scene embeddings.
    CoreSet,
    /// Regions by prediction entropy per cost, sparsity regularizer M.
    FineGrained,
    /// The uninformative control: Fine-Grained on random mixture weights (random scores).
    FineGrainedRandomScores,
}

impl Method {
    /// Every method, in the paper's Table 1 order, then the control.
    pub const ALL: [Method; 7] = [
        Method::RandomScenes,
        Method::RandomRegions,
        Method::CoreSet,
        Method::Learnloss,
        Method::CoarseGrained,
        Method::FineGrained,
        Method::FineGrainedRandomScores,
    ];

    /// The name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Method::RandomScenes => "Random Scenes",
            Method::RandomRegions => "Random Regions",
            Method::CoarseGrained => "Coarse-Grained",
            Method::Learnloss => "LearnLoss",
            Method::CoreSet => "Core-Set",
            Method::FineGrained => "Fine-Grained",
            Method::FineGrainedRandomScores => "Fine-Grained, random scores (control)",
        }
    }

    /// A file-name-safe key.
    pub fn key(self) -> &'static str {
        match self {
            Method::RandomScenes => "random-scenes",
            Method::RandomRegions => "random-regions",
            Method::CoarseGrained => "coarse-grained",
            Method::Learnloss => "learnloss",
            Method::CoreSet => "core-set",
            Method::FineGrained => "fine-grained",
            Method::FineGrainedRandomScores => "fine-grained-random-scores",
        }
    }

    /// Region-level methods start from partially labeled scenes (r = 1/4), as the paper's.
    pub fn region_level(self) -> bool {
        matches!(self, Method::RandomRegions | Method::FineGrained | Method::FineGrainedRandomScores)
    }

    /// Whether selection reads the model's outputs (so the pool is re-scored each iteration).
    pub fn reads_model(self) -> bool {
        !matches!(self, Method::RandomScenes | Method::RandomRegions)
    }

    /// The selector's strategy.
    pub fn strategy(self, m: u32) -> StrategyConfig {
        let fine = StrategyConfig::Fine(Fine {
            criterion: Criterion::Prediction,
            m,
            ranking: SceneRanking::Score,
            fill: true,
        });
        match self {
            Method::RandomScenes => StrategyConfig::RandomScenes(RandomScenes),
            Method::RandomRegions => StrategyConfig::RandomRegions(RandomRegions { density: 0.25 }),
            Method::CoarseGrained => StrategyConfig::Coarse(Coarse { criterion: Criterion::Prediction }),
            Method::Learnloss => StrategyConfig::Learnloss(LearnLoss { level: Level::Scene, m }),
            Method::CoreSet => StrategyConfig::Coreset(CoreSet),
            Method::FineGrained | Method::FineGrainedRandomScores => fine,
        }
    }
}

/// Training settings (the rest of [`TrainConfig`] keeps its defaults: ξ = 1, λ = 0.001).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSettings {
    /// Epochs (the budget is epochs × batches, so it scales with the labeled set).
    pub epochs: usize,
    /// Labeled actors per step.
    pub batch_size: usize,
    /// Initial learning rate.
    pub learning_rate: f64,
    /// Trunk width; also the scene-embedding dimension (must equal the simulator's, 128).
    pub hidden: usize,
}

impl Default for TrainSettings {
    fn default() -> Self {
        let t = TrainConfig::default();
        TrainSettings {
            epochs: t.epochs,
            batch_size: t.batch_size,
            learning_rate: t.learning_rate,
            hidden: 128,
        }
    }
}

impl TrainSettings {
    /// The trainer's configuration for `seed`.
    pub fn train_config(&self, seed: u64) -> TrainConfig {
        TrainConfig {
            model: ModelConfig { hidden: self.hidden, ..ModelConfig::default() },
            epochs: self.epochs,
            batch_size: self.batch_size,
            learning_rate: self.learning_rate,
            seed,
            ..TrainConfig::default()
        }
    }
}

/// The whole experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentConfig {
    /// Seed of the simulated world (pool and test scenes).
    pub world_seed: u64,
    /// Unlabeled pool: scenes `0..pool_scenes`.
    pub pool_scenes: u64,
    /// Fixed, fully labeled test set: the next `test_scenes` scenes (other logs).
    pub test_scenes: u64,
    /// Seeds of selection and training; every method runs once per seed.
    pub seeds: Vec<u64>,
    /// Active-learning iterations N.
    pub iterations: u32,
    /// Actors of the initial labeled set X_L^(0).
    pub initial_actors: u64,
    /// Budget B per iteration, in cost units (actors).
    pub budget: f64,
    /// Sparsity regularizer M of Fine-Grained.
    pub m: u32,
    /// Methods of the active-learning comparison.
    pub methods: Vec<Method>,
    /// Densities r of the partial-labeling experiment (§4.1); empty skips it.
    pub densities: Vec<f64>,
    /// Training.
    pub train: TrainSettings,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        ExperimentConfig {
            world_seed: 1,
            pool_scenes: 3000,
            test_scenes: 400,
            seeds: vec![1, 2, 3],
            iterations: 5,
            initial_actors: 1200,
            budget: 600.0,
            m: 5,
            methods: Method::ALL.to_vec(),
            densities: vec![1.0, 0.5, 0.25, 1.0 / 6.0],
            train: TrainSettings::default(),
        }
    }
}

impl ExperimentConfig {
    /// Checks every value, naming the first bad one.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let bad = |field: &'static str, value: String| Err(ExperimentError::Config { field, value });
        if self.pool_scenes == 0 {
            return bad("pool_scenes", "0".into());
        }
        if self.test_scenes == 0 {
            return bad("test_scenes", "0".into());
        }
        if self.seeds.is_empty() {
            return bad("seeds", "[]".into());
        }
        if !(self.budget.is_finite() && self.budget > 0.0) {
            return bad("budget", self.budget.to_string());
        }
        if let Some(r) = self.densities.iter().find(|r| !(r.is_finite() && **r > 0.0 && **r <= 1.0)) {
            return bad("densities", r.to_string());
        }
        self.train
            .train_config(0)
            .validate()
            .map_err(|e| ExperimentError::Config { field: "train", value: e.to_string() })
    }

    /// The total labeling budget a method has spent after the last iteration.
    pub fn total_budget(&self) -> f64 {
        self.initial_actors as f64 + self.iterations as f64 * self.budget
    }
}
