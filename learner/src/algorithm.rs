//! What the learner driver needs of an algorithm (Acme's `Learner` and `Saveable`):
//! turn sampled items into a batch, update on it, hand out the policy's weights, save
//! and restore its state. [`crate::dqn::Dqn`] and [`crate::sac::Sac`] implement it; one
//! driver ([`crate::driver`]) runs both.

use crate::error::LearnerError;
use armada_core::wire::SampledItem;
use armada_nets::NetworkId;
use candle_core::Tensor;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Named tensors (weights or optimizer state).
pub type Tensors = BTreeMap<String, Tensor>;

/// Makes a batch from sampled items; an error names why the items cannot be used.
pub type Batcher<B> = Arc<dyn Fn(&[SampledItem]) -> Result<B, String> + Send + Sync>;

/// What one update measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Update {
    pub loss: f64,
    pub mean_q: f64,
    /// New priorities |TD| per sampled item, in order (None: an item that could not be
    /// used); None for an algorithm that sends no priorities.
    pub td_errors: Option<Vec<Option<f32>>>,
    /// The algorithm's own figures for the learner log (`learner.jsonl`).
    pub log: serde_json::Map<String, serde_json::Value>,
}

/// A learning algorithm of one task.
pub trait Algorithm: Send + 'static {
    /// What [`Algorithm::batcher`] makes and [`Algorithm::update`] takes.
    type Batch: Send + 'static;

    /// The network it trains (checkpoints and broadcasts carry its name).
    fn network(&self) -> NetworkId;
    /// Items per sample request.
    fn batch_size(&self) -> u32;
    /// Prepare batches one ahead on their own thread (the replay query and the tensor
    /// preparation then overlap the previous update) instead of before each update.
    fn prefetch(&self) -> bool;
    /// The batch maker (runs on the prefetch thread when [`Algorithm::prefetch`]).
    fn batcher(&self) -> Batcher<Self::Batch>;
    /// One update.
    fn update(&mut self, batch: &Self::Batch) -> Result<Update, LearnerError>;
    /// Updates done, resumed ones included.
    fn updates(&self) -> u64;
    /// The weights actors act with (the broadcast).
    fn policy_weights(&self) -> Result<Tensors, LearnerError>;
    /// Model and optimizer tensors for a checkpoint.
    fn state(&self) -> Result<(Tensors, Tensors), LearnerError>;
    /// Restores [`Algorithm::state`]'s tensors and the update count.
    fn restore(
        &mut self,
        model: &Tensors,
        optimizer: Tensors,
        updates: u64,
        origin: &str,
    ) -> Result<(), LearnerError>;
}
