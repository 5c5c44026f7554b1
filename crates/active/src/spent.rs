//! The top-up rule: what an iteration has spent according to the ledger, and what is left.

use std::collections::BTreeSet;

use tessera_core::CostModel;
use tessera_labels::LedgerState;

/// What an iteration has spent already according to the ledger: true costs where labels
/// returned, estimates where they are still out.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IterationSpent {
    /// Cost spent: true costs, or estimates for regions still awaiting labels (summed in
    /// ledger order).
    pub cost: f64,
    /// Distinct batches of the iteration.
    pub batches: usize,
    /// Regions still awaiting labels (counted at their estimate).
    pub pending_regions: usize,
    /// The iteration's first batch (earliest recorded; its top-ups' ids start with it).
    pub first_batch: Option<String>,
}

impl IterationSpent {
    /// What `state` records for `iteration`.
    pub fn of(state: &LedgerState, iteration: u32) -> Self {
        let rows: Vec<_> = state.entries.iter().filter(|e| e.iteration == iteration).collect();
        let batches: BTreeSet<&str> = rows.iter().map(|e| e.batch_id.as_str()).collect();
        let first =
            rows.iter().min_by(|a, b| (a.recorded_at, &a.batch_id).cmp(&(b.recorded_at, &b.batch_id)));
        Self {
            cost: rows.iter().map(|e| e.true_cost.unwrap_or(e.est_cost)).sum(),
            batches: batches.len(),
            pending_regions: rows.iter().filter(|e| e.true_cost.is_none()).count(),
            first_batch: first.map(|e| e.batch_id.clone()),
        }
    }

    /// What is left of `budget` to top up with, or `None` when less than
    /// `min(cost_model.min_cost, 1)` is left (no top-up is worth selecting).
    pub fn remaining(&self, budget: f64, cost_model: &CostModel) -> Option<f64> {
        let remaining = budget - self.cost;
        (remaining >= cost_model.min_cost.min(1.0)).then_some(remaining)
    }

    /// The id of the next top-up of a batch whose id would be `base`: `<base>-topup<n>`, `n`
    /// the number of batches the iteration has already.
    pub fn top_up_batch_id(&self, base: &str) -> String {
        format!("{base}-topup{}", self.batches)
    }

    /// The id of the next top-up of the iteration's first batch, which it shares as a
    /// prefix (`<first>-topup<n>`); `None` when the iteration has no batch yet.
    pub fn next_top_up_id(&self) -> Option<String> {
        self.first_batch.as_deref().map(|first| self.top_up_batch_id(first))
    }
}

#[cfg(test)]
mod tests {
    use tessera_core::geometry::GridShape;
    use tessera_core::{CostModel, RegionId};
    use tessera_labels::LedgerState;
    use tessera_store::tables::LedgerEntry;

    use super::IterationSpent;

    fn entry(iteration: u32, batch: &str, est_cost: f64, true_cost: Option<f64>) -> LedgerEntry {
        LedgerEntry {
            iteration,
            batch_id: batch.into(),
            strategy: "fine".into(),
            scene_id: 1,
            model_version: "m".into(),
            grid: GridShape::new(2, 2).unwrap(),
            region: RegionId { row: 0, col: 0 },
            est_cost,
            true_cost,
            recorded_at: 0,
        }
    }

    #[test]
    fn spent_counts_true_costs_then_estimates_of_one_iteration() {
        let state = LedgerState {
            entries: vec![
                entry(1, "a", 2.0, Some(3.0)),
                entry(1, "a", 1.0, None),
                entry(1, "b", 4.0, Some(1.0)),
                entry(2, "c", 9.0, Some(9.0)),
            ],
            labels: Vec::new(),
        };
        let spent = IterationSpent::of(&state, 1);
        let first = Some("a".to_owned());
        assert_eq!(spent, IterationSpent { cost: 5.0, batches: 2, pending_regions: 1, first_batch: first });
        assert_eq!(spent.next_top_up_id().as_deref(), Some("a-topup2"), "top-ups share the first batch's id");
        assert_eq!(spent.remaining(10.0, &CostModel::PAPER), Some(5.0));
        assert_eq!(spent.remaining(5.5, &CostModel::PAPER), None, "less than one actor left");
        assert_eq!(spent.top_up_batch_id("fine-it1-00ff"), "fine-it1-00ff-topup2");
        assert_eq!(IterationSpent::of(&state, 3), IterationSpent::default());
    }
}
