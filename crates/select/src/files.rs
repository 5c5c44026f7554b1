//! Reading projected columns from committed Parquet files in parallel (which files a reader
//! sees is `tessera_store::layout`'s rule). A table is read as one task per
//! (file, row group), run on the rayon pool, each task reading only the projected columns;
//! the tasks' results come back in (file path, row group) order, so what a reader builds from
//! them does not depend on the scheduling.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use arrow_array::{Array, ArrowPrimitiveType, PrimitiveArray, RecordBatch};
use arrow_schema::DataType;
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::{ArrowReaderMetadata, ParquetRecordBatchReaderBuilder};
use rayon::prelude::*;
use tessera_schema::Table;

use tessera_store::TableReadError;

use crate::error::ReadError;

/// What the loader reports while it reads, for a progress bar.
#[derive(Debug, Clone, PartialEq)]
pub enum ProgressEvent {
    /// Reading of a table starts.
    Start {
        /// The table.
        table: &'static str,
        /// Committed files found.
        files: usize,
        /// Rows in them (from the footers).
        rows: u64,
    },
    /// Some rows of a table have been read (sent after every row group).
    Rows {
        /// The table.
        table: &'static str,
        /// Rows read so far.
        done: u64,
        /// All rows of the table.
        total: u64,
    },
    /// The ledger was applied.
    Ledger {
        /// Ledger rows read.
        rows: u64,
        /// Regions of this pool newly excluded.
        excluded: u64,
    },
    /// The strategy starts.
    Selecting {
        /// The strategy.
        strategy: &'static str,
    },
}

/// The progress callback type: called from reader threads, so `Sync`.
pub type Progress<'a> = &'a (dyn Fn(ProgressEvent) + Sync);

/// A progress callback that ignores everything.
pub fn no_progress(_: ProgressEvent) {}

fn io<'p>(action: &'static str, path: &'p Path) -> impl FnOnce(std::io::Error) -> ReadError + 'p {
    move |source| TableReadError::Io { action, path: path.to_owned(), source }.into()
}

/// Whether a file's column type matches the table's (list item names and nullability aside).
fn same_type(found: &DataType, expected: &DataType) -> bool {
    match (found, expected) {
        (DataType::List(a), DataType::List(b)) => a.data_type() == b.data_type(),
        _ => found == expected,
    }
}

/// One committed file opened for reading: its footer and the projection of the columns.
pub(crate) struct OpenFile {
    pub path: PathBuf,
    meta: ArrowReaderMetadata,
    mask: ProjectionMask,
}

/// A unit of parallel reading: one row group of one file.
struct Task {
    file: usize,
    row_group: usize,
    first_row: u64,
}

/// Where a batch came from, for error messages.
pub(crate) struct BatchOrigin<'a> {
    /// The file.
    pub path: &'a Path,
    /// Index of the file among the table's files.
    pub file: usize,
    /// Row index within the file of the batch's first row.
    pub first_row: u64,
}

/// Opens the footers of `files` and checks that each has `columns` with the table's types.
pub(crate) fn open(
    table: Table,
    files: &[PathBuf],
    columns: &[&'static str],
) -> Result<Vec<OpenFile>, ReadError> {
    open_with_optional(table, files, columns, &[])
}

/// [`open`], also projecting each of `optional` that a file has (columns added in a later
/// version of the table; a file of an earlier version lacks them). Their types are checked
/// like the others'.
pub(crate) fn open_with_optional(
    table: Table,
    files: &[PathBuf],
    columns: &[&'static str],
    optional: &[&'static str],
) -> Result<Vec<OpenFile>, ReadError> {
    let schema = table.schema();
    files
        .par_iter()
        .map(|path| {
            let file = File::open(path).map_err(io("opening", path))?;
            let meta = ArrowReaderMetadata::load(&file, Default::default())
                .map_err(|source| TableReadError::Parquet { path: path.clone(), source })?;
            let mut roots = Vec::with_capacity(columns.len() + optional.len());
            let wanted = columns.iter().map(|c| (c, true)).chain(optional.iter().map(|c| (c, false)));
            for (&column, required) in wanted {
                let expected = schema.field_with_name(column).expect("column of the table").data_type();
                let Some((i, field)) = meta.schema().column_with_name(column) else {
                    if required {
                        return Err(ReadError::MissingColumn { path: path.clone(), column });
                    }
                    continue;
                };
                // Version-1 class columns are codes (uint8); `tessera_store::class_of` reads both.
                let v1_class = column == "class" && *field.data_type() == DataType::UInt8;
                if !same_type(field.data_type(), expected) && !v1_class {
                    return Err(ReadError::WrongType {
                        path: path.clone(),
                        column,
                        found: field.data_type().to_string(),
                        expected: expected.to_string(),
                    });
                }
                roots.push(i);
            }
            let mask = ProjectionMask::roots(meta.metadata().file_metadata().schema_descr(), roots);
            Ok(OpenFile { path: path.clone(), meta, mask })
        })
        .collect()
}

/// Total rows of the files, from their footers.
pub(crate) fn total_rows(files: &[OpenFile]) -> u64 {
    files.iter().map(|f| f.meta.metadata().file_metadata().num_rows() as u64).sum()
}

/// Reads every row group of `files` in parallel: `fold` sees each record batch (projected to
/// the opened columns) with its origin and accumulates into one `A` per row group. Results
/// come back in (file, row group) order.
pub(crate) fn scan<A, I, F>(
    table: &'static str,
    files: &[OpenFile],
    progress: Progress<'_>,
    init: I,
    fold: F,
) -> Result<Vec<A>, ReadError>
where
    A: Send,
    I: Fn() -> A + Sync,
    F: Fn(&mut A, &BatchOrigin<'_>, &RecordBatch) -> Result<(), ReadError> + Sync,
{
    let mut tasks = Vec::new();
    for (fi, f) in files.iter().enumerate() {
        let mut first_row = 0u64;
        for (rg, g) in f.meta.metadata().row_groups().iter().enumerate() {
            tasks.push(Task { file: fi, row_group: rg, first_row });
            first_row += g.num_rows() as u64;
        }
    }
    let total = total_rows(files);
    progress(ProgressEvent::Start { table, files: files.len(), rows: total });
    let done = AtomicU64::new(0);
    tasks
        .par_iter()
        .map(|t| {
            let f = &files[t.file];
            let parquet_err = |source| TableReadError::Parquet { path: f.path.clone(), source };
            let file = File::open(&f.path).map_err(io("opening", &f.path))?;
            let reader = ParquetRecordBatchReaderBuilder::new_with_metadata(file, f.meta.clone())
                .with_projection(f.mask.clone())
                .with_row_groups(vec![t.row_group])
                .with_batch_size(64 * 1024)
                .build()
                .map_err(parquet_err)?;
            let mut acc = init();
            let mut row = t.first_row;
            for batch in reader {
                let batch =
                    batch.map_err(|e| TableReadError::Parquet { path: f.path.clone(), source: e.into() })?;
                fold(&mut acc, &BatchOrigin { path: &f.path, file: t.file, first_row: row }, &batch)?;
                row += batch.num_rows() as u64;
                let n = done.fetch_add(batch.num_rows() as u64, Ordering::Relaxed) + batch.num_rows() as u64;
                progress(ProgressEvent::Rows { table, done: n, total });
            }
            Ok(acc)
        })
        .collect()
}

/// A required primitive column of a batch, with no nulls.
pub(crate) fn column<'b, T: ArrowPrimitiveType>(
    batch: &'b RecordBatch,
    origin: &BatchOrigin<'_>,
    name: &'static str,
) -> Result<&'b PrimitiveArray<T>, ReadError> {
    let array = batch
        .column_by_name(name)
        .ok_or_else(|| ReadError::MissingColumn { path: origin.path.to_owned(), column: name })?;
    let typed = array.as_any().downcast_ref::<PrimitiveArray<T>>().ok_or_else(|| ReadError::WrongType {
        path: origin.path.to_owned(),
        column: name,
        found: array.data_type().to_string(),
        expected: T::DATA_TYPE.to_string(),
    })?;
    no_nulls(typed, origin, name)?;
    Ok(typed)
}

/// Errors on the first null of a required column.
pub(crate) fn no_nulls(
    array: &dyn Array,
    origin: &BatchOrigin<'_>,
    name: &'static str,
) -> Result<(), ReadError> {
    if array.null_count() > 0 {
        let i = (0..array.len()).find(|&i| array.is_null(i)).unwrap_or(0);
        return Err(ReadError::Invalid {
            path: origin.path.to_owned(),
            column: name,
            row: origin.first_row + i as u64,
            detail: "null in a required column".into(),
        });
    }
    Ok(())
}

/// Errors on the first non-finite value.
pub(crate) fn finite(
    values: &[f32],
    origin: &BatchOrigin<'_>,
    column: &'static str,
) -> Result<(), ReadError> {
    if values.iter().all(|v| v.is_finite()) {
        return Ok(());
    }
    let i = values.iter().position(|v| !v.is_finite()).unwrap_or(0);
    Err(ReadError::NotFinite {
        path: origin.path.to_owned(),
        column,
        row: origin.first_row + i as u64,
        value: values[i] as f64,
    })
}
