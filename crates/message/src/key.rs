//! The scene key: a string that leads from a scene back to its sensor data.
//!
//! The key is the publisher's: typically a URI such as
//! `s3://fleet/logs/2026-03-02/drive-17.mcap#frame=4031`, which an annotator or a trainer
//! follows to find the scene. Tessera never interprets it; it checks only what every reader
//! of the tables can hold: at most [`MAX_SCENE_KEY_LEN`] bytes of UTF-8 without NUL. The
//! empty key means "no key" (a version-1 message, or a publisher that sends none); the tables
//! store it as null.

use std::fmt;

/// The longest scene key, in bytes of UTF-8 (a URI of an S3 object key of its maximal 1,024
/// bytes with bucket and fragment fits several times).
pub const MAX_SCENE_KEY_LEN: usize = 4096;

/// Why a scene key is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SceneKeyError {
    /// Longer than [`MAX_SCENE_KEY_LEN`] bytes.
    #[error("scene key of {len} bytes is longer than the limit of {MAX_SCENE_KEY_LEN} bytes")]
    TooLong {
        /// Its length in bytes.
        len: usize,
    },
    /// Contains a NUL byte (C readers of the tables would cut it there).
    #[error("scene key contains a NUL byte at byte {at}")]
    Nul {
        /// Byte offset of the first NUL.
        at: usize,
    },
    /// The bytes are not UTF-8 (only a received message can say so; a `String` is UTF-8).
    #[error("scene key is not UTF-8 (valid up to byte {valid_up_to})")]
    NotUtf8 {
        /// Length of the longest valid UTF-8 prefix.
        valid_up_to: usize,
    },
}

impl tessera_core::ErrorDomain for SceneKeyError {
    fn domain(&self) -> tessera_core::Domain {
        tessera_core::Domain::User
    }
}

fn check(s: &str) -> Result<(), SceneKeyError> {
    if s.len() > MAX_SCENE_KEY_LEN {
        return Err(SceneKeyError::TooLong { len: s.len() });
    }
    match s.bytes().position(|b| b == 0) {
        Some(at) => Err(SceneKeyError::Nul { at }),
        None => Ok(()),
    }
}

/// Validates received key bytes: UTF-8, no NUL, at most [`MAX_SCENE_KEY_LEN`] bytes.
pub fn scene_key_from_bytes(bytes: &[u8]) -> Result<&str, SceneKeyError> {
    if bytes.len() > MAX_SCENE_KEY_LEN {
        return Err(SceneKeyError::TooLong { len: bytes.len() });
    }
    let s =
        std::str::from_utf8(bytes).map_err(|e| SceneKeyError::NotUtf8 { valid_up_to: e.valid_up_to() })?;
    check(s)?;
    Ok(s)
}

/// A validated scene key (possibly empty: no key).
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SceneKey(String);

impl SceneKey {
    /// No key.
    pub const fn none() -> Self {
        SceneKey(String::new())
    }

    /// A key, validated.
    pub fn new(key: impl Into<String>) -> Result<Self, SceneKeyError> {
        let key = key.into();
        check(&key)?;
        Ok(SceneKey(key))
    }

    /// The key's text (`""`: no key).
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Whether there is no key.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Bytes of the key.
    pub fn len(&self) -> usize {
        self.0.len()
    }
}

impl fmt::Display for SceneKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl TryFrom<&str> for SceneKey {
    type Error = SceneKeyError;
    fn try_from(s: &str) -> Result<Self, SceneKeyError> {
        SceneKey::new(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits() {
        assert!(SceneKey::new("s3://fleet/logs/a.mcap#frame=7").is_ok());
        assert!(SceneKey::new("x".repeat(MAX_SCENE_KEY_LEN)).is_ok());
        assert_eq!(
            SceneKey::new("x".repeat(MAX_SCENE_KEY_LEN + 1)),
            Err(SceneKeyError::TooLong { len: MAX_SCENE_KEY_LEN + 1 })
        );
        assert_eq!(SceneKey::new("ab\0c"), Err(SceneKeyError::Nul { at: 2 }));
        assert_eq!(scene_key_from_bytes(b"ok\xff"), Err(SceneKeyError::NotUtf8 { valid_up_to: 2 }));
        assert_eq!(scene_key_from_bytes("é#frame=1".as_bytes()), Ok("é#frame=1"));
        assert!(SceneKey::none().is_empty());
    }
}
