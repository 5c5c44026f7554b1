//! The budget reserve: keeping the **true** cost of a batch within the budget with a chosen
//! probability, calibrated from the ledger's own history of estimated against true cost.
//!
//! The estimate counts the model's post-NMS detections; the annotators return every actor
//! in the requested regions, including those the model missed, so a batch whose estimate
//! fills the budget exactly overshoots it about half the time. A region or scene where the
//! model detects nothing is estimated at 0 and would be taken for free by every walk, though
//! annotators still look at it and find the actors the detector missed.
//!
//! # The calibration ([`Calibration::from_ledger`])
//!
//! A pure function of the ledger. Its items are the **(batch, scene) groups** of the rows of
//! the selecting strategy whose labels returned (every row with a true cost), excluding the
//! initial set (strategy `"initial"`, whose estimate is the ground truth). Per region the
//! estimate and the truth attribute an actor to different regions (the estimate in
//! selection order, the truth to the lowest-index region), per scene they agree, so the
//! group is the unit. For group `g` with `n_g` regions, estimate `e_g` and true cost `t_g`:
//!
//! * **Per-region overhead β.** The groups whose estimated *actor* cost is 0 (`e_g` minus
//!   the cost model's own `per_region`/`per_scene` overheads) are the model's empty areas;
//!   β = Σ (their true actor cost) / Σ n_g: the cost annotators found per region handed out
//!   where the model saw nothing. 0 when the history has no such group. The selection
//!   charges β on **every** region (through the cost model's `per_region`, so every
//!   strategy pays it through the same cost function): an empty scene of a 20×20 grid is no
//!   longer free, it costs 400 β, what empty scenes cost on average.
//! * **Ratio and spread.** The charge of a group is `c_g = e_g + β n_g`; the ratio estimator
//!   ρ = Σ t_g / Σ c_g, the residuals `d_g = t_g − ρ c_g`, their variance
//!   `s² = Σ d_g² / (N − 1)` and the mean charge `c̄ = Σ c_g / N` over the N groups.
//!
//! # The plan ([`ReservePlan::plan`])
//!
//! A batch that charges `x` is modelled as `x / c̄` groups drawn like the history's: its true
//! cost is normal with mean ρx and variance `σ²(x) = x s² / c̄ + x² s² / (N c̄²)` — the
//! spread of the sum of its groups, plus the uncertainty of ρ itself (`Var ρ̂ = s² / (N c̄²)`).
//! The selection budget is the largest `x ≤ B` with `ρ'x + z σ(x) ≤ B` (found by bisection;
//! `ρ'x + z σ(x)` rises with `x`), `z = Φ⁻¹(p)`, `ρ' = max(ρ, 1)`: the reserve never counts
//! on the estimate overestimating ([`Calibration::planning_ratio`]). An iteration is a first batch and up to
//! `parts − 1` top-ups, each of which may overshoot, so the iteration's risk `1 − q` is split
//! evenly between them (a union bound): `p = 1 − (1 − q) / parts`. The top-ups still fill
//! toward B with true costs (`tessera select --continue`, `tessera_active::run_iteration`):
//! each plans its own reserve on what is left, with the history that now holds the earlier
//! parts.
//!
//! With fewer than `min_history` groups (the first batch of a ledger) there is nothing to
//! calibrate with: the batch is a **pilot** of `pilot · B` (default half), charged with the
//! cost model as given; its labels are the history of the top-ups that follow.
//!
//! Class weights are already in both `e_g` and `t_g`; the ledger does not record estimated
//! actors by class, so there is one ratio for all classes.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use tessera_core::CostModel;

use crate::error::{ExcludeError, SelectConfigError};
use crate::ledger::Ledger;

/// How the selector keeps true spend within the budget. Serialised with a `mode` tag:
/// `{"mode": "off"}` or `{"mode": "calibrated", "quantile": 0.9, ...}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ReserveConfig {
    /// No reserve: the estimate spends the whole budget and zero-detection regions are free
    /// (before issue 15 item 11; what batches of older summaries were made with).
    Off,
    /// The calibrated reserve (see the module docs).
    Calibrated {
        /// Probability that an iteration's true spend stays within its budget, in [0.5, 1).
        quantile: f64,
        /// Batches an iteration may have (the first and its top-ups), ≥ 1; the risk is split
        /// between them.
        parts: u32,
        /// Share of the budget a pilot batch (no usable history) spends, in (0, 1].
        pilot: f64,
        /// Fewest (batch, scene) groups with true costs to calibrate from, ≥ 2.
        min_history: u32,
    },
}

impl Default for ReserveConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl ReserveConfig {
    /// The default: true spend within the budget in 90 % of iterations of at most 4 batches
    /// (`tessera_active::MAX_PARTS`), a pilot of half the budget, 10 groups of history.
    pub const DEFAULT: ReserveConfig =
        ReserveConfig::Calibrated { quantile: 0.9, parts: 4, pilot: 0.5, min_history: 10 };

    /// The calibrated reserve with quantile `q` and the default's other parameters.
    pub fn with_quantile(q: f64) -> Self {
        match Self::DEFAULT {
            ReserveConfig::Calibrated { parts, pilot, min_history, .. } => {
                ReserveConfig::Calibrated { quantile: q, parts, pilot, min_history }
            }
            ReserveConfig::Off => unreachable!("the default is calibrated"),
        }
    }

    /// What a summary without the field was made with: no reserve.
    pub fn absent() -> Self {
        ReserveConfig::Off
    }

    /// Checks every parameter's range (NaN is out of every range).
    pub fn validate(&self) -> Result<(), SelectConfigError> {
        let ReserveConfig::Calibrated { quantile, parts, pilot, min_history } = *self else { return Ok(()) };
        let bad =
            |name, value: f64, requirement| Err(SelectConfigError::OutOfRange { name, value, requirement });
        if !(0.5..1.0).contains(&quantile) {
            return bad("reserve.quantile", quantile, "in [0.5, 1)");
        }
        if parts == 0 {
            return bad("reserve.parts", 0.0, "at least 1");
        }
        if !(pilot > 0.0 && pilot <= 1.0) {
            return bad("reserve.pilot", pilot, "in (0, 1]");
        }
        if min_history < 2 {
            return bad("reserve.min_history", min_history as f64, "at least 2");
        }
        Ok(())
    }
}

/// What the ledger's history says about the estimate (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// (batch, scene) groups with true costs used.
    pub groups: u64,
    /// Of those, groups whose estimated actor cost was 0.
    pub zero_groups: u64,
    /// Regions of the zero-estimate groups.
    pub zero_regions: u64,
    /// β: true actor cost per region of the zero-estimate groups (0 without any).
    pub per_region: f64,
    /// ρ = Σ t / Σ c (there is no calibration when Σ c = 0).
    pub ratio: f64,
    /// s²: variance of the residuals `t − ρ c` (0 with one group).
    pub residual_var: f64,
    /// c̄: mean charge of a group.
    pub mean_charge: f64,
}

/// One (batch, scene) group of ledger rows.
#[derive(Debug, Clone, Copy, Default)]
struct Group {
    regions: u64,
    est: f64,
    truth: f64,
    pending: bool,
}

impl Calibration {
    /// The calibration of `strategy` from `ledger` under `cm` (the cost model of both the
    /// estimates and the true costs); `None` when no group of the strategy has returned
    /// labels or their charges sum to 0. A NaN, infinite or negative cost in a row used is
    /// [`ExcludeError::BadCost`].
    pub fn from_ledger(
        ledger: &Ledger,
        strategy: &str,
        cm: &CostModel,
    ) -> Result<Option<Self>, ExcludeError> {
        // The batch that opened each scene: the earliest recorded (ties by batch id).
        let mut opener: BTreeMap<u64, (i64, &str)> = BTreeMap::new();
        for (_, _, e) in ledger.rows() {
            let key = (e.recorded_at, e.batch_id.as_str());
            opener.entry(e.scene_id).and_modify(|k| *k = (*k).min(key)).or_insert(key);
        }
        let mut groups: BTreeMap<(&str, u64), Group> = BTreeMap::new();
        for (path, row, e) in ledger.rows() {
            if e.strategy != strategy || e.strategy == INITIAL {
                continue;
            }
            let check = |column: &'static str, value: f64| {
                if value.is_finite() && value >= 0.0 {
                    Ok(value)
                } else {
                    Err(bad_cost(path, row, column, value))
                }
            };
            let g = groups.entry((e.batch_id.as_str(), e.scene_id)).or_default();
            g.regions += 1;
            g.est += check("est_cost", e.est_cost)?;
            match e.true_cost {
                Some(t) => g.truth += check("true_cost", t)?,
                None => g.pending = true,
            }
        }
        let mut used: Vec<(u64, f64, f64, bool)> = Vec::new();
        for (&(batch, scene), g) in &groups {
            if g.pending {
                continue;
            }
            let opened_here = opener.get(&scene).is_some_and(|&(_, b)| b == batch);
            let overhead = g.regions as f64 * cm.per_region + if opened_here { cm.per_scene } else { 0.0 };
            let tol = 1e-9 * overhead.max(1.0);
            let zero = g.est - overhead <= tol;
            used.push((g.regions, g.est, g.truth, zero));
        }
        Ok(Self::from_groups(&used))
    }

    /// The calibration of groups `(regions, estimate, truth, estimated actor cost is 0)`.
    fn from_groups(used: &[(u64, f64, f64, bool)]) -> Option<Self> {
        let (mut zero_groups, mut zero_regions, mut zero_true) = (0u64, 0u64, 0.0);
        for &(n, est, truth, zero) in used {
            if zero {
                zero_groups += 1;
                zero_regions += n;
                // The estimate is the overheads alone; the truth carries the same overheads.
                zero_true += (truth - est).max(0.0);
            }
        }
        let per_region = if zero_regions > 0 { zero_true / zero_regions as f64 } else { 0.0 };
        Self::fit(used.iter().map(|&(n, est, truth, _)| (est + per_region * n as f64, truth)), per_region)
            .map(|c| Calibration { zero_groups, zero_regions, ..c })
    }

    /// Ratio and spread of `(charge, truth)` pairs, with `per_region` recorded.
    fn fit(pairs: impl Iterator<Item = (f64, f64)> + Clone, per_region: f64) -> Option<Self> {
        let (n, sc, st) = pairs.clone().fold((0u64, 0.0, 0.0), |(n, sc, st), (c, t)| (n + 1, sc + c, st + t));
        if n == 0 || sc <= 0.0 {
            return None;
        }
        let ratio = st / sc;
        let ss: f64 = pairs.map(|(c, t)| (t - ratio * c).powi(2)).sum();
        Some(Calibration {
            groups: n,
            zero_groups: 0,
            zero_regions: 0,
            per_region,
            ratio,
            residual_var: if n > 1 { ss / (n - 1) as f64 } else { 0.0 },
            mean_charge: sc / n as f64,
        })
    }

    /// Mean and standard deviation of the true cost of a batch that charges `x`, planned
    /// with the ratio [`Calibration::planning_ratio`].
    pub fn predict(&self, x: f64) -> (f64, f64) {
        let n = self.groups as f64;
        let c = self.mean_charge;
        let var = x * self.residual_var / c + x * x * self.residual_var / (n * c * c);
        (self.planning_ratio() * x, var.max(0.0).sqrt())
    }

    /// The ratio the plan uses: `max(ρ, 1)`. A history whose estimates overestimated (ρ < 1)
    /// does not let a batch count on it: which items a strategy ranks first changes from
    /// iteration to iteration (LearnLoss on the simulated pool: ρ = 0.68 in one iteration,
    /// 1.06 in the next), and the reserve only ever protects the budget.
    pub fn planning_ratio(&self) -> f64 {
        self.ratio.max(1.0)
    }
}

/// The strategy name of the initial labeled set's rows (`tessera_labels::initial_set`),
/// whose estimate is the ground truth.
pub const INITIAL: &str = "initial";

fn bad_cost(path: &Path, row: u64, column: &'static str, value: f64) -> ExcludeError {
    ExcludeError::BadCost { path: path.to_owned(), row, column, value }
}

/// How a batch's selection budget was set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Basis {
    /// No reserve: the selection spends the whole budget by the estimate.
    Off,
    /// Too little history: a pilot batch of `pilot · budget`.
    Pilot,
    /// Calibrated from the ledger.
    Calibrated,
}

/// What the reserve made of a budget: recorded in the batch's summary.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReservePlan {
    /// How the selection budget was set.
    pub basis: Basis,
    /// The budget given (for a top-up: what is left of the iteration's).
    pub budget: f64,
    /// The budget the selection spent its charges against (≤ `budget`).
    pub selection_budget: f64,
    /// β charged on every region on top of the cost model's `per_region`.
    pub per_region_overhead: f64,
    /// The quantile each batch is planned at, `1 − (1 − q) / parts` (0 when off).
    pub batch_quantile: f64,
    /// The calibration used (or, with the reserve off or a pilot, what the history says).
    pub calibration: Option<Calibration>,
}

impl ReservePlan {
    /// The plan for `budget` under `config` with the history `calibration`.
    pub fn plan(config: &ReserveConfig, budget: f64, calibration: Option<Calibration>) -> Self {
        let off = ReservePlan {
            basis: Basis::Off,
            budget,
            selection_budget: budget,
            per_region_overhead: 0.0,
            batch_quantile: 0.0,
            calibration,
        };
        let ReserveConfig::Calibrated { quantile, parts, pilot, min_history } = *config else { return off };
        let p = 1.0 - (1.0 - quantile) / parts as f64;
        let usable = calibration.filter(|c| c.groups >= min_history as u64);
        let Some(cal) = usable else {
            return ReservePlan {
                basis: Basis::Pilot,
                selection_budget: pilot * budget,
                batch_quantile: p,
                ..off
            };
        };
        ReservePlan {
            basis: Basis::Calibrated,
            selection_budget: selection_budget(&cal, budget, normal_quantile(p)),
            per_region_overhead: cal.per_region,
            batch_quantile: p,
            ..off
        }
    }

    /// The cost model the selection charges with: `cm` plus β per region.
    pub fn charging(&self, cm: &CostModel) -> CostModel {
        CostModel { per_region: cm.per_region + self.per_region_overhead, ..*cm }
    }

    /// The probability, under the calibration, that a batch of `regions` regions charging
    /// `charged` (with this plan's overhead) costs more than the budget; `None` without a
    /// calibration. With the reserve off or a pilot, the calibration's β is added first.
    pub fn overshoot_risk(&self, charged: f64, regions: u64) -> Option<f64> {
        let cal = self.calibration?;
        let charge = charged + (cal.per_region - self.per_region_overhead) * regions as f64;
        let (mean, sd) = cal.predict(charge);
        Some(if sd > 0.0 {
            1.0 - normal_cdf((self.budget - mean) / sd)
        } else if mean > self.budget {
            1.0
        } else {
            0.0
        })
    }
}

/// The largest charge `x` in `[0, budget]` with `ρx + z σ(x) ≤ budget` (bisection; 0 when
/// even the smallest batch does not fit).
pub fn selection_budget(cal: &Calibration, budget: f64, z: f64) -> f64 {
    let upper = |x: f64| {
        let (m, s) = cal.predict(x);
        m + z * s
    };
    if budget <= 0.0 {
        return 0.0;
    }
    if upper(budget) <= budget {
        return budget;
    }
    let (mut lo, mut hi) = (0.0, budget);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if upper(mid) <= budget {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Φ⁻¹(p), the standard normal quantile, for `p` in (0, 1) (Acklam's rational
/// approximation, relative error below 1.2·10⁻⁹).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    const LOW: f64 = 0.02425;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Φ(x), the standard normal distribution function (erfc by Numerical Recipes' Chebyshev
/// fit, absolute error below 1.2·10⁻⁷).
pub fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.26551223
        + t * (1.00002368
            + t * (0.37409196
                + t * (0.09678418
                    + t * (-0.18628806
                        + t * (0.27886807
                            + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    let erfc = t * poly.exp();
    if x >= 0.0 { 1.0 - 0.5 * erfc } else { 0.5 * erfc }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn uniform(r: &mut Rng) -> f64 {
        (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A group of the test's world: charge 1..=12, truth the charge times a ratio around
    /// 1.1 plus, one time in five, 0 to 4 missed actors.
    fn group(r: &mut Rng) -> (f64, f64) {
        let c = 1.0 + r.below(12) as f64;
        let mut t = (c * (0.8 + 0.6 * uniform(r))).round();
        if r.below(5) == 0 {
            t += r.below(5) as f64;
        }
        (c, t)
    }

    #[test]
    fn the_normal_quantile_and_distribution_match_tables() {
        for (p, z) in
            [(0.5, 0.0), (0.9, 1.281_551_565_545), (0.975, 1.959_963_984_540), (0.01, -2.326_347_874_041)]
        {
            assert!((normal_quantile(p) - z).abs() < 1e-8, "Φ⁻¹({p}) = {}", normal_quantile(p));
            assert!((normal_cdf(z) - p).abs() < 2e-7, "Φ({z}) = {}", normal_cdf(z));
        }
        assert!((normal_cdf(-1.0) - 0.158_655_253_931).abs() < 2e-7);
    }

    #[test]
    fn with_an_exact_ratio_the_selection_budget_is_the_closed_form_root() {
        // N → ∞: σ² = a x, so ρx + z sqrt(a x) = B has the root sqrt(x) = (−z√a + sqrt(z²a + 4ρB)) / 2ρ.
        let cal = Calibration {
            groups: u64::MAX / 4,
            zero_groups: 0,
            zero_regions: 0,
            per_region: 0.0,
            ratio: 1.05,
            residual_var: 6.0,
            mean_charge: 2.5,
        };
        let (b, z, a): (f64, f64, f64) = (1500.0, normal_quantile(0.975), 6.0 / 2.5);
        let root = (-z * a.sqrt() + (z * z * a + 4.0 * 1.05 * b).sqrt()) / (2.0 * 1.05);
        let x = selection_budget(&cal, b, z);
        assert!((x - root * root).abs() < 1e-6, "{x} vs {}", root * root);
        let exact = Calibration { residual_var: 0.0, ratio: 0.8, ..cal };
        assert_eq!(selection_budget(&exact, b, z), b, "the reserve never raises the budget");
        let over = Calibration { ratio: 0.5, ..cal };
        assert_eq!(selection_budget(&over, b, z), selection_budget(&Calibration { ratio: 1.0, ..cal }, b, z));
        assert_eq!(selection_budget(&Calibration { ratio: 1.25, ..exact }, b, z), 1200.0);
    }

    /// Brute force: batches drawn from the calibration's own world, filled up to the
    /// selection budget like a walk, stay within the budget as often as planned.
    #[test]
    fn batches_planned_at_a_quantile_stay_within_budget_that_often() {
        let mut r = Rng::new(7, "reserve-history", 0);
        let history: Vec<(u64, f64, f64, bool)> = (0..400)
            .map(|_| {
                let (c, t) = group(&mut r);
                (4, c, t, false)
            })
            .collect();
        let cal = Calibration::from_groups(&history).unwrap();
        assert!(cal.ratio > 1.0, "the world overshoots: ρ = {}", cal.ratio);
        for (budget, q) in [(300.0, 0.9), (1500.0, 0.9), (1500.0, 0.975)] {
            let config = ReserveConfig::Calibrated { quantile: q, parts: 1, pilot: 0.5, min_history: 10 };
            let plan = ReservePlan::plan(&config, budget, Some(cal));
            assert_eq!(plan.basis, Basis::Calibrated);
            let x = plan.selection_budget;
            assert!(x < budget / cal.ratio, "a reserve beyond the mean ratio: {x}");
            let (trials, mut within, mut off) = (4000, 0, Rng::new(11, "reserve-batches", budget as u64));
            let mut raw_within = 0;
            for _ in 0..trials {
                let (mut charged, mut truth, mut raw_charged, mut raw_truth) = (0.0, 0.0, 0.0, 0.0);
                loop {
                    let (c, t) = group(&mut off);
                    let fits = charged + c <= x;
                    let raw_fits = raw_charged + c <= budget;
                    if fits {
                        (charged, truth) = (charged + c, truth + t);
                    }
                    if raw_fits {
                        (raw_charged, raw_truth) = (raw_charged + c, raw_truth + t);
                    }
                    if !fits && !raw_fits {
                        break;
                    }
                }
                within += u32::from(truth <= budget);
                raw_within += u32::from(raw_truth <= budget);
            }
            let share = within as f64 / trials as f64;
            // At least as often as planned, and not so conservative that it wastes the budget
            // (the ratio's own uncertainty makes it err on the safe side).
            assert!(share >= q - 0.02 && share < 1.0, "B = {budget}, q = {q}: {share} within");
            assert!(x > 0.85 * budget / cal.ratio, "B = {budget}: x = {x}");
            assert!((raw_within as f64) < 0.2 * trials as f64, "without a reserve: {raw_within} within");
        }
    }

    #[test]
    fn zero_estimate_groups_set_the_per_region_overhead() {
        let groups = [(4, 0.0, 2.0, true), (6, 0.0, 1.0, true), (2, 3.0, 4.0, false), (2, 5.0, 5.0, false)];
        let cal = Calibration::from_groups(&groups).unwrap();
        assert_eq!((cal.zero_groups, cal.zero_regions), (2, 10));
        assert!((cal.per_region - 0.3).abs() < 1e-12);
        // Charges 1.2, 1.8, 3.6, 5.6; truths 2, 1, 4, 5: ρ = 12 / 12.2.
        assert!((cal.ratio - 12.0 / 12.2).abs() < 1e-12);
        assert!((cal.mean_charge - 12.2 / 4.0).abs() < 1e-12);
        assert!(Calibration::from_groups(&[]).is_none());
        assert!(Calibration::from_groups(&[(3, 0.0, 0.0, true)]).is_none(), "nothing charged");
    }

    #[test]
    fn too_little_history_is_a_pilot_and_off_is_the_whole_budget() {
        let cal = Calibration::from_groups(&[(1, 2.0, 2.0, false), (1, 3.0, 4.0, false)]).unwrap();
        let plan = ReservePlan::plan(&ReserveConfig::DEFAULT, 100.0, Some(cal));
        assert_eq!((plan.basis, plan.selection_budget, plan.per_region_overhead), (Basis::Pilot, 50.0, 0.0));
        assert!((plan.batch_quantile - 0.975).abs() < 1e-12);
        let off = ReservePlan::plan(&ReserveConfig::Off, 100.0, Some(cal));
        assert_eq!((off.basis, off.selection_budget), (Basis::Off, 100.0));
        assert!(off.overshoot_risk(100.0, 0).unwrap() > 0.5, "2 groups, ratio 1.2: {off:?}");
    }
}
