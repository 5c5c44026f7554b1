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
//! * A region the annotators inspected and found empty is declared by an **empty-region
//!   record**, `{"batch_id": …, "scene_id": …, "region_row": …, "region_col": …, "empty":
//!   true}` (see [`IngestOptions`](crate::IngestOptions)); a requested region with neither labels nor
//!   such a record is refused unless the caller declares unlisted regions empty.
//! * Blank lines are skipped; line numbers in errors are 1-based.

use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::Path;

use serde::Deserialize;
use tessera_core::{Action, ClassVocabulary, RegionId, RotatedBox};
use tessera_store::{LabelRow, TableReadError};

use super::{Declared, IngestError, Located, Location, box_error};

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

/// An empty-region record: the annotators inspected the region and found no actor.
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct JsonEmpty {
    pub batch_id: String,
    pub scene_id: u64,
    pub region_row: u16,
    pub region_col: u16,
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

/// The rows of the file at `path`, the regions it declares empty and the unknown fields.
pub(super) fn read_rows(
    path: &Path,
    classes: &ClassVocabulary,
) -> Result<(Located, Vec<Declared>, BTreeSet<String>), IngestError> {
    let text = fs::read_to_string(path).map_err(|source| TableReadError::Io {
        action: "reading",
        path: path.to_owned(),
        source,
    })?;
    let mut rows = Vec::new();
    let mut declared = Vec::new();
    let mut ignored = BTreeSet::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let at = Location::Line(i as u64 + 1);
        let json =
            |e: serde_json::Error| IngestError::Json { path: path.to_owned(), at, message: e.to_string() };
        let value: serde_json::Value = serde_json::from_str(&quote_non_finite(line)).map_err(json)?;
        if let Some(flag) = value.get("empty") {
            let e: JsonEmpty = serde_json::from_value(value.clone()).map_err(json)?;
            if flag != &serde_json::Value::Bool(true) {
                let problem = format!("{flag} is not true (an empty-region record has \"empty\": true)");
                return Err(IngestError::Invalid { path: path.to_owned(), at, field: "empty", problem });
            }
            let region = RegionId { row: e.region_row, col: e.region_col };
            declared.push(Declared { at, scene_id: e.scene_id, region, batch_id: Some(e.batch_id) });
            continue;
        }
        let j: JsonLabel = serde_json::from_value(value).map_err(json)?;
        ignored.extend(j.extra.keys().cloned());
        rows.push((at, json_row(path, at, j, classes)?));
    }
    Ok((rows, declared, ignored))
}

fn json_row(
    path: &Path,
    at: Location,
    j: JsonLabel,
    classes: &ClassVocabulary,
) -> Result<LabelRow, IngestError> {
    let num = |field: &'static str, n: &Num| -> Result<f32, IngestError> {
        let v = n.value().map_err(|s| IngestError::Invalid {
            path: path.to_owned(),
            at,
            field,
            problem: format!("{s:?} is not a number"),
        })?;
        let f = v as f32;
        if !f.is_finite() {
            return Err(IngestError::NotFinite { path: path.to_owned(), at, field, value: v });
        }
        Ok(f)
    };
    let opt = |field, n: &Option<Num>| n.as_ref().map(|n| num(field, n)).transpose();
    let unknown = |field, value: String| IngestError::UnknownCode { path: path.to_owned(), at, field, value };
    let class = match &j.class {
        CodeOrName::Code(c) => classes.class(u32::try_from(*c).unwrap_or(u32::MAX)).ok(),
        CodeOrName::Name(n) => classes.id(n),
    }
    .ok_or_else(|| unknown("class", render(&j.class)))?;
    let action = match &j.action {
        None => None,
        Some(a) => Some(
            match a {
                CodeOrName::Code(c) => Action::from_code(u32::try_from(*c).unwrap_or(u32::MAX)).ok(),
                CodeOrName::Name(n) => Action::ALL.iter().copied().find(|c| c.name() == n),
            }
            .ok_or_else(|| unknown("action", render(a)))?,
        ),
    };
    let [x, y, length, width, heading] = [
        num("x", &j.x)?,
        num("y", &j.y)?,
        num("length", &j.length)?,
        num("width", &j.width)?,
        num("heading", &j.heading)?,
    ];
    let bbox = RotatedBox::new(x, y, length, width, heading).map_err(|e| box_error(path, at, e))?;
    let future = match (&j.future_x, &j.future_y) {
        (None, None) => None,
        (Some(xs), Some(ys)) if xs.len() == ys.len() => Some(
            xs.iter()
                .zip(ys)
                .map(|(x, y)| Ok([num("future_x", x)?, num("future_y", y)?]))
                .collect::<Result<Vec<_>, IngestError>>()?,
        ),
        _ => {
            let problem = "future_x and future_y must both be given with equal lengths".into();
            return Err(IngestError::Invalid { path: path.to_owned(), at, field: "future_x", problem });
        }
    };
    Ok(LabelRow {
        scene_id: j.scene_id,
        log_id: j.log_id,
        batch_id: Some(j.batch_id),
        region: Some(RegionId { row: j.region_row, col: j.region_col }),
        track_id: j.track_id,
        class,
        bbox,
        action,
        speed: opt("speed", &j.speed)?,
        distance: opt("distance", &j.distance)?,
        lidar_points: j.lidar_points,
        future,
    })
}

fn render(v: &CodeOrName) -> String {
    match v {
        CodeOrName::Code(c) => c.to_string(),
        CodeOrName::Name(n) => format!("{n:?}"),
    }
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
