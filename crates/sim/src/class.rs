//! The simulator's own three classes.
//!
//! Tessera's classes are configured ([`tessera_core::ClassVocabulary`]); the simulator
//! simulates exactly three, with behaviours of their own, so it keeps them as a closed enum
//! and names its vocabulary ([`SimClass::vocabulary`]). Everything it writes (messages,
//! labels) carries the [`ClassId`] of that vocabulary; a pipeline configured with other
//! classes refuses the simulator's output by name ([`SimClass::check_vocabulary`]).

use serde::{Deserialize, Serialize};
use tessera_core::{ClassId, ClassVocabulary, VocabularyMismatch};

/// A simulated actor's class.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimClass {
    /// Cars, trucks, buses.
    Vehicle = 0,
    /// People on foot.
    Pedestrian = 1,
    /// People on bicycles.
    Cyclist = 2,
}

impl SimClass {
    /// Every class, in code order.
    pub const ALL: &'static [SimClass] = &[SimClass::Vehicle, SimClass::Pedestrian, SimClass::Cyclist];
    /// Number of classes.
    pub const COUNT: usize = Self::ALL.len();
    /// The names of the simulator's vocabulary, in code order.
    pub const NAMES: [&'static str; 3] = ["vehicle", "pedestrian", "cyclist"];

    /// The lowercase name (as in the vocabulary).
    pub const fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// Position in [`Self::ALL`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The class's id in [`SimClass::vocabulary`].
    pub fn id(self) -> ClassId {
        ClassId::from_index(self as usize).expect("3 < MAX_CLASSES")
    }

    /// The simulator's vocabulary: `[vehicle, pedestrian, cyclist]` (also Tessera's default).
    pub fn vocabulary() -> ClassVocabulary {
        ClassVocabulary::new(&Self::NAMES).expect("valid names")
    }

    /// `Ok` if `configured` is the simulator's vocabulary, else the mismatch naming both.
    pub fn check_vocabulary(configured: &ClassVocabulary) -> Result<(), VocabularyMismatch> {
        configured.agree("the configuration ([classes] names)", &Self::vocabulary(), "the simulator")
    }
}

impl std::fmt::Display for SimClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_simulators_vocabulary_is_the_default_and_ids_follow_it() {
        let v = SimClass::vocabulary();
        assert_eq!(v, ClassVocabulary::default());
        for c in SimClass::ALL {
            assert_eq!(v.name(c.id()), c.name());
        }
        let four = ClassVocabulary::new(&["vehicle", "pedestrian", "cyclist", "truck"]).unwrap();
        let e = SimClass::check_vocabulary(&four).unwrap_err().to_string();
        assert!(e.contains("truck") && e.contains("the simulator has [vehicle, pedestrian, cyclist]"), "{e}");
        assert!(SimClass::check_vocabulary(&v).is_ok());
    }
}
