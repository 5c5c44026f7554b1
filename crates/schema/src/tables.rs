//! The Rust side of every table: column by column, in order.
//!
//! Writers build their arrays in exactly this order; `check_drift` keeps this file and
//! `schemas/tables/*.json` identical in names, types and nullability.

use std::sync::Arc;

use arrow_schema::{DataType, Field, TimeUnit};

use crate::Table;

fn req(name: &str, ty: DataType) -> Field {
    Field::new(name, ty, false)
}

fn opt(name: &str, ty: DataType) -> Field {
    Field::new(name, ty, true)
}

/// `timestamp[us, UTC]`.
pub fn timestamp_type() -> DataType {
    DataType::Timestamp(TimeUnit::Microsecond, Some("UTC".into()))
}

/// `list<T>` with non-null items.
pub fn list_type(item: DataType) -> DataType {
    DataType::List(Arc::new(Field::new_list_field(item, false)))
}

fn scene_key() -> Vec<Field> {
    vec![req("scene_id", DataType::UInt64), req("model_version", DataType::Utf8)]
}

fn grid() -> Vec<Field> {
    vec![req("grid_rows", DataType::UInt16), req("grid_cols", DataType::UInt16)]
}

fn region() -> Vec<Field> {
    vec![req("region_row", DataType::UInt16), req("region_col", DataType::UInt16)]
}

fn rotated_box() -> Vec<Field> {
    ["x", "y", "length", "width", "heading"].iter().map(|n| req(n, DataType::Float32)).collect()
}

fn cat(parts: Vec<Vec<Field>>) -> Vec<Field> {
    parts.into_iter().flatten().collect()
}

/// The columns of a table.
pub fn fields(table: Table) -> Vec<Field> {
    use DataType::*;
    match table {
        Table::Scenes => cat(vec![
            scene_key(),
            vec![
                req("log_id", UInt64),
                req("timestamp", timestamp_type()),
                req("worker_id", UInt32),
                req("sequence", UInt64),
            ],
            grid(),
            ["extent_x_min", "extent_x_max", "extent_y_min", "extent_y_max"]
                .iter()
                .map(|n| req(n, Float32))
                .collect(),
            vec![
                req("anchor_rows", UInt16),
                req("anchor_cols", UInt16),
                req("num_detections", UInt32),
                req("det_entropy", Float64),
                req("pred_entropy", Float64),
                req("predicted_loss", Float64),
                req("est_cost", Float64),
                req("embedding", list_type(Float32)),
                opt("scene_key", Utf8),
                req("content_hash", UInt64),
            ],
        ]),
        Table::Regions => cat(vec![
            scene_key(),
            region(),
            vec![
                req("det_entropy", Float32),
                req("det_entropy_by_class", list_type(Float32)),
                req("pred_entropy", Float32),
                req("est_actors", UInt32),
                req("est_cost", Float32),
                req("predicted_loss", Float32),
            ],
        ]),
        Table::Detections => cat(vec![
            scene_key(),
            vec![req("det_id", UInt32), req("class", Utf8), req("score", Float32)],
            rotated_box(),
            vec![
                req("pred_entropy", Float32),
                req("predicted_loss", Float32),
                opt("centre_row", UInt16),
                opt("centre_col", UInt16),
                req("cells", list_type(UInt32)),
            ],
        ]),
        Table::Labels => cat(vec![
            vec![
                req("scene_id", UInt64),
                opt("log_id", UInt64),
                opt("batch_id", Utf8),
                opt("region_row", UInt16),
                opt("region_col", UInt16),
                req("track_id", UInt64),
                req("class", Utf8),
            ],
            rotated_box(),
            vec![
                opt("action", UInt8),
                opt("speed", Float32),
                opt("distance", Float32),
                opt("lidar_points", UInt32),
                opt("future_x", list_type(Float32)),
                opt("future_y", list_type(Float32)),
            ],
        ]),
        Table::Ledger => cat(vec![
            vec![req("iteration", UInt32), req("batch_id", Utf8), req("strategy", Utf8)],
            scene_key(),
            grid(),
            region(),
            vec![req("est_cost", Float64), opt("true_cost", Float64), req("recorded_at", timestamp_type())],
        ]),
        Table::Batches => cat(vec![
            vec![
                req("batch_id", Utf8),
                req("iteration", UInt32),
                req("strategy", Utf8),
                req("scene_id", UInt64),
                req("log_id", UInt64),
                req("timestamp", timestamp_type()),
                req("model_version", Utf8),
            ],
            grid(),
            region(),
            ["x_min", "x_max", "y_min", "y_max"].iter().map(|n| req(n, Float32)).collect(),
            vec![req("est_cost", Float64), req("score", Float64), opt("scene_key", Utf8)],
        ]),
        Table::Manifest => cat(vec![
            vec![req("scene_id", UInt64), req("last_iteration", UInt32)],
            grid(),
            ["extent_x_min", "extent_x_max", "extent_y_min", "extent_y_max"]
                .iter()
                .map(|n| req(n, Float32))
                .collect(),
            vec![
                req("region_mask", list_type(UInt8)),
                req("labeled_regions", UInt32),
                req("anchor_rows", UInt16),
                req("anchor_cols", UInt16),
                req("anchor_row_cell", list_type(UInt16)),
                req("anchor_col_cell", list_type(UInt16)),
                req("track_ids", list_type(UInt64)),
                req("batch_ids", list_type(Utf8)),
                opt("scene_key", Utf8),
            ],
        ]),
        Table::Map => vec![
            req("scene_id", UInt64),
            req("kind", Utf8),
            req("closed", Boolean),
            req("x", list_type(Float32)),
            req("y", list_type(Float32)),
        ],
    }
}
