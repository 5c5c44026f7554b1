//! What a selection job is asked to do: [`SelectConfig`] and the strategy parameters.
//!
//! A strategy's parameters are its own struct, in its own file under `strategies/`, which is
//! also the strategy ([`Strategy`]); [`StrategyConfig`] lists them once, under the names that
//! tag them. Every struct refuses unknown fields, so a misspelt parameter in a configuration
//! file is an error rather than a silently ignored default; a missing one takes the
//! strategy's `Default`. Example (JSON):
//!
//! ```json
//! { "data_dir": "/data/pool", "ledger_dir": "/data/ledger", "out_dir": "/data/batches",
//!   "budget": 20000, "seed": 7, "iteration": 1,
//!   "strategy": { "name": "fine", "criterion": "prediction", "m": 5 } }
//! ```

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use tessera_core::{Budget, CostModel};

use crate::error::{SelectConfigError, StrategyError};
use crate::pool::{Needs, Pool};
use crate::reserve::ReserveConfig;
use crate::strategies::{
    Coarse, CoreSet, Fine, LearnLoss, RandomRegions, RandomScenes, SelectContext, Selection, Strategy,
    StrategyParams,
};

/// The region score `S(x_R)` of the fine and coarse strategies (paper §3.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Criterion {
    /// Prediction entropy `H_P` summed over the detections touching the region (eq. 11).
    #[default]
    Prediction,
    /// Detection entropy `H_D` summed over the anchors in the region (eq. 10).
    Detection,
    /// `w · prediction + (1 − w) · detection`, with `w` in `[0, 1]`.
    Mix(f64),
    /// The model's predicted loss summed over the detections touching the region (LearnLoss).
    PredictedLoss,
}

impl Criterion {
    /// Name used in summaries and batch ids.
    pub fn label(&self) -> String {
        match self {
            Criterion::Prediction => "prediction".into(),
            Criterion::Detection => "detection".into(),
            Criterion::Mix(w) => format!("mix({w})"),
            Criterion::PredictedLoss => "predicted-loss".into(),
        }
    }

    /// Checks the mix weight's range.
    pub(crate) fn validate(&self) -> Result<(), SelectConfigError> {
        if let Criterion::Mix(w) = *self
            && !(0.0..=1.0).contains(&w)
        {
            return Err(SelectConfigError::OutOfRange {
                name: "criterion.mix",
                value: w,
                requirement: "in [0, 1]",
            });
        }
        Ok(())
    }
}

/// How the fine strategy orders scenes (M > 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SceneRanking {
    /// The paper's: highest scene score first (sum of the scene's unlabeled region scores).
    #[default]
    Score,
    /// Highest value of the scene's M-chunk first (chunk score / chunk cost).
    ChunkValue,
}

/// At which level LearnLoss selects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Level {
    /// Whole scenes, valued like `coarse` (the paper's baseline).
    #[default]
    Scene,
    /// Regions, selected like `fine` with the given `m`.
    Region,
}

macro_rules! strategy_configs {
    ($($(#[$doc:meta])* $variant:ident($ty:ident) = $name:literal,)+) => {
        /// A strategy and its parameters, tagged by `name`. Each variant *is* the strategy
        /// (its struct implements [`Strategy`], and so does this enum, by delegation): one
        /// file and one variant per strategy.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "name", deny_unknown_fields)]
        pub enum StrategyConfig {
            $($(#[$doc])* #[serde(rename = $name)] $variant($ty),)+
        }

        impl StrategyConfig {
            /// Every strategy's name (its `name` tag), in declaration order.
            pub const NAMES: &'static [&'static str] = &[$($name),+];

            /// The strategy's name as written in batches and the ledger: its `name` tag.
            pub fn name(&self) -> &'static str {
                match self {
                    $(StrategyConfig::$variant(_) => $name,)+
                }
            }

            /// The strategy called `name` (one of [`Self::NAMES`]) with its default
            /// parameters.
            pub fn by_name(name: &str) -> Option<Self> {
                match name {
                    $($name => Some(StrategyConfig::$variant(<$ty>::default())),)+
                    _ => None,
                }
            }

            /// The configured strategy.
            pub fn strategy(&self) -> &dyn Strategy {
                match self {
                    $(StrategyConfig::$variant(s) => s,)+
                }
            }

            fn strategy_mut(&mut self) -> &mut dyn Strategy {
                match self {
                    $(StrategyConfig::$variant(s) => s,)+
                }
            }
        }

        $(impl $ty {
            /// The strategy's name: its `name` tag in [`StrategyConfig`].
            pub const NAME: &'static str = $name;
        })+
    };
}

strategy_configs! {
    /// The paper's fine-grained greedy with the sparsity regularizer ([`Fine`]).
    Fine(Fine) = "fine",
    /// Whole scenes by value ([`Coarse`]).
    Coarse(Coarse) = "coarse",
    /// Random whole scenes ([`RandomScenes`]).
    RandomScenes(RandomScenes) = "random-scenes",
    /// Random scenes, a random fraction of each ([`RandomRegions`]).
    RandomRegions(RandomRegions) = "random-regions",
    /// Predicted loss as the score ([`LearnLoss`]).
    Learnloss(LearnLoss) = "learnloss",
    /// k-center greedy on scene embeddings ([`CoreSet`]).
    Coreset(CoreSet) = "coreset",
}

impl Default for StrategyConfig {
    fn default() -> Self {
        StrategyConfig::Fine(Fine::default())
    }
}

/// A name that is none of [`StrategyConfig::NAMES`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown strategy {0:?} (known: {names})", names = StrategyConfig::NAMES.join(", "))]
pub struct UnknownStrategy(pub String);

impl tessera_core::ErrorDomain for UnknownStrategy {
    fn domain(&self) -> tessera_core::Domain {
        tessera_core::Domain::User
    }
}

impl std::str::FromStr for StrategyConfig {
    type Err = UnknownStrategy;

    /// The strategy of that name with its default parameters.
    fn from_str(name: &str) -> Result<Self, UnknownStrategy> {
        Self::by_name(name).ok_or_else(|| UnknownStrategy(name.to_owned()))
    }
}

impl Strategy for StrategyConfig {
    fn select(&self, pool: &Pool, ctx: &SelectContext) -> Result<Selection, StrategyError> {
        self.strategy().select(pool, ctx)
    }

    fn name(&self) -> &'static str {
        StrategyConfig::name(self)
    }

    fn needs(&self) -> Needs {
        self.strategy().needs()
    }

    fn region_level(&self) -> bool {
        self.strategy().region_level()
    }

    fn validate(&self) -> Result<(), SelectConfigError> {
        self.strategy().validate()
    }

    fn set_params(&mut self, params: &StrategyParams) {
        self.strategy_mut().set_params(params)
    }
}

/// How a job holds the pool: in memory, or by streaming the tables (module `stream`). The
/// batch is the same either way; only memory and time differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ExecutionMode {
    /// Stream when the strategy has a streaming form and the pool has more than
    /// [`Execution::stream_above_scenes`] scenes; in memory otherwise.
    #[default]
    Auto,
    /// Always in memory.
    InMemory,
    /// Always streaming (a strategy without a streaming form — `fine` with M = 0, Core-Set —
    /// is refused).
    Streaming,
}

/// [`ExecutionMode`] and the pool size above which `Auto` streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Execution {
    /// In memory, streaming, or chosen by pool size.
    pub mode: ExecutionMode,
    /// `Auto` streams above this many scenes (default 1,000,000: the in-memory pool's region
    /// scores alone are 1.6 GB there on a 20×20 grid).
    pub stream_above_scenes: u64,
}

impl Default for Execution {
    fn default() -> Self {
        Self { mode: ExecutionMode::Auto, stream_above_scenes: 1_000_000 }
    }
}

/// A whole selection job, as the CLI (or a configuration file) gives it to [`run`](crate::run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectConfig {
    /// Dataset directory with `scenes/`, `regions/`, `detections/` hive partitions.
    pub data_dir: PathBuf,
    /// Further datasets selected over together with `data_dir` (one per aggregator host;
    /// `tessera select --data A --data B`): see [`Pool::load_datasets`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub more_data_dirs: Vec<PathBuf>,
    /// Ledger directory (`*.parquet` of the `ledger` table); absent or `None` = nothing labeled.
    #[serde(default)]
    pub ledger_dir: Option<PathBuf>,
    /// Where the batch files are written.
    pub out_dir: PathBuf,
    /// Model version to select over; `None` = the only one present.
    #[serde(default)]
    pub model_version: Option<String>,
    /// Budget in cost units. For a top-up (`--continue`), the budget still remaining.
    pub budget: Budget,
    /// Strategy and parameters.
    #[serde(default)]
    pub strategy: StrategyConfig,
    /// Seed of every random choice.
    #[serde(default)]
    pub seed: u64,
    /// Active-learning iteration the batch belongs to.
    #[serde(default)]
    pub iteration: u32,
    /// Batch id; `None` = derived from (strategy, iteration, seed, model version).
    #[serde(default)]
    pub batch_id: Option<String>,
    /// Cost model of the estimate.
    #[serde(default)]
    pub cost_model: CostModel,
    /// The budget reserve that keeps the true cost within the budget
    /// ([`ReserveConfig`], module `reserve`); default: calibrated, 90 % of iterations.
    #[serde(default)]
    pub reserve: ReserveConfig,
    /// In memory or streaming ([`Execution`]; default: streaming above a million scenes).
    /// Does not change the batch, so it is not among the batch's inputs.
    #[serde(default)]
    pub execution: Execution,
}

impl SelectConfig {
    /// Every dataset directory: `data_dir`, then `more_data_dirs`.
    pub fn data_dirs(&self) -> Vec<PathBuf> {
        std::iter::once(&self.data_dir).chain(&self.more_data_dirs).cloned().collect()
    }

    /// Checks the strategy parameters, the cost model, the reserve and the batch id.
    pub fn validate(&self) -> Result<(), SelectConfigError> {
        self.strategy.validate()?;
        self.cost_model.validate()?;
        self.reserve.validate()?;
        if let Some(id) = &self.batch_id {
            tessera_core::BatchId::new(id.as_str())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The JSON users' files hold: the tags, field names and defaults of before the
    /// strategies became their own configurations, byte for byte (default batch ids hash it).
    #[test]
    fn strategy_json_keeps_its_tags_fields_and_defaults() {
        let cases = [
            (
                r#"{"name":"fine"}"#,
                r#"{"name":"fine","criterion":"prediction","m":5,"ranking":"score","fill":true}"#,
            ),
            (
                r#"{"name":"fine","criterion":{"mix":0.5},"m":3,"ranking":"chunk-value","fill":false}"#,
                r#"{"name":"fine","criterion":{"mix":0.5},"m":3,"ranking":"chunk-value","fill":false}"#,
            ),
            (r#"{"name":"coarse"}"#, r#"{"name":"coarse","criterion":"prediction"}"#),
            (r#"{"name":"random-scenes"}"#, r#"{"name":"random-scenes"}"#),
            (r#"{"name":"random-regions"}"#, r#"{"name":"random-regions","density":0.25}"#),
            (r#"{"name":"learnloss"}"#, r#"{"name":"learnloss","level":"scene","m":5}"#),
            (
                r#"{"name":"learnloss","level":"region","m":2}"#,
                r#"{"name":"learnloss","level":"region","m":2}"#,
            ),
            (r#"{"name":"coreset"}"#, r#"{"name":"coreset"}"#),
        ];
        for (input, written) in cases {
            let config: StrategyConfig = serde_json::from_str(input).unwrap();
            assert_eq!(serde_json::to_string(&config).unwrap(), written, "{input}");
            let by_name = StrategyConfig::by_name(config.name()).unwrap();
            if !input.contains(',') {
                assert_eq!(config, by_name, "{input}: the JSON defaults are the strategy's Default");
            }
        }
        for typo in
            [r#"{"name":"fine","mm":3}"#, r#"{"name":"coarse","m":1}"#, r#"{"name":"learnloss","x":1}"#]
        {
            let err = serde_json::from_str::<StrategyConfig>(typo).unwrap_err().to_string();
            assert!(err.contains("unknown field"), "{typo}: {err}");
        }
        for extra in [r#"{"name":"random-scenes","x":1}"#, r#"{"name":"coreset","k":1}"#] {
            assert!(serde_json::from_str::<StrategyConfig>(extra).is_err(), "{extra}: no parameters");
        }
        let err = serde_json::from_str::<StrategyConfig>(r#"{"name":"nope"}"#).unwrap_err().to_string();
        assert!(err.contains("unknown variant `nope`"), "{err}");
    }

    #[test]
    fn every_name_builds_its_strategy_and_parses_back() {
        for &name in StrategyConfig::NAMES {
            let config: StrategyConfig = name.parse().unwrap();
            assert_eq!((config.name(), config.strategy().name()), (name, name));
            let json = serde_json::to_value(&config).unwrap();
            assert_eq!(json["name"], name);
        }
        assert_eq!("fine".parse::<StrategyConfig>().unwrap(), StrategyConfig::default());
        let err = "finer".parse::<StrategyConfig>().unwrap_err();
        assert!(err.to_string().contains("known: fine, coarse"), "{err}");
    }

    #[test]
    fn parameters_go_to_the_strategies_that_have_them() {
        let params = StrategyParams {
            criterion: Some(Criterion::Detection),
            m: Some(2),
            ranking: Some(SceneRanking::ChunkValue),
            density: Some(0.5),
            level: Some(Level::Region),
        };
        let set = |name: &str| {
            let mut c = StrategyConfig::by_name(name).unwrap();
            c.set_params(&params);
            c
        };
        let fine =
            Fine { criterion: Criterion::Detection, m: 2, ranking: SceneRanking::ChunkValue, fill: true };
        assert_eq!(set("fine"), StrategyConfig::Fine(fine));
        assert_eq!(set("coarse"), StrategyConfig::Coarse(Coarse { criterion: Criterion::Detection }));
        assert_eq!(set("random-regions"), StrategyConfig::RandomRegions(RandomRegions { density: 0.5 }));
        assert_eq!(set("learnloss"), StrategyConfig::Learnloss(LearnLoss { level: Level::Region, m: 2 }));
        assert_eq!(set("random-scenes"), StrategyConfig::RandomScenes(RandomScenes));
        assert_eq!(set("coreset"), StrategyConfig::Coreset(CoreSet));
        let mut none = StrategyConfig::default();
        none.set_params(&StrategyParams::default());
        assert_eq!(none, StrategyConfig::default(), "no flag keeps the defaults");
        assert!(set("fine").region_level() && set("random-regions").region_level());
        assert!(!set("coarse").region_level() && !set("learnloss").region_level());
    }
}
