//! Argument types shared by several subcommands: the configuration file, the cost model,
//! the simulated pool and its scene range, the strategy. Command modules use these and never
//! each other.
//!
//! A flag that has a `tessera.toml` key is an `Option`: given, it wins; not given, the
//! configuration's value (itself the file's, the environment's or the embedded default)
//! applies (docs/config.md).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Args, ValueEnum};
use tessera_config::{CONFIG_ENV, Config, Layers, Resolved, SelectSection};
use tessera_core::CostModel;
use tessera_select::{
    Criterion, Level, ReserveConfig, SceneRanking, Strategy, StrategyConfig, StrategyParams,
};
use tessera_sim::{SIM_MODEL_VERSION, SimConfig, Simulator};

/// The configuration a command runs with, and the file it came from.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The checked configuration and each key's origin.
    pub resolved: Resolved,
    /// The config file (`--config`, else `TESSERA_CONFIG`), if any: what a command that
    /// starts other `tessera` processes hands them.
    pub file: Option<PathBuf>,
}

impl Settings {
    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.resolved.config
    }
}

/// The configuration of a command: the embedded defaults, the file of `--config` (else of
/// `TESSERA_CONFIG`), and the process's `TESSERA_<SECTION>__<KEY>` variables, checked with
/// every problem reported at once. A file that cannot be read is the user's error (exit 1),
/// like a bad value in it.
pub fn load_config(flag: Option<&Path>) -> Result<Settings> {
    let named = match flag {
        Some(p) => Some(p.to_owned()),
        None => std::env::var_os(CONFIG_ENV).filter(|v| !v.is_empty()).map(PathBuf::from),
    };
    let file = match &named {
        Some(p) => {
            // The message only (not the io::Error as a cause), so the exit code is the user's.
            let text = tessera_config::read_file(p).map_err(|e| anyhow::anyhow!("{e}"))?;
            Some((p.display().to_string(), text))
        }
        None => None,
    };
    let mut env = Vec::new();
    for (k, v) in std::env::vars_os() {
        match (k.into_string(), v.into_string()) {
            (Ok(k), Ok(v)) => env.push((k, v)),
            (Ok(k), Err(_)) if k.starts_with("TESSERA_") => bail!("environment {k}: the value is not UTF-8"),
            _ => {}
        }
    }
    let resolved = tessera_config::load(&Layers { file, env })?;
    Ok(Settings { resolved, file: named })
}

/// The cost model: the JSON file of `--cost-model` (replacing the whole `[cost]` section),
/// else the configuration's `[cost]`; its class weights (keyed by name) resolved against
/// `[classes] names`.
pub fn load_cost_model(path: Option<&PathBuf>, config: &Config) -> Result<CostModel> {
    let model = match path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading cost model {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("cost model {}", p.display()))?
        }
        None => config.cost,
    };
    let model: CostModel = model;
    model.resolve(&config.classes()?).context("invalid cost model")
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
    #[arg(long, allow_negative_numbers = true)]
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
///
/// The strategy is named as in configuration files; each parameter flag is taken by the
/// strategies that have that parameter ([`Strategy::set_params`]), which keep their own
/// defaults for flags not given. `--strategy`, `--min-actors` and `--seed` default to
/// `[select]` of the configuration.
#[derive(Debug, Args)]
pub struct StrategyArgs {
    /// Selection strategy [default: select.strategy of the configuration, "fine"].
    #[arg(long, value_parser = strategy_parser())]
    pub strategy: Option<StrategyConfig>,
    /// Sparsity regularizer M: minimum estimated actors per selected scene (fine, learnloss
    /// at region level) [default: select.min_actors, 5]; 0 = unconstrained region-level
    /// selection.
    #[arg(long)]
    pub min_actors: Option<u32>,
    /// Fraction of each scene's regions (random-regions; default 0.25).
    #[arg(long, allow_negative_numbers = true)]
    pub density: Option<f64>,
    /// Score for fine and coarse (default prediction).
    #[arg(long, value_enum)]
    pub criterion: Option<CriterionName>,
    /// Weight of prediction entropy in `--criterion mix` (w·prediction + (1−w)·detection).
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    pub mix_weight: f64,
    /// How fine ranks scenes: by scene score (the paper; default) or by the value of the
    /// M-chunk.
    #[arg(long, value_enum)]
    pub ranking: Option<RankingName>,
    /// LearnLoss at scene level (the paper's baseline; default) or region level.
    #[arg(long, value_enum)]
    pub level: Option<LevelName>,
    /// Seed of every random choice [default: select.seed, 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Model version to select over (default: the only one in the dataset).
    #[arg(long)]
    pub model_version: Option<String>,
}

/// `--strategy`: one of [`StrategyConfig::NAMES`], with that strategy's defaults.
fn strategy_parser() -> impl clap::builder::TypedValueParser<Value = StrategyConfig> {
    PossibleValuesParser::new(StrategyConfig::NAMES)
        .map(|name| StrategyConfig::by_name(&name).expect("one of StrategyConfig::NAMES"))
}

/// `--criterion`.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum CriterionName {
    Prediction,
    Detection,
    Mix,
}

/// `--ranking`.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum RankingName {
    Score,
    ChunkValue,
}

/// `--level`.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum LevelName {
    Scene,
    Region,
}

impl StrategyArgs {
    /// The strategy configuration: the named strategy (the flag, else `select.strategy`)
    /// with the flags it takes (`--min-actors`, else `select.min_actors`).
    pub fn config(&self, defaults: &SelectSection) -> Result<StrategyConfig> {
        let mut config = match &self.strategy {
            Some(s) => s.clone(),
            // Checked when the configuration was loaded.
            None => StrategyConfig::by_name(&defaults.strategy)
                .with_context(|| format!("select.strategy {:?} is not a strategy", defaults.strategy))?,
        };
        let params = StrategyParams {
            criterion: self.criterion.map(|c| match c {
                CriterionName::Prediction => Criterion::Prediction,
                CriterionName::Detection => Criterion::Detection,
                CriterionName::Mix => Criterion::Mix(self.mix_weight),
            }),
            m: Some(self.min_actors.unwrap_or(defaults.min_actors)),
            ranking: self.ranking.map(|r| match r {
                RankingName::Score => SceneRanking::Score,
                RankingName::ChunkValue => SceneRanking::ChunkValue,
            }),
            density: self.density,
            level: self.level.map(|l| match l {
                LevelName::Scene => Level::Scene,
                LevelName::Region => Level::Region,
            }),
        };
        config.set_params(&params);
        Ok(config)
    }

    /// `--seed`, else `select.seed`.
    pub fn seed(&self, defaults: &SelectSection) -> u64 {
        self.seed.unwrap_or(defaults.seed)
    }
}

/// The budget reserve (shared by `select`, `loop` and `demo`; docs/budget-reserve.md).
#[derive(Debug, Args)]
pub struct ReserveArgs {
    /// Probability that an iteration's true cost stays within its budget: each batch is
    /// selected short of the budget by a reserve calibrated from the ledger's estimated and
    /// true costs, and regions where the model detects nothing are charged what the ledger
    /// says they cost. Without history, a first batch spends half the budget [default:
    /// select.reserve_quantile of the configuration, 0.9].
    #[arg(long)]
    pub reserve_quantile: Option<f64>,
    /// No reserve: the estimate spends the whole budget and regions without detections are
    /// free, so the true cost may overshoot the budget.
    #[arg(long)]
    pub no_reserve: bool,
}

impl ReserveArgs {
    /// The reserve configuration: off, `--reserve-quantile`, else `select.reserve_quantile`.
    pub fn config(&self, defaults: &SelectSection) -> Result<ReserveConfig> {
        if self.no_reserve {
            return Ok(ReserveConfig::Off);
        }
        let config = ReserveConfig::with_quantile(self.reserve_quantile.unwrap_or(defaults.reserve_quantile));
        config.validate().context("invalid --reserve-quantile")?;
        Ok(config)
    }
}

/// A line naming an overshoot of `budget` by `spent`, or `None` within budget.
pub fn overshoot_note(spent: f64, budget: f64) -> Option<String> {
    (spent > budget).then(|| {
        let over = spent - budget;
        let pct = if budget > 0.0 { 100.0 * over / budget } else { f64::INFINITY };
        format!("OVERSHOOT: true cost {spent:.2} exceeds the budget {budget:.2} by {over:.2} ({pct:.1} %)")
    })
}
