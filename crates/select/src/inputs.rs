//! What determines a batch ([`BatchInputs`]): the committed data, the ledger, the whole
//! strategy configuration, the budget, the cost model, the seed, the iteration and the
//! budget reserve.
//!
//! The default batch id is derived from all of them, so two selections that could differ get
//! different ids, and an identical rerun gets the same id and finds its batch already written:
//! a no-op. The inputs are written into the batch's summary, so a batch id given by hand that
//! names a batch made from other inputs is refused, naming the inputs that differ.
//!
//! Committed files are never rewritten (they are published once under a new name), so a
//! dataset's and a ledger's state is fingerprinted by the names and sizes of their visible
//! files, without reading them.

use std::path::Path;

use serde::{Deserialize, Serialize};
use tessera_core::CostModel;
use tessera_core::rng::fnv1a;
use tessera_schema::Table;
use tessera_store::{TableReadError, layout};

use crate::config::SelectConfig;
use crate::reserve::ReserveConfig;

/// Everything a selection's result depends on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchInputs {
    /// Fingerprint of the committed score-table files of the model version (one per dataset,
    /// joined by `+`).
    pub data: String,
    /// Fingerprint of the ledger's files (`"none"` without a ledger).
    pub ledger: String,
    /// The model version selected over.
    pub model_version: String,
    /// The strategy with every parameter.
    pub strategy: serde_json::Value,
    /// The budget in cost units.
    pub budget: f64,
    /// The cost model of the estimate.
    pub cost_model: CostModel,
    /// The seed.
    pub seed: u64,
    /// The iteration.
    pub iteration: u32,
    /// The budget reserve (summaries written before it had none: [`ReserveConfig::Off`]).
    #[serde(default = "ReserveConfig::absent")]
    pub reserve: ReserveConfig,
}

fn fingerprint(root: &Path, files: &[std::path::PathBuf]) -> Result<String, TableReadError> {
    let mut key = String::new();
    for f in files {
        let len = std::fs::metadata(f)
            .map_err(|source| TableReadError::Io { action: "inspecting", path: f.clone(), source })?
            .len();
        let rel = f.strip_prefix(root).unwrap_or(f);
        key.push_str(&format!("{}:{len}\n", rel.display()));
    }
    Ok(format!("{}f-{:016x}", files.len(), fnv1a(key.as_bytes())))
}

impl BatchInputs {
    /// The inputs of `config` over `model_version` (as resolved from the dataset).
    /// With several datasets, `data` is their fingerprints joined by `+` in the order given.
    pub fn of(config: &SelectConfig, model_version: &str) -> Result<Self, TableReadError> {
        let mut prints = Vec::new();
        for data_dir in config.data_dirs() {
            let mut files = Vec::new();
            for table in [Table::Scenes, Table::Regions, Table::Detections] {
                let dir = data_dir.join(layout::table_dir(table));
                for (v, path) in layout::partitions(&dir, layout::MODEL_KEY)? {
                    if v == model_version {
                        files.extend(layout::parquet_files_recursive(&path)?);
                    }
                }
            }
            prints.push(fingerprint(&data_dir, &files)?);
        }
        let data = prints.join("+");
        let ledger = match &config.ledger_dir {
            Some(dir) => fingerprint(dir, &layout::parquet_files(dir)?)?,
            None => "none".into(),
        };
        Ok(Self {
            data,
            ledger,
            model_version: model_version.to_owned(),
            strategy: serde_json::to_value(&config.strategy).expect("a strategy serialises"),
            budget: config.budget.get(),
            cost_model: config.cost_model,
            seed: config.seed,
            iteration: config.iteration,
            reserve: config.reserve,
        })
    }

    /// The default batch id: `<strategy>-it<iteration>-<16 hex digits of the inputs' hash>`.
    pub fn batch_id(&self, strategy: &str) -> String {
        let key = serde_json::to_string(self).expect("inputs serialise");
        format!("{strategy}-it{}-{:016x}", self.iteration, fnv1a(key.as_bytes()))
    }

    /// The names of the inputs that differ between `self` and `other`.
    pub fn differences(&self, other: &BatchInputs) -> Vec<&'static str> {
        let mut out = Vec::new();
        let mut check = |name, same: bool| {
            if !same {
                out.push(name);
            }
        };
        check("data", self.data == other.data);
        check("ledger", self.ledger == other.ledger);
        check("model_version", self.model_version == other.model_version);
        check("strategy", self.strategy == other.strategy);
        check("budget", self.budget.to_bits() == other.budget.to_bits());
        check("cost_model", self.cost_model == other.cost_model);
        check("seed", self.seed == other.seed);
        check("iteration", self.iteration == other.iteration);
        check("reserve", self.reserve == other.reserve);
        out
    }
}
