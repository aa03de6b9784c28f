//! One replay table: FIFO storage, a sampler, importance weights and rate limiting.
//!
//! Items are addressed by their insertion ordinal (`key`); the slot is `key % capacity`.
//! A key therefore carries its generation: once an item is evicted its slot holds a
//! different key, and a priority update for the old key is recognised as stale.

use crate::rate_limiter::RateLimiter;
use crate::sum_tree::SumTree;
use armada_core::config::{SamplerKind, TableConfig};
use armada_core::wire::{KeyPriority, SampledItem, StoredTransition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What the table keeps per item.
#[derive(Debug, Clone)]
pub struct Item {
    pub key: u64,
    /// Raw priority (before the exponent).
    pub priority: f64,
    pub behaviour_version: u64,
    /// Bytes this item added to the store.
    pub bytes: usize,
    pub transition: StoredTransition,
}

/// Why a sample could not be served now.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NotReady {
    TooFewItems { size: usize, min: usize },
    RateLimited,
}

impl std::fmt::Display for NotReady {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NotReady::TooFewItems { size, min } => {
                write!(f, "table holds {size} items, sampling starts at {min}")
            }
            NotReady::RateLimited => write!(f, "rate limited: the sampler is ahead of inserts"),
        }
    }
}

/// Outcome of a priority update batch.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct UpdateOutcome {
    pub applied: usize,
    pub stale: usize,
}

/// A FIFO table with a prioritised or uniform sampler.
pub struct Table {
    cfg: TableConfig,
    slots: Vec<Option<Item>>,
    tree: SumTree,
    next_key: u64,
    size: usize,
    bytes: usize,
    evictions: u64,
    sampled_items: u64,
    limiter: RateLimiter,
    rng: ChaCha8Rng,
    priority_updates: u64,
    stale_priority_updates: u64,
    /// `(slot, leaf value)` of one priority batch (kept to reuse its allocation).
    leaf_scratch: Vec<(usize, f64)>,
}

impl Table {
    pub fn new(cfg: TableConfig, seed: u64) -> Self {
        let limiter = RateLimiter::new(
            cfg.samples_per_insert,
            cfg.min_size_to_sample,
            cfg.error_buffer,
        );
        let tree = SumTree::new(cfg.capacity);
        Self {
            slots: (0..cfg.capacity).map(|_| None).collect(),
            tree,
            next_key: 0,
            size: 0,
            bytes: 0,
            evictions: 0,
            sampled_items: 0,
            limiter,
            rng: ChaCha8Rng::seed_from_u64(seed),
            priority_updates: 0,
            stale_priority_updates: 0,
            leaf_scratch: vec![],
            cfg,
        }
    }

    pub fn config(&self) -> &TableConfig {
        &self.cfg
    }
    pub fn len(&self) -> usize {
        self.size
    }
    pub fn is_empty(&self) -> bool {
        self.size == 0
    }
    pub fn bytes(&self) -> usize {
        self.bytes
    }
    pub fn evictions(&self) -> u64 {
        self.evictions
    }
    pub fn next_key(&self) -> u64 {
        self.next_key
    }
    pub fn sampled_items(&self) -> u64 {
        self.sampled_items
    }
    pub fn limiter(&self) -> &RateLimiter {
        &self.limiter
    }
    /// Every key below this has certainly been evicted.
    pub fn evicted_below(&self) -> u64 {
        self.next_key.saturating_sub(self.cfg.capacity as u64)
    }

    fn slot(&self, key: u64) -> usize {
        (key % self.cfg.capacity as u64) as usize
    }

    /// Sum-tree leaf of an item: p^α (prioritised) or 1 (uniform).
    fn leaf_value(&self, priority: f64) -> f64 {
        match self.cfg.sampler {
            SamplerKind::Prioritized => {
                (priority.max(0.0) + self.cfg.priority_epsilon).powf(self.cfg.priority_exponent)
            }
            SamplerKind::Uniform => 1.0,
        }
    }

    /// Current β of the importance weights.
    pub fn beta(&self) -> f64 {
        let b0 = self.cfg.importance_exponent;
        let frac = if self.cfg.importance_anneal_samples == 0 {
            1.0
        } else {
            (self.sampled_items as f64 / self.cfg.importance_anneal_samples as f64).min(1.0)
        };
        b0 + (1.0 - b0) * frac
    }

    fn evict_slot(&mut self, slot: usize) -> Option<Item> {
        let old = self.slots[slot].take()?;
        self.bytes -= old.bytes;
        self.evictions += 1;
        self.size -= 1;
        self.tree.set(slot, 0.0);
        Some(old)
    }

    /// Inserts an item with `priority`; returns its key and the evicted item, if any.
    pub fn insert(
        &mut self,
        transition: StoredTransition,
        priority: f64,
        behaviour_version: u64,
        bytes: usize,
    ) -> (u64, Option<Item>) {
        let key = self.next_key;
        self.insert_at(key, transition, priority, behaviour_version, bytes)
    }

    /// Inserts under a given key ≥ `next_key` (recovery: keys are stable across
    /// restarts, and a damaged log can leave holes). Keys skipped over evict what
    /// their slots held, exactly as if they had been inserted.
    pub fn insert_at(
        &mut self,
        key: u64,
        transition: StoredTransition,
        priority: f64,
        behaviour_version: u64,
        bytes: usize,
    ) -> (u64, Option<Item>) {
        assert!(key >= self.next_key, "keys only grow");
        let skipped = (key - self.next_key).min(self.cfg.capacity as u64);
        for k in key - skipped..key {
            let slot = self.slot(k);
            self.evict_slot(slot);
        }
        self.next_key = key + 1;
        let slot = self.slot(key);
        let evicted = self.evict_slot(slot);
        self.size += 1;
        let v = self.leaf_value(priority);
        self.tree.set(slot, v);
        self.bytes += bytes;
        self.slots[slot] = Some(Item {
            key,
            priority,
            behaviour_version,
            bytes,
            transition,
        });
        self.limiter.record_insert();
        (key, evicted)
    }

    /// Whether `n` items can be sampled now, and why not.
    pub fn ready(&self, n: usize) -> Result<(), NotReady> {
        if self.size < self.cfg.min_size_to_sample {
            return Err(NotReady::TooFewItems {
                size: self.size,
                min: self.cfg.min_size_to_sample,
            });
        }
        if !self.limiter.can_sample(n as u64, self.size) {
            return Err(NotReady::RateLimited);
        }
        Ok(())
    }

    /// Draws `n` items (with replacement) with probabilities and normalised IS weights.
    pub fn sample(&mut self, n: usize) -> Result<Vec<SampledItem>, NotReady> {
        self.ready(n)?;
        let beta = self.beta();
        let mut out = Vec::with_capacity(n);
        let total = self.tree.total();
        // w_i = (N·P(i))^-β / max_j (N·P(j))^-β = (min leaf / leaf_i)^β; uniform: 1.
        let min_leaf = self.tree.min();
        for _ in 0..n {
            let u = self.rng.random::<f64>() * total;
            let slot = self.tree.find(u).expect("non-empty tree");
            let leaf = self.tree.get(slot);
            let item = self.slots[slot].as_ref().expect("leaf > 0 means occupied");
            let weight = (min_leaf / leaf).powf(beta);
            out.push(sampled(item, leaf / total, weight as f32));
        }
        self.sampled_items += n as u64;
        self.limiter.record_samples(n as u64);
        Ok(out)
    }

    /// Applies new raw priorities; keys no longer held are ignored and counted stale.
    pub fn update_priorities(&mut self, updates: &[KeyPriority]) -> UpdateOutcome {
        let mut out = UpdateOutcome::default();
        let mut leaves = std::mem::take(&mut self.leaf_scratch);
        leaves.clear();
        for u in updates {
            let slot = self.slot(u.key);
            let live = matches!(&self.slots[slot], Some(item) if item.key == u.key);
            if !(live && u.priority.is_finite() && u.priority >= 0.0) {
                out.stale += 1;
                continue;
            }
            let p = u.priority as f64;
            if let Some(item) = self.slots[slot].as_mut() {
                item.priority = p;
            }
            leaves.push((slot, self.leaf_value(p)));
            out.applied += 1;
        }
        self.tree.set_many(&leaves);
        self.leaf_scratch = leaves;
        self.priority_updates += out.applied as u64;
        self.stale_priority_updates += out.stale as u64;
        out
    }

    /// Priority updates applied and refused as stale since the table was created.
    pub fn priority_update_counts(&self) -> (u64, u64) {
        (self.priority_updates, self.stale_priority_updates)
    }

    /// Live `(key, raw priority)` pairs, oldest first (for snapshots).
    pub fn priorities(&self) -> Vec<KeyPriority> {
        let mut out: Vec<KeyPriority> = self
            .slots
            .iter()
            .flatten()
            .map(|it| KeyPriority {
                key: it.key,
                priority: it.priority as f32,
            })
            .collect();
        out.sort_by_key(|k| k.key);
        out
    }

    /// Restores sampler and limiter counters from a snapshot.
    pub fn restore_counters(&mut self, inserts: u64, samples: u64, sampled_items: u64) {
        // The snapshot's priorities were restored through `update_priorities`; they
        // are state, not updates.
        self.priority_updates = 0;
        self.stale_priority_updates = 0;
        self.limiter.restore(inserts, samples);
        self.sampled_items = sampled_items;
    }

    /// Sampling probability of a live key (tests, audits).
    pub fn probability(&self, key: u64) -> Option<f64> {
        let slot = self.slot(key);
        self.slots[slot].as_ref().filter(|it| it.key == key)?;
        Some(self.tree.get(slot) / self.tree.total())
    }
}

fn sampled(item: &Item, probability: f64, weight: f32) -> SampledItem {
    SampledItem {
        key: item.key,
        probability,
        weight,
        behaviour_version: item.behaviour_version,
        transition: item.transition.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use armada_core::wire::{Action, HeightmapObs, Observation, Primitive};
    use std::sync::Arc;

    fn transition(tag: u8) -> StoredTransition {
        let obs = Arc::new(Observation::PushGrasp(HeightmapObs::pack(
            1,
            1,
            &[tag, 0, 0],
            &[0.0],
            false,
        )));
        StoredTransition {
            obs: obs.clone(),
            action: Action::PushGrasp {
                primitive: Primitive::Push,
                rotation: 0,
                row: 0,
                col: 0,
            },
            reward: tag as f32,
            next_obs: obs,
            done: false,
            truncated: false,
            change: false,
            success: false,
        }
    }

    fn cfg(capacity: usize, sampler: SamplerKind) -> TableConfig {
        TableConfig {
            capacity,
            sampler,
            priority_exponent: 1.0,
            importance_exponent: 0.5,
            importance_anneal_samples: 0,
            min_size_to_sample: 1,
            samples_per_insert: 1.0,
            error_buffer: 1e12,
            priority_epsilon: 1e-12,
        }
    }

    /// Chi-square goodness of fit of sampled frequencies against priorities.
    #[test]
    fn sampling_frequencies_match_priorities() {
        let mut c = cfg(8, SamplerKind::Prioritized);
        c.priority_exponent = 0.7;
        c.importance_anneal_samples = 1_000_000;
        let mut t = Table::new(c, 42);
        let prios = [0.5, 1.0, 2.0, 4.0, 0.1, 3.0, 1.5, 8.0];
        for (i, p) in prios.iter().enumerate() {
            t.insert(transition(i as u8), *p, 0, 1);
        }
        let n = 200_000;
        let mut counts = [0u64; 8];
        for item in t.sample(n).unwrap() {
            counts[item.key as usize] += 1;
        }
        let weights: Vec<f64> = prios.iter().map(|p: &f64| (p + 1e-12).powf(0.7)).collect();
        let total: f64 = weights.iter().sum();
        let chi2: f64 = counts
            .iter()
            .zip(&weights)
            .map(|(&o, w)| {
                let e = n as f64 * w / total;
                (o as f64 - e).powi(2) / e
            })
            .sum();
        // 7 degrees of freedom: the 99.9% quantile is 24.32.
        assert!(chi2 < 24.32, "chi2 = {chi2}, counts {counts:?}");
    }

    #[test]
    fn uniform_frequencies_are_flat() {
        let mut t = Table::new(cfg(5, SamplerKind::Uniform), 3);
        for i in 0..7 {
            t.insert(transition(i), 1.0, 0, 1);
        }
        // FIFO kept keys 2..7.
        let n = 100_000;
        let mut counts = [0u64; 7];
        for item in t.sample(n).unwrap() {
            assert_eq!(item.weight, 1.0);
            assert!((item.probability - 0.2).abs() < 1e-12);
            counts[item.key as usize] += 1;
        }
        assert_eq!(&counts[..2], &[0, 0]);
        let chi2: f64 = counts[2..]
            .iter()
            .map(|&o| (o as f64 - 20_000.0).powi(2) / 20_000.0)
            .sum();
        assert!(chi2 < 18.47, "chi2 = {chi2}"); // 4 dof, 99.9%
    }

    /// IS weights against hand-computed values: α = 1, β = 0.5, priorities 1, 2, 4, 8
    /// give P = 1/15, 2/15, 4/15, 8/15 and w_i = (N·P_i)^-β / max_j (N·P_j)^-β
    /// = sqrt(1 / p_i) for p_min = 1: 1, 0.70711, 0.5, 0.35355.
    #[test]
    fn importance_weights_by_hand() {
        let mut c = cfg(4, SamplerKind::Prioritized);
        c.importance_anneal_samples = u64::MAX; // β stays at 0.5
        let mut t = Table::new(c, 1);
        for (i, p) in [1.0, 2.0, 4.0, 8.0].into_iter().enumerate() {
            t.insert(transition(i as u8), p, 0, 1);
        }
        let expected_w = [1.0, 0.707_106_77, 0.5, 0.353_553_38];
        let expected_p = [1.0 / 15.0, 2.0 / 15.0, 4.0 / 15.0, 8.0 / 15.0];
        let mut seen = [false; 4];
        for it in t.sample(2_000).unwrap() {
            let k = it.key as usize;
            seen[k] = true;
            assert!(
                (it.weight - expected_w[k]).abs() < 1e-6,
                "{k}: {}",
                it.weight
            );
            assert!((it.probability - expected_p[k]).abs() < 1e-9);
        }
        assert!(seen.iter().all(|&s| s));
    }

    #[test]
    fn beta_anneals_to_one() {
        let mut c = cfg(4, SamplerKind::Prioritized);
        c.importance_exponent = 0.4;
        c.importance_anneal_samples = 100;
        let mut t = Table::new(c, 1);
        t.insert(transition(0), 1.0, 0, 1);
        assert!((t.beta() - 0.4).abs() < 1e-12);
        t.sample(50).unwrap();
        assert!((t.beta() - 0.7).abs() < 1e-12);
        t.sample(500).unwrap();
        assert_eq!(t.beta(), 1.0);
    }

    #[test]
    fn fifo_eviction_and_stale_keys() {
        let mut t = Table::new(cfg(3, SamplerKind::Prioritized), 1);
        for i in 0..3 {
            let (key, ev) = t.insert(transition(i), 1.0, 0, 10);
            assert_eq!(key, i as u64);
            assert!(ev.is_none());
        }
        let (key, ev) = t.insert(transition(3), 1.0, 0, 10);
        assert_eq!(key, 3);
        assert_eq!(ev.unwrap().key, 0, "oldest goes first");
        assert_eq!(t.len(), 3);
        assert_eq!(t.evictions(), 1);
        assert_eq!(t.bytes(), 30);
        // Key 0 shares its slot with key 3: an update for 0 must not touch 3.
        let out = t.update_priorities(&[
            KeyPriority {
                key: 0,
                priority: 100.0,
            },
            KeyPriority {
                key: 3,
                priority: 2.0,
            },
        ]);
        assert_eq!(
            out,
            UpdateOutcome {
                applied: 1,
                stale: 1
            }
        );
        assert!((t.probability(3).unwrap() - 0.5).abs() < 1e-9);
        assert!(t.probability(0).is_none());
        assert_eq!(t.priority_update_counts(), (1, 1));
        // A key named twice in one batch keeps its last priority, as in order.
        t.update_priorities(&[
            KeyPriority {
                key: 1,
                priority: 9.0,
            },
            KeyPriority {
                key: 1,
                priority: 1.0,
            },
        ]);
        assert!((t.probability(1).unwrap() - 0.25).abs() < 1e-9);
        assert_eq!(t.priority_update_counts(), (3, 1));
    }

    #[test]
    fn rate_limiter_holds_the_sampler() {
        let mut c = cfg(100, SamplerKind::Uniform);
        c.min_size_to_sample = 2;
        c.samples_per_insert = 1.0;
        c.error_buffer = 1.0;
        let mut t = Table::new(c, 1);
        t.insert(transition(0), 1.0, 0, 1);
        assert!(matches!(t.sample(1), Err(NotReady::TooFewItems { .. })));
        t.insert(transition(1), 1.0, 0, 1);
        // diff = 2, min_diff = 1: one sample goes, the next waits for an insert.
        assert!(t.sample(1).is_ok());
        assert_eq!(t.sample(1).unwrap_err(), NotReady::RateLimited);
        t.insert(transition(2), 1.0, 0, 1);
        assert!(t.sample(1).is_ok());
    }

    #[test]
    fn holes_in_keys_evict_like_inserts() {
        let mut t = Table::new(cfg(4, SamplerKind::Uniform), 1);
        for i in 0..3 {
            t.insert(transition(i), 1.0, 0, 1);
        }
        // Keys 3..=5 never arrive (a damaged log); key 6 lands and evicts 2 (slot 2).
        let (key, _) = t.insert_at(6, transition(6), 1.0, 0, 1);
        assert_eq!(key, 6);
        assert_eq!(t.len(), 1, "keys 0, 1, 2 lie more than a capacity behind");
        for it in t.sample(100).unwrap() {
            assert_eq!(it.key, 6);
        }
        assert_eq!(t.evicted_below(), 3);
    }

    #[test]
    fn priorities_survive_a_round_trip() {
        let mut t = Table::new(cfg(3, SamplerKind::Prioritized), 1);
        for i in 0..5 {
            t.insert(transition(i), i as f64, 0, 1);
        }
        let p = t.priorities();
        assert_eq!(p.iter().map(|k| k.key).collect::<Vec<_>>(), vec![2, 3, 4]);
        assert_eq!(p[2].priority, 4.0);
    }
}
