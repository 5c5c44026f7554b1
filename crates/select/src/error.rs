//! The errors of the selector: one enum per fallible operation, each naming its input.
//!
//! | operation | error |
//! |---|---|
//! | checking a [`SelectConfig`](crate::SelectConfig) | [`SelectConfigError`] |
//! | loading the pool from Parquet ([`Pool::load`](crate::Pool::load)) | [`ReadError`] |
//! | reading and applying the ledger ([`Ledger`](crate::Ledger)) | [`ExcludeError`] |
//! | running a strategy ([`Strategy::select`](crate::Strategy::select)) | [`StrategyError`] |
//! | writing a batch ([`write_batch`](crate::write_batch)) | [`OutputError`] |
//! | selecting by streaming the tables ([`select_streaming`](crate::select_streaming)) | [`StreamError`] |
//! | the whole job ([`run`](crate::run)) | [`SelectError`] |

use std::path::PathBuf;

use tessera_core::geometry::GridShape;
use tessera_core::{CostModelError, Domain, ErrorDomain};
use tessera_store::{StoreError, TableReadError};

/// Why a configuration was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelectConfigError {
    /// A strategy or criterion parameter is outside its range.
    #[error("parameter {name} = {value} is out of range: must be {requirement}")]
    OutOfRange {
        /// Parameter name as in configuration (`"density"`, `"criterion.mix"`).
        name: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range, in words.
        requirement: &'static str,
    },
    /// The cost model or the budget is invalid.
    #[error("cost model: {0}")]
    Cost(#[from] CostModelError),
    /// The batch id given cannot name a file.
    #[error(transparent)]
    BatchId(#[from] tessera_core::BatchIdError),
}

impl ErrorDomain for SelectConfigError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

/// Why the pool could not be loaded from the dataset directory.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// A directory or file could not be listed, opened or decoded.
    #[error(transparent)]
    File(#[from] TableReadError),
    /// A dataset's class vocabulary cannot be read, or two datasets combined have different
    /// ones (the error names both).
    #[error(transparent)]
    Classes(#[from] tessera_store::DatasetClassesError),
    /// Datasets combined by `--data A --data B` have different class vocabularies.
    #[error(transparent)]
    ClassesDiffer(#[from] tessera_core::VocabularyMismatch),
    /// The dataset directory itself does not exist (or is not a directory).
    #[error("dataset directory {dir} does not exist or is not a directory")]
    MissingDataDir {
        /// The directory given.
        dir: PathBuf,
    },
    /// A table directory (`scenes/`, `regions/`, `detections/`) holds no committed file.
    #[error("no committed {table} files under {dir}")]
    NoFiles {
        /// The table.
        table: &'static str,
        /// The directory searched.
        dir: PathBuf,
    },
    /// The requested model version has no scenes.
    #[error("model version {requested:?} not found; versions present: {available:?}")]
    UnknownModel {
        /// The version asked for.
        requested: String,
        /// The versions found in `scenes/model=<v>` partitions.
        available: Vec<String>,
    },
    /// Several model versions are present and none was chosen.
    #[error("several model versions are present, choose one: {available:?}")]
    AmbiguousModel {
        /// The versions found.
        available: Vec<String>,
    },
    /// A column the strategy needs is absent from a file.
    #[error("{path}: column {column} is missing")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
    },
    /// A column has another type than the table's schema says.
    #[error("{path}: column {column} has type {found}, expected {expected}")]
    WrongType {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
        /// The type found.
        found: String,
        /// The schema's type.
        expected: String,
    },
    /// A score, extent or embedding value is NaN or infinite.
    #[error("{path}: column {column}, row {row}: value {value} is not finite")]
    NotFinite {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
        /// Row index within the file (0-based).
        row: u64,
        /// The value.
        value: f64,
    },
    /// A value is outside its domain (a class code, a cell index, a region row/col, an extent,
    /// a model-version column disagreeing with its partition, a null in a required column).
    #[error("{path}: column {column}, row {row}: {detail}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
        /// Row index within the file (0-based).
        row: u64,
        /// What is wrong.
        detail: String,
    },
    /// Scenes of the chosen model use different grid shapes.
    #[error("scenes use different grid shapes: {first} ({first_path}) and {second} ({second_path})")]
    MixedGrids {
        /// One shape.
        first: GridShape,
        /// A file using it.
        first_path: PathBuf,
        /// Another shape.
        second: GridShape,
        /// A file using that one.
        second_path: PathBuf,
    },
    /// A scene id appears twice in the scenes table.
    #[error("{path}: row {row}: scene {scene_id} appears twice in the scenes table")]
    DuplicateScene {
        /// The file of the second occurrence.
        path: PathBuf,
        /// Its row.
        row: u64,
        /// The scene.
        scene_id: u64,
    },
    /// A region or detection row names a scene absent from the scenes table.
    #[error("{path}: row {row}: scene {scene_id} is not in the scenes table")]
    UnknownScene {
        /// The file.
        path: PathBuf,
        /// Its row.
        row: u64,
        /// The scene.
        scene_id: u64,
    },
    /// A region of a scene appears twice in the regions table.
    #[error("{path}: row {row}: region ({region_row}, {region_col}) of scene {scene_id} appears twice")]
    DuplicateRegion {
        /// The file of the second occurrence.
        path: PathBuf,
        /// Its row.
        row: u64,
        /// The scene.
        scene_id: u64,
        /// Region row.
        region_row: u16,
        /// Region column.
        region_col: u16,
    },
    /// A scene lacks some of its H×W region rows.
    #[error("scene {scene_id}: region ({region_row}, {region_col}) has no row in the regions table")]
    MissingRegion {
        /// The scene.
        scene_id: u64,
        /// Region row.
        region_row: u16,
        /// Region column.
        region_col: u16,
    },
    /// Embeddings are needed (Core-Set) but a scene has none or a different length.
    #[error(
        "{path}: row {row}: embedding of scene {scene_id} has {found} values, expected {expected} (every scene needs one, of one length)"
    )]
    Embedding {
        /// The file.
        path: PathBuf,
        /// Its row.
        row: u64,
        /// The scene.
        scene_id: u64,
        /// Length found.
        found: usize,
        /// Length expected (that of the first scene read; at least 1).
        expected: usize,
    },
    /// The same dataset directory is given twice.
    #[error("dataset directory {dir} is given twice (as {first} and {second})")]
    SameDataset {
        /// The directory, canonical.
        dir: PathBuf,
        /// As given first.
        first: PathBuf,
        /// As given again.
        second: PathBuf,
    },
    /// One (scene, model version) is in two datasets with different content (different
    /// content hashes): which copy to label is not Tessera's to guess.
    #[error(
        "scene {} of model {} is in two datasets with different content: {} (row {}, content hash \
         {:#018x}) and {} (row {}, content hash {:#018x}); remove one copy or select the datasets separately",
        .0.scene_id, .0.model_version, .0.first.display(), .0.first_row, .0.first_hash,
        .0.second.display(), .0.second_row, .0.second_hash
    )]
    ConflictingScene(Box<Copies>),
    /// One (scene, model version) is in two datasets and one copy has no content hash (a
    /// version-1 scenes table, or a hash of 0: not recorded), so identical copies cannot be
    /// told from different ones.
    #[error(
        "scene {} of model {} is in two datasets, {} (row {}) and {} (row {}), and {} records no \
         content hash for it (a version-1 scenes table, without content_hash), so whether the copies \
         are identical cannot be checked; re-aggregate it or select the datasets separately",
        .0.scene_id, .0.model_version, .0.first.display(), .0.first_row, .0.second.display(),
        .0.second_row, .0.without_hash().display()
    )]
    UnverifiableDuplicate(Box<Copies>),
}

/// The two copies of one (scene, model version) found in two datasets.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Copies {
    /// The scene.
    pub scene_id: u64,
    /// The model version.
    pub model_version: String,
    /// The scenes file of the first copy (the earlier dataset given).
    pub first: PathBuf,
    /// Its row.
    pub first_row: u64,
    /// Its content hash (0: not recorded).
    pub first_hash: u64,
    /// The scenes file of the second copy.
    pub second: PathBuf,
    /// Its row.
    pub second_row: u64,
    /// Its content hash (0: not recorded).
    pub second_hash: u64,
}

impl Copies {
    /// The file of a copy without a content hash (the first such).
    pub fn without_hash(&self) -> &std::path::Path {
        if self.first_hash == 0 { &self.first } else { &self.second }
    }
}

impl ErrorDomain for ReadError {
    fn domain(&self) -> Domain {
        match self {
            ReadError::File(e) => e.domain(),
            ReadError::Classes(e) => e.domain(),
            _ => Domain::User,
        }
    }
}

/// Why the ledger could not be read or applied to the pool.
#[derive(Debug, thiserror::Error)]
pub enum ExcludeError {
    /// A ledger file could not be listed or read, or a row is invalid.
    #[error("reading the ledger: {0}")]
    Read(#[from] TableReadError),
    /// A ledger row was recorded on another grid shape than the pool's.
    #[error("ledger {path}: row {row}: scene {scene_id} was labeled on a {found} grid, the pool uses {pool}")]
    GridMismatch {
        /// The file.
        path: PathBuf,
        /// Row in the file.
        row: u64,
        /// The scene.
        scene_id: u64,
        /// The ledger row's shape.
        found: GridShape,
        /// The pool's shape.
        pool: GridShape,
    },
    /// A ledger row the budget reserve calibrates from has a NaN, infinite or negative cost.
    #[error("ledger {path}: row {row}: {column} = {value} is not a cost (finite, non-negative)")]
    BadCost {
        /// The file.
        path: PathBuf,
        /// Row in the file.
        row: u64,
        /// `est_cost` or `true_cost`.
        column: &'static str,
        /// The value found.
        value: f64,
    },
}

impl ErrorDomain for ExcludeError {
    fn domain(&self) -> Domain {
        match self {
            ExcludeError::Read(e) => e.domain(),
            ExcludeError::GridMismatch { .. } | ExcludeError::BadCost { .. } => Domain::User,
        }
    }
}

/// Why a strategy could not select.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StrategyError {
    /// The pool was loaded without data the strategy needs (see [`Needs`](crate::Needs)).
    #[error("strategy {strategy} needs {what}, which the pool was loaded without")]
    MissingData {
        /// The strategy.
        strategy: &'static str,
        /// `"region scores of its criterion"` or `"scene embeddings"`.
        what: &'static str,
    },
    /// The selection broke an invariant (estimated spend over budget, a labeled region
    /// reselected, marginal costs not adding up): a bug.
    #[error("internal error in strategy {strategy}: {detail}")]
    Internal {
        /// The strategy.
        strategy: &'static str,
        /// What broke.
        detail: String,
    },
}

impl ErrorDomain for StrategyError {
    fn domain(&self) -> Domain {
        match self {
            StrategyError::MissingData { .. } => Domain::User,
            StrategyError::Internal { .. } => Domain::Internal,
        }
    }
}

/// Why a batch could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Writing or committing a file of the batch failed.
    #[error("writing the batch: {0}")]
    Store(#[from] StoreError),
    /// A file of the batch exists already: batches are never overwritten.
    #[error("{0} already exists; batches are never overwritten")]
    Exists(PathBuf),
    /// The output location (`--out`) is not a path or a supported URI.
    #[error("--out: {0}")]
    Location(#[from] tessera_store::LocationError),
}

impl ErrorDomain for OutputError {
    fn domain(&self) -> Domain {
        match self {
            OutputError::Store(e) => e.domain(),
            OutputError::Exists(_) | OutputError::Location(_) => Domain::User,
        }
    }
}

/// Why the streaming path could not select (module `stream`).
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The strategy (or its configuration) has no streaming form.
    #[error("strategy {strategy} cannot select by streaming: {why}; select in memory (--in-memory)")]
    NotStreamable {
        /// The strategy.
        strategy: &'static str,
        /// What it needs that streaming does not keep.
        why: &'static str,
    },
    /// A detections or regions row names a scene of this dataset that its file's scenes file
    /// (the scenes file of the same name) does not hold: the tables are not grouped by file as
    /// the aggregator writes them.
    #[error(
        "{path}: row {row}: scene {scene_id} is in another scenes file than the one named like this          file; streaming needs every row of a scene in the files named like its scenes file (as the          aggregator writes them); select in memory (--in-memory)"
    )]
    SceneOutsideGroup {
        /// The detections or regions file.
        path: PathBuf,
        /// Its row.
        row: u64,
        /// The scene.
        scene_id: u64,
    },
    /// A scene lacks region rows in the regions file named like its scenes file.
    #[error(
        "scene {scene_id}: region ({region_row}, {region_col}) has no row in {path}, the regions file          named like its scenes file (streaming needs every row of a scene there; select in memory          with --in-memory if its rows are elsewhere)"
    )]
    IncompleteScene {
        /// The regions file.
        path: PathBuf,
        /// The scene.
        scene_id: u64,
        /// Region row.
        region_row: u16,
        /// Region column.
        region_col: u16,
    },
    /// A detections or regions file has no scenes file of the same name, or a scenes file no
    /// regions or detections file of its name.
    #[error(
        "{path}: no {missing} file of the same name at {expected} (streaming reads the three tables file by file)"
    )]
    Ungrouped {
        /// The file found.
        path: PathBuf,
        /// The table whose file is missing.
        missing: &'static str,
        /// Where it was expected.
        expected: PathBuf,
    },
    /// Reading the tables failed.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The ledger could not be applied.
    #[error(transparent)]
    Ledger(#[from] ExcludeError),
}

impl ErrorDomain for StreamError {
    fn domain(&self) -> Domain {
        match self {
            StreamError::Read(e) => e.domain(),
            StreamError::Ledger(e) => e.domain(),
            _ => Domain::User,
        }
    }
}

/// Why a selection job ([`run`](crate::run)) failed: the error of the step that failed.
#[derive(Debug, thiserror::Error)]
pub enum SelectError {
    /// The configuration is invalid.
    #[error("configuration: {0}")]
    Config(#[from] SelectConfigError),
    /// The pool could not be loaded.
    #[error("pool: {0}")]
    Read(#[from] ReadError),
    /// The ledger could not be read or applied.
    #[error("ledger: {0}")]
    Ledger(#[from] ExcludeError),
    /// The strategy failed.
    #[error("selection: {0}")]
    Strategy(#[from] StrategyError),
    /// Selecting by streaming the tables failed (boxed: it holds a [`ReadError`] and more).
    #[error("streaming selection: {0}")]
    Stream(Box<StreamError>),
    /// The batch could not be written.
    #[error("output: {0}")]
    Output(#[from] OutputError),
    /// The dataset or ledger could not be listed, or an existing batch could not be read.
    #[error(transparent)]
    Files(#[from] TableReadError),
    /// A batch of this id exists, made from other inputs: a rerun would not reproduce it.
    #[error("batch {batch_id} exists ({path}) and was made from other inputs: {} differ", fields.join(", "))]
    Clash {
        /// The batch id.
        batch_id: String,
        /// Its summary.
        path: PathBuf,
        /// The names of the inputs that differ (`budget`, `ledger`, `data`, …).
        fields: Vec<&'static str>,
    },
}

impl From<StreamError> for SelectError {
    fn from(e: StreamError) -> Self {
        SelectError::Stream(Box::new(e))
    }
}

impl ErrorDomain for SelectError {
    fn domain(&self) -> Domain {
        match self {
            SelectError::Config(e) => e.domain(),
            SelectError::Read(e) => e.domain(),
            SelectError::Ledger(e) => e.domain(),
            SelectError::Strategy(e) => e.domain(),
            SelectError::Stream(e) => e.domain(),
            SelectError::Output(e) => e.domain(),
            SelectError::Files(e) => e.domain(),
            SelectError::Clash { .. } => Domain::User,
        }
    }
}
