//! `tessera schema`: every spec in `schemas/` is printed with every field, and the JSON
//! format is byte-identical to the file (the binary embeds the one source of truth).

use crate::util::{run, table_spec_path};

const TABLES: [&str; 8] =
    ["scenes", "regions", "detections", "labels", "ledger", "batches", "manifest", "map"];

#[test]
fn markdown_lists_every_field_of_every_table() {
    for table in TABLES {
        let out = run(&["schema", table]);
        assert!(out.status.success(), "{table}: {}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).unwrap();
        let spec: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(table_spec_path(table)).unwrap()).unwrap();
        for f in spec["fields"].as_array().unwrap() {
            let row = format!("| `{}` | {} |", f["name"].as_str().unwrap(), f["type"].as_str().unwrap());
            assert!(text.contains(&row), "{table}: missing {row}");
        }
    }
}

#[test]
fn json_format_is_the_file_itself() {
    for table in TABLES {
        let out = run(&["schema", table, "--format", "json"]);
        assert!(out.status.success());
        let file = std::fs::read_to_string(table_spec_path(table)).unwrap();
        assert_eq!(String::from_utf8(out.stdout).unwrap().trim_end(), file.trim_end(), "{table}");
    }
}

#[test]
fn unknown_table_is_a_clear_error() {
    let out = run(&["schema", "region"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("unknown table \"region\"") && err.contains("regions"), "{err}");
}
