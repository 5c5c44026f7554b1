//! Where Tessera's files lie: the dataset's hive partitions and the rule of which files a
//! reader sees.
//!
//! A dataset is `<root>/<table>/model=<version>/date=<yyyy-mm-dd>/part-<n>.parquet`, with
//! metadata under `<root>/_tessera/`. The partition keys are named `model` and `date` — not
//! `model_version`, which is a column inside every file — so that readers which add
//! partition columns (DuckDB, Polars, pyarrow, Spark) never meet two columns of one name.
//! Values are escaped Hive-style ([`escape`], [`unescape`]).
//!
//! Files and directories whose names start with `.` or `_` are never read: in-progress files
//! (`.inprogress-…`) and metadata (`_tessera/`, a ledger's `_labels/`). DuckDB, Polars,
//! pyarrow and Spark skip the same names.

use std::fs;
use std::path::{Path, PathBuf};

use tessera_schema::Table;

use crate::TableReadError;

/// The partition of a scene: model version (path-escaped) and UTC capture date.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Partition {
    /// The model version as written in the path.
    pub model: String,
    /// `yyyy-mm-dd`.
    pub date: String,
}

/// The partition key of the model version.
pub const MODEL_KEY: &str = "model";
/// The partition key of the capture date.
pub const DATE_KEY: &str = "date";

impl Partition {
    /// The partition of a model version and a capture time (µs since the epoch, UTC).
    pub fn of(model_version: &str, timestamp_us: i64) -> Self {
        Self { model: escape(model_version), date: tessera_core::time::utc_date(timestamp_us) }
    }

    /// The directory, relative to a table's root.
    pub fn dir(&self) -> String {
        format!("{MODEL_KEY}={}/{DATE_KEY}={}", self.model, self.date)
    }
}

/// The directory of a table, relative to the dataset root.
pub fn table_dir(table: Table) -> &'static str {
    table.name()
}

/// The name of data file number `n` of a partition.
pub fn part_file_name(n: u64) -> String {
    format!("part-{n:08}.parquet")
}

/// The number in a data file name `part-<n>.parquet`.
pub fn part_file_number(name: &str) -> Option<u64> {
    name.strip_prefix("part-")?.strip_suffix(".parquet")?.parse().ok()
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

/// Decodes the `%XX` escapes of a partition value (malformed escapes are kept as written).
pub fn unescape(v: &str) -> String {
    let b = v.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%'
            && i + 2 < b.len()
            && let Some(x) =
                std::str::from_utf8(&b[i + 1..i + 3]).ok().and_then(|h| u8::from_str_radix(h, 16).ok())
        {
            out.push(x);
            i += 3;
            continue;
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Whether a file or directory name is hidden from readers.
pub fn hidden(name: &str) -> bool {
    name.starts_with(['.', '_'])
}

fn io<'p>(action: &'static str, path: &'p Path) -> impl FnOnce(std::io::Error) -> TableReadError + 'p {
    move |source| TableReadError::Io { action, path: path.to_owned(), source }
}

/// A visible entry of a directory: name, path, whether it is a directory.
type Entry = (String, PathBuf, bool);

/// The visible entries of `dir`, or `None` if it does not exist.
fn visible(dir: &Path) -> Result<Option<Vec<Entry>>, TableReadError> {
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(TableReadError::Io { action: "listing", path: dir.to_owned(), source: e }),
    };
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(io("listing", dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if hidden(&name) {
            continue;
        }
        let path = entry.path();
        let is_dir = entry.file_type().map_err(io("inspecting", &path))?.is_dir() || path.is_dir();
        out.push((name, path, is_dir));
    }
    Ok(Some(out))
}

/// Visible `*.parquet` files directly in `dir`, sorted; a missing directory has none.
pub fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>, TableReadError> {
    let mut out: Vec<PathBuf> = visible(dir)?
        .unwrap_or_default()
        .into_iter()
        .filter(|(name, _, is_dir)| !is_dir && name.ends_with(".parquet"))
        .map(|(_, path, _)| path)
        .collect();
    out.sort();
    Ok(out)
}

/// Every visible `*.parquet` file under `dir`, recursively (hidden directories skipped),
/// sorted by path; a missing directory has none.
pub fn parquet_files_recursive(dir: &Path) -> Result<Vec<PathBuf>, TableReadError> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), TableReadError> {
        for (name, path, is_dir) in visible(dir)?.unwrap_or_default() {
            if is_dir {
                walk(&path, out)?;
            } else if name.ends_with(".parquet") {
                out.push(path);
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, &mut out)?;
    out.sort();
    Ok(out)
}

/// Visible sub-directories `key=value` of `dir`, as (decoded value, path), sorted by value;
/// a missing `dir` gives nothing.
pub fn partitions(dir: &Path, key: &str) -> Result<Vec<(String, PathBuf)>, TableReadError> {
    let mut out = Vec::new();
    for (name, path, is_dir) in visible(dir)?.unwrap_or_default() {
        if !is_dir {
            continue;
        }
        if let Some(v) = name.strip_prefix(key).and_then(|r| r.strip_prefix('=')) {
            out.push((unescape(v), path));
        }
    }
    out.sort();
    Ok(out)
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

    #[test]
    fn partition_values_are_decoded() {
        assert_eq!(unescape("v1%2F2"), "v1/2");
        assert_eq!(unescape("plain"), "plain");
        assert_eq!(unescape("bad%zz"), "bad%zz");
        assert_eq!(unescape("end%2"), "end%2");
        assert_eq!(unescape("end%2F"), "end/");
    }

    #[test]
    fn every_escaped_value_decodes_to_itself() {
        for v in ["", "a/b c=d", "100%", "%41", "ü-ß", "model=v2/date=x", "..", "_x"] {
            assert_eq!(unescape(&escape(v)), v);
        }
    }

    #[test]
    fn part_file_names_round_trip() {
        assert_eq!(part_file_name(7), "part-00000007.parquet");
        assert_eq!(part_file_number(&part_file_name(123_456_789)), Some(123_456_789));
        assert_eq!(part_file_number("other.parquet"), None);
    }
}
