//! The JSONL form of returned labels: one JSON object per line, the `labels` table's field
//! names.
//!
//! ```json
//! {"scene_id": 7, "batch_id": "fine-it1-…", "region_row": 3, "region_col": 11, "track_id": 42,
//!  "class": "pedestrian", "x": 12.5, "y": -3.25, "length": 0.8, "width": 0.7, "heading": 1.57,
//!  "action": "straight", "speed": 1.4, "annotator": "team-b"}
//! ```
//!
//! * Required: `scene_id`, `batch_id`, `region_row`, `region_col`, `track_id`, `class`, `x`,
//!   `y`, `length`, `width`, `heading`. Optional (absent or `null`): `log_id`, `action`,
//!   `speed`, `distance`, `lidar_points`, `future_x`, `future_y` (arrays of equal length).
//! * `class` and `action` are a name (`"vehicle"`, `"u_turn"`) or the numeric code.
//! * Numbers may be written `NaN`, `Infinity`, `-Infinity` (as Python's `json` does) or as
//!   those strings: they parse, and are then refused as non-finite naming the field, rather
//!   than failing as a syntax error.
//! * **Unknown fields are ignored** (labeling tools add annotator ids, timestamps, QA flags
//!   the `labels` table has no column for); their names are reported in
//!   [`Returned::ignored_fields`](crate::Returned::ignored_fields) so a caller can warn about
//!   a misspelt optional field.
//! * Blank lines are skipped; line numbers in errors are 1-based.

use std::borrow::Cow;
use std::collections::BTreeMap;

use serde::Deserialize;

/// A number, or the spelling of a non-finite one.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub(crate) enum Num {
    F(f64),
    S(String),
}

impl Num {
    /// The value; `Err` with the text for a string that names no number.
    pub(crate) fn value(&self) -> Result<f64, String> {
        match self {
            Num::F(v) => Ok(*v),
            Num::S(s) => match s.trim().to_ascii_lowercase().as_str() {
                "nan" | "-nan" => Ok(f64::NAN),
                "infinity" | "inf" | "+infinity" | "+inf" => Ok(f64::INFINITY),
                "-infinity" | "-inf" => Ok(f64::NEG_INFINITY),
                other => other.parse().map_err(|_| s.clone()),
            },
        }
    }
}

/// A code or a name of a closed vocabulary.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub(crate) enum CodeOrName {
    Code(u64),
    Name(String),
}

/// One line, before validation.
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct JsonLabel {
    pub scene_id: u64,
    #[serde(default)]
    pub log_id: Option<u64>,
    pub batch_id: String,
    pub region_row: u16,
    pub region_col: u16,
    pub track_id: u64,
    pub class: CodeOrName,
    pub x: Num,
    pub y: Num,
    pub length: Num,
    pub width: Num,
    pub heading: Num,
    #[serde(default)]
    pub action: Option<CodeOrName>,
    #[serde(default)]
    pub speed: Option<Num>,
    #[serde(default)]
    pub distance: Option<Num>,
    #[serde(default)]
    pub lidar_points: Option<u32>,
    #[serde(default)]
    pub future_x: Option<Vec<Num>>,
    #[serde(default)]
    pub future_y: Option<Vec<Num>>,
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// Quotes bare `NaN`, `Infinity` and `-Infinity` tokens outside strings, so they parse.
pub(crate) fn quote_non_finite(line: &str) -> Cow<'_, str> {
    if !line.contains("NaN") && !line.contains("Infinity") {
        return Cow::Borrowed(line);
    }
    let mut out = String::with_capacity(line.len() + 8);
    let (mut in_string, mut escaped) = (false, false);
    let mut rest = line;
    while let Some(c) = rest.chars().next() {
        if in_string {
            out.push(c);
            match (escaped, c) {
                (true, _) => escaped = false,
                (false, '\\') => escaped = true,
                (false, '"') => in_string = false,
                _ => {}
            }
            rest = &rest[c.len_utf8()..];
            continue;
        }
        if c == '"' {
            in_string = true;
        }
        let token = ["-Infinity", "Infinity", "NaN"].into_iter().find(|t| rest.starts_with(t));
        match token {
            Some(t) => {
                out.push('"');
                out.push_str(t);
                out.push('"');
                rest = &rest[t.len()..];
            }
            None => {
                out.push(c);
                rest = &rest[c.len_utf8()..];
            }
        }
    }
    Cow::Owned(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bare_non_finite_tokens_are_quoted_outside_strings_only() {
        assert_eq!(quote_non_finite(r#"{"x": NaN, "y": -Infinity}"#), r#"{"x": "NaN", "y": "-Infinity"}"#);
        assert_eq!(quote_non_finite(r#"{"n": "a NaN \" NaN"}"#), r#"{"n": "a NaN \" NaN"}"#);
        assert_eq!(Num::S("Infinity".into()).value().unwrap(), f64::INFINITY);
        assert!(Num::S("NaN".into()).value().unwrap().is_nan());
        assert!(Num::S("abc".into()).value().is_err());
    }
}
