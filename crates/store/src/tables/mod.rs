//! Every table Tessera writes and reads back, each with its one home: the row type, the
//! Arrow writer and the reader. The Arrow schemas themselves are `tessera-schema`'s (tied to
//! `schemas/tables/`); the score tables' row builders are the aggregator's
//! (`tessera_aggregate::ScoreTablesBuilder`), which only writes them.

pub mod batches;
pub mod batches_remote;
pub mod coverage;
pub mod labels;
pub mod ledger;
pub mod manifest;
pub mod map;

pub use batches::{Batch, BatchFiles, BatchRow, read_batch, read_committed_batch};
pub use batches_remote::{
    read_committed_batch_at, read_committed_batch_remote, remote_files, remote_summary,
};
pub use coverage::{Coverage, read_coverage, write_coverage};
pub use labels::{LabelReadError, LabelRow, LabelsBuilder, class_of, read_labels};
pub use ledger::{
    LABELS_SUBDIR, LedgerEntry, LedgerFile, labels_file, ledger_batch, ledger_file, read_ledger,
    read_ledger_dir,
};
pub use manifest::{ManifestRow, manifest_batch, write_manifest};
pub use map::{MapBuilder, MapElement, MapReadError, SceneMaps, read_map_file};
