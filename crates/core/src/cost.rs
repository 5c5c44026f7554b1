//! The labeling cost model and budgets (paper §3.2, eq. 3).
//!
//! Labeling cost is linear in the actors labeled: annotators spend their time drawing boxes.
//! The paper charges 1 per actor; Tessera adds what a real annotation contract has — a weight
//! per class (a pedestrian may be cheaper than a truck), a fixed overhead per region handed
//! out and per scene opened. Budgets are in the same units as costs.
//!
//! Before labeling, the actor counts are the model's post-NMS detections (the paper's proxy);
//! after labeling, the actors that came back. Both go through [`CostModel::cost`].
//!
//! # Zero-cost candidates
//!
//! Selection ranks by value `V = S / C`. A region where the model detects nothing has an
//! estimated cost of 0 (with no overheads); its value is defined with the denominator raised to
//! [`CostModel::min_cost`] (default: one actor), so `V` is always finite — see
//! [`CostModel::value`].

use serde::{Deserialize, Serialize};

use crate::{ActorClass, Domain, ErrorDomain};

/// Per-class multipliers of the per-actor cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClassWeights {
    /// Weight of a vehicle.
    pub vehicle: f64,
    /// Weight of a pedestrian.
    pub pedestrian: f64,
    /// Weight of a cyclist.
    pub cyclist: f64,
}

impl Default for ClassWeights {
    fn default() -> Self {
        Self { vehicle: 1.0, pedestrian: 1.0, cyclist: 1.0 }
    }
}

impl ClassWeights {
    /// The weight of one class.
    pub fn of(&self, class: ActorClass) -> f64 {
        match class {
            ActorClass::Vehicle => self.vehicle,
            ActorClass::Pedestrian => self.pedestrian,
            ActorClass::Cyclist => self.cyclist,
        }
    }
}

/// How much labeling costs. Deserialised from configuration with unknown fields refused;
/// validate with [`CostModel::validate`] (the constructors of the stages do).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostModel {
    /// Cost of one actor of weight 1 (paper: 1).
    pub per_actor: f64,
    /// Per-class weights applied to `per_actor`.
    pub class_weights: ClassWeights,
    /// Fixed cost of every region handed out (default 0).
    pub per_region: f64,
    /// Fixed cost of every scene opened (default 0).
    pub per_scene: f64,
    /// The smallest denominator used for value `S / C` (default 1: one actor); must be > 0.
    pub min_cost: f64,
}

impl Default for CostModel {
    fn default() -> Self {
        Self::PAPER
    }
}

/// What a set of labels consists of, for costing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LabelCount {
    /// Actors per class, indexed by [`ActorClass::index`].
    pub actors: [u32; ActorClass::COUNT],
    /// Regions handed out.
    pub regions: u32,
    /// Scenes opened.
    pub scenes: u32,
}

impl LabelCount {
    /// Adds one actor of a class.
    pub fn add_actor(&mut self, class: ActorClass) {
        self.actors[class.index()] += 1;
    }

    /// All actors, whatever their class.
    pub fn total_actors(&self) -> u64 {
        self.actors.iter().map(|&n| n as u64).sum()
    }
}

/// Why a cost model or budget was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CostModelError {
    /// A parameter is NaN or infinite.
    #[error("cost parameter {name} = {value} is not finite")]
    NotFinite {
        /// Parameter name as in configuration.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A parameter is negative, or zero where it must be positive.
    #[error("cost parameter {name} = {value} must be {requirement}")]
    OutOfRange {
        /// Parameter name as in configuration.
        name: &'static str,
        /// Its value.
        value: f64,
        /// `"positive"` or `"non-negative"`.
        requirement: &'static str,
    },
}

impl ErrorDomain for CostModelError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

fn check(name: &'static str, value: f64, positive: bool) -> Result<(), CostModelError> {
    if !value.is_finite() {
        return Err(CostModelError::NotFinite { name, value });
    }
    if value < 0.0 || (positive && value == 0.0) {
        let requirement = if positive { "positive" } else { "non-negative" };
        return Err(CostModelError::OutOfRange { name, value, requirement });
    }
    Ok(())
}

impl CostModel {
    /// The paper's model: 1 per actor, no overheads, no class weights.
    pub const PAPER: CostModel = CostModel {
        per_actor: 1.0,
        class_weights: ClassWeights { vehicle: 1.0, pedestrian: 1.0, cyclist: 1.0 },
        per_region: 0.0,
        per_scene: 0.0,
        min_cost: 1.0,
    };

    /// Checks every parameter: finite, non-negative; `per_actor` and `min_cost` positive.
    pub fn validate(&self) -> Result<(), CostModelError> {
        check("per_actor", self.per_actor, true)?;
        check("class_weights.vehicle", self.class_weights.vehicle, false)?;
        check("class_weights.pedestrian", self.class_weights.pedestrian, false)?;
        check("class_weights.cyclist", self.class_weights.cyclist, false)?;
        check("per_region", self.per_region, false)?;
        check("per_scene", self.per_scene, false)?;
        check("min_cost", self.min_cost, true)
    }

    /// The cost of one actor of `class`.
    #[inline]
    pub fn actor_cost(&self, class: ActorClass) -> f64 {
        self.per_actor * self.class_weights.of(class)
    }

    /// The cost of a set of labels.
    pub fn cost(&self, n: &LabelCount) -> f64 {
        let actors: f64 =
            ActorClass::ALL.iter().map(|&c| n.actors[c.index()] as f64 * self.actor_cost(c)).sum();
        actors + n.regions as f64 * self.per_region + n.scenes as f64 * self.per_scene
    }

    /// Value `S / max(C, min_cost)`: finite for every finite score and cost.
    pub fn value(&self, score: f64, cost: f64) -> f64 {
        score / cost.max(self.min_cost)
    }
}

/// A labeling budget, in cost units: finite and non-negative.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct Budget(f64);

impl Budget {
    /// A validated budget.
    pub fn new(value: f64) -> Result<Self, CostModelError> {
        check("budget", value, false)?;
        Ok(Self(value))
    }

    /// The amount.
    pub fn get(&self) -> f64 {
        self.0
    }
}

impl TryFrom<f64> for Budget {
    type Error = CostModelError;
    fn try_from(v: f64) -> Result<Self, Self::Error> {
        Self::new(v)
    }
}

impl From<Budget> for f64 {
    fn from(b: Budget) -> f64 {
        b.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_model_counts_actors() {
        let mut n = LabelCount::default();
        for _ in 0..7 {
            n.add_actor(ActorClass::Vehicle);
        }
        n.add_actor(ActorClass::Cyclist);
        n.regions = 3;
        n.scenes = 1;
        assert_eq!(CostModel::PAPER.cost(&n), 8.0);
    }

    #[test]
    fn overheads_and_class_weights_are_linear() {
        let m = CostModel {
            per_actor: 2.0,
            class_weights: ClassWeights { vehicle: 1.0, pedestrian: 0.5, cyclist: 0.75 },
            per_region: 0.1,
            per_scene: 3.0,
            min_cost: 1.0,
        };
        m.validate().unwrap();
        let n = LabelCount { actors: [4, 2, 4], regions: 10, scenes: 2 };
        // 2·(4·1 + 2·0.5 + 4·0.75) + 10·0.1 + 2·3
        assert!((m.cost(&n) - (2.0 * 8.0 + 1.0 + 6.0)).abs() < 1e-12);
    }

    #[test]
    fn zero_cost_value_is_finite() {
        assert_eq!(CostModel::PAPER.value(3.0, 0.0), 3.0);
        assert_eq!(CostModel::PAPER.value(3.0, 6.0), 0.5);
    }

    #[test]
    fn invalid_parameters_are_named() {
        let mut m = CostModel::PAPER;
        m.per_scene = f64::NAN;
        assert!(matches!(m.validate(), Err(CostModelError::NotFinite { name: "per_scene", .. })));
        let mut m = CostModel::PAPER;
        m.min_cost = 0.0;
        assert!(matches!(m.validate(), Err(CostModelError::OutOfRange { name: "min_cost", .. })));
        let mut m = CostModel::PAPER;
        m.class_weights.pedestrian = -1.0;
        let err = m.validate().unwrap_err();
        assert!(err.to_string().contains("class_weights.pedestrian"), "{err}");
        assert!(Budget::new(-1.0).is_err());
        assert!(Budget::new(f64::INFINITY).is_err());
        assert_eq!(Budget::new(20_000.0).unwrap().get(), 20_000.0);
    }

    #[test]
    fn config_refuses_unknown_fields() {
        let err = serde_json::from_str::<CostModel>(r#"{"per_actor": 1.0, "per_acter": 2.0}"#).unwrap_err();
        assert!(err.to_string().contains("per_acter"), "{err}");
        let m: CostModel = serde_json::from_str(r#"{"per_region": 0.5}"#).unwrap();
        assert_eq!(m.per_region, 0.5);
        assert_eq!(m.per_actor, 1.0);
    }
}
