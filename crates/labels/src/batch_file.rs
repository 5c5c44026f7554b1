//! Reading a batch back from its Parquet file (`<batch_id>.parquet`, `batches` table, as
//! the selector writes it), so labels can be ingested by a separate process.

use std::path::{Path, PathBuf};

use arrow_array::Array;
use arrow_array::cast::AsArray;
use arrow_array::types::{
    Float32Type, Float64Type, TimestampMicrosecondType, UInt16Type, UInt32Type, UInt64Type,
};
use tessera_core::geometry::GridShape;
use tessera_core::{Domain, ErrorDomain};
use tessera_select::{Batch, BatchRow};

use crate::files::{self, FileError};

/// Why a batch file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum BatchReadError {
    /// The file could not be read.
    #[error(transparent)]
    File(#[from] FileError),
    /// A column is missing, has the wrong type or holds a null.
    #[error("batch {path}: column {column}: {problem}")]
    Column {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// Rows disagree on a per-batch field (batch id, iteration, strategy, model, grid).
    #[error("batch {path}: row {row}: {column} differs from the first row's")]
    Mixed {
        /// The file.
        path: PathBuf,
        /// Row.
        row: usize,
        /// The column.
        column: &'static str,
    },
    /// The file has no rows, so no batch identity.
    #[error("batch {0}: no rows")]
    Empty(PathBuf),
}

impl ErrorDomain for BatchReadError {
    fn domain(&self) -> Domain {
        match self {
            BatchReadError::File(e) => e.domain(),
            _ => Domain::User,
        }
    }
}

/// Reads a `batches` Parquet file.
pub fn read_batch(path: &Path) -> Result<Batch, BatchReadError> {
    let mut out: Option<Batch> = None;
    let mut row = 0usize;
    for b in files::read_parquet(path)? {
        let col = |column: &'static str| {
            let problem =
                |p: &str| BatchReadError::Column { path: path.to_owned(), column, problem: p.into() };
            let c = b.column_by_name(column).ok_or_else(|| problem("missing"))?;
            if c.null_count() > 0 {
                return Err(problem("null in a required column"));
            }
            Ok((c.clone(), problem("wrong type")))
        };
        macro_rules! prim {
            ($n:literal, $t:ty) => {{
                let (c, wrong) = col($n)?;
                c.as_primitive_opt::<$t>().ok_or(wrong)?.clone()
            }};
        }
        macro_rules! string {
            ($n:literal) => {{
                let (c, wrong) = col($n)?;
                c.as_string_opt::<i32>().ok_or(wrong)?.clone()
            }};
        }
        let (id, it, strat, model) = (
            string!("batch_id"),
            prim!("iteration", UInt32Type),
            string!("strategy"),
            string!("model_version"),
        );
        let (scene, log, ts) = (
            prim!("scene_id", UInt64Type),
            prim!("log_id", UInt64Type),
            prim!("timestamp", TimestampMicrosecondType),
        );
        let (gr, gc, rr, rc) = (
            prim!("grid_rows", UInt16Type),
            prim!("grid_cols", UInt16Type),
            prim!("region_row", UInt16Type),
            prim!("region_col", UInt16Type),
        );
        let bounds = [
            prim!("x_min", Float32Type),
            prim!("x_max", Float32Type),
            prim!("y_min", Float32Type),
            prim!("y_max", Float32Type),
        ];
        let (est, score) = (prim!("est_cost", Float64Type), prim!("score", Float64Type));
        for i in 0..b.num_rows() {
            let batch = match &mut out {
                Some(batch) => batch,
                None => {
                    let grid = GridShape::new(gr.value(i) as u64, gc.value(i) as u64).map_err(|e| {
                        BatchReadError::Column {
                            path: path.to_owned(),
                            column: "grid_rows",
                            problem: e.to_string(),
                        }
                    })?;
                    out.insert(Batch {
                        batch_id: id.value(i).to_owned(),
                        iteration: it.value(i),
                        strategy: strat.value(i).to_owned(),
                        model_version: model.value(i).to_owned(),
                        grid,
                        rows: Vec::new(),
                    })
                }
            };
            let mixed = |column| BatchReadError::Mixed { path: path.to_owned(), row, column };
            let checks = [
                ("batch_id", id.value(i) == batch.batch_id),
                ("iteration", it.value(i) == batch.iteration),
                ("strategy", strat.value(i) == batch.strategy),
                ("model_version", model.value(i) == batch.model_version),
                ("grid_rows", gr.value(i) == batch.grid.rows()),
                ("grid_cols", gc.value(i) == batch.grid.cols()),
            ];
            if let Some((column, _)) = checks.iter().find(|(_, ok)| !ok) {
                return Err(mixed(*column));
            }
            batch.rows.push(BatchRow {
                scene_id: scene.value(i),
                log_id: log.value(i),
                timestamp: ts.value(i),
                region_row: rr.value(i),
                region_col: rc.value(i),
                x_min: bounds[0].value(i),
                x_max: bounds[1].value(i),
                y_min: bounds[2].value(i),
                y_max: bounds[3].value(i),
                est_cost: est.value(i),
                score: score.value(i),
            });
            row += 1;
        }
    }
    out.ok_or_else(|| BatchReadError::Empty(path.to_owned()))
}
