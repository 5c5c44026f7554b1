//! Reading Tessera's tables back: whole files, typed columns, and the one error type every
//! table reader returns.

use std::fs::File;
use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::ArrowPrimitiveType;
use arrow_array::{Array, ArrayRef, GenericListArray, PrimitiveArray, RecordBatch, StringArray};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tessera_core::{Domain, ErrorDomain};

/// Why a file of one of Tessera's tables could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TableReadError {
    /// The file system refused an operation.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done (`"opening"`, `"listing"`…).
        action: &'static str,
        /// The path involved.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The Parquet decoder failed (not Parquet, truncated, an unsupported codec…).
    #[error("reading parquet {path}: {source}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The decoder's error.
        source: parquet::errors::ParquetError,
    },
    /// A column is missing, has the wrong type, or holds a null where none is allowed.
    #[error("{path}: column {column}: {problem}")]
    Column {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// A row's values are invalid (an unknown code, a box of non-positive size, a region
    /// outside its grid, a per-file field that differs from the first row's…).
    #[error("{path}: row {row}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Row index within the file.
        row: u64,
        /// What is wrong.
        problem: String,
    },
    /// A unit of several files is not committed: its commit point is missing (a batch
    /// without its summary is what a killed selection leaves).
    #[error("{path} belongs to a batch that was never committed: {missing} is missing (rerun the selection)")]
    Incomplete {
        /// The file read.
        path: PathBuf,
        /// The unit's commit point.
        missing: PathBuf,
    },
    /// The file has no rows where at least one is required (a batch has no identity without
    /// one).
    #[error("{0}: no rows")]
    Empty(PathBuf),
    /// An object store refused or failed a read.
    #[error(transparent)]
    Remote(#[from] crate::RemoteError),
    /// A location could not be parsed or opened.
    #[error(transparent)]
    Location(#[from] crate::LocationError),
}

impl ErrorDomain for TableReadError {
    fn domain(&self) -> Domain {
        match self {
            TableReadError::Io { .. } => Domain::External,
            TableReadError::Remote(e) => e.domain(),
            _ => Domain::User,
        }
    }
}

/// The reader of the Parquet file at `path`, its footer read.
fn open_parquet(path: &Path) -> Result<ParquetRecordBatchReaderBuilder<File>, TableReadError> {
    let file = File::open(path).map_err(|source| TableReadError::Io {
        action: "opening",
        path: path.to_owned(),
        source,
    })?;
    ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|source| TableReadError::Parquet { path: path.to_owned(), source })
}

/// Every record batch of a Parquet file.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, TableReadError> {
    batches_of(path, open_parquet(path)?)
}

/// Every record batch of a Parquet file held in memory (an object fetched from a store);
/// `name` names it in errors.
pub fn read_parquet_bytes(name: &Path, bytes: bytes::Bytes) -> Result<Vec<RecordBatch>, TableReadError> {
    let builder = ParquetRecordBatchReaderBuilder::try_new(bytes)
        .map_err(|source| TableReadError::Parquet { path: name.to_owned(), source })?;
    batches_of(name, builder)
}

fn batches_of<R: parquet::file::reader::ChunkReader + 'static>(
    path: &Path,
    builder: ParquetRecordBatchReaderBuilder<R>,
) -> Result<Vec<RecordBatch>, TableReadError> {
    let pq = |source| TableReadError::Parquet { path: path.to_owned(), source };
    let reader = builder.with_batch_size(64 * 1024).build().map_err(pq)?;
    // Other writers' string and list layouts (Polars: large_string, large_list) are read as
    // the table types (`narrow`).
    reader.map(|b| b.and_then(crate::narrow::narrow_batch).map_err(|e| pq(e.into()))).collect()
}

/// The value of `key` in the metadata of the Parquet file at `path` — its Arrow schema's
/// metadata, or else the footer's key-value pairs — whether or not the file has rows.
pub fn read_key_value(path: &Path, key: &str) -> Result<Option<String>, TableReadError> {
    let builder = open_parquet(path)?;
    if let Some(value) = builder.schema().metadata().get(key) {
        return Ok(Some(value.clone()));
    }
    let pairs = builder.metadata().file_metadata().key_value_metadata();
    Ok(pairs.into_iter().flatten().rev().find(|kv| kv.key == key).and_then(|kv| kv.value.clone()))
}

/// Typed access to the columns of one record batch of a file, with errors naming the file,
/// the column and the row.
#[derive(Debug, Clone, Copy)]
pub struct Columns<'a> {
    batch: &'a RecordBatch,
    path: &'a Path,
    first_row: u64,
}

impl<'a> Columns<'a> {
    /// The batch of `path` whose first row is row `first_row` of the file.
    pub fn new(batch: &'a RecordBatch, path: &'a Path, first_row: u64) -> Self {
        Self { batch, path, first_row }
    }

    /// The record batch.
    pub fn batch(&self) -> &'a RecordBatch {
        self.batch
    }

    /// Rows of the batch.
    pub fn len(&self) -> usize {
        self.batch.num_rows()
    }

    /// Whether the batch has no rows.
    pub fn is_empty(&self) -> bool {
        self.batch.num_rows() == 0
    }

    /// Row `i` of the batch as a row of the file.
    pub fn row(&self, i: usize) -> u64 {
        self.first_row + i as u64
    }

    /// An error for row `i` of the batch.
    pub fn invalid(&self, i: usize, problem: impl Into<String>) -> TableReadError {
        TableReadError::Invalid { path: self.path.to_owned(), row: self.row(i), problem: problem.into() }
    }

    fn problem(&self, column: &'static str, problem: impl Into<String>) -> TableReadError {
        TableReadError::Column { path: self.path.to_owned(), column, problem: problem.into() }
    }

    fn array(&self, column: &'static str, required: bool) -> Result<&'a ArrayRef, TableReadError> {
        let c = self.batch.column_by_name(column).ok_or_else(|| self.problem(column, "missing"))?;
        if required && c.null_count() > 0 {
            let i = (0..c.len()).find(|&i| c.is_null(i)).unwrap_or(0);
            return Err(self.invalid(i, format!("null in required column {column}")));
        }
        Ok(c)
    }

    fn wrong(&self, column: &'static str, c: &ArrayRef, expected: impl std::fmt::Display) -> TableReadError {
        self.problem(column, format!("type {}, expected {expected}", c.data_type()))
    }

    /// A primitive column with no nulls.
    pub fn prim<T: ArrowPrimitiveType>(
        &self,
        column: &'static str,
    ) -> Result<&'a PrimitiveArray<T>, TableReadError> {
        self.prim_of(column, true)
    }

    /// A primitive column that may hold nulls.
    pub fn opt_prim<T: ArrowPrimitiveType>(
        &self,
        column: &'static str,
    ) -> Result<&'a PrimitiveArray<T>, TableReadError> {
        self.prim_of(column, false)
    }

    fn prim_of<T: ArrowPrimitiveType>(
        &self,
        column: &'static str,
        required: bool,
    ) -> Result<&'a PrimitiveArray<T>, TableReadError> {
        let c = self.array(column, required)?;
        c.as_primitive_opt::<T>().ok_or_else(|| self.wrong(column, c, T::DATA_TYPE))
    }

    /// A UTF-8 column with no nulls.
    pub fn string(&self, column: &'static str) -> Result<&'a StringArray, TableReadError> {
        self.string_of(column, true)
    }

    /// A UTF-8 column that may hold nulls.
    pub fn opt_string(&self, column: &'static str) -> Result<&'a StringArray, TableReadError> {
        self.string_of(column, false)
    }

    /// A UTF-8 column that may hold nulls, or `None` when the file has no such column (a
    /// column added in a later version of the table).
    pub fn string_if_present(&self, column: &'static str) -> Result<Option<&'a StringArray>, TableReadError> {
        match self.batch.column_by_name(column) {
            None => Ok(None),
            Some(_) => self.string_of(column, false).map(Some),
        }
    }

    fn string_of(&self, column: &'static str, required: bool) -> Result<&'a StringArray, TableReadError> {
        let c = self.array(column, required)?;
        c.as_string_opt::<i32>().ok_or_else(|| self.wrong(column, c, "utf8"))
    }

    /// A list column (nulls allowed unless `required`).
    pub fn list(
        &self,
        column: &'static str,
        required: bool,
    ) -> Result<&'a GenericListArray<i32>, TableReadError> {
        let c = self.array(column, required)?;
        c.as_list_opt::<i32>().ok_or_else(|| self.wrong(column, c, "list"))
    }

    /// The values of list item `i` of a list column, as a primitive array.
    pub fn list_values<T: ArrowPrimitiveType>(
        &self,
        list: &GenericListArray<i32>,
        column: &'static str,
        i: usize,
    ) -> Result<PrimitiveArray<T>, TableReadError> {
        let v = list.value(i);
        match v.as_primitive_opt::<T>() {
            Some(p) => Ok(p.clone()),
            None => Err(self
                .problem(column, format!("list items of type {}, expected {}", v.data_type(), T::DATA_TYPE))),
        }
    }
}

/// Reads every batch of `path`, calling `rows` with typed columns; returns what it gathered.
pub fn read_rows<T>(
    path: &Path,
    rows: impl FnMut(&Columns<'_>, &mut Vec<T>) -> Result<(), TableReadError>,
) -> Result<Vec<T>, TableReadError> {
    rows_of(path, read_parquet(path)?, rows)
}

/// [`read_rows`] of record batches already read (from `path`, which names them in errors).
pub fn rows_of<T>(
    path: &Path,
    batches: Vec<RecordBatch>,
    mut rows: impl FnMut(&Columns<'_>, &mut Vec<T>) -> Result<(), TableReadError>,
) -> Result<Vec<T>, TableReadError> {
    let mut out = Vec::new();
    let mut first = 0u64;
    for b in batches {
        rows(&Columns::new(&b, path, first), &mut out)?;
        first += b.num_rows() as u64;
    }
    Ok(out)
}
