//! Tessera's storage edge: Arrow row builders for its tables, and Parquet files that appear
//! atomically.
//!
//! # Design
//!
//! Readers — the selector, DuckDB, Polars, pyarrow, Spark — must only ever see complete
//! files: a Parquet file without its footer is unreadable, and a half-written one would
//! poison every query over the dataset. So a [`ParquetFile`] is written under a hidden
//! in-progress name in the destination directory, flushed, `fsync`ed, renamed into place and
//! the directory `fsync`ed; only then does [`ParquetFile::commit`] return. A crash at any
//! point leaves either no file or the whole file, plus possibly a hidden leftover that
//! [`clean_in_progress`] removes at start (names beginning with `.` or `_` are ignored by
//! every reader named above).
//!
//! Files are zstd-compressed with page statistics, and carry the table's Arrow schema
//! (with Tessera's version and each column's description and unit) so they open as they are.

mod labels;
mod parquet_file;
pub mod space;

pub use labels::{LabelReadError, LabelRow, LabelsBuilder};
pub use parquet_file::{
    CommittedFile, IN_PROGRESS_PREFIX, ParquetFile, StagedFile, StoreError, WriteOptions, clean_in_progress,
    sync_dir,
};
