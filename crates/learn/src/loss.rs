//! The training loss under partial supervision (the paper's eq. 6, prediction part):
//!
//! ```text
//! ℒ = Σ_{i labeled} [ smoothL1(τ_{i,k*} − y_i) + CE(π_i, k*) ]  +  λ · Σ_pairs rank(l̂, l)
//! ```
//!
//! * **MTP** (Cui et al. 2019): `k*` is the mode whose trajectory is closest to the truth in
//!   ADE; only it is regressed (smooth L1, averaged over its `2T` coordinates), and the mode
//!   probabilities `π = softmax(logits)` are trained by cross-entropy towards `k*`.
//! * **Masking**: only the rows of labeled actors are gathered before anything is computed,
//!   so an unlabeled actor's target is never read: its value, even NaN, changes nothing.
//! * **Sum, not mean**, over labeled actors (the paper's note): a sparsely labeled scene's
//!   actors weigh what a densely labeled scene's do.
//! * **LearnLoss** (Yoo & Kweon 2019), trained on the prediction loss only: the labeled
//!   actors of a batch are paired (first half with second half), and the predicted losses
//!   `l̂` ranked like the (detached) true losses `l` with the margin loss
//!   `max(0, −sign(l_i − l_j) · (l̂_i − l̂_j) + ξ)`, ξ = 1, summed, weighted λ = 0.001.

use candle_core::{D, Device, Tensor};

use crate::LearnError;
use crate::model::Forward;

/// The paper's LearnLoss margin ξ.
pub const LEARNLOSS_MARGIN: f64 = 1.0;
/// The paper's LearnLoss weight λ.
pub const LEARNLOSS_WEIGHT: f64 = 0.001;

/// The loss's hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossConfig {
    /// Ranking margin ξ.
    pub margin: f64,
    /// Weight λ of the ranking loss.
    pub learnloss_weight: f64,
}

impl Default for LossConfig {
    fn default() -> Self {
        LossConfig { margin: LEARNLOSS_MARGIN, learnloss_weight: LEARNLOSS_WEIGHT }
    }
}

/// A batch's loss.
#[derive(Debug, Clone)]
pub struct Loss {
    /// The scalar to back-propagate.
    pub total: Tensor,
    /// Σ of the MTP loss over labeled actors.
    pub mtp_sum: f64,
    /// Σ of the ranking loss over pairs.
    pub ranking_sum: f64,
    /// Labeled actors that contributed.
    pub labeled: usize,
}

/// The loss of a batch: `futures[i]` is row `i`'s target (`None` for a false positive),
/// `labeled[i]` whether its label was received. `None` when no row is labeled.
pub fn batch_loss(
    fwd: &Forward,
    futures: &[Option<&[[f32; 2]]>],
    labeled: &[bool],
    config: LossConfig,
) -> Result<Option<Loss>, LearnError> {
    let (n, k, t, _) = fwd.traj.dims4()?;
    if futures.len() != n || labeled.len() != n {
        return Err(LearnError::BatchShape { rows: n, futures: futures.len(), labeled: labeled.len() });
    }
    let rows: Vec<u32> = (0..n).filter(|&i| labeled[i] && futures[i].is_some()).map(|i| i as u32).collect();
    if rows.is_empty() {
        return Ok(None);
    }
    let m = rows.len();
    let mut y: Vec<f32> = Vec::with_capacity(m * t * 2);
    for &r in &rows {
        let f = futures[r as usize].expect("filtered above");
        if f.len() != t {
            return Err(LearnError::Horizon { expected: t, found: f.len() });
        }
        if f.iter().flatten().any(|v| !v.is_finite()) {
            return Err(LearnError::NonFiniteTarget { row: r as usize });
        }
        y.extend(f.iter().flatten());
    }
    let dev = Device::Cpu;
    let idx = Tensor::from_vec(rows, m, &dev)?;
    let traj = fwd.traj.index_select(&idx, 0)?;
    let logits = fwd.logits.index_select(&idx, 0)?;
    let y = Tensor::from_vec(y, (m, 1, t, 2), &dev)?;
    // k*: the mode of least ADE, on detached values (a choice, not a gradient path).
    let ade = traj.detach().broadcast_sub(&y)?.sqr()?.sum(D::Minus1)?.sqrt()?.mean(D::Minus1)?;
    let best = ade.argmin(1)?;
    let best_v = best.to_vec1::<u32>()?;
    let flat: Vec<u32> = best_v.iter().enumerate().map(|(i, &b)| (i * k) as u32 + b).collect();
    let chosen = traj.reshape((m * k, t * 2))?.index_select(&Tensor::from_vec(flat, m, &dev)?, 0)?;
    let d = (chosen - y.reshape((m, t * 2))?)?.abs()?;
    let small = d.minimum(1.0)?;
    let reg = ((small.sqr()? * 0.5)? + (d - small)?)?.mean(1)?;
    let log_p = candle_nn::ops::log_softmax(&logits, 1)?;
    let ce = log_p.gather(&best.unsqueeze(1)?, 1)?.squeeze(1)?.neg()?;
    let per = (reg + ce)?;
    let mtp = per.sum_all()?;
    let mut total = mtp.clone();
    let mut ranking_sum = 0.0;
    let half = m / 2;
    if half > 0 && config.learnloss_weight != 0.0 {
        let pl = fwd.predicted_loss.index_select(&idx, 0)?;
        let truth = per.detach();
        let sign = (truth.narrow(0, 0, half)? - truth.narrow(0, half, half)?)?.sign()?;
        let gap = (pl.narrow(0, 0, half)? - pl.narrow(0, half, half)?)?;
        let rank = ((sign * gap)?.neg()? + config.margin)?.relu()?.sum_all()?;
        ranking_sum = rank.to_scalar::<f32>()? as f64;
        total = (total + (rank * config.learnloss_weight)?)?;
    }
    Ok(Some(Loss { mtp_sum: mtp.to_scalar::<f32>()? as f64, total, ranking_sum, labeled: m }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fwd(traj: Vec<f32>, logits: Vec<f32>, pl: Vec<f32>, n: usize, k: usize, t: usize) -> Forward {
        let dev = Device::Cpu;
        Forward {
            traj: Tensor::from_vec(traj, (n, k, t, 2), &dev).unwrap(),
            logits: Tensor::from_vec(logits, (n, k), &dev).unwrap(),
            predicted_loss: Tensor::from_vec(pl, n, &dev).unwrap(),
            features: Tensor::zeros((n, 1), candle_core::DType::F32, &dev).unwrap(),
        }
    }

    #[test]
    fn closed_form_on_a_tiny_case() {
        // One actor, K = 2, T = 1: modes at (0, 0) and (3, 0), truth (2.5, 0.5): mode 1 is
        // closer; its errors are (0.5, −0.5): smooth L1 0.125 each, mean 0.125; the mode
        // probabilities are softmax(0, ln 3) = (1/4, 3/4): CE = −ln(3/4).
        let f = fwd(vec![0.0, 0.0, 3.0, 0.0], vec![0.0, 3f32.ln()], vec![0.0], 1, 2, 1);
        let y = [[2.5f32, 0.5]];
        let l = batch_loss(&f, &[Some(&y)], &[true], LossConfig::default()).unwrap().unwrap();
        let expected = 0.125 + -(0.75f64).ln();
        assert!((l.mtp_sum - expected).abs() < 1e-6, "{} vs {expected}", l.mtp_sum);
        assert_eq!(l.labeled, 1);
        // A large error is linear: |5 − 0| − 0.5 on x, 0.5·0.5² on y.
        let y = [[-5.0f32, 0.5]];
        let l = batch_loss(&f, &[Some(&y)], &[true], LossConfig::default()).unwrap().unwrap();
        let expected = (4.5 + 0.125) / 2.0 + -(0.25f64).ln();
        assert!((l.mtp_sum - expected).abs() < 1e-5, "{} vs {expected}", l.mtp_sum);
    }

    #[test]
    fn sums_over_labeled_actors_and_ranks_pairs() {
        // Two actors, K = 1, T = 1: losses are smooth L1 only (CE of one mode is 0).
        let f = fwd(vec![0.0, 0.0, 0.0, 0.0], vec![0.0, 0.0], vec![0.2, 0.5], 2, 1, 1);
        let (a, b) = ([[0.5f32, 0.0]], [[3.0f32, 0.0]]);
        let la = 0.125 / 2.0; // x: 0.5·0.5², y: 0 → mean over 2 coordinates
        let lb = 2.5 / 2.0;
        let both =
            batch_loss(&f, &[Some(&a), Some(&b)], &[true, true], LossConfig::default()).unwrap().unwrap();
        assert!((both.mtp_sum - (la + lb)).abs() < 1e-6, "a sum, not a mean: {}", both.mtp_sum);
        // l_a < l_b and l̂_a = 0.2 < l̂_b = 0.5: the ranking loss is max(0, −(−1)(−0.3) + 1) = 0.7.
        assert!((both.ranking_sum - 0.7).abs() < 1e-6, "{}", both.ranking_sum);
        let total = both.total.to_scalar::<f32>().unwrap() as f64;
        assert!((total - (la + lb + 0.001 * 0.7)).abs() < 1e-6);
        let one =
            batch_loss(&f, &[Some(&a), Some(&b)], &[true, false], LossConfig::default()).unwrap().unwrap();
        assert!((one.mtp_sum - la).abs() < 1e-7 && one.labeled == 1 && one.ranking_sum == 0.0);
        assert!(batch_loss(&f, &[None, Some(&b)], &[true, false], LossConfig::default()).unwrap().is_none());
    }

    #[test]
    fn a_labeled_non_finite_target_is_an_error() {
        let f = fwd(vec![0.0, 0.0], vec![0.0], vec![0.0], 1, 1, 1);
        let y = [[f32::NAN, 0.0]];
        assert!(matches!(
            batch_loss(&f, &[Some(&y)], &[true], LossConfig::default()),
            Err(LearnError::NonFiniteTarget { row: 0 })
        ));
        // Unlabeled, it is never read.
        assert!(batch_loss(&f, &[Some(&y)], &[false], LossConfig::default()).unwrap().is_none());
    }
}
