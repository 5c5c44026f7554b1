//! The learner end to end on simulated scenes: the loss ignores unlabeled actors (loss,
//! gradients and trained weights identical whatever their labels say), training is
//! deterministic for a seed and learns, checkpoints round-trip, and the learned outputs
//! go through the simulator's message writer and are scored like any worker's.

use std::collections::{BTreeMap, BTreeSet};

use tessera_core::CostModel;
use tessera_core::entropy::categorical_entropy;
use tessera_core::geometry::GridShape;
use tessera_learn::{
    LossConfig, ModelConfig, MtpModel, TrainConfig, TrainingSet, batch_loss, checkpoint, evaluate,
    learned_scene, model::input_tensor, scene_samples, train,
};
use tessera_sim::{SimConfig, Simulator, encode_scene};

fn sim() -> Simulator {
    Simulator::new(SimConfig::default(), 21).unwrap()
}

/// Scenes `0..n`, about half of each scene's actors labeled (every other track id).
fn half_labeled(sim: &Simulator, n: u64) -> TrainingSet {
    let labels: BTreeMap<u64, BTreeSet<u64>> = (0..n)
        .map(|i| (i, sim.scene(i).actors.iter().map(|a| a.track_id).filter(|t| t % 2 == 0).collect()))
        .collect();
    TrainingSet::build(sim, &labels).unwrap()
}

fn small(epochs: usize, seed: u64) -> TrainConfig {
    TrainConfig {
        model: ModelConfig { hidden: 32, loss_hidden: 8, ..ModelConfig::default() },
        epochs,
        batch_size: 64,
        seed,
        ..TrainConfig::default()
    }
}

/// Every unlabeled actor's future replaced (by a far-away trajectory).
fn scramble_unlabeled(set: &TrainingSet) -> TrainingSet {
    let mut s = set.clone();
    for (sample, &l) in s.samples.iter_mut().zip(&s.labeled) {
        if !l && let Some(f) = &mut sample.future {
            f.iter_mut().for_each(|p| *p = [1e4, -1e4]);
        }
    }
    s
}

fn weights(m: &MtpModel) -> Vec<Vec<f32>> {
    m.params().iter().map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap()).collect()
}

#[test]
fn labels_outside_the_mask_change_nothing() {
    let sim = sim();
    let set = half_labeled(&sim, 12);
    let (labeled, total) = (set.labeled_actors(), set.samples.len());
    assert!(labeled > 20 && labeled < total, "{labeled} of {total}");
    let other = scramble_unlabeled(&set);
    assert_ne!(set.samples, other.samples, "the scramble changed unlabeled targets");

    // One batch holding labeled and unlabeled rows: loss and every gradient bit-identical.
    let model = MtpModel::new(ModelConfig::default(), 3).unwrap();
    let x = input_tensor(&set.samples.iter().map(|s| s.features).collect::<Vec<_>>()).unwrap();
    let grads = |set: &TrainingSet| {
        let fwd = model.forward(&x).unwrap();
        let futures: Vec<_> = set.samples.iter().map(|s| s.future.as_deref()).collect();
        let loss = batch_loss(&fwd, &futures, &set.labeled, LossConfig::default()).unwrap().unwrap();
        let g = loss.total.backward().unwrap();
        let per_var: Vec<Vec<f32>> = model
            .params()
            .iter()
            .map(|(_, v)| g.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap())
            .collect();
        (loss.total.to_scalar::<f32>().unwrap().to_bits(), loss.labeled, per_var)
    };
    let (a, b) = (grads(&set), grads(&other));
    assert_eq!(a.1, labeled);
    assert_eq!(a, b, "loss or gradients depend on labels outside the mask");

    // And the mask matters: labeling one more actor changes the loss.
    let mut more = set.clone();
    let extra = more.labeled.iter().zip(&more.samples).position(|(&l, s)| !l && s.future.is_some()).unwrap();
    more.labeled[extra] = true;
    assert_ne!(grads(&more).0, a.0);

    // Whole trainings agree to the bit.
    let (m1, r1) = train(&set, &small(2, 9)).unwrap();
    let (m2, r2) = train(&other, &small(2, 9)).unwrap();
    assert_eq!(weights(&m1), weights(&m2));
    assert_eq!((r1.labeled_actors, r1.steps), (r2.labeled_actors, r2.steps));
}

#[test]
fn training_is_deterministic_for_a_seed_and_learns() {
    let sim = sim();
    let set = half_labeled(&sim, 150);
    let test: Vec<_> = (1000..1040).flat_map(|i| scene_samples(&sim.scene(i)).unwrap()).collect();
    let untrained = evaluate(&MtpModel::new(small(1, 4).model, 4).unwrap(), &test).unwrap();
    let (a, report) = train(&set, &small(12, 4)).unwrap();
    let (b, _) = train(&set, &small(12, 4)).unwrap();
    let (c, _) = train(&set, &small(12, 5)).unwrap();
    assert_eq!(weights(&a), weights(&b), "same seed, same weights");
    assert_ne!(weights(&a), weights(&c), "another seed, other weights");
    assert_eq!(report.steps, 12 * set.labeled_actors().div_ceil(64), "budget = epochs x batches");
    let trained = evaluate(&a, &test).unwrap();
    assert!(trained.moving.actors > 100, "{:?}", trained.moving);
    assert!(
        trained.moving.min_ade < 0.5 * untrained.moving.min_ade,
        "training did not learn: {:?} vs untrained {:?}",
        trained.moving,
        untrained.moving
    );
    assert!(trained.moving.min_ade <= trained.moving.mean_ade);
    let by: u64 = trained.by_action.iter().map(|(_, s)| s.actors).sum();
    assert_eq!(by, trained.overall.actors);
}

#[test]
fn checkpoints_round_trip_and_bad_files_are_refused() {
    let dir = tessera_testkit::TempDir::new("learn-ckpt");
    let sim = sim();
    let set = half_labeled(&sim, 6);
    let (model, _) = train(&set, &small(1, 2)).unwrap();
    let path = dir.path().join("model.safetensors");
    checkpoint::save(&model, &path).unwrap();
    let back = checkpoint::load(&path).unwrap();
    assert_eq!(back.config(), model.config());
    assert_eq!(weights(&back), weights(&model));
    let x = input_tensor(&set.samples.iter().map(|s| s.features).collect::<Vec<_>>()).unwrap();
    let (p, q) = (model.forward(&x).unwrap(), back.forward(&x).unwrap());
    let v = |t: &candle_core::Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(v(&p.traj), v(&q.traj));
    assert_eq!(v(&p.logits), v(&q.logits));

    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"not a checkpoint").unwrap();
    assert!(matches!(checkpoint::load(&junk), Err(tessera_learn::LearnError::Checkpoint { .. })));
    // A NaN weight is refused, named.
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    bytes[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&junk, &bytes).unwrap();
    let err = checkpoint::load(&junk).unwrap_err().to_string();
    assert!(err.contains("not finite"), "{err}");
    assert!(checkpoint::load(&dir.path().join("missing.safetensors")).is_err());
}

#[test]
fn learned_outputs_are_published_and_scored_like_any_worker() {
    let sim = sim();
    let (model, _) = train(&half_labeled(&sim, 20), &small(2, 1).with_hidden_for(&sim)).unwrap();
    let mut scorer = tessera_score::Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let mut checked = 0;
    for i in 500..510 {
        let scene = learned_scene(&model, &sim.scene(i)).unwrap();
        let msg = encode_scene(&sim, &scene, 0, i, tessera_learn::LEARNED_MODEL_VERSION).unwrap();
        let view = tessera_message::decode(&msg.header, msg.payload()).unwrap();
        let scores = scorer.score(&view).unwrap();
        // Prediction entropy per region, by hand: the learned weights' entropy summed over
        // the detections whose box touches the region.
        let grid = tessera_core::Grid::new(sim.config().extent, GridShape::PAPER);
        let mut expected = vec![0.0f64; grid.len()];
        for d in &scene.outputs.detections {
            let h = categorical_entropy(&d.mixture_weights).unwrap() as f64;
            let mut cells = Vec::new();
            grid.cells_touched(&d.bbox, &mut cells);
            for r in cells {
                expected[grid.index(r).unwrap() as usize] += h;
            }
        }
        for (c, e) in expected.iter().enumerate() {
            let got = scores.pred_entropy[c] as f64;
            assert!((got - e).abs() < 1e-3 * (1.0 + e), "scene {i} region {c}: {got} vs {e}");
        }
        checked += scene.outputs.detections.len();
    }
    assert!(checked > 50);
}

trait HiddenFor {
    fn with_hidden_for(self, sim: &Simulator) -> Self;
}

impl HiddenFor for TrainConfig {
    /// The scene embedding is the trunk width: match the simulator's message dimension.
    fn with_hidden_for(mut self, sim: &Simulator) -> Self {
        self.model.hidden = sim.config().scene_embedding_dim as usize;
        self
    }
}
