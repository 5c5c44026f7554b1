//! The network: a per-detection MLP trunk with three heads — K trajectories, K mode logits
//! (MTP, Cui et al. 2019) and a LearnLoss head (Yoo & Kweon 2019) — whose trunk features,
//! averaged over a scene's detections, are the scene embedding for Core-Set.
//!
//! Parameters are candle [`Var`]s initialised from a seeded [`SimRng`] stream (candle's CPU
//! device cannot be seeded), PyTorch's `Linear` rule: `U(−1/√fan_in, 1/√fan_in)`.

use candle_core::{DType, Device, Tensor, Var};
use serde::{Deserialize, Serialize};
use tessera_sim::SimRng;

use crate::LearnError;
use crate::features::FEATURES;

/// Trajectory outputs are in units of this many metres (keeps the head's outputs O(1)).
pub const TRAJ_SCALE: f64 = 10.0;

/// The network's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Trunk width (also the scene-embedding dimension).
    pub hidden: usize,
    /// Mixture modes K.
    pub modes: usize,
    /// Future points per trajectory.
    pub horizon: usize,
    /// Width of the LearnLoss head's hidden layer.
    pub loss_hidden: usize,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig { hidden: 128, modes: 6, horizon: 6, loss_hidden: 32 }
    }
}

impl ModelConfig {
    /// Checks every size is usable.
    pub fn validate(&self) -> Result<(), LearnError> {
        for (field, v, max) in [
            ("hidden", self.hidden, 4096),
            ("modes", self.modes, 64),
            ("horizon", self.horizon, 100),
            ("loss_hidden", self.loss_hidden, 4096),
        ] {
            if v == 0 || v > max {
                return Err(LearnError::BadConfig { field, value: v as f64, expected: "1..=max" });
            }
        }
        Ok(())
    }

    /// `(name, [out, in])` of every weight matrix and `(name, [out])` of every bias, in a
    /// fixed order (the checkpoint's tensor names).
    pub fn parameter_shapes(&self) -> Vec<(&'static str, Vec<usize>)> {
        let (h, k, t, l) = (self.hidden, self.modes, self.horizon, self.loss_hidden);
        vec![
            ("trunk.0.weight", vec![h, FEATURES]),
            ("trunk.0.bias", vec![h]),
            ("trunk.1.weight", vec![h, h]),
            ("trunk.1.bias", vec![h]),
            ("traj.weight", vec![k * t * 2, h]),
            ("traj.bias", vec![k * t * 2]),
            ("modes.weight", vec![k, h]),
            ("modes.bias", vec![k]),
            ("loss.0.weight", vec![l, h]),
            ("loss.0.bias", vec![l]),
            ("loss.1.weight", vec![1, l]),
            ("loss.1.bias", vec![1]),
        ]
    }
}

/// The learned MTP predictor.
#[derive(Debug, Clone)]
pub struct MtpModel {
    config: ModelConfig,
    params: Vec<(&'static str, Var)>,
}

/// What the network outputs for `N` detections.
#[derive(Debug, Clone)]
pub struct Forward {
    /// `[N, K, T, 2]` trajectories in the detection frame (m).
    pub traj: Tensor,
    /// `[N, K]` mode logits.
    pub logits: Tensor,
    /// `[N]` predicted loss (softplus, ≥ 0).
    pub predicted_loss: Tensor,
    /// `[N, hidden]` trunk features.
    pub features: Tensor,
}

impl MtpModel {
    /// A freshly initialised model; the same seed gives the same weights.
    pub fn new(config: ModelConfig, seed: u64) -> Result<Self, LearnError> {
        config.validate()?;
        let mut rng = SimRng::from_seed(seed);
        let params = config
            .parameter_shapes()
            .into_iter()
            .map(|(name, shape)| {
                let fan_in = if shape.len() == 2 { shape[1] } else { param_fan_in(&config, name) };
                let bound = 1.0 / (fan_in as f64).sqrt();
                let n: usize = shape.iter().product();
                let values: Vec<f32> = (0..n).map(|_| rng.range(-bound, bound) as f32).collect();
                let t = Tensor::from_vec(values, shape, &Device::Cpu)?;
                Ok((name, Var::from_tensor(&t)?))
            })
            .collect::<Result<_, LearnError>>()?;
        Ok(MtpModel { config, params })
    }

    /// A model from named tensors (a checkpoint); every shape must match `config`.
    pub fn from_tensors(
        config: ModelConfig,
        mut get: impl FnMut(&str) -> Option<Tensor>,
    ) -> Result<Self, LearnError> {
        config.validate()?;
        let params = config
            .parameter_shapes()
            .into_iter()
            .map(|(name, shape)| {
                let t = get(name).ok_or(LearnError::MissingTensor { name })?;
                if t.dims() != shape.as_slice() {
                    return Err(LearnError::TensorShape { name, expected: shape, found: t.dims().to_vec() });
                }
                let t = t.to_dtype(DType::F32)?;
                let values = t.flatten_all()?.to_vec1::<f32>()?;
                if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                    return Err(LearnError::NonFiniteWeight { name, index: i });
                }
                Ok((name, Var::from_tensor(&t)?))
            })
            .collect::<Result<_, LearnError>>()?;
        Ok(MtpModel { config, params })
    }

    /// The shape.
    pub fn config(&self) -> ModelConfig {
        self.config
    }

    /// The parameters, in [`ModelConfig::parameter_shapes`] order.
    pub fn params(&self) -> &[(&'static str, Var)] {
        &self.params
    }

    /// The trainable variables (for the optimiser).
    pub fn vars(&self) -> Vec<Var> {
        self.params.iter().map(|(_, v)| v.clone()).collect()
    }

    fn p(&self, i: usize) -> &Tensor {
        self.params[i].1.as_tensor()
    }

    /// The forward pass over `x` (`[N, FEATURES]`).
    pub fn forward(&self, x: &Tensor) -> Result<Forward, LearnError> {
        let n = x.dim(0)?;
        let (k, t) = (self.config.modes, self.config.horizon);
        let linear = |x: &Tensor, w: usize| -> candle_core::Result<Tensor> {
            x.matmul(&self.p(w).t()?)?.broadcast_add(self.p(w + 1))
        };
        let h1 = linear(x, 0)?.relu()?;
        let h = linear(&h1, 2)?.relu()?;
        let traj = (linear(&h, 4)? * TRAJ_SCALE)?.reshape((n, k, t, 2))?;
        let logits = linear(&h, 6)?;
        let raw = linear(&linear(&h, 8)?.relu()?, 10)?.squeeze(1)?;
        // softplus(x) = relu(x) + ln(1 + e^−|x|): stable for any x.
        let predicted_loss = (raw.relu()? + (raw.abs()?.neg()?.exp()? + 1.0)?.log()?)?;
        Ok(Forward { traj, logits, predicted_loss, features: h })
    }
}

/// Biases take their layer's fan-in.
fn param_fan_in(config: &ModelConfig, name: &str) -> usize {
    match name {
        "trunk.0.bias" => FEATURES,
        "loss.1.bias" => config.loss_hidden,
        _ => config.hidden,
    }
}

/// A `[rows, FEATURES]` input tensor.
pub fn input_tensor(rows: &[[f32; FEATURES]]) -> Result<Tensor, LearnError> {
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    Ok(Tensor::from_vec(flat, (rows.len(), FEATURES), &Device::Cpu)?)
}
