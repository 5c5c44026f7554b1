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

use crate::classes::{ClassId, ClassVocabulary, MAX_CLASSES, VocabularyError};
use crate::{Domain, ErrorDomain};

/// Per-class multipliers of the per-actor cost, keyed by class name.
///
/// Either *uniform* (no names: every class weighs 1, the paper's model) or a list of
/// (name, weight). As configured it may name only some classes; [`CostModel::resolve`] turns
/// it into the list of a [`ClassVocabulary`], in its order, every class present (1 where
/// none was given), so that [`ClassWeights::of`] is one indexed load. Serialized as a map
/// from name to weight (empty when uniform).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassWeights {
    classes: Option<ClassVocabulary>,
    weights: [f64; MAX_CLASSES],
}

impl Default for ClassWeights {
    fn default() -> Self {
        Self::UNIFORM
    }
}

impl ClassWeights {
    /// Every class weighs 1.
    pub const UNIFORM: ClassWeights = ClassWeights { classes: None, weights: [1.0; MAX_CLASSES] };

    /// The weights of named classes (the others weigh 1 once resolved).
    pub fn from_pairs<S: AsRef<str>>(pairs: &[(S, f64)]) -> Result<Self, VocabularyError> {
        if pairs.is_empty() {
            return Ok(Self::UNIFORM);
        }
        let names: Vec<&str> = pairs.iter().map(|(n, _)| n.as_ref()).collect();
        let mut w =
            ClassWeights { classes: Some(ClassVocabulary::new(&names)?), weights: [1.0; MAX_CLASSES] };
        for (i, (_, x)) in pairs.iter().enumerate() {
            w.weights[i] = *x;
        }
        Ok(w)
    }

    /// The weight of one class (of the vocabulary this was resolved against).
    #[inline]
    pub fn of(&self, class: ClassId) -> f64 {
        self.weights[class.index()]
    }

    /// Every (name, weight) given, in order (none when uniform).
    pub fn iter(&self) -> impl Iterator<Item = (&str, f64)> {
        self.classes.iter().flat_map(|v| v.names()).zip(self.weights)
    }

    /// The smallest weight of any class (1 when uniform).
    pub fn min(&self) -> f64 {
        match &self.classes {
            None => 1.0,
            Some(v) => self.weights[..v.len()].iter().copied().fold(f64::INFINITY, f64::min),
        }
    }

    /// The weights of `vocabulary`'s classes in its order: the given weight of each named
    /// class, 1 for the others; an error for a name not in `vocabulary`.
    pub fn resolve(&self, vocabulary: &ClassVocabulary) -> Result<ClassWeights, CostModelError> {
        let mut out = ClassWeights { classes: Some(*vocabulary), weights: [1.0; MAX_CLASSES] };
        for (name, w) in self.iter() {
            let Some(c) = vocabulary.id(name) else {
                let (name, vocabulary) = (name.to_owned(), vocabulary.to_string());
                return Err(CostModelError::UnknownClass { name, vocabulary });
            };
            out.weights[c.index()] = w;
        }
        Ok(out)
    }
}

impl Serialize for ClassWeights {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(self.iter())
    }
}

impl<'de> Deserialize<'de> for ClassWeights {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = ClassWeights;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a map from class name to weight")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<ClassWeights, A::Error> {
                let mut pairs: Vec<(String, f64)> = Vec::new();
                while let Some(entry) = m.next_entry::<String, f64>()? {
                    pairs.push(entry);
                }
                ClassWeights::from_pairs(&pairs).map_err(serde::de::Error::custom)
            }
        }
        d.deserialize_map(Visit)
    }
}

/// How much labeling costs. Deserialised from configuration with unknown fields refused;
/// validate with [`CostModel::validate`] (the constructors of the stages do).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostModel {
    /// Cost of one actor of weight 1 (paper: 1).
    pub per_actor: f64,
    /// Per-class weights applied to `per_actor` (uniform by default).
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
    /// Actors per class, indexed by [`ClassId::index`].
    pub actors: [u32; MAX_CLASSES],
    /// Regions handed out.
    pub regions: u32,
    /// Scenes opened.
    pub scenes: u32,
}

impl LabelCount {
    /// Adds one actor of a class.
    pub fn add_actor(&mut self, class: ClassId) {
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
        /// Parameter name as in configuration (`class_weights.<class>` for a weight).
        name: String,
        /// Its value.
        value: f64,
    },
    /// A parameter is negative, or zero where it must be positive.
    #[error("cost parameter {name} = {value} must be {requirement}")]
    OutOfRange {
        /// Parameter name as in configuration (`class_weights.<class>` for a weight).
        name: String,
        /// Its value.
        value: f64,
        /// `"positive"` or `"non-negative"`.
        requirement: &'static str,
    },
    /// A class weight names a class that is not in the vocabulary.
    #[error("cost parameter class_weights.{name}: {name:?} is not a class of the vocabulary {vocabulary}")]
    UnknownClass {
        /// The class name.
        name: String,
        /// The vocabulary it was resolved against, as `[a, b, …]`.
        vocabulary: String,
    },
}

impl ErrorDomain for CostModelError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

fn check(name: &str, value: f64, positive: bool) -> Result<(), CostModelError> {
    if !value.is_finite() {
        return Err(CostModelError::NotFinite { name: name.to_owned(), value });
    }
    if value < 0.0 || (positive && value == 0.0) {
        let requirement = if positive { "positive" } else { "non-negative" };
        return Err(CostModelError::OutOfRange { name: name.to_owned(), value, requirement });
    }
    Ok(())
}

impl CostModel {
    /// The paper's model: 1 per actor, no overheads, no class weights.
    pub const PAPER: CostModel = CostModel {
        per_actor: 1.0,
        class_weights: ClassWeights::UNIFORM,
        per_region: 0.0,
        per_scene: 0.0,
        min_cost: 1.0,
    };

    /// Checks every parameter: finite, non-negative; `per_actor` and `min_cost` positive.
    pub fn validate(&self) -> Result<(), CostModelError> {
        check("per_actor", self.per_actor, true)?;
        for (name, w) in self.class_weights.iter() {
            check(&format!("class_weights.{name}"), w, false)?;
        }
        check("per_region", self.per_region, false)?;
        check("per_scene", self.per_scene, false)?;
        check("min_cost", self.min_cost, true)
    }

    /// This model with its class weights resolved against `vocabulary`
    /// ([`ClassWeights::resolve`]), then validated: what every stage runs with.
    pub fn resolve(&self, vocabulary: &ClassVocabulary) -> Result<CostModel, CostModelError> {
        self.validate()?;
        Ok(CostModel { class_weights: self.class_weights.resolve(vocabulary)?, ..*self })
    }

    /// The cost of one actor of `class`.
    #[inline]
    pub fn actor_cost(&self, class: ClassId) -> f64 {
        self.per_actor * self.class_weights.of(class)
    }

    /// The cheapest actor of any class.
    pub fn min_actor_cost(&self) -> f64 {
        self.per_actor * self.class_weights.min()
    }

    /// The cost of a set of labels.
    pub fn cost(&self, n: &LabelCount) -> f64 {
        let actors: f64 = n
            .actors
            .iter()
            .zip(self.class_weights.weights)
            .map(|(&k, w)| k as f64 * self.per_actor * w)
            .sum();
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
            n.add_actor(ClassId::from_index(0).unwrap());
        }
        n.add_actor(ClassId::from_index(2).unwrap());
        n.regions = 3;
        n.scenes = 1;
        assert_eq!(CostModel::PAPER.cost(&n), 8.0);
    }

    #[test]
    fn overheads_and_class_weights_are_linear() {
        let m = CostModel {
            per_actor: 2.0,
            class_weights: ClassWeights::from_pairs(&[("pedestrian", 0.5), ("cyclist", 0.75)]).unwrap(),
            per_region: 0.1,
            per_scene: 3.0,
            min_cost: 1.0,
        };
        let m = m.resolve(&ClassVocabulary::default()).unwrap();
        let mut actors = [0; MAX_CLASSES];
        actors[..3].copy_from_slice(&[4, 2, 4]);
        let n = LabelCount { actors, regions: 10, scenes: 2 };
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
        assert!(matches!(m.validate(), Err(CostModelError::NotFinite { name, .. }) if name == "per_scene"));
        let mut m = CostModel::PAPER;
        m.min_cost = 0.0;
        assert!(matches!(m.validate(), Err(CostModelError::OutOfRange { name, .. }) if name == "min_cost"));
        let mut m = CostModel::PAPER;
        m.class_weights = ClassWeights::from_pairs(&[("pedestrian", -1.0)]).unwrap();
        let err = m.validate().unwrap_err();
        assert!(err.to_string().contains("class_weights.pedestrian"), "{err}");
        m.class_weights = ClassWeights::from_pairs(&[("truck", f64::INFINITY)]).unwrap();
        assert!(
            matches!(m.validate(), Err(CostModelError::NotFinite { name, .. }) if name == "class_weights.truck")
        );
        assert!(Budget::new(-1.0).is_err());
        assert!(Budget::new(f64::INFINITY).is_err());
        assert_eq!(Budget::new(20_000.0).unwrap().get(), 20_000.0);
    }

    #[test]
    fn weights_are_keyed_by_name_and_resolved_in_vocabulary_order() {
        let v = ClassVocabulary::new(&["vehicle", "pedestrian", "cyclist", "truck"]).unwrap();
        let m: CostModel =
            serde_json::from_str(r#"{"class_weights": {"truck": 3.0, "vehicle": 2.0}}"#).unwrap();
        let r = m.resolve(&v).unwrap();
        let by_class: Vec<f64> = v.ids().map(|c| r.actor_cost(c)).collect();
        assert_eq!(by_class, [2.0, 1.0, 1.0, 3.0]);
        assert_eq!(r.min_actor_cost(), 1.0);
        // Resolved, every class is listed in vocabulary order, and reads back the same.
        let json = serde_json::to_string(&r.class_weights).unwrap();
        assert_eq!(json, r#"{"vehicle":2.0,"pedestrian":1.0,"cyclist":1.0,"truck":3.0}"#);
        assert_eq!(serde_json::from_str::<ClassWeights>(&json).unwrap(), r.class_weights);
        // A weight for a class outside the vocabulary is refused, naming its key.
        let err = m.resolve(&ClassVocabulary::default()).unwrap_err();
        assert!(matches!(&err, CostModelError::UnknownClass { name, .. } if name == "truck"), "{err}");
        assert!(err.to_string().contains("class_weights.truck"), "{err}");
        // Duplicates and bad names are refused by the deserializer.
        assert!(serde_json::from_str::<ClassWeights>(r#"{"car": 1.0, "car": 2.0}"#).is_err());
        assert!(serde_json::from_str::<ClassWeights>(r#"{"Car": 1.0}"#).is_err());
        assert_eq!(serde_json::from_str::<ClassWeights>("{}").unwrap(), ClassWeights::UNIFORM);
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
