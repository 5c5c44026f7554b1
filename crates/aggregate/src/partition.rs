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
        Self { model: escape(model_version), date: civil_date(timestamp_us) }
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

/// `yyyy-mm-dd` of a UTC timestamp (proleptic Gregorian; H. Hinnant's days-to-civil).
pub fn civil_date(timestamp_us: i64) -> String {
    let days = timestamp_us.div_euclid(86_400_000_000);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_match_known_days() {
        assert_eq!(civil_date(0), "1970-01-01");
        assert_eq!(civil_date(-1), "1969-12-31");
        assert_eq!(civil_date(1_600_000_000_000_000), "2020-09-13");
        assert_eq!(civil_date(951_782_400_000_000), "2000-02-29"); // leap day
        assert_eq!(civil_date(4_107_542_400_000_000), "2100-03-01"); // 2100 is not a leap year
    }

    #[test]
    fn partition_values_are_escaped() {
        assert_eq!(escape("pnp-v1.2_rc"), "pnp-v1.2_rc");
        assert_eq!(escape("a/b c=d"), "a%2Fb%20c%3Dd");
        assert_eq!(Partition::of("m", 0).dir(), "model=m/date=1970-01-01");
    }
}
