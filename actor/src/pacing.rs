//! Keeps an actor near a fixed number of learner updates per environment step: before
//! each step it waits while its share of the steps runs more than the plan's slack
//! ahead of what the learner's update count (read from the weight broadcasts) allows.
//! On a 2-core machine this holds the update-to-data ratio the configuration asks for
//! (the replay's rate limiter only slows the sampler: inserts are never blocked).
//!
//! # Why the pacing cannot deadlock
//!
//! The learner's update `k + 1` needs batch `k + 1` from the replay, which the rate
//! limiter releases once the table holds `m` items (`min_size_to_sample`) and
//! `inserts · spi − samples ≥ spi · m − e` (Reverb's `SampleToInsertRatio`), i.e. after
//! `m + ((k + 1) · b − e) / spi` inserts (`b` the batch size, `e` the error buffer).
//! Actors see the update count only in weight broadcasts, every `broadcast_every`
//! (`B`) updates, so after `k` updates they may believe `k − B + 1`. [`PacingPlan`]
//! therefore allows
//!
//! `slack = warm_up + B · s + max_ahead` steps before the first seen update and `s`
//! steps per seen update, with `s = max(wanted, b / spi)` and
//! `warm_up = max(learning_starts, m + max(0, b − e) / spi)`.
//!
//! Then after `k` updates the actors may take at least
//! `warm_up + (k + 1) · s ≥ m + ((k + 1) · b − e) / spi` steps, which is what update
//! `k + 1` needs: for any batch size, minimum size, samples per insert, error buffer,
//! broadcast interval and number of actors (every step is one insert). The test
//! `never_deadlocks_for_any_settings` replays this argument in a model of the three
//! roles.

use armada_bus::weights::WeightsReceiver;
use armada_core::Config;
use armada_core::config::TableConfig;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How far actors may run ahead of the learner; plain numbers, from the config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PacingPlan {
    /// Environment steps (over all actors) allowed per learner update.
    pub steps_per_update: f64,
    /// Steps allowed before the first update and ahead of the ratio.
    pub slack: f64,
}

/// What the plan is made from (one replay table and the learner feeding on it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PacingInputs {
    /// Steps per update the learner's config asks for.
    pub wanted_steps_per_update: f64,
    /// Items per learner update.
    pub batch_size: usize,
    /// The table's `min_size_to_sample`, `samples_per_insert` and `error_buffer`.
    pub min_size_to_sample: usize,
    pub samples_per_insert: f64,
    pub error_buffer: f64,
    /// Steps of random actions before the policy acts (SAC's `learning_starts`).
    pub learning_starts: usize,
    /// The learner broadcasts weights (and so its update count) every this many updates.
    pub broadcast_every: u64,
    /// The configured steps ahead of the ratio (`max_actions_ahead`, `max_steps_ahead`).
    pub max_ahead: u64,
}

impl PacingInputs {
    /// The inputs for a task's replay table.
    pub fn new(
        cfg: &Config,
        table: &TableConfig,
        batch_size: usize,
        wanted_steps_per_update: f64,
        learning_starts: usize,
        max_ahead: u64,
    ) -> Self {
        Self {
            wanted_steps_per_update,
            batch_size,
            min_size_to_sample: table.min_size_to_sample,
            samples_per_insert: table.samples_per_insert,
            error_buffer: table.error_buffer,
            learning_starts,
            broadcast_every: cfg.learner.broadcast_every.max(1),
            max_ahead,
        }
    }
}

impl PacingPlan {
    /// The plan for `inputs` (see the module doc for why it always makes progress).
    pub fn new(i: &PacingInputs) -> Self {
        let spi = i.samples_per_insert.max(f64::MIN_POSITIVE);
        let replay_steps_per_update = i.batch_size as f64 / spi;
        let wanted = if i.wanted_steps_per_update.is_finite() && i.wanted_steps_per_update > 0.0 {
            i.wanted_steps_per_update
        } else {
            replay_steps_per_update
        };
        let steps_per_update = wanted.max(replay_steps_per_update);
        let first_batch = (i.batch_size as f64 - i.error_buffer).max(0.0) / spi;
        let warm_up = (i.learning_starts as f64).max(i.min_size_to_sample as f64 + first_batch);
        let lag = i.broadcast_every as f64 * steps_per_update;
        Self {
            steps_per_update,
            slack: warm_up.ceil() + lag.ceil() + i.max_ahead as f64,
        }
    }

    /// The plan of actors whose steps the learner does not wait for (push-grasp's prior
    /// actors): `warm_up` steps before the first update, `per_update` steps per update
    /// after it, and the broadcast interval's lag. They only add inserts, so the
    /// argument above holds for the other actors whatever this plan says.
    pub fn extra(per_update: f64, warm_up: u64, broadcast_every: u64) -> Self {
        Self {
            steps_per_update: per_update,
            slack: warm_up as f64 + (broadcast_every.max(1) as f64 * per_update).ceil(),
        }
    }

    /// Total steps (over all actors) allowed after `updates` updates.
    pub fn allowed(&self, updates: f64) -> f64 {
        self.slack + updates.max(0.0) * self.steps_per_update
    }
}

pub struct Pacer {
    /// The learner's update count when this actor started: a resumed run (or an actor
    /// joining late) keeps the ratio from there on instead of running free until its
    /// own step count catches up with every update the learner ever made.
    updates_at_start: f64,
    plan: PacingPlan,
    /// Actors sharing the learner (this one's steps count for all of them).
    actors: f64,
}

impl Pacer {
    pub fn new(rx: &WeightsReceiver, plan: PacingPlan, actors: usize) -> Self {
        Self {
            updates_at_start: Self::updates(rx),
            plan,
            actors: actors.max(1) as f64,
        }
    }

    fn updates(rx: &WeightsReceiver) -> f64 {
        rx.newer_than(0).map_or(0, |w| w.updates) as f64
    }

    /// Waits until step `steps + 1` is allowed or `stop` is set.
    pub fn wait(&self, rx: &WeightsReceiver, steps: u64, stop: &AtomicBool) {
        while (steps as f64) * self.actors
            > self.plan.allowed(Self::updates(rx) - self.updates_at_start)
            && !stop.load(Ordering::Relaxed)
        {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A model of actors, replay rate limiter and learner, stepped one event at a
    /// time in a seeded random order: returns the updates made in `events` events.
    fn simulate(i: &PacingInputs, actors: usize, events: usize, seed: u64) -> u64 {
        let plan = PacingPlan::new(i);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut steps = vec![0u64; actors];
        let (mut inserts, mut samples, mut updates, mut seen) = (0u64, 0u64, 0u64, 0u64);
        // Batches sampled ahead of the updates (the prefetcher holds up to two).
        let mut fetched = 0u64;
        let spi = i.samples_per_insert;
        let min_diff = spi * i.min_size_to_sample as f64 - i.error_buffer;
        let can_sample = |ins: u64, smp: u64| {
            ins as usize >= i.min_size_to_sample
                && ins as f64 * spi - smp as f64 - i.batch_size as f64 >= min_diff
        };
        for _ in 0..events {
            match rng.random_range(0..actors + 2) {
                a if a < actors => {
                    if (steps[a] as f64) * actors as f64 <= plan.allowed(seen as f64) {
                        steps[a] += 1;
                        inserts += 1;
                    }
                }
                a if a == actors => {
                    if fetched < 2 && can_sample(inserts, samples) {
                        samples += i.batch_size as u64;
                        fetched += 1;
                    }
                }
                _ => {
                    if fetched > 0 {
                        fetched -= 1;
                        updates += 1;
                        if updates.is_multiple_of(i.broadcast_every) {
                            seen = updates;
                        }
                    }
                }
            }
        }
        updates
    }

    #[test]
    fn an_extra_plan_allows_its_warm_up_then_its_rate() {
        let p = PacingPlan::extra(2.0, 100, 5);
        assert_eq!(p.allowed(0.0), 110.0);
        assert_eq!(p.allowed(10.0), 130.0);
    }

    #[test]
    fn never_deadlocks_for_any_settings() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for case in 0..400 {
            let batch_size = rng.random_range(1..300);
            let i = PacingInputs {
                wanted_steps_per_update: [0.25, 1.0, 4.0, 0.0][rng.random_range(0..4)],
                batch_size,
                min_size_to_sample: rng.random_range(1..400),
                samples_per_insert: [0.5, 1.0, 2.0, 64.0, 256.0][rng.random_range(0..5)],
                error_buffer: [1.0, 200.0, 256_000.0][rng.random_range(0..3)],
                learning_starts: rng.random_range(0..300),
                broadcast_every: rng.random_range(1..20),
                max_ahead: rng.random_range(0..60),
            };
            let actors = rng.random_range(1..5);
            let updates = simulate(&i, actors, 200_000, case);
            assert!(
                updates >= 20,
                "case {case}: {i:?} with {actors} actors made only {updates} updates"
            );
        }
    }

    #[test]
    fn the_old_pick_place_defaults_deadlocked_and_now_progress() {
        // batch 256, min size 256, 256 samples per insert, 100 learning starts,
        // 50 steps ahead: the old slack (learning_starts + 50 = 150 steps) stopped the
        // actor before the learner could sample at all.
        let i = PacingInputs {
            wanted_steps_per_update: 1.0,
            batch_size: 256,
            min_size_to_sample: 256,
            samples_per_insert: 256.0,
            error_buffer: 256_000.0,
            learning_starts: 100,
            broadcast_every: 5,
            max_ahead: 50,
        };
        let plan = PacingPlan::new(&i);
        assert!(plan.slack >= 256.0 + 5.0, "{plan:?}");
        assert!(simulate(&i, 1, 100_000, 1) > 1000);
    }

    #[test]
    fn holds_the_wanted_ratio_when_the_replay_allows_it() {
        let i = PacingInputs {
            wanted_steps_per_update: 4.0,
            batch_size: 64,
            min_size_to_sample: 64,
            samples_per_insert: 64.0,
            error_buffer: 64_000.0,
            learning_starts: 0,
            broadcast_every: 1,
            max_ahead: 0,
        };
        assert_eq!(PacingPlan::new(&i).steps_per_update, 4.0);
        // A replay that allows fewer updates than wanted sets the pace.
        let slow = PacingInputs {
            samples_per_insert: 16.0,
            ..i
        };
        assert_eq!(PacingPlan::new(&slow).steps_per_update, 4.0);
        let slower = PacingInputs {
            samples_per_insert: 8.0,
            ..i
        };
        assert_eq!(PacingPlan::new(&slower).steps_per_update, 8.0);
    }
}
