//! The exactly-once memory: which (scene id, model version) pairs the dataset holds.
//!
//! A long-running aggregator remembers every scene it ever committed, so the cost per scene
//! is what bounds how long it can run. A set of `(u64, String)` pairs costs ~70 bytes per
//! scene (the pair, a heap copy of the version string, the table's slack); model versions
//! are few, so [`SceneKeys`] keeps one set of ids per version instead: ~10 bytes per scene,
//! and no string is allocated to look a scene up.

use std::collections::{HashMap, HashSet};

/// A set of (scene id, model version) pairs, stored as one id set per model version.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SceneKeys {
    by_model: HashMap<String, HashSet<u64>>,
    len: usize,
}

impl SceneKeys {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the pair; false if it was there already. Allocates only for a new model version.
    pub fn insert(&mut self, scene_id: u64, model_version: &str) -> bool {
        let ids = match self.by_model.get_mut(model_version) {
            Some(ids) => ids,
            None => self.by_model.entry(model_version.to_owned()).or_default(),
        };
        let new = ids.insert(scene_id);
        self.len += new as usize;
        new
    }

    /// Whether the pair is in the set.
    pub fn contains(&self, scene_id: u64, model_version: &str) -> bool {
        self.by_model.get(model_version).is_some_and(|ids| ids.contains(&scene_id))
    }

    /// Removes the pair; false if it was not there.
    pub fn remove(&mut self, scene_id: u64, model_version: &str) -> bool {
        let Some(ids) = self.by_model.get_mut(model_version) else { return false };
        let removed = ids.remove(&scene_id);
        if ids.is_empty() {
            self.by_model.remove(model_version);
        }
        self.len -= removed as usize;
        removed
    }

    /// Pairs in the set.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Every pair, in no particular order.
    pub fn iter(&self) -> impl Iterator<Item = (u64, &str)> {
        self.by_model.iter().flat_map(|(m, ids)| ids.iter().map(move |&id| (id, m.as_str())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A random walk of inserts, removes and lookups over a few ids and versions, checked
    /// step by step against a set of owned pairs.
    #[test]
    fn agrees_with_a_set_of_pairs() {
        let models = ["a", "b", "model-v2"];
        let (mut keys, mut reference) = (SceneKeys::new(), HashSet::<(u64, String)>::new());
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        for _ in 0..20_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let (id, model) = (state % 64, models[(state >> 8) as usize % models.len()]);
            let pair = (id, model.to_owned());
            match (state >> 16) % 3 {
                0 => assert_eq!(keys.insert(id, model), reference.insert(pair)),
                1 => assert_eq!(keys.remove(id, model), reference.remove(&pair)),
                _ => assert_eq!(keys.contains(id, model), reference.contains(&pair)),
            }
            assert_eq!(keys.len(), reference.len());
        }
        let mut listed: Vec<(u64, String)> = keys.iter().map(|(id, m)| (id, m.to_owned())).collect();
        let mut expected: Vec<(u64, String)> = reference.into_iter().collect();
        listed.sort();
        expected.sort();
        assert_eq!(listed, expected);
        assert_eq!(keys.is_empty(), expected.is_empty());
    }

    #[test]
    fn a_version_emptied_by_removes_leaves_no_entry() {
        let mut keys = SceneKeys::new();
        assert!(keys.insert(7, "v1"));
        assert!(!keys.insert(7, "v1"));
        assert!(keys.insert(7, "v2"), "the same scene under another model version is another key");
        assert!(keys.remove(7, "v1"));
        assert!(!keys.contains(7, "v1") && keys.contains(7, "v2"));
        assert!(keys.remove(7, "v2"));
        assert!(keys.is_empty() && keys.by_model.is_empty());
    }
}
