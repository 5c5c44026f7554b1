//! Tessera's **learned** P&P prediction model: a small multimodal trajectory predictor (MTP,
//! Cui et al. 2019; the Gaussian-mixture baseline of Casas et al. 2020) trained on partially
//! labeled scenes, so that selection, labels, partial supervision and a model actually
//! interact (issue 17). It is the only trained model in Tessera; detection stays
//! **simulated** (`tessera-sim`'s detector, boxes and anchor map), and so do the scenes.
//!
//! # Design
//!
//! * **Per detection, on CPU, in Rust: candle.** The network is an MLP over each detection's
//!   inputs — the simulated tracker's observed past, the detected class, score and size, the
//!   map around it and the other detections of the scene ([`features`]) — with three heads:
//!   K = 6 trajectories, K mode logits, and a LearnLoss head ([`model`]). candle
//!   (`candle-core` + `candle-nn`, CPU backend) was chosen over burn because it is a plain
//!   tensor library with reverse-mode autodiff and an AdamW optimiser, no backend generics to
//!   thread through for a CPU-only MLP, and reads/writes safetensors natively. No libtorch, no
//!   Python.
//! * **The loss only where labels are** ([`loss`]): MTP (best-mode regression + mode
//!   cross-entropy) **summed over labeled actors only** — the paper's eq. 6 and its note on
//!   `sum` — plus the LearnLoss ranking loss (ξ = 1, λ = 0.001) on the prediction loss.
//! * **Budgeted training** ([`train`](fn@train)): a linear learning-rate decay to zero over
//!   `epochs × ⌈labeled / batch⌉` steps, so the schedule scales with the dataset.
//! * **Deterministic for a seed**: weights are initialised from a seeded stream, batches
//!   shuffled by one, and candle's CPU kernels are sequential per output (tested).
//! * **What Tessera scores** ([`predict`]): mixture weights (prediction entropy), predicted
//!   loss and a scene embedding (mean trunk features), substituted into a simulated scene so
//!   the simulator's message writer publishes them like any worker's.
//! * **Checkpoints** are safetensors with the config in the header ([`checkpoint`]).
//! * **Metrics** ([`eval`]): minADE and meanADE (expected ADE under the mixture) per
//!   high-level action, on detected actors of fully labeled test scenes.

pub mod checkpoint;
pub mod eval;
pub mod features;
pub mod loss;
pub mod model;
pub mod predict;
pub mod train;

use std::path::PathBuf;

use tessera_core::{Domain, ErrorDomain};

pub use eval::{AdeStats, EvalReport, evaluate};
pub use features::{FEATURES, Sample, scene_samples};
pub use loss::{LEARNLOSS_MARGIN, LEARNLOSS_WEIGHT, Loss, LossConfig, batch_loss};
pub use model::{Forward, ModelConfig, MtpModel};
pub use predict::{SceneOutputs, learned_scene, predict_scene};
pub use train::{TrainConfig, TrainReport, TrainingSet, train};

/// Model version the learned model's outputs are published under.
pub const LEARNED_MODEL_VERSION: &str = "tessera-learn-mtp-v1";

/// Why learning, predicting or a checkpoint failed.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A tensor operation failed.
    #[error("tensor operation: {0}")]
    Tensor(#[from] candle_core::Error),
    /// A configuration value is out of range.
    #[error("learn config {field} = {value} (expected {expected})")]
    BadConfig {
        /// Field.
        field: &'static str,
        /// Value.
        value: f64,
        /// What is accepted.
        expected: &'static str,
    },
    /// A simulated detection produced a NaN or infinite input feature.
    #[error("scene {scene_id} detection {det_id}: feature {index} is not finite")]
    NonFiniteFeature {
        /// Scene.
        scene_id: u64,
        /// Detection.
        det_id: u32,
        /// Feature index.
        index: usize,
    },
    /// A labeled target is NaN or infinite.
    #[error("batch row {row}: the labeled future is not finite")]
    NonFiniteTarget {
        /// Row.
        row: usize,
    },
    /// A target has the wrong number of points.
    #[error("a future has {found} points, the model predicts {expected}")]
    Horizon {
        /// Model horizon.
        expected: usize,
        /// Target length.
        found: usize,
    },
    /// Per-row inputs of a batch disagree in length.
    #[error("batch of {rows} rows with {futures} futures and {labeled} labeled flags")]
    BatchShape {
        /// Rows of the forward pass.
        rows: usize,
        /// Futures given.
        futures: usize,
        /// Flags given.
        labeled: usize,
    },
    /// The loss became NaN or infinite.
    #[error("training diverged at step {step}: loss {loss}")]
    Diverged {
        /// Step.
        step: usize,
        /// Loss.
        loss: f64,
    },
    /// The model produced a NaN or infinite output.
    #[error("scene {scene_id}: the model's output is not finite")]
    NonFiniteOutput {
        /// Scene.
        scene_id: u64,
    },
    /// The model's outputs do not fit the simulated scene's message.
    #[error("the model's {what} has {model} values, the simulated scene's {simulator}")]
    OutputShape {
        /// Which output.
        what: &'static str,
        /// Model's size.
        model: usize,
        /// Simulator's size.
        simulator: usize,
    },
    /// A labeled scene has no samples.
    #[error("labeled scene {scene_id} is not in the simulated pool")]
    UnknownScene {
        /// Scene.
        scene_id: u64,
    },
    /// A checkpoint lacks a tensor.
    #[error("checkpoint has no tensor {name}")]
    MissingTensor {
        /// Tensor name.
        name: &'static str,
    },
    /// A checkpoint tensor has the wrong shape.
    #[error("checkpoint tensor {name} has shape {found:?}, expected {expected:?}")]
    TensorShape {
        /// Tensor name.
        name: &'static str,
        /// Expected.
        expected: Vec<usize>,
        /// Found.
        found: Vec<usize>,
    },
    /// A checkpoint weight is NaN or infinite.
    #[error("checkpoint tensor {name}: value {index} is not finite")]
    NonFiniteWeight {
        /// Tensor name.
        name: &'static str,
        /// Flat index.
        index: usize,
    },
    /// A checkpoint file is not a valid Tessera checkpoint.
    #[error("checkpoint {}: {problem}", path.display())]
    Checkpoint {
        /// File.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A checkpoint path has no file name.
    #[error("checkpoint path {} has no file name", path.display())]
    CheckpointPath {
        /// Path.
        path: PathBuf,
    },
    /// Reading or writing a checkpoint failed.
    #[error("checkpoint {}: {source}", path.display())]
    CheckpointIo {
        /// File.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

impl ErrorDomain for LearnError {
    fn domain(&self) -> Domain {
        match self {
            LearnError::Tensor(_) | LearnError::NonFiniteFeature { .. } | LearnError::BatchShape { .. } => {
                Domain::Internal
            }
            LearnError::CheckpointIo { .. } => Domain::External,
            _ => Domain::User,
        }
    }
}
