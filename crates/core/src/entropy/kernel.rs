//! The vectorised binary-entropy kernel over whole anchor maps.
//!
//! Binary entropy over an anchor map is bound by `ln`, not by memory: the standard library's
//! scalar `ln` costs 7–9 ns per element, a polynomial `ln` vectorised ~1 ns. The kernel is
//! therefore one branch-free loop — validate, two polynomial logarithms, combine — written
//! element-wise into an output buffer (summing per region in the same loop would not
//! vectorise), compiled three times (generic x86-64 / aarch64, AVX2+FMA, AVX-512) and chosen
//! once at run time with CPU-feature detection, so the binary runs on any x86-64.

use std::sync::OnceLock;

use super::{ProbabilityError, check_probability};

/// The largest absolute difference between [`binary_entropy_into`] and the f64 reference
/// over all of `[0, 1]`, as checked by the tests (the polynomial `ln` has a relative error
/// of about 1e-7; `1 - p` rounds in f32).
pub const KERNEL_MAX_ABS_ERROR: f32 = 2e-6;

/// `out[i] = H_D(probs[i])` for a whole slice, validating every element in the same pass.
///
/// On invalid input nothing is promised about `out`'s contents and the error names the
/// first offending index.
pub fn binary_entropy_into(probs: &[f32], out: &mut [f32]) -> Result<(), ProbabilityError> {
    if probs.len() != out.len() {
        return Err(ProbabilityError::LengthMismatch { probs: probs.len(), out: out.len() });
    }
    let kernel = selected().1;
    // SAFETY: `selected` only returns kernels whose target features the CPU has.
    let all_valid = unsafe { (kernel.set)(probs, out) };
    first_invalid(probs, all_valid)
}

/// `acc[i] += H_D(probs[i])` for a whole slice, validating every element in the same pass:
/// the aggregator sums the rows of a region block into one accumulator row this way, with no
/// intermediate buffer. On invalid input `acc` is unspecified and the error names the first
/// offending index.
pub fn binary_entropy_add_into(probs: &[f32], acc: &mut [f32]) -> Result<(), ProbabilityError> {
    if probs.len() != acc.len() {
        return Err(ProbabilityError::LengthMismatch { probs: probs.len(), out: acc.len() });
    }
    let kernel = selected().1;
    // SAFETY: as in `binary_entropy_into`.
    let all_valid = unsafe { (kernel.add)(probs, acc) };
    first_invalid(probs, all_valid)
}

fn first_invalid(probs: &[f32], all_valid: bool) -> Result<(), ProbabilityError> {
    if all_valid {
        return Ok(());
    }
    for (index, &p) in probs.iter().enumerate() {
        check_probability(index, p)?;
    }
    unreachable!("the kernel reported an invalid probability that the scalar check accepts")
}

/// `-Σ πₖ ln πₖ` with the kernel's polynomial `ln`, in f32, for weights already validated
/// (`check_mixture`). Agrees with [`super::categorical_entropy`] to `K · KERNEL_MAX_ABS_ERROR`.
pub fn categorical_entropy_unchecked(weights: &[f32]) -> f32 {
    -weights.iter().map(|&w| w * ln_approx(w)).sum::<f32>()
}

/// The prediction entropies of many actors at once: `weights` holds `out.len()` mixtures of
/// `k` validated weights each, back to back; `terms` is scratch of the same length as
/// `weights`. One vectorised pass computes every `-π ln π`, then each mixture's `k` terms are
/// summed — the aggregator's per-scene path, much faster than one call per actor.
pub fn categorical_entropies_unchecked(weights: &[f32], k: usize, terms: &mut [f32], out: &mut [f32]) {
    assert!(k > 0 && weights.len() == k * out.len() && terms.len() == weights.len(), "mixture batch shapes");
    // SAFETY: as in `binary_entropy_into`.
    unsafe { (selected().1.xlnx)(weights, terms) };
    for (o, t) in out.iter_mut().zip(terms.chunks_exact(k)) {
        *o = t.iter().sum();
    }
}

/// The instruction set the kernel was dispatched to on this CPU (`"avx512f"`, `"avx2+fma"` or
/// `"generic"`), for benchmark reports.
pub fn kernel_isa() -> &'static str {
    selected().0
}

type KernelFn = unsafe fn(&[f32], &mut [f32]) -> bool;

/// One compiled variant: `set` writes `out[i] = H_D(p[i])`, `add` does `out[i] += H_D(p[i])`,
/// `xlnx` writes `out[i] = -p[i] ln p[i]`.
#[derive(Clone, Copy)]
struct Kernel {
    set: KernelFn,
    add: KernelFn,
    xlnx: KernelFn,
}

fn selected() -> (&'static str, Kernel) {
    static SELECTED: OnceLock<(&'static str, Kernel)> = OnceLock::new();
    *SELECTED.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                return (
                    "avx512f",
                    Kernel { set: x86::avx512::<false>, add: x86::avx512::<true>, xlnx: x86::avx512_xlnx },
                );
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return (
                    "avx2+fma",
                    Kernel { set: x86::avx2::<false>, add: x86::avx2::<true>, xlnx: x86::avx2_xlnx },
                );
            }
        }
        ("generic", Kernel { set: generic::<false>, add: generic::<true>, xlnx: generic_xlnx })
    })
}

/// # Safety
/// Always safe; `unsafe` only to share the kernel signature.
unsafe fn generic<const ADD: bool>(probs: &[f32], out: &mut [f32]) -> bool {
    body::<ADD>(probs, out)
}

/// # Safety
/// Always safe; `unsafe` only to share the kernel signature.
unsafe fn generic_xlnx(p: &[f32], out: &mut [f32]) -> bool {
    xlnx_body(p, out)
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2_xlnx(p: &[f32], out: &mut [f32]) -> bool {
        super::xlnx_body(p, out)
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512_xlnx(p: &[f32], out: &mut [f32]) -> bool {
        super::xlnx_body(p, out)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2<const ADD: bool>(probs: &[f32], out: &mut [f32]) -> bool {
        super::body::<ADD>(probs, out)
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512<const ADD: bool>(probs: &[f32], out: &mut [f32]) -> bool {
        super::body::<ADD>(probs, out)
    }
}

/// The loop every variant compiles. Returns whether every input was a valid probability.
#[inline(always)]
fn body<const ADD: bool>(probs: &[f32], out: &mut [f32]) -> bool {
    let mut valid = true;
    for (o, &p) in out.iter_mut().zip(probs) {
        // `!(p >= 0 && p <= 1)` is also true for NaN.
        valid &= (0.0..=1.0).contains(&p);
        let q = 1.0 - p;
        let h = -(p * ln_approx(p) + q * ln_approx(q));
        *o = if ADD { *o + h } else { h };
    }
    valid
}

/// `out[i] = -p[i] ln p[i]` for values already validated to lie in `[0, 1]`.
#[inline(always)]
fn xlnx_body(p: &[f32], out: &mut [f32]) -> bool {
    for (o, &x) in out.iter_mut().zip(p) {
        *o = -(x * ln_approx(x));
    }
    true
}

/// Natural log for `x` in `[0, 1]` (Cephes `logf` polynomial, relative error ~1e-7),
/// branch-free so it vectorises. `x` is raised to the smallest normal `f32` first so that
/// `0 · ln 0` evaluates to `0 · (-87.3) = 0` exactly, as the paper's convention requires.
#[inline(always)]
fn ln_approx(x: f32) -> f32 {
    const SQRT_HALF: f32 = std::f32::consts::FRAC_1_SQRT_2;
    let x = x.max(f32::MIN_POSITIVE);
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 126;
    // Mantissa in [0.5, 1).
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    let small = m < SQRT_HALF;
    e -= small as i32;
    m = if small { m + m } else { m };
    let f = m - 1.0;
    let z = f * f;
    let mut y = 7.037_683_6e-2_f32;
    y = y * f - 1.151_461_1e-1;
    y = y * f + 1.167_699_9e-1;
    y = y * f - 1.242_014_1e-1;
    y = y * f + 1.424_932_3e-1;
    y = y * f - 1.666_805_8e-1;
    y = y * f + 2.000_071_5e-1;
    y = y * f - 2.499_999_4e-1;
    y = y * f + 3.333_333e-1;
    y *= f * z;
    let ef = e as f32;
    y += -2.121_944_4e-4 * ef;
    y += -0.5 * z;
    f + y + 0.693_359_4 * ef
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::entropy::reference;

    fn max_error(probs: &[f32]) -> f64 {
        let mut out = vec![0.0; probs.len()];
        binary_entropy_into(probs, &mut out).unwrap();
        probs
            .iter()
            .zip(&out)
            .map(|(&p, &h)| (h as f64 - reference::binary_entropy(p as f64)).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn kernel_matches_reference_on_a_fine_sweep() {
        let probs: Vec<f32> = (0..=1_000_000).map(|i| i as f32 / 1_000_000.0).collect();
        let err = max_error(&probs);
        assert!(err <= KERNEL_MAX_ABS_ERROR as f64, "max error {err} on {}", kernel_isa());
    }

    #[test]
    fn kernel_matches_reference_near_the_ends_and_on_subnormals() {
        let mut probs = vec![0.0, 1.0, f32::MIN_POSITIVE, 1e-40, 1e-30, 1e-10, 1e-7, 0.5];
        probs.extend((1..200).map(|i| 1.0 - i as f32 * f32::EPSILON / 2.0));
        probs.extend((0..149).map(|i| f32::from_bits(1 << (i % 23)) * (i as f32 + 1.0)));
        assert!(max_error(&probs) <= KERNEL_MAX_ABS_ERROR as f64);
        let mut out = vec![1.0; 2];
        binary_entropy_into(&[0.0, 1.0], &mut out).unwrap();
        assert_eq!(out, [0.0, 0.0]);
    }

    #[test]
    fn kernel_names_the_first_invalid_index() {
        let mut probs = vec![0.3f32; 1000];
        probs[517] = f32::NAN;
        probs[900] = 2.0;
        let mut out = vec![0.0; 1000];
        assert!(matches!(
            binary_entropy_into(&probs, &mut out),
            Err(ProbabilityError::NotFinite { index: 517, .. })
        ));
        probs[517] = -1e-9;
        assert!(matches!(
            binary_entropy_into(&probs, &mut out),
            Err(ProbabilityError::OutOfRange { index: 517, .. })
        ));
        assert!(matches!(
            binary_entropy_into(&probs, &mut out[..3]),
            Err(ProbabilityError::LengthMismatch { probs: 1000, out: 3 })
        ));
    }

    #[test]
    fn add_into_accumulates_the_same_entropies() {
        let probs: Vec<f32> = (0..5003).map(|i| (i as f32 * 0.377) % 1.0).collect();
        let mut once = vec![0.0; probs.len()];
        binary_entropy_into(&probs, &mut once).unwrap();
        let mut acc = vec![1.5f32; probs.len()];
        binary_entropy_add_into(&probs, &mut acc).unwrap();
        binary_entropy_add_into(&probs, &mut acc).unwrap();
        for (a, h) in acc.iter().zip(&once) {
            assert!((a - (1.5 + 2.0 * h)).abs() < 1e-6);
        }
        let mut bad = probs.clone();
        bad[4000] = -0.5;
        assert!(matches!(
            binary_entropy_add_into(&bad, &mut acc),
            Err(ProbabilityError::OutOfRange { index: 4000, .. })
        ));
        assert!(binary_entropy_add_into(&probs, &mut acc[..3]).is_err());
    }

    #[test]
    fn unchecked_mixture_entropy_matches_the_reference() {
        for k in 1..=16usize {
            let uniform = vec![1.0 / k as f32; k];
            let h = categorical_entropy_unchecked(&uniform) as f64;
            assert!((h - (k as f64).ln()).abs() <= k as f64 * KERNEL_MAX_ABS_ERROR as f64, "K={k}");
            let mut peaked = vec![0.0f32; k];
            peaked[0] = 1.0;
            assert_eq!(categorical_entropy_unchecked(&peaked), 0.0);
            let raw: Vec<f32> = (0..k).map(|i| 1.0 + (i * 7 % 5) as f32).collect();
            let sum: f32 = raw.iter().sum();
            let w: Vec<f32> = raw.iter().map(|x| x / sum).collect();
            let r = reference::categorical_entropy(&w);
            assert!(
                (categorical_entropy_unchecked(&w) as f64 - r).abs()
                    <= k as f64 * KERNEL_MAX_ABS_ERROR as f64
            );
        }
    }

    #[test]
    fn batched_mixture_entropies_match_one_at_a_time() {
        let k = 6;
        let weights: Vec<f32> = (0..50)
            .flat_map(|d| {
                let raw: Vec<f32> = (0..k).map(|i| ((d * 13 + i * 7) % 11) as f32 + 0.5).collect();
                let sum: f32 = raw.iter().sum();
                raw.into_iter().map(move |x| x / sum)
            })
            .collect();
        let mut terms = vec![0.0; weights.len()];
        let mut out = vec![0.0; 50];
        categorical_entropies_unchecked(&weights, k, &mut terms, &mut out);
        for (h, w) in out.iter().zip(weights.chunks_exact(k)) {
            assert!((h - categorical_entropy_unchecked(w)).abs() < 1e-6);
        }
    }

    #[test]
    fn every_compiled_variant_agrees_with_the_generic_one() {
        let probs: Vec<f32> = (0..10_007).map(|i| (i as f32 * 0.618_034) % 1.0).collect();
        let mut expect = vec![0.0; probs.len()];
        // SAFETY: the generic kernel has no feature requirement.
        assert!(unsafe { generic::<false>(&probs, &mut expect) });
        let mut got = vec![0.0; probs.len()];
        binary_entropy_into(&probs, &mut got).unwrap();
        // Same operations in the same order: FMA is never used, so results are bit-identical.
        assert_eq!(expect, got, "dispatched to {}", kernel_isa());
    }
}
