//! Region scores of the paper (§3.2–3.3), computed from one decoded scene message.
//!
//! # Design
//!
//! Scoring is a pure function from a [`SceneView`] — which borrows the message where it lies,
//! in shared memory — to [`SceneScores`]: no copy of the anchor map, no I/O, no clock. For
//! every region R of the H×W grid it computes
//!
//! * detection entropy: Σ H_D over the anchors whose **centre** lies in R, per class and in
//!   total (eq. 10);
//! * prediction entropy: Σ H_P over the detections whose **box touches** R, any part (eq. 11),
//!   with the same rule as the labeling oracle, so that score and cost describe the same
//!   actors;
//! * estimated actors and cost: the detections touching R (the paper's cost proxy) through the
//!   [`CostModel`];
//! * predicted loss: Σ over the detections touching R (LearnLoss);
//!
//! plus the scene totals (each detection counted once) and, per detection, its H_P, centre
//! cell and every cell it touches, so the selector can count a straddling actor once.
//!
//! The anchor loop is the hot path (120,000 anchors per standard scene). It runs one anchor
//! row at a time: the vectorised entropy kernel of the core writes the row's entropies into
//! a small L1-resident buffer, which is then summed over the contiguous runs of anchors that
//! share a cell column (the anchor→cell maps are computed once per geometry and cached).
//! [`reference::score`] is the straightforward scalar version — per anchor: centre, cell,
//! f64 entropy — that the fast path is tested against.

pub mod reference;
mod scorer;

pub use scorer::{DetectionScore, SceneScores, SceneTotals, ScoreError, Scorer};

pub use tessera_core::CostModel;
pub use tessera_message::SceneView;
