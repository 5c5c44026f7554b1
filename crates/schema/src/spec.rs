//! The machine-readable table specs of `schemas/tables/` and the drift check against the
//! Rust schemas.

use std::collections::BTreeMap;
use std::sync::Arc;

use arrow_schema::{DataType, Field, Schema, TimeUnit};
use serde::Deserialize;
use tessera_core::{Domain, ErrorDomain};

/// One table's spec, as in `schemas/tables/<name>.json`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableSpec {
    /// Table name.
    pub name: String,
    /// Schema version.
    pub version: u32,
    /// What a row is.
    pub description: String,
    /// Which commands write it.
    pub written_by: String,
    /// Hive partition keys of the dataset directory (not columns of the files).
    #[serde(default)]
    pub partitioning: Vec<String>,
    /// The columns, in order.
    pub fields: Vec<FieldSpec>,
}

/// One column's spec.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldSpec {
    /// Column name.
    pub name: String,
    /// Type, in the small grammar of [`parse_type`].
    #[serde(rename = "type")]
    pub ty: String,
    /// Whether nulls may appear.
    pub nullable: bool,
    /// Unit of the values, if they have one.
    pub unit: Option<String>,
    /// What the column holds.
    pub description: String,
    /// For integer codes: the name of each code, in code order.
    #[serde(default, rename = "enum")]
    pub codes: Option<Vec<String>>,
}

/// Why a spec could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The JSON does not parse or does not have the spec's shape.
    #[error("table spec is not valid: {0}")]
    Json(#[from] serde_json::Error),
    /// A field's type string is outside the grammar.
    #[error("field {field:?} has unknown type {ty:?}")]
    UnknownType {
        /// The field.
        field: String,
        /// The type string.
        ty: String,
    },
}

impl ErrorDomain for SpecError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

impl TableSpec {
    /// Parses a spec and checks every type string.
    pub fn parse(json: &str) -> Result<Self, SpecError> {
        let spec: TableSpec = serde_json::from_str(json)?;
        for f in &spec.fields {
            parse_type(&f.ty)
                .ok_or_else(|| SpecError::UnknownType { field: f.name.clone(), ty: f.ty.clone() })?;
        }
        Ok(spec)
    }

    /// The field with this name.
    pub fn field(&self, name: &str) -> Option<&FieldSpec> {
        self.fields.iter().find(|f| f.name == name)
    }

    /// The spec as a Markdown section: description, writer, partitioning, one row per field.
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "## {} (version {})\n\n{}\n\nWritten by: {}.\n",
            self.name, self.version, self.description, self.written_by
        );
        if !self.partitioning.is_empty() {
            out += &format!("Partitioned (hive-style directories) by: {}.\n", self.partitioning.join(", "));
        }
        out += "\n| column | type | null | unit | description |\n|---|---|---|---|---|\n";
        for f in &self.fields {
            let mut description = f.description.clone();
            if let Some(codes) = &f.codes {
                let named: Vec<String> =
                    codes.iter().enumerate().map(|(i, c)| format!("{i} = {c}")).collect();
                description += &format!(" Codes: {}.", named.join(", "));
            }
            let null = if f.nullable { "yes" } else { "no" };
            let unit = f.unit.as_deref().unwrap_or("");
            out += &format!("| `{}` | {} | {null} | {unit} | {description} |\n", f.name, f.ty);
        }
        out
    }
}

impl FieldSpec {
    /// The metadata attached to the Arrow field: `description`, `unit`, `enum`.
    pub fn arrow_metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::from([("description".to_owned(), self.description.clone())]);
        if let Some(u) = &self.unit {
            m.insert("unit".to_owned(), u.clone());
        }
        if let Some(codes) = &self.codes {
            m.insert("enum".to_owned(), codes.join(","));
        }
        m
    }
}

/// The Arrow type of a spec type string: `bool`, `int8`…`int64`, `uint8`…`uint64`,
/// `float32`, `float64`, `utf8`, `timestamp[us,UTC]`, `list<T>` (items not null).
pub fn parse_type(ty: &str) -> Option<DataType> {
    if let Some(inner) = ty.strip_prefix("list<").and_then(|r| r.strip_suffix('>')) {
        return Some(DataType::List(Arc::new(Field::new_list_field(parse_type(inner)?, false))));
    }
    Some(match ty {
        "bool" => DataType::Boolean,
        "int8" => DataType::Int8,
        "int16" => DataType::Int16,
        "int32" => DataType::Int32,
        "int64" => DataType::Int64,
        "uint8" => DataType::UInt8,
        "uint16" => DataType::UInt16,
        "uint32" => DataType::UInt32,
        "uint64" => DataType::UInt64,
        "float32" => DataType::Float32,
        "float64" => DataType::Float64,
        "utf8" => DataType::Utf8,
        "timestamp[us,UTC]" => DataType::Timestamp(TimeUnit::Microsecond, Some("UTC".into())),
        _ => return None,
    })
}

/// Byte size of a fixed-size type of the message layout (`uint32`, `float32`, `uint8[32]`…).
pub fn type_size(ty: &str) -> Option<u64> {
    if let Some((elem, n)) = ty.strip_suffix(']').and_then(|t| t.split_once('[')) {
        return Some(type_size(elem)? * n.parse::<u64>().ok()?);
    }
    Some(match ty {
        "uint8" | "int8" => 1,
        "uint16" | "int16" => 2,
        "uint32" | "int32" | "float32" => 4,
        "uint64" | "int64" | "float64" => 8,
        _ => return None,
    })
}

/// A difference between a spec and a Rust schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Drift {
    /// The spec has a column the schema lacks (or vice versa), or they are in another order.
    Columns {
        /// Column names in the spec.
        spec: Vec<String>,
        /// Column names in the Rust schema.
        rust: Vec<String>,
    },
    /// A column's type differs.
    Type {
        /// Column.
        field: String,
        /// The spec's type string.
        spec: String,
        /// The Rust type.
        rust: String,
    },
    /// A column's nullability differs.
    Nullability {
        /// Column.
        field: String,
        /// The spec's nullability.
        spec: bool,
    },
    /// The versions differ.
    Version {
        /// The spec's version.
        spec: u32,
        /// The schema metadata's version (`None` when missing).
        rust: Option<String>,
    },
}

/// Every difference between a spec and an Arrow schema (empty when they agree).
pub fn check_drift(spec: &TableSpec, schema: &Schema) -> Vec<Drift> {
    let mut drift = Vec::new();
    let rust_version = schema.metadata().get(crate::VERSION_KEY).cloned();
    if rust_version.as_deref() != Some(spec.version.to_string().as_str()) {
        drift.push(Drift::Version { spec: spec.version, rust: rust_version });
    }
    let spec_names: Vec<String> = spec.fields.iter().map(|f| f.name.clone()).collect();
    let rust_names: Vec<String> = schema.fields().iter().map(|f| f.name().clone()).collect();
    if spec_names != rust_names {
        drift.push(Drift::Columns { spec: spec_names, rust: rust_names });
        return drift;
    }
    for (s, r) in spec.fields.iter().zip(schema.fields()) {
        if parse_type(&s.ty).as_ref() != Some(r.data_type()) {
            drift.push(Drift::Type {
                field: s.name.clone(),
                spec: s.ty.clone(),
                rust: r.data_type().to_string(),
            });
        }
        if s.nullable != r.is_nullable() {
            drift.push(Drift::Nullability { field: s.name.clone(), spec: s.nullable });
        }
    }
    drift
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Table;

    fn mutated(table: Table, edit: impl FnOnce(&mut serde_json::Value)) -> TableSpec {
        let mut v: serde_json::Value = serde_json::from_str(table.spec_json()).unwrap();
        edit(&mut v);
        TableSpec::parse(&v.to_string()).unwrap()
    }

    #[test]
    fn drift_is_found_when_a_type_changes_on_the_spec_side() {
        let spec = mutated(Table::Regions, |v| v["fields"][4]["type"] = "float64".into());
        let drift = check_drift(&spec, &Table::Regions.schema());
        assert!(matches!(&drift[..], [Drift::Type { field, .. }] if field == "det_entropy"), "{drift:?}");
    }

    #[test]
    fn drift_is_found_when_a_field_changes_on_the_rust_side() {
        let schema = Table::Detections.schema();
        let mut fields: Vec<Field> = schema.fields().iter().map(|f| f.as_ref().clone()).collect();
        fields[3] = fields[3].clone().with_nullable(true);
        let changed = Schema::new(fields.clone()).with_metadata(schema.metadata().clone());
        let drift = check_drift(Table::Detections.spec(), &changed);
        assert!(
            matches!(&drift[..], [Drift::Nullability { field, spec: false }] if field == "class"),
            "{drift:?}"
        );
        fields.swap(0, 1);
        let reordered = Schema::new(fields).with_metadata(schema.metadata().clone());
        assert!(matches!(&check_drift(Table::Detections.spec(), &reordered)[..], [Drift::Columns { .. }]));
    }

    #[test]
    fn drift_is_found_when_a_column_is_added_or_the_version_bumped() {
        let spec = mutated(Table::Ledger, |v| {
            v["fields"].as_array_mut().unwrap().push(serde_json::json!({
                "name": "extra", "type": "uint8", "nullable": false, "unit": null, "description": "x"}));
        });
        assert!(matches!(&check_drift(&spec, &Table::Ledger.schema())[..], [Drift::Columns { .. }]));
        let spec = mutated(Table::Ledger, |v| v["version"] = 2.into());
        assert!(matches!(&check_drift(&spec, &Table::Ledger.schema())[..], [Drift::Version { spec: 2, .. }]));
    }

    #[test]
    fn unknown_types_and_fields_are_refused() {
        let mut v: serde_json::Value = serde_json::from_str(Table::Scenes.spec_json()).unwrap();
        v["fields"][0]["type"] = "uint128".into();
        assert!(matches!(TableSpec::parse(&v.to_string()), Err(SpecError::UnknownType { .. })));
        let mut v: serde_json::Value = serde_json::from_str(Table::Scenes.spec_json()).unwrap();
        v["fields"][0]["colour"] = "red".into();
        assert!(matches!(TableSpec::parse(&v.to_string()), Err(SpecError::Json(_))));
    }

    #[test]
    fn type_grammar() {
        assert_eq!(parse_type("uint16"), Some(DataType::UInt16));
        assert!(
            matches!(parse_type("list<uint32>"), Some(DataType::List(f)) if f.data_type() == &DataType::UInt32)
        );
        assert_eq!(parse_type("list<nope>"), None);
        assert_eq!(type_size("uint8[32]"), Some(32));
        assert_eq!(type_size("float32[K]"), None);
    }
}
