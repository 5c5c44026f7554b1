//! The actor-class vocabulary: configured names, and a small index into them.
//!
//! # Design
//!
//! A detector's classes are the model's, not Tessera's: the simulator has three (vehicle,
//! pedestrian, cyclist), a deployed model may have a truck or a bus. The names are configured
//! once (`[classes] names` in `tessera.toml`) as a [`ClassVocabulary`]; everything per-class
//! — a detection's class, the cost weights, the actor counts — is a [`ClassId`], the class's
//! position in that list. Messages carry the index (their class count must equal the
//! vocabulary's size); tables carry the name.
//!
//! The vocabulary has at most [`MAX_CLASSES`] classes so that per-class arrays stay
//! fixed-size and `Copy` (a [`ClassWeights`](crate::cost::ClassWeights) is an array, the
//! cost of an actor one indexed load), and each name has at most [`MAX_NAME_LEN`] bytes so
//! that the vocabulary itself is `Copy` and can be handed to every stage by value.

use std::fmt;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::{Domain, ErrorDomain, UnknownCode};

/// Most classes a vocabulary may have.
pub const MAX_CLASSES: usize = 16;
/// Longest class name, in bytes.
pub const MAX_NAME_LEN: usize = 31;

/// A class: its position in the [`ClassVocabulary`] (`0..len`), also its code in messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ClassId(u8);

impl ClassId {
    /// The class at `index`, if `index < MAX_CLASSES` (whether a vocabulary has it is the
    /// vocabulary's question: [`ClassVocabulary::class`]).
    pub const fn from_index(index: usize) -> Option<ClassId> {
        if index < MAX_CLASSES { Some(ClassId(index as u8)) } else { None }
    }

    /// The code written to messages (equal to the index).
    pub const fn code(self) -> u8 {
        self.0
    }

    /// The position in the vocabulary, for indexing per-class arrays.
    pub const fn index(self) -> usize {
        self.0 as usize
    }
}

impl fmt::Display for ClassId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "class {}", self.0)
    }
}

/// One class name, stored inline: 1 to [`MAX_NAME_LEN`] bytes of `[a-z0-9_]`, starting with
/// a letter, no `__` (so a name is a TOML bare key and maps to one environment variable).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
struct Name {
    len: u8,
    bytes: [u8; MAX_NAME_LEN],
}

impl Name {
    const EMPTY: Name = Name { len: 0, bytes: [0; MAX_NAME_LEN] };

    /// The name, if it follows the rules (const, for the built-in vocabulary).
    const fn new(s: &str) -> Option<Name> {
        let b = s.as_bytes();
        if b.is_empty() || b.len() > MAX_NAME_LEN || !b[0].is_ascii_lowercase() {
            return None;
        }
        let mut out = Name::EMPTY;
        let mut i = 0;
        while i < b.len() {
            let c = b[i];
            let ok = c.is_ascii_lowercase() || c.is_ascii_digit() || c == b'_';
            if !ok || (c == b'_' && i > 0 && b[i - 1] == b'_') {
                return None;
            }
            out.bytes[i] = c;
            i += 1;
        }
        out.len = b.len() as u8;
        Some(out)
    }

    fn as_str(&self) -> &str {
        std::str::from_utf8(&self.bytes[..self.len as usize]).expect("names are ASCII")
    }
}

/// The configured classes, in code order. `Copy`; at most [`MAX_CLASSES`] names.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct ClassVocabulary {
    len: u8,
    names: [Name; MAX_CLASSES],
}

/// Why a list of names is not a vocabulary.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VocabularyError {
    /// The list is empty.
    #[error("the class list is empty (at least one class is needed)")]
    Empty,
    /// More than [`MAX_CLASSES`] names.
    #[error("{count} classes are more than the most supported, {max}")]
    TooMany {
        /// Names given.
        count: usize,
        /// [`MAX_CLASSES`].
        max: usize,
    },
    /// A name breaks the naming rule.
    #[error(
        "class name {name:?} (position {index}) must be 1 to {MAX_NAME_LEN} characters of [a-z0-9_], \
         start with a letter and have no \"__\""
    )]
    BadName {
        /// Position in the list (0-based).
        index: usize,
        /// The name.
        name: String,
    },
    /// A name appears twice.
    #[error("class name {name:?} appears twice (positions {first} and {second})")]
    Duplicate {
        /// The name.
        name: String,
        /// Its first position.
        first: usize,
        /// Its second position.
        second: usize,
    },
}

impl ErrorDomain for VocabularyError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

/// Two vocabularies that must agree and do not (messages against the aggregator, datasets
/// combined by a selector, a config against the simulator).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the class vocabularies differ: {what} has {left}, {other} has {right}")]
pub struct VocabularyMismatch {
    /// The first side (e.g. a dataset's directory).
    pub what: String,
    /// Its vocabulary, as `[a, b, …]`.
    pub left: String,
    /// The second side.
    pub other: String,
    /// Its vocabulary, as `[a, b, …]`.
    pub right: String,
}

impl ErrorDomain for VocabularyMismatch {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

impl ClassVocabulary {
    /// The default: the simulator's three classes.
    pub const DEFAULT_NAMES: [&'static str; 3] = ["vehicle", "pedestrian", "cyclist"];

    /// The vocabulary of [`Self::DEFAULT_NAMES`] (also [`ClassVocabulary::default`]).
    pub const DEFAULT: ClassVocabulary = {
        let mut v = ClassVocabulary { len: 0, names: [Name::EMPTY; MAX_CLASSES] };
        let mut i = 0;
        while i < Self::DEFAULT_NAMES.len() {
            v.names[i] = match Name::new(Self::DEFAULT_NAMES[i]) {
                Some(n) => n,
                None => panic!("the default names are valid"),
            };
            i += 1;
        }
        v.len = Self::DEFAULT_NAMES.len() as u8;
        v
    };

    /// The vocabulary of `names`, in that order.
    pub fn new<S: AsRef<str>>(names: &[S]) -> Result<Self, VocabularyError> {
        if names.is_empty() {
            return Err(VocabularyError::Empty);
        }
        if names.len() > MAX_CLASSES {
            return Err(VocabularyError::TooMany { count: names.len(), max: MAX_CLASSES });
        }
        let mut v = ClassVocabulary { len: 0, names: [Name::EMPTY; MAX_CLASSES] };
        for (index, s) in names.iter().enumerate() {
            let s = s.as_ref();
            let name = Name::new(s).ok_or_else(|| VocabularyError::BadName { index, name: s.to_owned() })?;
            if let Some(first) = v.id(s) {
                return Err(VocabularyError::Duplicate {
                    name: s.to_owned(),
                    first: first.index(),
                    second: index,
                });
            }
            v.names[index] = name;
            v.len += 1;
        }
        Ok(v)
    }

    /// Number of classes (`1..=MAX_CLASSES`).
    #[allow(clippy::len_without_is_empty)] // never empty
    pub const fn len(&self) -> usize {
        self.len as usize
    }

    /// Every class, in code order.
    pub fn ids(&self) -> impl ExactSizeIterator<Item = ClassId> + use<> {
        (0..self.len).map(ClassId)
    }

    /// Every name, in code order.
    pub fn names(&self) -> impl ExactSizeIterator<Item = &str> {
        self.names[..self.len()].iter().map(Name::as_str)
    }

    /// The name of a class of this vocabulary (`"?"` for an id beyond it, which no checked
    /// input produces).
    pub fn name(&self, class: ClassId) -> &str {
        if class.index() < self.len() { self.names[class.index()].as_str() } else { "?" }
    }

    /// The class named `name`, if any.
    pub fn id(&self, name: &str) -> Option<ClassId> {
        self.names().position(|n| n == name).map(|i| ClassId(i as u8))
    }

    /// The class with message code `code`, or an error naming the valid range.
    #[inline]
    pub fn class(&self, code: u32) -> Result<ClassId, UnknownCode> {
        if code < self.len as u32 {
            Ok(ClassId(code as u8))
        } else {
            Err(UnknownCode { vocabulary: "actor class", code, max: self.len as u32 - 1 })
        }
    }

    /// `Ok` if `other` is the same list; else the mismatch, naming both sides.
    pub fn agree(
        &self,
        what: &str,
        other: &ClassVocabulary,
        other_what: &str,
    ) -> Result<(), VocabularyMismatch> {
        if self == other {
            Ok(())
        } else {
            Err(VocabularyMismatch {
                what: what.to_owned(),
                left: self.to_string(),
                other: other_what.to_owned(),
                right: other.to_string(),
            })
        }
    }

    /// The names as owned strings (for metadata and messages).
    pub fn to_vec(&self) -> Vec<String> {
        self.names().map(str::to_owned).collect()
    }
}

impl Default for ClassVocabulary {
    /// [`ClassVocabulary::DEFAULT_NAMES`].
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl fmt::Display for ClassVocabulary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[{}]", self.names().collect::<Vec<_>>().join(", "))
    }
}

impl fmt::Debug for ClassVocabulary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ClassVocabulary{self}")
    }
}

impl Serialize for ClassVocabulary {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.names())
    }
}

impl<'de> Deserialize<'de> for ClassVocabulary {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let names = Vec::<String>::deserialize(d)?;
        ClassVocabulary::new(&names).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_map_to_codes_and_back() {
        let v = ClassVocabulary::new(&["vehicle", "pedestrian", "cyclist", "truck"]).unwrap();
        assert_eq!(v.len(), 4);
        for (i, c) in v.ids().enumerate() {
            assert_eq!(c.index(), i);
            assert_eq!(v.class(c.code() as u32), Ok(c));
            assert_eq!(v.id(v.name(c)), Some(c));
        }
        assert_eq!(v.name(v.id("truck").unwrap()), "truck");
        let err = v.class(4).unwrap_err();
        assert_eq!((err.code, err.max), (4, 3));
        assert_eq!(v.to_string(), "[vehicle, pedestrian, cyclist, truck]");
        assert_eq!(ClassVocabulary::default().to_vec(), ClassVocabulary::DEFAULT_NAMES);
        assert_eq!(ClassVocabulary::DEFAULT, ClassVocabulary::new(&ClassVocabulary::DEFAULT_NAMES).unwrap());
    }

    #[test]
    fn bad_lists_are_typed_errors() {
        assert_eq!(ClassVocabulary::new::<&str>(&[]), Err(VocabularyError::Empty));
        let many: Vec<String> = (0..17).map(|i| format!("c{i}")).collect();
        assert_eq!(ClassVocabulary::new(&many), Err(VocabularyError::TooMany { count: 17, max: 16 }));
        assert!(ClassVocabulary::new(&many[..16]).is_ok());
        for bad in ["", "Truck", "1car", "a b", "a__b", "é", &"x".repeat(32)] {
            assert_eq!(
                ClassVocabulary::new(&["car", bad]),
                Err(VocabularyError::BadName { index: 1, name: bad.to_owned() }),
                "{bad:?}"
            );
        }
        assert!(ClassVocabulary::new(&["x".repeat(31), "bus_2".into()]).is_ok());
        assert_eq!(
            ClassVocabulary::new(&["car", "bus", "car"]),
            Err(VocabularyError::Duplicate { name: "car".into(), first: 0, second: 2 })
        );
    }

    #[test]
    fn serde_is_the_list_of_names_and_checks_it() {
        let v = ClassVocabulary::new(&["car", "bus"]).unwrap();
        assert_eq!(serde_json::to_string(&v).unwrap(), r#"["car","bus"]"#);
        assert_eq!(serde_json::from_str::<ClassVocabulary>(r#"["car","bus"]"#).unwrap(), v);
        let err = serde_json::from_str::<ClassVocabulary>(r#"["car","car"]"#).unwrap_err();
        assert!(err.to_string().contains("appears twice"), "{err}");
    }

    #[test]
    fn a_mismatch_names_both_sides() {
        let a = ClassVocabulary::default();
        let b = ClassVocabulary::new(&["vehicle", "pedestrian", "cyclist", "truck"]).unwrap();
        assert!(a.agree("x", &a, "y").is_ok());
        let e = a.agree("dataset A", &b, "dataset B").unwrap_err().to_string();
        assert!(e.contains("dataset A has [vehicle, pedestrian, cyclist]"), "{e}");
        assert!(e.contains("dataset B has [vehicle, pedestrian, cyclist, truck]"), "{e}");
    }
}
