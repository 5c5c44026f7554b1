// PyO3 + pyo3-arrow probe extension (scratch crate; not part of the workspace). Build: maturin build --release
// Cargo.toml: [lib] crate-type = ["cdylib"]; [dependencies] pyo3 = { version = "0.30", features = ["extension-module", "abi3-py311"] }, pyo3-arrow = { version = "0.21", default-features = false }, arrow-array = "60.2", arrow-schema = "60.2"
//! Probe: a per-scene stage in Rust, called from PySpark's mapInArrow / applyInArrow through the
//! Arrow C data interface (pyo3-arrow). Input: rows of (scene_id int64, est_cost float64,
//! det_entropy float64); output: one row per scene (scene_id, regions, cost, entropy).
use std::collections::BTreeMap;
use std::sync::Arc;

use arrow_array::{Array, Float64Array, Int64Array, RecordBatch, UInt32Array};
use arrow_schema::{DataType, Field, Schema};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3_arrow::PyRecordBatch;

#[pyfunction]
fn per_scene(py: Python<'_>, batch: PyRecordBatch) -> PyResult<Bound<'_, PyAny>> {
    let b = batch.into_inner();
    let col = |name: &str| {
        b.column_by_name(name).ok_or_else(|| PyValueError::new_err(format!("missing column {name}")))
    };
    let ids = col("scene_id")?.as_any().downcast_ref::<Int64Array>().ok_or_else(|| PyValueError::new_err("scene_id: want int64"))?.clone();
    let cost = col("est_cost")?.as_any().downcast_ref::<Float64Array>().ok_or_else(|| PyValueError::new_err("est_cost: want float64"))?.clone();
    let ent = col("det_entropy")?.as_any().downcast_ref::<Float64Array>().ok_or_else(|| PyValueError::new_err("det_entropy: want float64"))?.clone();
    let mut acc: BTreeMap<i64, (u32, f64, f64)> = BTreeMap::new();
    for i in 0..ids.len() {
        let e = acc.entry(ids.value(i)).or_default();
        e.0 += 1;
        e.1 += cost.value(i);
        e.2 += ent.value(i);
    }
    let schema = Arc::new(Schema::new(vec![
        Field::new("scene_id", DataType::Int64, false),
        Field::new("regions", DataType::UInt32, false),
        Field::new("cost", DataType::Float64, false),
        Field::new("entropy", DataType::Float64, false),
    ]));
    let out = RecordBatch::try_new(schema, vec![
        Arc::new(Int64Array::from_iter_values(acc.keys().copied())),
        Arc::new(UInt32Array::from_iter_values(acc.values().map(|v| v.0))),
        Arc::new(Float64Array::from_iter_values(acc.values().map(|v| v.1))),
        Arc::new(Float64Array::from_iter_values(acc.values().map(|v| v.2))),
    ]).map_err(|e| PyValueError::new_err(e.to_string()))?;
    PyRecordBatch::new(out).into_pyarrow(py)
}

#[pymodule]
fn tessera_spark_probe(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(per_scene, m)?)
}
