//! The exactly-once memory: which (scene id, model version) pairs the dataset holds.
//!
//! A long-running aggregator remembers every scene it ever committed, so the cost per scene
//! is what bounds how long it can run. A set of `(u64, String)` pairs costs ~70 bytes per
//! scene (the pair, a heap copy of the version string, the table's slack); model versions
//! are few, so [`SceneKeys`] keeps one set of ids per version instead: ~10 bytes per scene,
//! and no string is allocated to look a scene up. The dataset's copy also keeps each
//! scene's [`Content`] (hash and accepting worker, for conflicts): ~30 bytes per scene.

use std::collections::HashMap;

/// A set of (scene id, model version) pairs, stored as one id map per model version, each
/// pair with a value `V` (none for the receive side's plain set; the scene's [`Content`]
/// for the dataset's memory).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneKeys<V = ()> {
    by_model: HashMap<String, HashMap<u64, V>>,
    len: usize,
}

impl<V> Default for SceneKeys<V> {
    fn default() -> Self {
        Self { by_model: HashMap::new(), len: 0 }
    }
}

/// What the dataset remembers of a committed or pending scene besides its key: a hash of
/// its content ([`crate::content_hash`]) and the worker whose copy was accepted, so that a
/// later copy with other content is a conflict naming both workers — also after a restart
/// (both are in the commit log). ~16 bytes a scene more than the key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Content {
    /// The content hash; 0 when unknown (committed before content hashes were recorded:
    /// [`crate::content_hash`] never returns 0).
    pub hash: u64,
    /// The worker whose copy was accepted (0 when unknown).
    pub worker: u32,
}

impl Content {
    /// Whether the hash is known (the commit recorded it).
    pub fn is_known(&self) -> bool {
        self.hash != 0
    }
}

impl SceneKeys<()> {
    /// Adds the pair; false if it was there already. Allocates only for a new model version.
    pub fn insert(&mut self, scene_id: u64, model_version: &str) -> bool {
        self.insert_with(scene_id, model_version, ())
    }
}

impl<V> SceneKeys<V> {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the pair with `value`; false (and the old value kept) if it was there already.
    /// Allocates only for a new model version.
    pub fn insert_with(&mut self, scene_id: u64, model_version: &str, value: V) -> bool {
        let ids = match self.by_model.get_mut(model_version) {
            Some(ids) => ids,
            None => self.by_model.entry(model_version.to_owned()).or_default(),
        };
        let std::collections::hash_map::Entry::Vacant(slot) = ids.entry(scene_id) else { return false };
        slot.insert(value);
        self.len += 1;
        true
    }

    /// The pair's value, if the pair is in the set.
    pub fn get(&self, scene_id: u64, model_version: &str) -> Option<&V> {
        self.by_model.get(model_version).and_then(|ids| ids.get(&scene_id))
    }

    /// Whether the pair is in the set.
    pub fn contains(&self, scene_id: u64, model_version: &str) -> bool {
        self.get(scene_id, model_version).is_some()
    }

    /// Removes the pair; false if it was not there.
    pub fn remove(&mut self, scene_id: u64, model_version: &str) -> bool {
        let Some(ids) = self.by_model.get_mut(model_version) else { return false };
        let removed = ids.remove(&scene_id).is_some();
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
        self.by_model.iter().flat_map(|(m, ids)| ids.keys().map(move |&id| (id, m.as_str())))
    }

    /// The pairs without their values.
    pub fn keys(&self) -> SceneKeys {
        let by_model = self
            .by_model
            .iter()
            .map(|(m, ids)| (m.clone(), ids.keys().map(|&id| (id, ())).collect()))
            .collect();
        SceneKeys { by_model, len: self.len }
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
        let (mut keys, mut reference) =
            (SceneKeys::<()>::new(), std::collections::HashSet::<(u64, String)>::new());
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
        assert_eq!(keys.keys(), keys, "keys() of a plain set is the set");
    }

    #[test]
    fn a_version_emptied_by_removes_leaves_no_entry() {
        let mut keys = SceneKeys::<()>::new();
        assert!(keys.insert(7, "v1"));
        assert!(!keys.insert(7, "v1"));
        assert!(keys.insert(7, "v2"), "the same scene under another model version is another key");
        assert!(keys.remove(7, "v1"));
        assert!(!keys.contains(7, "v1") && keys.contains(7, "v2"));
        assert!(keys.remove(7, "v2"));
        assert!(keys.is_empty() && keys.by_model.is_empty());
    }
}
