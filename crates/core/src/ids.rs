//! Identifiers and the small closed vocabularies (high-level actions; the actor classes are
//! configured: [`crate::classes`]).
//!
//! Codes are stable: they are written into shared-memory messages and Parquet files
//! (`schemas/`), so a variant's code never changes once released.

use serde::{Deserialize, Serialize};
use std::fmt;

/// A scene: one LiDAR sweep (and its map) at one instant of one log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct SceneId(pub u64);

/// A drive log: a sequence of scenes recorded by one vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct LogId(pub u64);

impl fmt::Display for SceneId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "scene {}", self.0)
    }
}

impl fmt::Display for LogId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "log {}", self.0)
    }
}

/// A labeling batch: names its files (`<id>.parquet`, the ledger's `batch-<id>.parquet`), so
/// it is non-empty, uses only `[A-Za-z0-9._-]` and does not start with `.` or `_` (names
/// readers hide).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct BatchId(String);

/// A string that cannot be a [`BatchId`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("batch id {0:?} must be non-empty and use only [A-Za-z0-9._-], not starting with '.' or '_'")]
pub struct BatchIdError(pub String);

impl crate::ErrorDomain for BatchIdError {
    fn domain(&self) -> crate::Domain {
        crate::Domain::User
    }
}

impl BatchId {
    /// The id, if `id` can name a file.
    pub fn new(id: impl Into<String>) -> Result<Self, BatchIdError> {
        let id = id.into();
        let ok = !id.is_empty()
            && !id.starts_with(['.', '_'])
            && id.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
        if ok { Ok(BatchId(id)) } else { Err(BatchIdError(id)) }
    }

    /// The id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for BatchId {
    type Error = BatchIdError;
    fn try_from(id: String) -> Result<Self, BatchIdError> {
        BatchId::new(id)
    }
}

impl From<BatchId> for String {
    fn from(id: BatchId) -> String {
        id.0
    }
}

impl std::str::FromStr for BatchId {
    type Err = BatchIdError;
    fn from_str(s: &str) -> Result<Self, BatchIdError> {
        BatchId::new(s)
    }
}

impl fmt::Display for BatchId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// A numeric code that names no variant of a closed vocabulary.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{code} is not a valid {vocabulary} code (valid: 0..={max})")]
pub struct UnknownCode {
    /// The vocabulary the code was read for (`"actor class"`, `"action"`).
    pub vocabulary: &'static str,
    /// The code that was read.
    pub code: u32,
    /// The largest valid code.
    pub max: u32,
}

impl crate::ErrorDomain for UnknownCode {
    fn domain(&self) -> crate::Domain {
        crate::Domain::User
    }
}

macro_rules! vocabulary {
    ($(#[$m:meta])* $name:ident, $label:literal, { $($(#[$vm:meta])* $v:ident = $code:literal => $s:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "snake_case")]
        #[repr(u8)]
        pub enum $name {
            $($(#[$vm])* $v = $code),+
        }

        impl $name {
            /// Every variant, in code order.
            pub const ALL: &'static [$name] = &[$($name::$v),+];
            /// Number of variants.
            pub const COUNT: usize = Self::ALL.len();

            /// The stable numeric code written to messages and tables.
            pub const fn code(self) -> u8 {
                self as u8
            }

            /// The variant with this code.
            #[inline]
            pub fn from_code(code: u32) -> Result<Self, UnknownCode> {
                match code {
                    $($code => Ok($name::$v),)+
                    _ => Err(UnknownCode { vocabulary: $label, code, max: (Self::COUNT - 1) as u32 }),
                }
            }

            /// The lowercase name used in tables, JSONL and on the command line.
            pub const fn name(self) -> &'static str {
                match self { $($name::$v => $s),+ }
            }

            /// This variant's position in [`Self::ALL`] (equal to its code).
            pub const fn index(self) -> usize {
                self as usize
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

vocabulary!(
    /// The high-level action of an actor over the prediction horizon (the paper's Table 1
    /// breakdown, plus U-turns).
    Action, "action", {
        /// Not moving (parked, or waiting).
        Stationary = 0 => "stationary",
        /// Driving or walking straight.
        Straight = 1 => "straight",
        /// Turning left.
        Left = 2 => "left",
        /// Turning right.
        Right = 3 => "right",
        /// Reversing direction.
        UTurn = 4 => "u_turn",
    }
);

impl Action {
    /// Whether the actor moves (everything but [`Action::Stationary`]).
    pub const fn is_moving(self) -> bool {
        !matches!(self, Action::Stationary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_unknown_codes_are_errors() {
        for a in Action::ALL {
            assert_eq!(Action::from_code(a.code() as u32).unwrap(), *a);
        }
        let err = Action::from_code(5).unwrap_err();
        assert_eq!(err.max, 4);
        assert!(err.to_string().contains("action"), "{err}");
    }

    #[test]
    fn serde_names_match_display_names() {
        for a in Action::ALL {
            let json = serde_json::to_string(a).unwrap();
            assert_eq!(json, format!("\"{}\"", a.name()));
        }
    }

    #[test]
    fn batch_ids_must_name_a_visible_file() {
        for ok in ["fine-it1-b716cacf74cb3fe8", "a", "A.b_c-9"] {
            assert_eq!(BatchId::new(ok).unwrap().as_str(), ok);
        }
        for bad in ["", ".hidden", "_meta", "a/b", "a b", "ü"] {
            assert_eq!(BatchId::new(bad), Err(BatchIdError(bad.to_owned())), "{bad:?}");
        }
        let id: BatchId = serde_json::from_str("\"x-1\"").unwrap();
        assert_eq!(serde_json::to_string(&id).unwrap(), "\"x-1\"");
        assert!(serde_json::from_str::<BatchId>("\"../x\"").is_err());
    }
}
