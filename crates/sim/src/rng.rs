//! The simulator's deterministic pseudo-random numbers: no `rand` crate, no global state.
//!
//! * [`SimRng`] is xoshiro256++ (Blackman & Vigna), seeded through SplitMix64.
//! * [`SimRng::derive`] builds an independent stream from `(seed, stream, index)` by hashing
//!   the three words with the SplitMix64 finaliser, so scene `i` can be generated without
//!   generating scenes `0..i` (random access, any order, any process).
//! * The integer core and the `u64 → f64` conversion are IEEE-exact and therefore identical on
//!   every platform. The continuous distributions use `ln`, `sqrt`, `sin`/`cos` and `exp` from
//!   `std`; those are identical for one binary on one machine, and may differ in the last ulp
//!   across platforms' maths libraries.

/// Named stream tags for [`SimRng::derive`]: one per independent use, so that (for example)
/// changing the detector settings never changes the ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub(crate) enum Stream {
    /// Per log: the layout chain.
    LogLayout = 1,
    /// Per log: the log's traffic density.
    LogDensity = 2,
    /// Per log: the spacing of its scenes in time.
    LogTiming = 3,
    /// Per log: the log's appearance vector in the scene embedding.
    LogAppearance = 4,
    /// Per scene: the ground truth (layout geometry, actors).
    SceneTruth = 16,
    /// Per scene: the simulated model's outputs.
    SceneModel = 17,
    /// Per scene: anchor-map background noise.
    SceneAnchors = 18,
    /// Per scene: scene-embedding noise.
    SceneEmbedding = 19,
    /// Per scene: detection-embedding noise.
    DetectionEmbedding = 20,
    /// Per calibration scene (the uninformative model's marginal table).
    Calibration = 32,
    /// Once per simulator: the embedding projection matrices.
    Projection = 33,
}

/// SplitMix64's output function (Stafford variant 13): a bijective 64-bit mixer.
pub(crate) const fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

const GOLDEN: u64 = 0x9e37_79b9_7f4a_7c15;

/// A deterministic xoshiro256++ generator with the few distributions the simulator needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimRng {
    s: [u64; 4],
}

impl SimRng {
    /// A generator whose 256-bit state is filled by SplitMix64 from `seed`.
    pub fn from_seed(seed: u64) -> Self {
        let mut x = seed;
        let mut next = || {
            x = x.wrapping_add(GOLDEN);
            mix64(x)
        };
        let mut s = [next(), next(), next(), next()];
        if s == [0; 4] {
            // The all-zero state is xoshiro's only fixed point; SplitMix64 never produces it
            // in practice, but guard anyway.
            s[0] = GOLDEN;
        }
        Self { s }
    }

    /// An independent stream for `(seed, stream, index)`.
    pub(crate) fn derive(seed: u64, stream: Stream, index: u64) -> Self {
        let h = mix64(seed ^ GOLDEN);
        let h = mix64(h ^ (stream as u64).wrapping_mul(GOLDEN));
        let h = mix64(h.wrapping_add(index).wrapping_add(GOLDEN));
        Self::from_seed(h)
    }

    /// The next 64 random bits (xoshiro256++).
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let out = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        out
    }

    /// Uniform in `[0, 1)`, with 53 random bits (exact conversion).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `(0, 1]` (safe to take the logarithm of).
    pub fn uniform_open(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in `0..n` (Lemire's multiply-shift; `n = 0` gives 0).
    pub fn below(&mut self, n: u64) -> u64 {
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }

    /// `true` with probability `p`.
    pub fn bernoulli(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// Standard normal (Box–Muller, one output per call).
    pub fn normal(&mut self) -> f64 {
        let r = (-2.0 * self.uniform_open().ln()).sqrt();
        r * (std::f64::consts::TAU * self.uniform()).cos()
    }

    /// Normal with the given mean and standard deviation.
    pub fn gaussian(&mut self, mean: f64, sd: f64) -> f64 {
        mean + sd * self.normal()
    }

    /// Log-normal with mean exactly 1: `exp(σ z − σ²/2)`.
    pub fn lognormal_mean_one(&mut self, sigma: f64) -> f64 {
        (sigma * self.normal() - 0.5 * sigma * sigma).exp()
    }

    /// Exponential with the given rate.
    pub fn exponential(&mut self, rate: f64) -> f64 {
        -self.uniform_open().ln() / rate
    }

    /// Poisson with mean `lambda` (exact: Knuth's product method on pieces of mean ≤ 16,
    /// summed, so large means neither underflow nor approximate).
    pub fn poisson(&mut self, lambda: f64) -> u64 {
        let mut remaining = lambda.max(0.0);
        let mut total = 0u64;
        while remaining > 0.0 {
            let piece = remaining.min(16.0);
            remaining -= piece;
            let limit = (-piece).exp();
            let mut product = self.uniform_open();
            while product > limit {
                total += 1;
                product *= self.uniform_open();
            }
        }
        total
    }

    /// An index drawn with probability proportional to `weights` (non-negative, not all
    /// zero; an all-zero slice gives the last index).
    pub fn categorical(&mut self, weights: &[f64]) -> usize {
        let total: f64 = weights.iter().sum();
        let mut u = self.uniform() * total;
        for (i, &w) in weights.iter().enumerate() {
            if u < w {
                return i;
            }
            u -= w;
        }
        // Rounding can leave `u` just past the end: return the last positive weight.
        weights.iter().rposition(|&w| w > 0.0).unwrap_or(weights.len().saturating_sub(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xoshiro_matches_the_reference_sequence() {
        // Reference: xoshiro256plusplus.c with state {1, 2, 3, 4}.
        let mut r = SimRng { s: [1, 2, 3, 4] };
        let expected = [41943041u64, 58720359, 3588806011781223, 3591011842654386];
        for e in expected {
            assert_eq!(r.next_u64(), e);
        }
    }

    #[test]
    fn derived_streams_are_distinct_and_reproducible() {
        let a = SimRng::derive(7, Stream::SceneTruth, 0).next_u64();
        assert_eq!(a, SimRng::derive(7, Stream::SceneTruth, 0).next_u64());
        assert_ne!(a, SimRng::derive(7, Stream::SceneTruth, 1).next_u64());
        assert_ne!(a, SimRng::derive(8, Stream::SceneTruth, 0).next_u64());
        assert_ne!(a, SimRng::derive(7, Stream::SceneModel, 0).next_u64());
    }

    #[test]
    fn distributions_have_their_moments() {
        let mut r = SimRng::from_seed(42);
        let n = 200_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let z = r.normal();
            s1 += z;
            s2 += z * z;
        }
        assert!((s1 / n as f64).abs() < 0.01);
        assert!((s2 / n as f64 - 1.0).abs() < 0.02);

        let m: f64 = (0..n).map(|_| r.lognormal_mean_one(0.8)).sum::<f64>() / n as f64;
        assert!((m - 1.0).abs() < 0.02, "lognormal mean {m}");

        for lambda in [0.5, 7.0, 40.0] {
            let m = (0..20_000).map(|_| r.poisson(lambda) as f64).sum::<f64>() / 20_000.0;
            assert!((m - lambda).abs() < 0.05 * lambda.max(1.0), "poisson {lambda}: {m}");
        }
        let e = (0..n).map(|_| r.exponential(2.0)).sum::<f64>() / n as f64;
        assert!((e - 0.5).abs() < 0.01);

        let mut counts = [0u32; 3];
        for _ in 0..30_000 {
            counts[r.categorical(&[1.0, 0.0, 3.0])] += 1;
        }
        assert_eq!(counts[1], 0);
        assert!((counts[2] as f64 / 30_000.0 - 0.75).abs() < 0.015);
        assert!((0..1000).all(|_| r.below(7) < 7));
        assert_eq!(r.below(0), 0);
    }

    #[test]
    fn uniform_bounds() {
        let mut r = SimRng::from_seed(1);
        for _ in 0..10_000 {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            let v = r.uniform_open();
            assert!(v > 0.0 && v <= 1.0);
        }
    }
}
