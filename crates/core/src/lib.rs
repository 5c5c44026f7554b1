//! The pure core of Tessera: the domain every pipeline stage shares.
//!
//! # Design
//!
//! Tessera decides *what to label* in perception-and-prediction datasets (Segal et al.,
//! "Just Label What You Need"). Every stage — workers, aggregator, selector, labels — talks
//! about the same few things: a scene's bird's-eye-view [`Extent`], the H×W [`Grid`] of
//! labelable regions over it, rotated actor boxes ([`RotatedBox`]), the two entropies the paper
//! scores with, and the [cost model](CostModel) that turns actors into budget units.
//!
//! This crate holds exactly that and nothing else: **no I/O, no clocks, no threads, no
//! allocation in the hot kernels**. Shared memory, files and time live at the edges, in the
//! stage crates. Keeping the core pure means the equations of the paper are plain functions
//! over data, testable against closed forms and brute force without any fixture.
//!
//! Every fallible operation has its own error enum ([`ExtentError`], [`GridError`],
//! [`BoxError`], [`ProbabilityError`], [`MixtureError`], [`CostModelError`]); each error
//! names the offending input and reports its [`Domain`] so callers can route user mistakes
//! differently from internal bugs.

pub mod classes;
pub mod cost;
pub mod entropy;
pub mod error;
pub mod geometry;
pub mod ids;
pub mod rng;
pub mod time;

pub use classes::{ClassId, ClassVocabulary, MAX_CLASSES, VocabularyError, VocabularyMismatch};
pub use cost::{Budget, ClassWeights, CostModel, CostModelError, LabelCount};
pub use entropy::{MixtureError, ProbabilityError};
pub use error::{Domain, ErrorDomain};
pub use geometry::{BoxError, Extent, ExtentError, Grid, GridError, Rect, RegionId, RotatedBox};
pub use ids::{Action, BatchId, BatchIdError, LogId, SceneId, UnknownCode};
