//! Items in rank order without sorting what is never consumed.
//!
//! [`Ranked`] yields the items of a vector best first. It sorts only a growing prefix: each
//! time the sorted part is used up, it partitions the rest with `select_nth_unstable_by`
//! (O(n)) around the next block (twice as large as the previous) and sorts that block.
//! Consuming the top `k` of `n` items costs O(n · log(k) + k log k) instead of O(n log n);
//! the comparison must be a total order (ties broken by a unique key) for determinism.

use std::cmp::Ordering;

/// Iterator over `items` in `cmp` order (smallest first: put the best item first). The items
/// are reordered in place (a walk run twice over the same keys reuses the sorted prefix).
pub(crate) struct Ranked<'a, T, F> {
    items: &'a mut [T],
    pos: usize,
    sorted: usize,
    block: usize,
    cmp: F,
}

impl<'a, T: Copy, F: FnMut(&T, &T) -> Ordering> Ranked<'a, T, F> {
    pub(crate) fn new(items: &'a mut [T], first_block: usize, cmp: F) -> Self {
        Self { items, pos: 0, sorted: 0, block: first_block.max(16), cmp }
    }
}

impl<T: Copy, F: FnMut(&T, &T) -> Ordering> Iterator for Ranked<'_, T, F> {
    type Item = T;

    fn next(&mut self) -> Option<T> {
        if self.pos == self.items.len() {
            return None;
        }
        if self.pos == self.sorted {
            let end = (self.pos + self.block).min(self.items.len());
            if end < self.items.len() {
                self.items[self.pos..].select_nth_unstable_by(end - self.pos - 1, &mut self.cmp);
            }
            self.items[self.pos..end].sort_unstable_by(&mut self.cmp);
            self.sorted = end;
            self.block = self.block.saturating_mul(2);
        }
        let item = self.items[self.pos];
        self.pos += 1;
        Some(item)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yields_a_full_sort_in_order() {
        let mut v: Vec<u32> = (0..1000).map(|i| (i * 7919) % 1000).collect();
        let mut items = v.clone();
        let got: Vec<u32> = Ranked::new(&mut items, 3, |a: &u32, b: &u32| b.cmp(a)).collect();
        v.sort_unstable_by(|a, b| b.cmp(a));
        assert_eq!(got, v);
        let again: Vec<u32> = Ranked::new(&mut items, 5, |a: &u32, b: &u32| b.cmp(a)).collect();
        assert_eq!(again, v, "a second pass over the reordered items");
        assert_eq!(Ranked::new(&mut Vec::<u32>::new(), 1, u32::cmp).count(), 0);
    }
}
