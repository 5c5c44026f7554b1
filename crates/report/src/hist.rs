//! Histograms of labeled actors, per strategy, normalised per unit of cost.
//!
//! A numeric histogram has fixed, documented edges (the same for every strategy, so bars
//! compare): bin `i` holds values in `[edges[i], edges[i + 1])` and the last bin is open to
//! the right (`[edges[n−1], ∞)`); values below the first edge go to the first bin. A
//! categorical histogram has one bin per name, in the given order. Counts are of **distinct
//! actors** (scene, track): an actor returned through two regions counts once.
//!
//! **Per unit of cost:** a bin's value is its count divided by the strategy's total true cost
//! (the ledger's `true_cost`, summed). With the paper's cost model (one unit per actor) the
//! bins of one histogram sum to the distinct actors bought per unit spent (≤ 1 unless
//! earlier batches gave actors for free).

use serde::Serialize;

/// One histogram: bin labels and, per strategy, counts and counts per unit of cost.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Histogram {
    /// Figure key (file name stem, `report.json` key).
    pub key: String,
    /// What is counted, for the axis label.
    pub title: String,
    /// Bin labels, in order.
    pub bins: Vec<String>,
    /// One series per strategy.
    pub series: Vec<Series>,
}

/// One strategy's bars.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Series {
    /// Strategy.
    pub strategy: String,
    /// True cost spent (the normaliser).
    pub cost: f64,
    /// Distinct actors per bin.
    pub counts: Vec<u64>,
    /// `counts / cost` (0 when nothing was spent).
    pub per_cost: Vec<f64>,
}

impl Series {
    /// A series from its counts and the cost that bought them.
    pub fn new(strategy: &str, counts: Vec<u64>, cost: f64) -> Self {
        let per_cost = counts.iter().map(|&c| if cost > 0.0 { c as f64 / cost } else { 0.0 }).collect();
        Self { strategy: strategy.to_owned(), cost, counts, per_cost }
    }
}

/// The bin of `v` under `edges` (ascending, at least one): the last `i` with `edges[i] ≤ v`,
/// or 0 below the first edge. NaN goes to bin 0 (callers reject NaN before).
pub fn bin_of(v: f64, edges: &[f64]) -> usize {
    edges.partition_point(|&e| e <= v).saturating_sub(1)
}

/// Counts of `values` per bin of `edges` (`edges.len()` bins).
pub fn count_numeric(values: impl IntoIterator<Item = f64>, edges: &[f64]) -> Vec<u64> {
    let mut counts = vec![0; edges.len()];
    for v in values {
        counts[bin_of(v, edges)] += 1;
    }
    counts
}

/// Counts of `names` per bin of `bins` (names not among them are not counted).
pub fn count_categorical<'a>(names: impl IntoIterator<Item = &'a str>, bins: &[String]) -> Vec<u64> {
    let mut counts = vec![0; bins.len()];
    for n in names {
        if let Some(i) = bins.iter().position(|b| b == n) {
            counts[i] += 1;
        }
    }
    counts
}

/// Labels of numeric bins: `a–b` for each closed-open bin, `≥ a` for the last.
pub fn numeric_labels(edges: &[f64], unit: &str) -> Vec<String> {
    edges
        .iter()
        .enumerate()
        .map(|(i, a)| match edges.get(i + 1) {
            Some(b) => format!("{a}–{b}{unit}"),
            None => format!("≥ {a}{unit}"),
        })
        .collect()
}

/// Speed bins (m/s).
pub const SPEED_EDGES: [f64; 9] = [0.0, 0.5, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0];
/// Distance-to-SDV bins (m).
pub const DISTANCE_EDGES: [f64; 7] = [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0];
/// LiDAR-points bins.
pub const LIDAR_EDGES: [f64; 9] = [0.0, 1.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0];

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: for each value, scan the bins linearly.
    fn brute(values: &[f64], edges: &[f64]) -> Vec<u64> {
        let mut counts = vec![0; edges.len()];
        for &v in values {
            let mut bin = 0;
            for (i, &e) in edges.iter().enumerate() {
                if v >= e {
                    bin = i;
                }
            }
            counts[bin] += 1;
        }
        counts
    }

    #[test]
    fn numeric_counts_equal_a_brute_force_count() {
        // A deterministic spread of values over and beyond every edge, edges included.
        let mut values: Vec<f64> =
            (0..5000).map(|i| ((i * 7919) % 10007) as f64 / 10007.0 * 4000.0 - 50.0).collect();
        values.extend(LIDAR_EDGES);
        values.extend(SPEED_EDGES);
        for edges in [&SPEED_EDGES[..], &DISTANCE_EDGES, &LIDAR_EDGES] {
            let got = count_numeric(values.iter().copied(), edges);
            assert_eq!(got, brute(&values, edges));
            assert_eq!(got.iter().sum::<u64>(), values.len() as u64);
        }
    }

    #[test]
    fn edges_are_closed_open_and_the_last_bin_open_ended() {
        assert_eq!(bin_of(0.5, &SPEED_EDGES), 1);
        assert_eq!(bin_of(0.499, &SPEED_EDGES), 0);
        assert_eq!(bin_of(-3.0, &SPEED_EDGES), 0);
        assert_eq!(bin_of(1e9, &SPEED_EDGES), 8);
        assert_eq!(numeric_labels(&[0.0, 2.0, 5.0], " m"), ["0–2 m", "2–5 m", "≥ 5 m"]);
    }

    #[test]
    fn categorical_counts_and_cost_normalisation() {
        let bins: Vec<String> = ["left", "right", "straight"].map(String::from).to_vec();
        let counts = count_categorical(["left", "straight", "left", "u_turn"], &bins);
        assert_eq!(counts, [2, 0, 1]);
        let s = Series::new("fine", counts, 4.0);
        assert_eq!(s.per_cost, [0.5, 0.0, 0.25]);
        assert_eq!(Series::new("x", vec![3], 0.0).per_cost, [0.0]);
    }
}
