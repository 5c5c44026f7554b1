//! `tessera.toml`: the one configuration file of every `tessera` command.
//!
//! The file has one section per part of the pipeline — `[transport]`, `[classes]`,
//! `[aggregate]`, `[grid]`, `[cost]`, `[select]` — and every key has a default, embedded in the binary and
//! printed with a comment per key by `tessera config default` ([`DEFAULT_TOML`]). The
//! sections are the configuration types of the crates that own their meaning where one
//! exists ([`TransportConfig`], [`CostModel`]); the others are plain data the binary turns
//! into the runtime types ([`Config::grid_shape`], [`Config::reserve`]).
//!
//! [`load`] layers the embedded defaults, the file and the environment
//! (`TESSERA_<SECTION>__<KEY>`, a double underscore between the levels: see [`env_name`])
//! and checks the result; it reports every problem at once ([`LoadError`], one [`Issue`]
//! each: the key path, where the value came from, what is wrong). Command-line flags
//! override all three in the binary. This crate does no I/O except [`read_file`]; the
//! caller passes the environment in, so the layering is tested without touching the
//! process's own.

mod issue;
mod load;

use serde::{Deserialize, Serialize};
use tessera_core::geometry::{GridError, GridShape};
use tessera_core::{ClassVocabulary, CostModel, CostModelError, VocabularyError};
use tessera_select::{ReserveConfig, StrategyConfig};
pub use tessera_transport::TransportConfig;

pub use issue::{Issue, LoadError, Origin, Problem};
pub use load::{CONFIG_ENV, Layers, ReadError, Resolved, env_name, leaf_paths, load, read_file};

/// The defaults as `tessera config default` prints them: TOML with a comment per key. A test
/// pins it to [`Config::default`], key for key.
pub const DEFAULT_TOML: &str = include_str!("tessera.default.toml");

/// The whole configuration. Every field has a default (an empty file is valid); unknown
/// keys are refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// How every process opens the prediction transport (`tessera_transport`'s own type).
    pub transport: TransportConfig,
    /// The actor-class vocabulary of the model's predictions.
    pub classes: ClassesSection,
    /// The aggregator's output and roll policy.
    pub aggregate: AggregateSection,
    /// The region grid the aggregator scores on.
    pub grid: GridSection,
    /// The labeling cost model (`tessera_core`'s own type).
    pub cost: CostModel,
    /// The defaults of `tessera select` (and `tessera loop`).
    pub select: SelectSection,
}

impl Default for Config {
    /// The defaults of every crate's section, except that commit acknowledgements are on:
    /// the library leaves them off (a send then reaches an aggregator or fails), every
    /// `tessera` process takes part in them unless `transport.acks.enabled = false` or
    /// `--no-acks`.
    fn default() -> Self {
        let mut transport = TransportConfig::default();
        transport.acks.enabled = true;
        Self {
            transport,
            classes: ClassesSection::default(),
            aggregate: AggregateSection::default(),
            grid: GridSection::default(),
            cost: CostModel::default(),
            select: SelectSection::default(),
        }
    }
}

/// `[classes]`: the actor classes of the model, in the order of its anchor map and class
/// codes (a message's class count must equal their number).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClassesSection {
    /// 1 to [`tessera_core::MAX_CLASSES`] distinct names of `[a-z0-9_]` (starting with a
    /// letter, at most 31 characters, no `__`); default the simulator's `vehicle`,
    /// `pedestrian`, `cyclist`.
    pub names: Vec<String>,
}

impl Default for ClassesSection {
    fn default() -> Self {
        Self { names: ClassVocabulary::DEFAULT_NAMES.iter().map(|&n| n.to_owned()).collect() }
    }
}

/// `[aggregate]`: where the aggregator writes and when it commits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AggregateSection {
    /// Dataset directory; `""` (the default) means `--out` must be given.
    pub out: String,
    /// Commit a partition's file after this many scenes (≥ 1), default 2048.
    pub roll_scenes: usize,
    /// Commit a partition's file after this many seconds (finite, ≥ 0), default 30.
    pub roll_secs: f64,
    /// Most scenes held uncommitted over all partitions (≥ 1), default 8192.
    pub max_pending: usize,
}

impl Default for AggregateSection {
    fn default() -> Self {
        Self { out: String::new(), roll_scenes: 2048, roll_secs: 30.0, max_pending: 8192 }
    }
}

/// `[grid]`: the region grid, `rows` along y by `cols` along x (1 × 1 is whole scenes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridSection {
    /// Rows, in `1..=GridShape::MAX_SIDE`, default 20.
    pub rows: u64,
    /// Columns, in `1..=GridShape::MAX_SIDE`, default 20.
    pub cols: u64,
}

impl Default for GridSection {
    fn default() -> Self {
        Self { rows: 20, cols: 20 }
    }
}

/// `[select]`: the defaults of the selection flags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectSection {
    /// Strategy, one of `tessera_select::StrategyConfig::NAMES`, default `"fine"`.
    pub strategy: String,
    /// Sparsity regularizer M (fine, learnloss at region level), default 5; 0 = none.
    pub min_actors: u32,
    /// Seed of every random choice, default 0.
    pub seed: u64,
    /// Probability that an iteration's true cost stays within its budget, in [0.5, 1),
    /// default 0.9.
    pub reserve_quantile: f64,
    /// `tessera select` streams the tables above this many scenes (when the strategy can),
    /// default 1,000,000.
    pub stream_above_scenes: u64,
}

impl Default for SelectSection {
    fn default() -> Self {
        Self {
            strategy: "fine".into(),
            min_actors: 5,
            seed: 0,
            reserve_quantile: 0.9,
            stream_above_scenes: 1_000_000,
        }
    }
}

impl Config {
    /// `[classes] names` as the vocabulary.
    pub fn classes(&self) -> Result<ClassVocabulary, VocabularyError> {
        ClassVocabulary::new(&self.classes.names)
    }

    /// `[cost]` resolved against `[classes]`: every class's weight in vocabulary order (1
    /// where none is given), validated.
    pub fn cost_model(&self) -> Result<CostModel, ConfigCostError> {
        Ok(self.cost.resolve(&self.classes()?)?)
    }

    /// `[grid]` as the runtime shape.
    pub fn grid_shape(&self) -> Result<GridShape, GridError> {
        GridShape::new(self.grid.rows, self.grid.cols)
    }

    /// `select.strategy` with its own defaults, or `None` for an unknown name.
    pub fn strategy(&self) -> Option<StrategyConfig> {
        StrategyConfig::by_name(&self.select.strategy)
    }

    /// `select.reserve_quantile` as the calibrated reserve.
    pub fn reserve(&self) -> ReserveConfig {
        ReserveConfig::with_quantile(self.select.reserve_quantile)
    }

    /// Every range and cross-field problem, as (key path, problem). Types, unknown keys and
    /// NaN are checked earlier, by [`load`].
    pub fn problems(&self) -> Vec<(String, Problem)> {
        let mut out = Vec::new();
        let mut bad = |path: &str, why: String| out.push((path.to_owned(), Problem::OutOfRange(why)));
        for e in self.transport.problems() {
            use tessera_transport::TransportConfigError as E;
            let field = match &e {
                E::Service(_) => "service",
                E::Zero { field } => field,
                E::SliceTooSmall { .. } => "max_slice_len",
                E::UnackedTooSmall { .. } => "acks.unacked_bytes",
            };
            bad(&format!("transport.{field}"), e.to_string());
        }
        let a = &self.aggregate;
        if a.roll_scenes == 0 {
            bad("aggregate.roll_scenes", "must be at least 1".into());
        }
        if a.max_pending == 0 {
            bad("aggregate.max_pending", "must be at least 1".into());
        }
        if !(a.roll_secs.is_finite() && a.roll_secs >= 0.0) {
            bad("aggregate.roll_secs", format!("{} is not a non-negative number of seconds", a.roll_secs));
        }
        let max = GridShape::MAX_SIDE as u64;
        for (key, v) in [("grid.rows", self.grid.rows), ("grid.cols", self.grid.cols)] {
            if !(1..=max).contains(&v) {
                bad(key, format!("{v} is outside 1..={max}"));
            }
        }
        let classes = match self.classes() {
            Ok(v) => Some(v),
            Err(e) => {
                bad("classes.names", e.to_string());
                None
            }
        };
        // Each cost parameter on its own, so that every bad one is reported (the model's
        // own check stops at the first).
        let c = self.cost;
        let p = CostModel::PAPER;
        let singles = [
            ("per_actor", CostModel { per_actor: c.per_actor, ..p }),
            ("per_region", CostModel { per_region: c.per_region, ..p }),
            ("per_scene", CostModel { per_scene: c.per_scene, ..p }),
            ("min_cost", CostModel { min_cost: c.min_cost, ..p }),
        ];
        for (key, model) in singles {
            if let Err(e) = model.validate() {
                bad(&format!("cost.{key}"), e.to_string());
            }
        }
        for (name, w) in c.class_weights.iter() {
            let key = format!("cost.class_weights.{name}");
            if !(w.is_finite() && w >= 0.0) {
                bad(&key, format!("{w} is not a finite non-negative weight"));
            } else if let Some(v) = classes.filter(|v| v.id(name).is_none()) {
                bad(&key, format!("{name:?} is not a class of classes.names {v}"));
            }
        }
        if self.strategy().is_none() {
            bad(
                "select.strategy",
                format!(
                    "{:?} is not a strategy (known: {})",
                    self.select.strategy,
                    StrategyConfig::NAMES.join(", ")
                ),
            );
        }
        if let Err(e) = self.reserve().validate() {
            bad("select.reserve_quantile", e.to_string());
        }
        out
    }
}

/// Why [`Config::cost_model`] failed (a configuration [`load`] accepted never fails).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigCostError {
    /// `[classes] names` is not a vocabulary.
    #[error("classes.names: {0}")]
    Classes(#[from] VocabularyError),
    /// The cost model is invalid or names a class outside the vocabulary.
    #[error("cost: {0}")]
    Cost(#[from] CostModelError),
}

impl tessera_core::ErrorDomain for ConfigCostError {
    fn domain(&self) -> tessera_core::Domain {
        tessera_core::Domain::User
    }
}

#[cfg(test)]
mod tests;
