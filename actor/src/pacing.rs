//! Keeps an actor near a fixed number of learner updates per environment step: before
//! each step it waits while its share of the steps runs more than `slack` steps ahead of
//! what the learner's update count (read from the weight broadcasts) allows. On a
//! 2-core machine this holds the update-to-data ratio the configuration asks for (the
//! replay's rate limiter only slows the sampler: inserts are never blocked).

use armada_common::weights::WeightsReceiver;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

pub struct Pacer {
    /// The learner's update count when this actor started: a resumed run (or an actor
    /// joining late) keeps the ratio from there on instead of running free until its
    /// own step count catches up with every update the learner ever made.
    updates_at_start: f64,
    /// Environment steps (over all actors) allowed per learner update.
    steps_per_update: f64,
    /// Steps allowed before the first update and ahead of the ratio.
    slack: f64,
    /// Actors sharing the learner (this one's steps count for all of them).
    actors: f64,
}

impl Pacer {
    /// None when pacing is off (`steps_per_update` not finite and positive).
    pub fn new(
        rx: &WeightsReceiver,
        steps_per_update: f64,
        slack: f64,
        actors: usize,
    ) -> Option<Self> {
        (steps_per_update.is_finite() && steps_per_update > 0.0).then(|| Self {
            updates_at_start: Self::updates(rx),
            steps_per_update,
            slack,
            actors: actors.max(1) as f64,
        })
    }

    fn updates(rx: &WeightsReceiver) -> f64 {
        rx.newer_than(0).map_or(0, |w| w.updates) as f64
    }

    /// Steps this actor may have taken by now.
    fn allowed(&self, rx: &WeightsReceiver) -> f64 {
        let updates = (Self::updates(rx) - self.updates_at_start).max(0.0);
        self.slack + updates * self.steps_per_update
    }

    /// Waits until step `steps + 1` is allowed or `stop` is set.
    pub fn wait(&self, rx: &WeightsReceiver, steps: u64, stop: &AtomicBool) {
        while (steps as f64) * self.actors > self.allowed(rx) && !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}
