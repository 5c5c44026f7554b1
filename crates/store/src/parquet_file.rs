//! One Parquet file, written in place and committed atomically.

use std::fs::{self, File};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;
use tessera_core::{Domain, ErrorDomain};
use tessera_schema::Table;

use crate::space::{Patient, patiently};

/// Prefix of files being written. Hidden from DuckDB, Polars, pyarrow and Spark readers (a
/// leading dot), and in-progress names end in `.tmp`, so no `*.parquet` glob matches them.
pub const IN_PROGRESS_PREFIX: &str = ".inprogress-";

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
}

impl ErrorDomain for StoreError {
    fn domain(&self) -> Domain {
        match self {
            StoreError::Io { .. } | StoreError::Parquet { .. } | StoreError::Exists(_) => Domain::External,
            StoreError::SchemaMismatch { .. } | StoreError::Arrow { .. } => Domain::Internal,
        }
    }
}

fn io<'p>(action: &'static str, path: &'p Path) -> impl FnOnce(std::io::Error) -> StoreError + 'p {
    move |source| StoreError::Io { action, path: path.to_owned(), source }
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

/// A file that has been committed: complete, durable and visible under its final name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CommittedFile {
    /// Final path.
    pub path: PathBuf,
    /// Rows written.
    pub rows: u64,
    /// Bytes on disk.
    pub bytes: u64,
}

/// A Parquet file of one table, being written under a hidden name.
pub struct ParquetFile {
    table: Table,
    temp: PathBuf,
    dest: PathBuf,
    writer: Option<ArrowWriter<BufWriter<Patient<File>>>>,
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
        let dest = dest.into();
        let dir = dest.parent().map(Path::to_owned).unwrap_or_else(|| PathBuf::from("."));
        patiently("creating directory", &dir, || fs::create_dir_all(&dir))
            .map_err(io("creating directory", &dir))?;
        if dest.exists() {
            return Err(StoreError::Exists(dest));
        }
        let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let temp = dir.join(format!("{IN_PROGRESS_PREFIX}{}-{name}.tmp", std::process::id()));
        let file = patiently("creating", &temp, || File::create(&temp)).map_err(io("creating", &temp))?;
        let zstd = ZstdLevel::try_new(options.zstd_level)
            .map_err(|source| StoreError::Parquet { path: temp.clone(), source })?;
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
        let props = props.build();
        let writer = ArrowWriter::try_new(
            BufWriter::with_capacity(1 << 20, Patient::new(file, &temp)),
            table.schema(),
            Some(props),
        )
        .map_err(|source| StoreError::Parquet { path: temp.clone(), source })?;
        Ok(Self { table, temp, dest, writer: Some(writer), rows: 0 })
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
        let writer = self.writer.as_mut().expect("writer present until commit");
        writer.write(batch).map_err(|source| StoreError::Parquet { path: self.temp.clone(), source })?;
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
    pub fn stage(mut self) -> Result<StagedFile, StoreError> {
        let writer = self.writer.take().expect("writer present until commit");
        let buffered =
            writer.into_inner().map_err(|source| StoreError::Parquet { path: self.temp.clone(), source })?;
        let file = buffered
            .into_inner()
            .map_err(|e| StoreError::Io {
                action: "flushing",
                path: self.temp.clone(),
                source: e.into_error(),
            })?
            .into_inner();
        file.sync_all().map_err(io("syncing", &self.temp))?;
        let bytes = file.metadata().map_err(io("reading metadata of", &self.temp))?.len();
        Ok(StagedFile { temp: self.temp.clone(), dest: self.dest.clone(), rows: self.rows, bytes })
    }

    /// Like [`create`](Self::create), with the in-progress name chosen by the caller (it must
    /// start with [`IN_PROGRESS_PREFIX`] and lie in the destination's directory), so that a
    /// commit log can name it before it is published.
    pub fn create_staged(
        table: Table,
        dest: impl Into<PathBuf>,
        temp_name: &str,
        options: WriteOptions,
    ) -> Result<Self, StoreError> {
        let mut f = Self::create(table, dest, options)?;
        let temp = f.dest.with_file_name(temp_name);
        debug_assert!(temp_name.starts_with(IN_PROGRESS_PREFIX));
        patiently("renaming", &temp, || fs::rename(&f.temp, &temp)).map_err(io("renaming", &temp))?;
        f.temp = temp;
        Ok(f)
    }
}

/// A complete, durable file under its in-progress name (see [`ParquetFile::stage`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StagedFile {
    /// The in-progress path.
    pub temp: PathBuf,
    /// Where it will be published.
    pub dest: PathBuf,
    /// Rows.
    pub rows: u64,
    /// Bytes on disk.
    pub bytes: u64,
}

impl StagedFile {
    /// Renames the file into place and makes the rename durable. Idempotent: a file already
    /// published (the temp gone, the destination present) is reported as published.
    pub fn publish(self) -> Result<CommittedFile, StoreError> {
        if !self.temp.exists() && self.dest.exists() {
            return Ok(CommittedFile { path: self.dest, rows: self.rows, bytes: self.bytes });
        }
        if self.dest.exists() {
            return Err(StoreError::Exists(self.dest));
        }
        patiently("renaming into place", &self.dest, || fs::rename(&self.temp, &self.dest))
            .map_err(io("renaming into place", &self.dest))?;
        sync_dir(self.dest.parent().unwrap_or(Path::new(".")))?;
        Ok(CommittedFile { path: self.dest, rows: self.rows, bytes: self.bytes })
    }
}

impl Drop for ParquetFile {
    fn drop(&mut self) {
        // An uncommitted file (an error or a panic on the way) never becomes visible.
        if self.writer.is_some() {
            let _ = fs::remove_file(&self.temp);
        }
    }
}

/// `fsync`s a directory so that a rename in it is durable.
pub fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(io("syncing directory", dir))
}

/// Removes in-progress files left in `dir` (and its subdirectories) by a crashed writer.
/// Returns how many were removed.
pub fn clean_in_progress(dir: &Path) -> Result<usize, StoreError> {
    let mut removed = 0;
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(StoreError::Io { action: "listing", path: dir.to_owned(), source: e }),
    };
    for entry in entries {
        let entry = entry.map_err(io("listing", dir))?;
        let path = entry.path();
        let kind = entry.file_type().map_err(io("inspecting", &path))?;
        if kind.is_dir() {
            removed += clean_in_progress(&path)?;
        } else if entry.file_name().to_string_lossy().starts_with(IN_PROGRESS_PREFIX) {
            fs::remove_file(&path).map_err(io("removing", &path))?;
            removed += 1;
        }
    }
    Ok(removed)
}
