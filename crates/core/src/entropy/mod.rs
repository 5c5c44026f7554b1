//! The paper's two uncertainty measures.
//!
//! * **Detection entropy** `H_D` (paper eq. 10): the binary entropy of an anchor's
//!   probability, `-(p ln p + (1-p) ln(1-p))`, natural log, with `0 · ln 0 = 0`, so `p = 0` and
//!   `p = 1` give 0 and `p = ½` gives `ln 2`. A region's score sums it over its anchors.
//! * **Prediction entropy** `H_P` (paper eq. 11): the entropy `-Σ πₖ ln πₖ` of the categorical
//!   distribution given by an actor's Gaussian-mixture mode weights. A region's score sums it
//!   over its actors.
//!
//! Inputs are validated, never clamped: a probability outside `[0, 1]`, NaN or infinite is a
//! [`ProbabilityError`]; mixture weights must be finite, in `[0, 1]` and sum to 1 within
//! [`MIXTURE_SUM_TOLERANCE`], or they are a [`MixtureError`].
//!
//! The scalar functions compute in `f64` with the standard library's `ln` and are the
//! reference. [`binary_entropy_into`] is the aggregator's hot loop over whole anchor maps: a
//! polynomial `ln` written so the compiler vectorises it, dispatched at run time to the widest
//! instruction set the CPU has (see [`kernel_isa`]); it agrees with the reference to
//! [`KERNEL_MAX_ABS_ERROR`].

mod kernel;

pub use kernel::{
    KERNEL_MAX_ABS_ERROR, binary_entropy_add_into, binary_entropy_into, categorical_entropies_unchecked,
    categorical_entropy_unchecked, kernel_isa,
};

use crate::{Domain, ErrorDomain};

/// How far from 1 the mixture weights of one actor may sum (absolute), to allow for the
/// rounding of a softmax computed in `f32` (or `f16`) by the model.
pub const MIXTURE_SUM_TOLERANCE: f32 = 1e-3;

/// Why an anchor probability (or a slice of them) was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProbabilityError {
    /// NaN or ±infinity.
    #[error("probability at index {index} is {value}, not a finite number")]
    NotFinite {
        /// Position in the slice (0 for a single value).
        index: usize,
        /// The value.
        value: f32,
    },
    /// Finite but outside `[0, 1]`.
    #[error("probability at index {index} is {value}, outside [0, 1]")]
    OutOfRange {
        /// Position in the slice (0 for a single value).
        index: usize,
        /// The value.
        value: f32,
    },
    /// The output buffer does not match the input.
    #[error("output buffer holds {out} values for {probs} probabilities")]
    LengthMismatch {
        /// Input length.
        probs: usize,
        /// Output length.
        out: usize,
    },
}

impl ErrorDomain for ProbabilityError {
    fn domain(&self) -> Domain {
        match self {
            ProbabilityError::LengthMismatch { .. } => Domain::Internal,
            _ => Domain::User,
        }
    }
}

/// Why a set of mixture weights was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MixtureError {
    /// No weights at all (K = 0).
    #[error("mixture has no modes")]
    Empty,
    /// A weight is NaN or infinite.
    #[error("mixture weight {index} is {value}, not a finite number")]
    NotFinite {
        /// Mode index.
        index: usize,
        /// The value.
        value: f32,
    },
    /// A weight is outside `[0, 1]`.
    #[error("mixture weight {index} is {value}, outside [0, 1]")]
    OutOfRange {
        /// Mode index.
        index: usize,
        /// The value.
        value: f32,
    },
    /// The weights do not sum to 1 within [`MIXTURE_SUM_TOLERANCE`].
    #[error("mixture weights sum to {sum}, not 1 (tolerance {MIXTURE_SUM_TOLERANCE})")]
    SumNotOne {
        /// Their sum.
        sum: f64,
    },
}

impl ErrorDomain for MixtureError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

/// Checks one probability.
pub fn check_probability(index: usize, p: f32) -> Result<(), ProbabilityError> {
    if !p.is_finite() {
        Err(ProbabilityError::NotFinite { index, value: p })
    } else if !(0.0..=1.0).contains(&p) {
        Err(ProbabilityError::OutOfRange { index, value: p })
    } else {
        Ok(())
    }
}

/// `H_D(p)`, validated, computed in f64 (the reference).
pub fn binary_entropy(p: f32) -> Result<f32, ProbabilityError> {
    check_probability(0, p)?;
    Ok(reference::binary_entropy(p as f64) as f32)
}

/// `H_P(π)`, validated, computed in f64.
pub fn categorical_entropy(weights: &[f32]) -> Result<f32, MixtureError> {
    check_mixture(weights)?;
    Ok(reference::categorical_entropy(weights) as f32)
}

/// Checks mixture weights without computing their entropy.
pub fn check_mixture(weights: &[f32]) -> Result<(), MixtureError> {
    if weights.is_empty() {
        return Err(MixtureError::Empty);
    }
    let mut sum = 0.0f64;
    for (index, &w) in weights.iter().enumerate() {
        if !w.is_finite() {
            return Err(MixtureError::NotFinite { index, value: w });
        }
        if !(0.0..=1.0).contains(&w) {
            return Err(MixtureError::OutOfRange { index, value: w });
        }
        sum += w as f64;
    }
    if (sum - 1.0).abs() > MIXTURE_SUM_TOLERANCE as f64 {
        return Err(MixtureError::SumNotOne { sum });
    }
    Ok(())
}

/// Unvalidated f64 formulas, straight from the paper: the reference every fast path and every
/// stage's scoring is tested against. Callers validate first.
pub mod reference {
    /// `x ln x` with `0 ln 0 = 0`.
    pub fn x_ln_x(x: f64) -> f64 {
        if x == 0.0 { 0.0 } else { x * x.ln() }
    }

    /// `-(p ln p + (1-p) ln(1-p))`.
    pub fn binary_entropy(p: f64) -> f64 {
        -(x_ln_x(p) + x_ln_x(1.0 - p))
    }

    /// `-Σ πₖ ln πₖ`.
    pub fn categorical_entropy(weights: &[f32]) -> f64 {
        -weights.iter().map(|&w| x_ln_x(w as f64)).sum::<f64>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::LN_2;

    #[test]
    fn binary_entropy_closed_forms() {
        assert_eq!(binary_entropy(0.0).unwrap(), 0.0);
        assert_eq!(binary_entropy(1.0).unwrap(), 0.0);
        assert!((binary_entropy(0.5).unwrap() as f64 - LN_2).abs() < 1e-7);
        let p = 0.1f64;
        let closed = -(p * p.ln() + 0.9 * 0.9f64.ln());
        assert!((binary_entropy(0.1).unwrap() as f64 - closed).abs() < 1e-7);
    }

    #[test]
    fn binary_entropy_rejects_what_is_not_a_probability() {
        assert!(matches!(binary_entropy(f32::NAN), Err(ProbabilityError::NotFinite { .. })));
        assert!(matches!(binary_entropy(f32::NEG_INFINITY), Err(ProbabilityError::NotFinite { .. })));
        assert!(matches!(binary_entropy(1.0001), Err(ProbabilityError::OutOfRange { .. })));
        assert!(matches!(binary_entropy(-0.0001), Err(ProbabilityError::OutOfRange { .. })));
    }

    #[test]
    fn categorical_entropy_closed_forms() {
        for k in 1..=12usize {
            let w = vec![1.0 / k as f32; k];
            let h = categorical_entropy(&w).unwrap() as f64;
            assert!((h - (k as f64).ln()).abs() < 1e-5, "K={k}: {h}");
        }
        assert_eq!(categorical_entropy(&[1.0, 0.0, 0.0]).unwrap(), 0.0);
    }

    #[test]
    fn categorical_entropy_rejects_bad_weights() {
        assert_eq!(categorical_entropy(&[]), Err(MixtureError::Empty));
        assert!(matches!(
            categorical_entropy(&[0.5, f32::NAN]),
            Err(MixtureError::NotFinite { index: 1, .. })
        ));
        assert!(matches!(categorical_entropy(&[1.5, -0.5]), Err(MixtureError::OutOfRange { index: 0, .. })));
        assert!(matches!(categorical_entropy(&[0.5, 0.4]), Err(MixtureError::SumNotOne { .. })));
        // Within tolerance is accepted.
        assert!(categorical_entropy(&[0.5, 0.5005]).is_ok());
    }
}
