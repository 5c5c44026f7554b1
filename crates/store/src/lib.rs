//! Tessera's storage edge: the one owner of every on-disk contract — each table's row type,
//! Arrow writer and reader ([`tables`]), the dataset's layout ([`layout`]), and the one way a
//! file becomes visible ([`AtomicFile`]).
//!
//! # Design
//!
//! Readers — the selector, DuckDB, Polars, pyarrow, Spark — must only ever see complete
//! files: a Parquet file without its footer is unreadable, and a half-written one would
//! poison every query over the dataset. So every file Tessera writes — Parquet
//! ([`ParquetFile`]), prediction logs, JSON — is an [`AtomicFile`]: written under a hidden
//! in-progress name in the destination directory, flushed, `fsync`ed, renamed into place and
//! the directory `fsync`ed, every step waiting out a full disk ([`space`]). A crash at any
//! point leaves either no file or the whole file, plus possibly a hidden leftover that
//! [`clean_in_progress`] removes at start (names beginning with `.` or `_` are ignored by
//! every reader named above). Units of several files (a selector batch, the aggregator's
//! partitions) are staged first and published after ([`publish_all`], [`StagedFile`]).
//!
//! Tables live below both the selector and the labels crate, so neither reads the other's
//! files with a private copy of the format. Parquet files are zstd-compressed with page
//! statistics, and carry the table's Arrow schema (with Tessera's version and each column's
//! description and unit) so they open as they are.

mod atomic;
pub mod classes;
pub mod layout;
pub mod location;
mod narrow;
mod parquet_file;
mod read;
pub mod space;
pub mod tables;

pub use atomic::{
    AtomicFile, CommittedFile, IN_PROGRESS_PREFIX, StagedFile, clean_in_progress, dir_of, publish_all,
    remove_stale_in_progress, replace_atomic, stage_bytes, sync_dir, write_atomic,
};
pub use classes::{CLASSES_FILE, DatasetClassesError, dataset_classes, record_dataset_classes};
pub use location::{Location, LocationError, Remote, RemoteError};
pub use parquet_file::{ParquetFile, StoreError, WriteOptions, parquet_bytes};
pub use read::{
    Columns, TableReadError, read_key_value, read_parquet, read_parquet_bytes, read_rows, rows_of,
};
pub use tables::{LabelReadError, LabelRow, LabelsBuilder, class_of};
