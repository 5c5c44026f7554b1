//! The simulated world of one experiment: the unlabeled pool, the fixed test set, their
//! ground truth (what the simulated oracle answers from), and the learner's inputs for every
//! detection, computed once.
//!
//! [`World::score_pool`] is the inference pass of an iteration: every pool scene goes through
//! the simulator's message writer with the prediction outputs a [`PoolOutputs`] gives, is
//! decoded and scored by `tessera_score`, and is committed to a Parquet dataset by
//! `tessera_aggregate` — the aggregator's library path, in process.

use std::path::Path;
use std::time::Instant;

use tessera_aggregate::{Dataset, DatasetConfig};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_labels::GroundTruth;
use tessera_learn::{MtpModel, Sample, learned_scene, scene_samples};
use tessera_score::Scorer;
use tessera_sim::{SimConfig, SimRng, SimScene, Simulator, encode_scene, label_rows};

use crate::ExperimentError;

/// What a pool scoring publishes as the prediction outputs.
#[derive(Debug, Clone, Copy)]
pub enum PoolOutputs<'a> {
    /// The learned model's.
    Model(&'a MtpModel),
    /// The uninformative control: mixture weights drawn at random per detection (seeded,
    /// independent of the actor), the learned model's predicted loss and embedding.
    RandomScores(&'a MtpModel, u64),
}

/// The pool, the test set and their truth.
pub struct World {
    /// The simulator.
    pub sim: Simulator,
    /// Pool scenes `0..pool_scenes`.
    pub pool: Vec<SimScene>,
    /// The learner's samples of every pool scene, by scene index.
    pub pool_samples: Vec<Vec<Sample>>,
    /// Every detection of the test scenes (fully labeled).
    pub test_samples: Vec<Sample>,
    /// The pool's ground truth, for the simulated oracle.
    pub truth: GroundTruth,
}

impl World {
    /// Simulates `pool_scenes` pool scenes and the `test_scenes` after them.
    pub fn new(seed: u64, pool_scenes: u64, test_scenes: u64) -> Result<Self, ExperimentError> {
        let sim = Simulator::new(SimConfig::default(), seed)?;
        let pool: Vec<SimScene> = sim.scenes(0..pool_scenes).collect();
        let pool_samples = pool.iter().map(scene_samples).collect::<Result<Vec<_>, _>>()?;
        let mut test_samples = Vec::new();
        for scene in sim.scenes(pool_scenes..pool_scenes + test_scenes) {
            test_samples.extend(scene_samples(&scene)?);
        }
        let mut truth = GroundTruth::from_rows(pool.iter().flat_map(label_rows));
        truth.cover(0..pool_scenes);
        Ok(World { sim, pool, pool_samples, test_samples, truth })
    }

    /// The samples of pool scene `scene_id`.
    pub fn samples_of(&self, scene_id: u64) -> Option<&[Sample]> {
        self.pool_samples.get(usize::try_from(scene_id).ok()?).map(Vec::as_slice)
    }

    /// Scores the whole pool with `outputs` into a new dataset at `dir` under
    /// `model_version`; returns the seconds it took.
    pub fn score_pool(
        &self,
        outputs: PoolOutputs<'_>,
        dir: &Path,
        model_version: &str,
    ) -> Result<f64, ExperimentError> {
        let started = Instant::now();
        let (mut ds, _) = Dataset::open(DatasetConfig::new(dir))?;
        let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
        let now = Instant::now();
        for (i, scene) in self.pool.iter().enumerate() {
            let scene = match outputs {
                PoolOutputs::Model(m) => learned_scene(m, scene)?,
                PoolOutputs::RandomScores(m, seed) => random_scores(learned_scene(m, scene)?, seed),
            };
            let msg = encode_scene(&self.sim, &scene, 0, i as u64, model_version)?;
            let view = tessera_message::decode(&msg.header, msg.payload())?;
            let scores = scorer.score(&view)?;
            ds.add(&view, &scores, now)?;
            ds.commit_due(now)?;
        }
        ds.commit_all()?;
        Ok(started.elapsed().as_secs_f64())
    }
}

/// Mixture weights replaced by a softmax of random logits (scale drawn per detection, so
/// entropies span one-hot to uniform), from a stream seeded by `seed` and the scene.
fn random_scores(mut scene: SimScene, seed: u64) -> SimScene {
    let mut rng = SimRng::from_seed(seed ^ scene.scene_id.0.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    for d in &mut scene.outputs.detections {
        let scale = rng.range(0.0, 4.0);
        let logits: Vec<f64> = d.mixture_weights.iter().map(|_| rng.gaussian(0.0, scale)).collect();
        let top = logits.iter().copied().fold(f64::MIN, f64::max);
        let e: Vec<f64> = logits.iter().map(|l| (l - top).exp()).collect();
        let z: f64 = e.iter().sum();
        d.mixture_weights = e.iter().map(|x| (x / z) as f32).collect();
    }
    scene
}
