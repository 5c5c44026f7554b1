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
    // SAFETY: `selected` only returns a kernel whose target features the CPU has.
    let all_valid = unsafe { kernel(probs, out) };
    if all_valid {
        return Ok(());
    }
    for (index, &p) in probs.iter().enumerate() {
        check_probability(index, p)?;
    }
    unreachable!("the kernel reported an invalid probability that the scalar check accepts")
}

/// The instruction set the kernel was dispatched to on this CPU (`"avx512f"`, `"avx2+fma"` or
/// `"generic"`), for benchmark reports.
pub fn kernel_isa() -> &'static str {
    selected().0
}

type Kernel = unsafe fn(&[f32], &mut [f32]) -> bool;

fn selected() -> (&'static str, Kernel) {
    static SELECTED: OnceLock<(&'static str, Kernel)> = OnceLock::new();
    *SELECTED.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                return ("avx512f", x86::avx512 as Kernel);
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return ("avx2+fma", x86::avx2 as Kernel);
            }
        }
        ("generic", generic as Kernel)
    })
}

/// # Safety
/// Always safe; `unsafe` only to share the kernel signature.
unsafe fn generic(probs: &[f32], out: &mut [f32]) -> bool {
    body(probs, out)
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2(probs: &[f32], out: &mut [f32]) -> bool {
        super::body(probs, out)
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512(probs: &[f32], out: &mut [f32]) -> bool {
        super::body(probs, out)
    }
}

/// The loop every variant compiles. Returns whether every input was a valid probability.
#[inline(always)]
fn body(probs: &[f32], out: &mut [f32]) -> bool {
    let mut valid = true;
    for (o, &p) in out.iter_mut().zip(probs) {
        // `!(p >= 0 && p <= 1)` is also true for NaN.
        valid &= (0.0..=1.0).contains(&p);
        let q = 1.0 - p;
        *o = -(p * ln_approx(p) + q * ln_approx(q));
    }
    valid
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
    fn every_compiled_variant_agrees_with_the_generic_one() {
        let probs: Vec<f32> = (0..10_007).map(|i| (i as f32 * 0.618_034) % 1.0).collect();
        let mut expect = vec![0.0; probs.len()];
        // SAFETY: the generic kernel has no feature requirement.
        assert!(unsafe { generic(&probs, &mut expect) });
        let mut got = vec![0.0; probs.len()];
        binary_entropy_into(&probs, &mut got).unwrap();
        // Same operations in the same order: FMA is never used, so results are bit-identical.
        assert_eq!(expect, got, "dispatched to {}", kernel_isa());
    }
}
