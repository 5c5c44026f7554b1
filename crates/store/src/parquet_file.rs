//! One Parquet file of a table, written under its in-progress name and committed atomically
//! ([`AtomicFile`]).

use std::collections::HashMap;
use std::path::PathBuf;

use arrow_array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;
use tessera_core::{Domain, ErrorDomain};
use tessera_schema::Table;

use crate::atomic::{AtomicFile, CommittedFile, StagedFile};

/// Why a file could not be written or committed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The file system refused an operation.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done (`"creating"`, `"renaming"`…).
        action: &'static str,
        /// The path involved.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The Parquet encoder failed.
    #[error("writing parquet {path}: {source}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The encoder's error.
        source: parquet::errors::ParquetError,
    },
    /// A batch's schema is not the table's schema (a bug in a builder).
    #[error("batch for table {table} does not match its schema: {detail}")]
    SchemaMismatch {
        /// The table.
        table: &'static str,
        /// What differs.
        detail: String,
    },
    /// The destination already exists: committed files are never overwritten.
    #[error("{0} already exists; committed files are never overwritten")]
    Exists(PathBuf),
    /// Arrow refused to build a batch (a bug in a builder).
    #[error("building a {table} batch: {source}")]
    Arrow {
        /// The table.
        table: &'static str,
        /// Arrow's error.
        source: arrow_schema::ArrowError,
    },
    /// An object store refused or failed a write.
    #[error(transparent)]
    Remote(#[from] crate::RemoteError),
    /// A file of a unit is there, with other contents, and the unit's commit point is not: a
    /// writer still at work, or a killed one with other inputs (object stores have no lease
    /// to tell which).
    #[error(
        "{0} exists without its batch's summary: another selection is writing this batch, or one with other inputs was killed; if none is running, delete the batch's objects and rerun"
    )]
    Uncommitted(PathBuf),
}

impl ErrorDomain for StoreError {
    fn domain(&self) -> Domain {
        match self {
            StoreError::Io { .. } | StoreError::Parquet { .. } | StoreError::Exists(_) => Domain::External,
            StoreError::SchemaMismatch { .. } | StoreError::Arrow { .. } => Domain::Internal,
            StoreError::Remote(e) => e.domain(),
            StoreError::Uncommitted(_) => Domain::External,
        }
    }
}

/// Encoding options.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriteOptions {
    /// Rows per row group (the unit of parallel reads and of statistics-based pruning).
    pub row_group_rows: usize,
    /// zstd level (1 is fast and already compresses score tables well).
    pub zstd_level: i32,
}

impl Default for WriteOptions {
    fn default() -> Self {
        Self { row_group_rows: 256 * 1024, zstd_level: 1 }
    }
}

/// How every Parquet file of `table` is encoded.
fn writer_properties(
    table: Table,
    options: WriteOptions,
) -> Result<WriterProperties, parquet::errors::ParquetError> {
    let zstd = ZstdLevel::try_new(options.zstd_level)?;
    // Dictionary encoding pays off for the repetitive string columns (model version,
    // strategy, batch id) and is wasted work on scores and coordinates: the aggregator's
    // profile showed 13 % of its time in the dictionary encoder of float columns.
    let mut props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(zstd))
        .set_statistics_enabled(EnabledStatistics::Page)
        .set_max_row_group_row_count(Some(options.row_group_rows.max(1)))
        .set_created_by(format!("tessera {}", env!("CARGO_PKG_VERSION")))
        .set_dictionary_enabled(false);
    for field in table.schema().fields() {
        if field.data_type() == &arrow_schema::DataType::Utf8 {
            props = props.set_column_dictionary_enabled(ColumnPath::from(field.name().as_str()), true);
        }
    }
    Ok(props.build())
}

/// The bytes of a Parquet file of `table` holding `batches` in order, encoded exactly as a
/// [`ParquetFile`] writing them would (for an object store, where the upload is the
/// commit); `name` names the file in errors.
pub fn parquet_bytes(table: Table, batches: &[RecordBatch], name: &str) -> Result<Vec<u8>, StoreError> {
    let fail = |source| StoreError::Parquet { path: PathBuf::from(name), source };
    let props = writer_properties(table, WriteOptions::default()).map_err(fail)?;
    let mut w = ArrowWriter::try_new(Vec::new(), table.schema(), Some(props)).map_err(fail)?;
    for batch in batches {
        if batch.schema().fields() != table.schema().fields() {
            return Err(StoreError::SchemaMismatch { table: table.name(), detail: "columns differ".into() });
        }
        w.write(batch).map_err(fail)?;
    }
    w.into_inner().map_err(fail)
}

/// A Parquet file of one table, being written under a hidden name.
pub struct ParquetFile {
    table: Table,
    dest: PathBuf,
    writer: ArrowWriter<AtomicFile>,
    rows: u64,
}

impl std::fmt::Debug for ParquetFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParquetFile")
            .field("table", &self.table)
            .field("dest", &self.dest)
            .field("rows", &self.rows)
            .finish()
    }
}

impl ParquetFile {
    /// Starts `dest` (its directory is created if needed). Fails if `dest` exists.
    pub fn create(table: Table, dest: impl Into<PathBuf>, options: WriteOptions) -> Result<Self, StoreError> {
        Self::on(table, AtomicFile::create(dest)?, options, HashMap::new())
    }

    /// Like [`create`](Self::create), with `metadata` added to the table's schema metadata
    /// (so pyarrow, which reads the Arrow schema stored in the file, keeps it when it rewrites
    /// the file); read back with [`read_key_value`](crate::read_key_value).
    pub fn create_with_metadata(
        table: Table,
        dest: impl Into<PathBuf>,
        options: WriteOptions,
        metadata: HashMap<String, String>,
    ) -> Result<Self, StoreError> {
        Self::on(table, AtomicFile::create(dest)?, options, metadata)
    }

    /// Like [`create`](Self::create), with the in-progress name chosen by the caller (it must
    /// start with [`IN_PROGRESS_PREFIX`](crate::IN_PROGRESS_PREFIX) and lie in the
    /// destination's directory), so that a commit log can name it before it is published.
    pub fn create_staged(
        table: Table,
        dest: impl Into<PathBuf>,
        temp_name: &str,
        options: WriteOptions,
    ) -> Result<Self, StoreError> {
        Self::on(table, AtomicFile::create_named(dest, temp_name)?, options, HashMap::new())
    }

    fn on(
        table: Table,
        file: AtomicFile,
        options: WriteOptions,
        metadata: HashMap<String, String>,
    ) -> Result<Self, StoreError> {
        let temp = file.temp_path().to_owned();
        let dest = file.dest().to_owned();
        let props = writer_properties(table, options)
            .map_err(|source| StoreError::Parquet { path: temp.clone(), source })?;
        let mut schema = table.schema();
        if !metadata.is_empty() {
            let mut all = schema.metadata().clone();
            all.extend(metadata);
            schema = std::sync::Arc::new(schema.as_ref().clone().with_metadata(all));
        }
        let writer = ArrowWriter::try_new(file, schema, Some(props))
            .map_err(|source| StoreError::Parquet { path: temp, source })?;
        Ok(Self { table, dest, writer, rows: 0 })
    }

    /// The table being written.
    pub fn table(&self) -> Table {
        self.table
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Appends a batch, which must have exactly the table's schema.
    pub fn write(&mut self, batch: &RecordBatch) -> Result<(), StoreError> {
        if batch.schema().fields() != self.table.schema().fields() {
            return Err(StoreError::SchemaMismatch {
                table: self.table.name(),
                detail: format!(
                    "got columns {:?}",
                    batch.schema().fields().iter().map(|f| f.name()).collect::<Vec<_>>()
                ),
            });
        }
        let dest = &self.dest;
        self.writer.write(batch).map_err(|source| StoreError::Parquet { path: dest.clone(), source })?;
        self.rows += batch.num_rows() as u64;
        Ok(())
    }

    /// Finishes the file, makes it durable and renames it into place. Nothing is visible
    /// under the final name before this returns `Ok`.
    pub fn commit(self) -> Result<CommittedFile, StoreError> {
        self.stage()?.publish()
    }

    /// Finishes the file and makes it durable under its in-progress name, without
    /// publishing it. A caller that must publish several files as one unit records the
    /// staged files (in a commit log) and then publishes them: after a crash, a recorded
    /// staged file is rolled forward with [`StagedFile::publish`], an unrecorded one deleted.
    pub fn stage(self) -> Result<StagedFile, StoreError> {
        let dest = self.dest;
        let file = self.writer.into_inner().map_err(|source| StoreError::Parquet { path: dest, source })?;
        file.stage()
    }
}
