//! A sum tree (with a parallel min tree) over a fixed number of leaves.
//!
//! * `set` and `find` are O(log n); `set_many` updates a batch of leaves and then
//!   recomputes each ancestor once, level by level in index order (a batch of 256
//!   shares its top levels, and ordered access is kinder to the cache);
//! * leaf values are stored exactly, and every inner node is recomputed from its two
//!   children on each update (never adjusted by a delta), so float drift cannot
//!   accumulate however many updates run;
//! * the min tree gives the smallest positive leaf, for normalising importance weights.

/// Sum and min over `capacity` non-negative leaves.
#[derive(Debug, Clone)]
pub struct SumTree {
    /// Leaves start at `base` (a power of two).
    base: usize,
    len: usize,
    sums: Vec<f64>,
    /// Min over positive leaves; empty leaves count as +inf.
    mins: Vec<f64>,
    /// Inner nodes to recompute in `set_many` (kept to reuse its allocation).
    dirty: Vec<usize>,
}

impl SumTree {
    /// A tree of `capacity` zero leaves.
    pub fn new(capacity: usize) -> Self {
        let base = capacity.max(1).next_power_of_two();
        Self {
            base,
            len: capacity,
            sums: vec![0.0; 2 * base],
            mins: vec![f64::INFINITY; 2 * base],
            dirty: vec![],
        }
    }

    pub fn capacity(&self) -> usize {
        self.len
    }

    /// Sum of all leaves.
    pub fn total(&self) -> f64 {
        self.sums[1]
    }

    /// Smallest positive leaf (+inf when all are zero).
    pub fn min(&self) -> f64 {
        self.mins[1]
    }

    /// The exact value of leaf `i`.
    pub fn get(&self, i: usize) -> f64 {
        self.sums[self.base + i]
    }

    /// Sets leaf `i` to `value` (≥ 0, finite) and recomputes its ancestors.
    pub fn set(&mut self, i: usize, value: f64) {
        assert!(i < self.len, "leaf {i} out of {}", self.len);
        debug_assert!(value.is_finite() && value >= 0.0);
        let mut n = self.base + i;
        self.sums[n] = value;
        self.mins[n] = if value > 0.0 { value } else { f64::INFINITY };
        while n > 1 {
            n /= 2;
            let (l, r) = (2 * n, 2 * n + 1);
            self.sums[n] = self.sums[l] + self.sums[r];
            self.mins[n] = self.mins[l].min(self.mins[r]);
        }
    }

    /// Sets every `(leaf, value)` (as `set` in order: a leaf named twice keeps its
    /// last value), then recomputes each ancestor of the changed leaves exactly once.
    pub fn set_many(&mut self, leaves: &[(usize, f64)]) {
        let mut dirty = std::mem::take(&mut self.dirty);
        dirty.clear();
        for &(i, value) in leaves {
            assert!(i < self.len, "leaf {i} out of {}", self.len);
            debug_assert!(value.is_finite() && value >= 0.0);
            let n = self.base + i;
            self.sums[n] = value;
            self.mins[n] = if value > 0.0 { value } else { f64::INFINITY };
            dirty.push(n / 2);
        }
        dirty.sort_unstable();
        dirty.dedup();
        // Every leaf is at the same depth, so `dirty` always holds one level, sorted.
        while let Some(&first) = dirty.first() {
            if first == 0 {
                break;
            }
            for &n in &dirty {
                let (l, r) = (2 * n, 2 * n + 1);
                self.sums[n] = self.sums[l] + self.sums[r];
                self.mins[n] = self.mins[l].min(self.mins[r]);
            }
            if first == 1 {
                break;
            }
            let mut kept = 0;
            for j in 0..dirty.len() {
                let parent = dirty[j] / 2;
                if kept == 0 || dirty[kept - 1] != parent {
                    dirty[kept] = parent;
                    kept += 1;
                }
            }
            dirty.truncate(kept);
        }
        self.dirty = dirty;
    }

    /// The leaf whose cumulative range holds `u` ∈ [0, total). Only leaves with a
    /// positive value are returned; `None` when the tree is empty.
    pub fn find(&self, u: f64) -> Option<usize> {
        if self.sums[1] <= 0.0 {
            return None;
        }
        let mut u = u.clamp(0.0, self.sums[1]);
        let mut n = 1;
        while n < self.base {
            let l = 2 * n;
            let left = self.sums[l];
            // Go right when u is past the left mass, or the left side is empty (this also
            // keeps rounding at the right edge from landing on an empty leaf).
            if (u < left && left > 0.0) || self.sums[l + 1] <= 0.0 {
                n = l;
            } else {
                u -= left;
                n = l + 1;
            }
        }
        let leaf = n - self.base;
        (self.sums[n] > 0.0).then_some(leaf)
    }

    /// Recomputes the total from the leaves directly (tests and audits).
    pub fn exact_total(&self) -> f64 {
        self.sums[self.base..self.base + self.len].iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn total_min_and_find() {
        let mut t = SumTree::new(5);
        for (i, v) in [1.0, 0.0, 3.0, 2.0, 4.0].into_iter().enumerate() {
            t.set(i, v);
        }
        assert_eq!(t.total(), 10.0);
        assert_eq!(t.min(), 1.0);
        assert_eq!(t.find(0.0), Some(0));
        assert_eq!(t.find(0.999), Some(0));
        assert_eq!(t.find(1.0), Some(2));
        assert_eq!(t.find(3.999), Some(2));
        assert_eq!(t.find(4.0), Some(3));
        assert_eq!(t.find(6.0), Some(4));
        assert_eq!(t.find(10.0), Some(4));
        assert_eq!(t.find(1e9), Some(4));
        t.set(0, 0.0);
        assert_eq!(t.min(), 2.0);
        assert_eq!(t.find(0.0), Some(2));
    }

    #[test]
    fn empty_tree_finds_nothing() {
        let t = SumTree::new(8);
        assert_eq!(t.find(0.0), None);
        assert_eq!(t.min(), f64::INFINITY);
    }

    #[test]
    fn no_drift_after_many_updates() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut t = SumTree::new(1000);
        for _ in 0..200_000 {
            let i = rng.random_range(0..1000);
            let v: f64 = rng.random::<f64>() * 10f64.powi(rng.random_range(-6..6));
            t.set(i, v);
        }
        for i in 0..1000 {
            t.set(i, 0.0);
        }
        // Recomputing parents from children leaves exactly zero, not a residue.
        assert_eq!(t.total(), 0.0);
        t.set(3, 1.5);
        assert_eq!(t.total(), 1.5);
        assert_eq!(t.exact_total(), 1.5);
    }

    /// A batch update leaves the tree exactly as the same updates one at a time.
    #[test]
    fn set_many_equals_sets_in_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for capacity in [1, 2, 5, 37, 1000] {
            let mut one = SumTree::new(capacity);
            let mut many = SumTree::new(capacity);
            for _ in 0..50 {
                let batch: Vec<(usize, f64)> = (0..rng.random_range(0..40))
                    .map(|_| {
                        let v = if rng.random::<f64>() < 0.2 {
                            0.0
                        } else {
                            rng.random::<f64>()
                        };
                        (rng.random_range(0..capacity), v)
                    })
                    .collect();
                for &(i, v) in &batch {
                    one.set(i, v);
                }
                many.set_many(&batch);
                assert_eq!(one.sums, many.sums, "capacity {capacity}");
                assert_eq!(one.mins, many.mins, "capacity {capacity}");
            }
        }
    }

    #[test]
    fn find_never_returns_an_empty_leaf() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut t = SumTree::new(37);
        for i in (0..37).step_by(3) {
            t.set(i, rng.random::<f64>() + 1e-12);
        }
        for _ in 0..10_000 {
            let u = rng.random::<f64>() * t.total() * 1.01;
            let i = t.find(u).unwrap();
            assert!(t.get(i) > 0.0);
        }
    }
}
