//! Every table Tessera reads or writes, as an Arrow schema, with `schemas/` as the one source
//! of truth.
//!
//! # Design
//!
//! The specs in `schemas/tables/*.json` are what analysts, other languages and reviewers read:
//! each field's name, type, nullability, unit and meaning. The Rust schemas in [`tables`] are
//! what the stages compile against, written out field by field so the compiler and
//! `RecordBatch::try_new` check every writer. The two are tied together by [`check_drift`]:
//! the test suite compares every table's Rust schema with its spec and fails on any
//! difference in order, name, type or nullability, or in the version. The specs are embedded
//! at compile time ([`Table::spec_json`]) so the descriptions and units also travel into the
//! Arrow field metadata — and from there into every Parquet file Tessera writes.
//!
//! Versions: each table carries `tessera.schema_version` in its schema metadata; a change
//! to a table bumps the version in both places.

mod spec;
pub mod tables;

pub use spec::{Drift, FieldSpec, SpecError, TableSpec, check_drift, parse_type, type_size};

use std::sync::{Arc, OnceLock};

use arrow_schema::{Schema, SchemaRef};

/// Schema-metadata key holding the table name.
pub const TABLE_KEY: &str = "tessera.table";
/// Schema-metadata key holding the table's schema version.
pub const VERSION_KEY: &str = "tessera.schema_version";

/// The tables of Tessera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Table {
    /// Per-scene totals and provenance (aggregator output).
    Scenes,
    /// Per-region scores (aggregator output).
    Regions,
    /// Per-detection rows with the cells each touches (aggregator output).
    Detections,
    /// Actor labels: ground-truth pools and returned batches.
    Labels,
    /// The append-only record of labeled regions.
    Ledger,
    /// Labeling batches (selector output).
    Batches,
    /// The partial-supervision manifest for a trainer: labeled-region masks per scene.
    Manifest,
    /// The street map of each scene (areas and lines in the ego frame).
    Map,
}

impl Table {
    /// Every table.
    pub const ALL: [Table; 8] = [
        Table::Scenes,
        Table::Regions,
        Table::Detections,
        Table::Labels,
        Table::Ledger,
        Table::Batches,
        Table::Manifest,
        Table::Map,
    ];

    /// The table name, as in `schemas/tables/<name>.json`.
    pub fn name(self) -> &'static str {
        match self {
            Table::Scenes => "scenes",
            Table::Regions => "regions",
            Table::Detections => "detections",
            Table::Labels => "labels",
            Table::Ledger => "ledger",
            Table::Batches => "batches",
            Table::Manifest => "manifest",
            Table::Map => "map",
        }
    }

    /// The table with this name.
    pub fn from_name(name: &str) -> Option<Table> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The schema version the Rust side writes. `scenes`, `batches` and `manifest` are at 2
    /// (the scene key; `scenes` also the content hash): their readers read version-1 files,
    /// whose rows have no key. `regions`, `detections` and `labels` are at 2 (the class
    /// vocabulary: classes by name, per-class entropies as one list): their readers read
    /// version-1 files, whose classes are codes of the default three. `ledger` and `map` are
    /// at 1.
    pub fn version(self) -> u32 {
        match self {
            Table::Ledger | Table::Map => 1,
            _ => 2,
        }
    }

    /// The embedded text of `schemas/tables/<name>.json`.
    pub fn spec_json(self) -> &'static str {
        match self {
            Table::Scenes => include_str!("../../../schemas/tables/scenes.json"),
            Table::Regions => include_str!("../../../schemas/tables/regions.json"),
            Table::Detections => include_str!("../../../schemas/tables/detections.json"),
            Table::Labels => include_str!("../../../schemas/tables/labels.json"),
            Table::Ledger => include_str!("../../../schemas/tables/ledger.json"),
            Table::Batches => include_str!("../../../schemas/tables/batches.json"),
            Table::Manifest => include_str!("../../../schemas/tables/manifest.json"),
            Table::Map => include_str!("../../../schemas/tables/map.json"),
        }
    }

    /// The parsed spec.
    pub fn spec(self) -> &'static TableSpec {
        static SPECS: OnceLock<Vec<TableSpec>> = OnceLock::new();
        let specs = SPECS.get_or_init(|| {
            Self::ALL
                .iter()
                .map(|t| TableSpec::parse(t.spec_json()).expect("embedded spec parses (checked by tests)"))
                .collect()
        });
        &specs[self as usize]
    }

    /// The Arrow schema, with table name and version in the schema metadata and each field's
    /// description and unit in its field metadata.
    pub fn schema(self) -> SchemaRef {
        static SCHEMAS: OnceLock<Vec<SchemaRef>> = OnceLock::new();
        let schemas = SCHEMAS.get_or_init(|| Self::ALL.iter().map(|t| Arc::new(t.build())).collect());
        schemas[self as usize].clone()
    }

    fn build(self) -> Schema {
        let fields = tables::fields(self);
        let spec = self.spec();
        let fields = fields.into_iter().map(|f| match spec.field(f.name()) {
            Some(s) => f.with_metadata(s.arrow_metadata()),
            None => f,
        });
        let metadata = [
            (TABLE_KEY.to_owned(), self.name().to_owned()),
            (VERSION_KEY.to_owned(), self.version().to_string()),
        ];
        let metadata: std::collections::BTreeMap<String, String> = metadata.into_iter().collect();
        Schema::new(fields.collect::<Vec<_>>()).with_metadata(metadata)
    }
}

/// The embedded text of `schemas/prediction-message.json`: the shared-memory message layout.
pub const PREDICTION_MESSAGE_SPEC: &str = include_str!("../../../schemas/prediction-message.json");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rust_schemas_match_the_specs() {
        for t in Table::ALL {
            let drift = check_drift(t.spec(), &t.schema());
            assert!(
                drift.is_empty(),
                "{} drifted from schemas/tables/{}.json: {drift:#?}",
                t.name(),
                t.name()
            );
            assert_eq!(t.spec().version, t.version(), "{} version", t.name());
            assert_eq!(t.spec().name, t.name());
        }
    }

    #[test]
    fn metadata_carries_version_descriptions_and_units() {
        let s = Table::Regions.schema();
        assert_eq!(s.metadata()[VERSION_KEY], "2");
        assert_eq!(s.metadata()[TABLE_KEY], "regions");
        let f = s.field_with_name("det_entropy").unwrap();
        assert_eq!(f.metadata()["unit"], "nat");
        assert!(f.metadata()["description"].contains("anchors"));
    }

    #[test]
    fn names_round_trip() {
        for t in Table::ALL {
            assert_eq!(Table::from_name(t.name()), Some(t));
        }
        assert_eq!(Table::from_name("nope"), None);
    }

    #[test]
    fn prediction_message_spec_is_consistent() {
        let v: serde_json::Value = serde_json::from_str(PREDICTION_MESSAGE_SPEC).unwrap();
        let header = &v["header"];
        let mut offset = 0u64;
        for f in header["fields"].as_array().unwrap() {
            assert_eq!(f["offset"].as_u64().unwrap(), offset, "{}", f["name"]);
            offset += spec::type_size(f["type"].as_str().unwrap()).unwrap();
        }
        assert_eq!(offset, header["size"].as_u64().unwrap());
        let det = &v["detection_record"];
        let mut offset = 0u64;
        for f in det["fields"].as_array().unwrap() {
            assert_eq!(f["offset"].as_u64().unwrap(), offset, "{}", f["name"]);
            offset += spec::type_size(f["type"].as_str().unwrap()).unwrap_or(0);
        }
        assert_eq!(offset, det["fixed_size"].as_u64().unwrap());
    }
}
