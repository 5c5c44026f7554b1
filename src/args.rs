//! Argument types shared by several subcommands: the cost model, the simulated pool and its
//! scene range, the strategy. Command modules use these and never each other.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use tessera_core::CostModel;
use tessera_select::{Criterion, Level, SceneRanking, StrategyConfig};
use tessera_sim::{SIM_MODEL_VERSION, SimConfig, Simulator};

/// Reads a cost model file, or the paper's model.
pub fn load_cost_model(path: Option<&PathBuf>) -> Result<CostModel> {
    let model = match path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading cost model {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("cost model {}", p.display()))?
        }
        None => CostModel::PAPER,
    };
    model.validate().context("invalid cost model")?;
    Ok(model)
}

/// Which scenes of the seeded pool: `first..first + scenes`.
#[derive(Debug, Args)]
pub struct SceneRange {
    /// Number of scenes.
    #[arg(long)]
    pub scenes: u64,
    /// First scene index (scenes first..first+N of the seeded pool).
    #[arg(long, default_value_t = 0)]
    pub first: u64,
}

impl SceneRange {
    /// The index range, refusing an empty or overflowing one.
    pub fn range(&self) -> Result<std::ops::Range<u64>> {
        if self.scenes == 0 {
            bail!("--scenes must be at least 1");
        }
        let Some(end) = self.first.checked_add(self.scenes) else { bail!("--first + --scenes overflows") };
        Ok(self.first..end)
    }
}

/// Which simulated pool: its seed and configuration, and the model version its simulated
/// outputs carry.
#[derive(Debug, Args)]
pub struct SimPool {
    /// Seed of the simulated pool (same seed, same bytes).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulator configuration (JSON; unknown fields are refused; defaults documented in
    /// `tessera_sim::SimConfig`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override the config's informativeness (1 = uncertainty follows difficulty, 0 = an
    /// uninformative simulated model).
    #[arg(long)]
    pub informativeness: Option<f64>,
    /// Model version written into the prediction messages.
    #[arg(long, default_value = SIM_MODEL_VERSION)]
    pub model_version: String,
}

impl SimPool {
    /// The configured simulator.
    pub fn simulator(&self) -> Result<Simulator> {
        let config = load_sim_config(self.config.as_ref(), self.informativeness)?;
        Simulator::new(config, self.seed).context("invalid simulator configuration")
    }
}

/// Reads a simulator config file, or the defaults.
fn load_sim_config(path: Option<&PathBuf>, informativeness: Option<f64>) -> Result<SimConfig> {
    let mut config = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading simulator config {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("simulator config {}", p.display()))?
        }
        None => SimConfig::default(),
    };
    if let Some(i) = informativeness {
        config.informativeness = i;
    }
    Ok(config)
}

/// Which strategy, with its parameters (shared by `select` and `loop`).
#[derive(Debug, Args)]
pub struct StrategyArgs {
    /// Selection strategy.
    #[arg(long, value_enum, default_value_t = StrategyName::Fine)]
    pub strategy: StrategyName,
    /// Sparsity regularizer M: minimum estimated actors per selected scene (fine, learnloss
    /// at region level); 0 = unconstrained region-level selection.
    #[arg(long, default_value_t = 5)]
    pub min_actors: u32,
    /// Fraction of each scene's regions (random-regions).
    #[arg(long, default_value_t = 0.25)]
    pub density: f64,
    /// Score for fine and coarse.
    #[arg(long, value_enum, default_value_t = CriterionName::Prediction)]
    pub criterion: CriterionName,
    /// Weight of prediction entropy in `--criterion mix` (w·prediction + (1−w)·detection).
    #[arg(long, default_value_t = 0.5)]
    pub mix_weight: f64,
    /// How fine ranks scenes: by scene score (the paper) or by the value of the M-chunk.
    #[arg(long, value_enum, default_value_t = RankingName::Score)]
    pub ranking: RankingName,
    /// LearnLoss at scene level (the paper's baseline) or region level.
    #[arg(long, value_enum, default_value_t = LevelName::Scene)]
    pub level: LevelName,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Model version to select over (default: the only one in the dataset).
    #[arg(long)]
    pub model_version: Option<String>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum StrategyName {
    Fine,
    Coarse,
    RandomScenes,
    RandomRegions,
    Learnloss,
    Coreset,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum CriterionName {
    Prediction,
    Detection,
    Mix,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum RankingName {
    Score,
    ChunkValue,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum LevelName {
    Scene,
    Region,
}

impl StrategyArgs {
    /// The strategy configuration.
    pub fn config(&self) -> StrategyConfig {
        let criterion = match self.criterion {
            CriterionName::Prediction => Criterion::Prediction,
            CriterionName::Detection => Criterion::Detection,
            CriterionName::Mix => Criterion::Mix(self.mix_weight),
        };
        match self.strategy {
            StrategyName::Fine => StrategyConfig::Fine {
                criterion,
                m: self.min_actors,
                ranking: match self.ranking {
                    RankingName::Score => SceneRanking::Score,
                    RankingName::ChunkValue => SceneRanking::ChunkValue,
                },
                fill: true,
            },
            StrategyName::Coarse => StrategyConfig::Coarse { criterion },
            StrategyName::RandomScenes => StrategyConfig::RandomScenes,
            StrategyName::RandomRegions => StrategyConfig::RandomRegions { density: self.density },
            StrategyName::Learnloss => StrategyConfig::Learnloss {
                level: match self.level {
                    LevelName::Scene => Level::Scene,
                    LevelName::Region => Level::Region,
                },
                m: self.min_actors,
            },
            StrategyName::Coreset => StrategyConfig::Coreset,
        }
    }
}
