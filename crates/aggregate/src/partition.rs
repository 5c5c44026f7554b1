//! Hive-style partition directories: `<table>/model=<version>/date=<yyyy-mm-dd>/`.
//!
//! The partition keys are named `model` and `date` — not `model_version`, which is a column
//! inside every file — so that readers which add partition columns (DuckDB, Polars, pyarrow,
//! Spark) never meet two columns of one name.

/// The partition of a scene: model version (path-escaped) and UTC capture date.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Partition {
    /// The model version as written in the path.
    pub model: String,
    /// `yyyy-mm-dd`.
    pub date: String,
}

impl Partition {
    /// The partition of a model version and a capture time (µs since the epoch, UTC).
    pub fn of(model_version: &str, timestamp_us: i64) -> Self {
        Self { model: escape(model_version), date: tessera_core::time::utc_date(timestamp_us) }
    }

    /// The directory, relative to a table's root.
    pub fn dir(&self) -> String {
        format!("model={}/date={}", self.model, self.date)
    }
}

/// Escapes a partition value Hive-style: bytes outside `[A-Za-z0-9._-]` become `%XX`.
pub fn escape(value: &str) -> String {
    let mut out = String::with_capacity(value.len());
    for b in value.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-') {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partition_values_are_escaped() {
        assert_eq!(escape("pnp-v1.2_rc"), "pnp-v1.2_rc");
        assert_eq!(escape("a/b c=d"), "a%2Fb%20c%3Dd");
        assert_eq!(Partition::of("m", 0).dir(), "model=m/date=1970-01-01");
    }
}
