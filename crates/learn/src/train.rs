//! Budgeted training (Li et al. 2020) of the MTP model on the labeled actors of a
//! partially labeled set.
//!
//! The schedule scales with the dataset: `epochs × ⌈labeled / batch⌉` steps, the learning
//! rate decaying linearly from its initial value to 0 over exactly those steps (Li et al.'s
//! best budget-aware schedule). AdamW; batches drawn by a seeded Fisher–Yates shuffle per
//! epoch, so a seed fixes the run.
//!
//! Only labeled actors enter a batch. That is the masked loss ([`crate::loss`]) evaluated
//! without the work it would discard: the network is per detection (its scene context is
//! in the input features, computed from every detection whether labeled or not), so an
//! unlabeled row's forward pass affects no labeled row, and the loss never reads it.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use tessera_sim::{SimRng, Simulator};

use crate::LearnError;
use crate::features::{Sample, scene_samples};
use crate::loss::{LossConfig, batch_loss};
use crate::model::{ModelConfig, MtpModel, input_tensor};

/// Detections of labeled scenes, with which of them carry a received label.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrainingSet {
    /// Every detection of every labeled scene.
    pub samples: Vec<Sample>,
    /// Whether `samples[i]`'s actor was labeled (its label received).
    pub labeled: Vec<bool>,
}

impl TrainingSet {
    /// The detections of the scenes of `labels` (scene id → labeled track ids, e.g. a
    /// manifest's `track_ids`), their actors labeled where the track id is listed.
    pub fn build(sim: &Simulator, labels: &BTreeMap<u64, BTreeSet<u64>>) -> Result<Self, LearnError> {
        let mut cache = BTreeMap::new();
        for &id in labels.keys() {
            cache.insert(id, scene_samples(&sim.scene(id))?);
        }
        Self::from_samples(|id| cache.get(&id).map(Vec::as_slice), labels)
    }

    /// As [`Self::build`], from already computed samples per scene (`samples_of(scene_id)`).
    pub fn from_samples<'a>(
        samples_of: impl Fn(u64) -> Option<&'a [Sample]>,
        labels: &BTreeMap<u64, BTreeSet<u64>>,
    ) -> Result<Self, LearnError> {
        let mut set = TrainingSet::default();
        for (&scene_id, tracks) in labels {
            let samples = samples_of(scene_id).ok_or(LearnError::UnknownScene { scene_id })?;
            for s in samples {
                set.labeled.push(s.track_id.is_some_and(|t| tracks.contains(&t)) && s.future.is_some());
                set.samples.push(s.clone());
            }
        }
        Ok(set)
    }

    /// Labeled actors.
    pub fn labeled_actors(&self) -> usize {
        self.labeled.iter().filter(|&&l| l).count()
    }
}

/// How to train.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainConfig {
    /// The network.
    pub model: ModelConfig,
    /// Passes over the labeled actors (the budget scales with their number).
    pub epochs: usize,
    /// Labeled actors per step.
    pub batch_size: usize,
    /// Initial learning rate (linearly decayed to 0).
    pub learning_rate: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// The loss.
    pub loss: LossConfig,
    /// Seed of the initial weights and the batch order.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            model: ModelConfig::default(),
            epochs: 30,
            batch_size: 128,
            learning_rate: 2e-3,
            weight_decay: 1e-4,
            loss: LossConfig::default(),
            seed: 0,
        }
    }
}

impl TrainConfig {
    /// Checks every value.
    pub fn validate(&self) -> Result<(), LearnError> {
        self.model.validate()?;
        let bad = |field, value: f64, expected| Err(LearnError::BadConfig { field, value, expected });
        if self.epochs == 0 || self.epochs > 10_000 {
            return bad("epochs", self.epochs as f64, "1..=10000");
        }
        if self.batch_size == 0 {
            return bad("batch_size", 0.0, ">= 1");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate", self.learning_rate, "finite, > 0");
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad("weight_decay", self.weight_decay, "finite, >= 0");
        }
        if !(self.loss.margin.is_finite()
            && self.loss.learnloss_weight.is_finite()
            && self.loss.learnloss_weight >= 0.0)
        {
            return bad("loss", self.loss.learnloss_weight, "finite margin, weight >= 0");
        }
        Ok(())
    }
}

/// What a training run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainReport {
    /// Labeled actors trained on.
    pub labeled_actors: usize,
    /// Optimiser steps (the budget).
    pub steps: usize,
    /// Epochs.
    pub epochs: usize,
    /// Wall time (s).
    pub seconds: f64,
    /// Mean MTP loss per labeled actor over the last epoch.
    pub last_epoch_loss: f64,
}

impl TrainReport {
    /// Training throughput: labeled actors × epochs per second.
    pub fn actor_epochs_per_second(&self) -> f64 {
        if self.seconds > 0.0 { (self.labeled_actors * self.epochs) as f64 / self.seconds } else { 0.0 }
    }
}

/// Trains a fresh model (seed `config.seed`) on the labeled actors of `set`.
pub fn train(set: &TrainingSet, config: &TrainConfig) -> Result<(MtpModel, TrainReport), LearnError> {
    config.validate()?;
    let started = Instant::now();
    let model = MtpModel::new(config.model, config.seed)?;
    let mut rows: Vec<usize> = (0..set.samples.len()).filter(|&i| set.labeled[i]).collect();
    let n = rows.len();
    let per_epoch = n.div_ceil(config.batch_size);
    let total = per_epoch * config.epochs;
    let params =
        ParamsAdamW { lr: config.learning_rate, weight_decay: config.weight_decay, ..Default::default() };
    let mut opt = AdamW::new(model.vars(), params)?;
    let mut rng = SimRng::from_seed(config.seed ^ 0x5eed_ba7c);
    let mut step = 0usize;
    let mut last_epoch_loss = 0.0;
    for _ in 0..config.epochs {
        for i in (1..rows.len()).rev() {
            rows.swap(i, rng.below(i as u64 + 1) as usize);
        }
        let mut epoch_sum = 0.0;
        for batch in rows.chunks(config.batch_size) {
            opt.set_learning_rate(config.learning_rate * (1.0 - step as f64 / total as f64));
            let x = input_tensor(&batch.iter().map(|&i| set.samples[i].features).collect::<Vec<_>>())?;
            let futures: Vec<Option<&[[f32; 2]]>> =
                batch.iter().map(|&i| set.samples[i].future.as_deref()).collect();
            let fwd = model.forward(&x)?;
            let loss = batch_loss(&fwd, &futures, &vec![true; batch.len()], config.loss)?
                .expect("every row of a batch is labeled");
            if !loss.mtp_sum.is_finite() {
                return Err(LearnError::Diverged { step, loss: loss.mtp_sum });
            }
            epoch_sum += loss.mtp_sum;
            opt.backward_step(&loss.total)?;
            step += 1;
        }
        last_epoch_loss = if n > 0 { epoch_sum / n as f64 } else { 0.0 };
    }
    let report = TrainReport {
        labeled_actors: n,
        steps: step,
        epochs: config.epochs,
        seconds: started.elapsed().as_secs_f64(),
        last_epoch_loss,
    };
    Ok((model, report))
}
