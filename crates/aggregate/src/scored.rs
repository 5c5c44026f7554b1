//! A scored scene, owned: everything the three tables need, taken out of the shared-memory
//! sample so that the sample can go back to its worker before any row is written.
//!
//! The anchor map (480 KB of a standard scene) is never copied: it is reduced to region sums
//! in place. What is copied is small — the header, the model version, ~40 bytes per
//! detection and the scene embedding — and lands in buffers that are recycled: a
//! [`ScoredScene`] that has been turned into rows goes back to a [`Recycler`] and is reused
//! by the next scoring task, so steady-state scoring allocates nothing.

use crossbeam_channel::{Receiver, Sender, bounded};
use tessera_core::ClassId;
use tessera_message::{PredictionHeader, SceneView};
use tessera_score::{SceneScores, ScoreError, Scorer};

/// The per-detection fields the detections table keeps (the mixture weights are reduced to
/// H_P, which lives in [`SceneScores::detections`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionFields {
    /// Detection id within the scene.
    pub det_id: u32,
    /// Actor class.
    pub class: ClassId,
    /// Post-NMS confidence.
    pub score: f32,
    /// Box centre x, y, length, width, heading.
    pub bbox: [f32; 5],
    /// The model's predicted loss.
    pub predicted_loss: f32,
}

/// One scored scene, independent of the shared memory it was scored from.
#[derive(Debug, Clone)]
pub struct ScoredScene {
    /// The message header (scene id, log, time, worker, sequence, extent, dimensions).
    pub header: PredictionHeader,
    /// Model version of the predictions.
    pub model_version: String,
    /// The scene key (`""`: the message carried none).
    pub scene_key: String,
    /// Detection fields, in message order.
    pub detections: Vec<DetectionFields>,
    /// Scene embedding.
    pub embedding: Vec<f32>,
    /// Region, scene and detection scores.
    pub scores: SceneScores,
    /// The message's content hash ([`crate::content_hash`]): a later copy of the scene with
    /// another hash is a conflict.
    pub content_hash: u64,
}

impl ScoredScene {
    /// An empty record, to be filled by [`ScoredScene::fill`].
    pub fn empty() -> Self {
        let header = PredictionHeader::zeroed();
        Self {
            header,
            model_version: String::new(),
            scene_key: String::new(),
            detections: Vec::new(),
            embedding: Vec::new(),
            scores: SceneScores::empty(),
            content_hash: 0,
        }
    }

    /// Scores `view` with `scorer` and copies out what the tables need, reusing this
    /// record's buffers.
    pub fn fill(&mut self, scorer: &mut Scorer, view: &SceneView<'_>) -> Result<(), ScoreError> {
        scorer.score_into(view, &mut self.scores)?;
        self.capture(view);
        Ok(())
    }

    /// Copies the header, model version, scene key, detection fields and embedding of `view` and
    /// hashes its content (the scores are left as they are).
    pub fn capture(&mut self, view: &SceneView<'_>) {
        self.content_hash = crate::content::content_hash(view);
        self.header = *view.header;
        self.model_version.clear();
        self.model_version.push_str(view.model_version);
        self.scene_key.clear();
        self.scene_key.push_str(view.scene_key);
        self.detections.clear();
        self.detections.extend(view.detections.iter().map(|d| {
            let b = d.bbox();
            DetectionFields {
                det_id: d.det_id(),
                class: d.class(),
                score: d.score(),
                bbox: [b.x(), b.y(), b.length(), b.width(), b.heading()],
                predicted_loss: d.predicted_loss(),
            }
        }));
        self.embedding.clear();
        self.embedding.extend_from_slice(view.scene_embedding);
    }

    /// A record of `view` with the given scores (tests and one-off callers).
    pub fn of(view: &SceneView<'_>, scores: &SceneScores) -> Self {
        let mut s = Self::empty();
        s.scores = scores.clone();
        s.capture(view);
        s
    }

    /// Scene id.
    pub fn scene_id(&self) -> u64 {
        self.header.scene_id
    }
}

/// A bounded pool of spent [`ScoredScene`]s: scoring tasks [`take`](Recycler::take) one,
/// the writer [`give`](Recycler::give)s it back once its rows are built. When the pool is
/// empty a new record is made; when it is full a returned one is dropped.
#[derive(Debug, Clone)]
pub struct Recycler {
    tx: Sender<Box<ScoredScene>>,
    rx: Receiver<Box<ScoredScene>>,
}

impl Recycler {
    /// A pool keeping at most `capacity` spare records.
    pub fn new(capacity: usize) -> Self {
        let (tx, rx) = bounded(capacity.max(1));
        Self { tx, rx }
    }

    /// A spare record, or a new one.
    pub fn take(&self) -> Box<ScoredScene> {
        self.rx.try_recv().unwrap_or_else(|_| Box::new(ScoredScene::empty()))
    }

    /// Returns a spent record to the pool (dropped if the pool is full).
    pub fn give(&self, scene: Box<ScoredScene>) {
        let _ = self.tx.try_send(scene);
    }
}
