//! Message bodies. Each implements [`Message`] with its kind and its checks.

use super::envelope::{Message, MessageKind};
use super::observation::Observation;
use crate::task::Task;
use serde::{Deserialize, Serialize};
use serde_bytes::ByteBuf;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Most items one sample request may ask for.
pub const MAX_BATCH: u32 = 4_096;
/// Most priority updates in one message.
pub const MAX_PRIORITY_UPDATES: usize = 1 << 20;

/// Push-grasp primitive (docs/reference.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Primitive {
    Push,
    Grasp,
}

/// An executed action of either task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Action {
    /// Primitive at heightmap pixel (row, col) and rotation index k (θ = k·360°/rotations).
    PushGrasp {
        primitive: Primitive,
        rotation: u8,
        row: u16,
        col: u16,
    },
    /// 7-D continuous action in [−1, 1]: Δposition (3), Δorientation (3), gripper (1).
    PickPlace { action: [f32; 7] },
}

impl Action {
    fn validate(&self, task: Task) -> Result<(), String> {
        match (self, task) {
            (Action::PushGrasp { .. }, Task::PushGrasp) => Ok(()),
            (Action::PickPlace { action }, Task::PickPlace) => {
                if action
                    .iter()
                    .all(|a| a.is_finite() && (-1.0..=1.0).contains(a))
                {
                    Ok(())
                } else {
                    Err("pick-place action outside [-1, 1]".into())
                }
            }
            _ => Err(format!("action does not belong to task {task}")),
        }
    }
}

/// One environment step, as an actor sends it.
///
/// Each observation crosses the wire once: `obs` (s_t) travels only with the first step
/// of an episode; later steps omit it and the replay takes s_t from the previous step's
/// `next_obs`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    pub task: Task,
    /// Episode id, unique per sender.
    pub episode: u64,
    /// Step index inside the episode, from 0.
    pub step: u32,
    /// s_t; present when `step == 0`.
    pub obs: Option<Observation>,
    pub action: Action,
    pub reward: f32,
    /// s_{t+1}.
    pub next_obs: Observation,
    /// The episode ended at s_{t+1} (terminal: no bootstrapping).
    pub done: bool,
    /// The episode was cut at s_{t+1} by a limit (bootstrapping still applies).
    pub truncated: bool,
    /// Push-grasp: the scene changed (docs/reference.md §5); pick-place: the step is a
    /// scripted-expert demonstration's.
    pub change: bool,
    /// Push-grasp: grasp success; pick-place: the task succeeded at this step.
    pub success: bool,
    /// Priority to insert with (Ape-X: the actor's own |TD| estimate), > 0.
    pub initial_priority: f32,
    /// The sender's oldest unacknowledged sequence number when it sent this (this one's
    /// own when everything before it was acknowledged). The replay accepts a sequence
    /// gap only when this equals the message's sequence number; otherwise it waits for
    /// the resend of the earlier ones, so inserts stay in order and exactly once.
    pub oldest_unacked: u64,
}

impl Message for Transition {
    const KIND: MessageKind = MessageKind::Transition;
    fn validate(&self) -> Result<(), String> {
        if self.step == 0 && self.obs.is_none() {
            return Err("the first step of an episode must carry its observation".into());
        }
        if !self.reward.is_finite() {
            return Err("non-finite reward".into());
        }
        if !(self.initial_priority.is_finite() && self.initial_priority > 0.0) {
            return Err("initial priority must be finite and > 0".into());
        }
        self.action.validate(self.task)?;
        for o in self.obs.iter().chain(std::iter::once(&self.next_obs)) {
            let matches = matches!(
                (o, self.task),
                (Observation::PushGrasp(_), Task::PushGrasp)
                    | (Observation::PickPlace(_), Task::PickPlace)
            );
            if !matches {
                return Err(format!("observation does not belong to task {}", self.task));
            }
            o.validate()?;
        }
        Ok(())
    }
}

/// Replay → actor: every transition of this sender up to `highest_seq` is durable.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ack {
    pub task: Task,
    pub highest_seq: u64,
}

impl Message for Ack {
    const KIND: MessageKind = MessageKind::Ack;
}

/// Learner → replay query body.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SampleRequest {
    pub task: Task,
    pub batch_size: u32,
}

impl Message for SampleRequest {
    const KIND: MessageKind = MessageKind::SampleRequest;
    fn validate(&self) -> Result<(), String> {
        if self.batch_size == 0 || self.batch_size > MAX_BATCH {
            return Err(format!(
                "batch size {} outside 1..={MAX_BATCH}",
                self.batch_size
            ));
        }
        Ok(())
    }
}

/// A transition as the replay holds it: both observations resolved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredTransition {
    pub obs: Arc<Observation>,
    pub action: Action,
    pub reward: f32,
    pub next_obs: Arc<Observation>,
    pub done: bool,
    pub truncated: bool,
    pub change: bool,
    pub success: bool,
}

/// One sampled item.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampledItem {
    /// Key for priority updates; carries a generation, so a stale key is ignored.
    pub key: u64,
    /// Probability with which it was drawn.
    pub probability: f64,
    /// Normalised importance-sampling weight (max over the table = 1).
    pub weight: f32,
    /// Policy version that produced it (for policy lag).
    pub behaviour_version: u64,
    pub transition: StoredTransition,
}

/// Outcome of a sample request.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum SampleStatus {
    Ok,
    /// Not served this time (too few items, or the rate limiter held it); ask again.
    Retry {
        reason: String,
    },
}

/// Replay → learner query reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleReply {
    pub status: SampleStatus,
    pub table_size: u64,
    /// β used for the weights.
    pub beta: f32,
    pub items: Vec<SampledItem>,
}

impl Message for SampleReply {
    const KIND: MessageKind = MessageKind::SampleReply;
    fn validate(&self) -> Result<(), String> {
        for it in &self.items {
            it.transition.obs.validate()?;
            it.transition.next_obs.validate()?;
            if !(it.weight.is_finite() && it.probability.is_finite()) {
                return Err("non-finite weight or probability".into());
            }
        }
        Ok(())
    }
}

/// New priority of one item.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KeyPriority {
    pub key: u64,
    pub priority: f32,
}

/// Learner → replay: new priorities (|TD error|) for sampled keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PriorityUpdate {
    pub task: Task,
    pub updates: Vec<KeyPriority>,
}

impl Message for PriorityUpdate {
    const KIND: MessageKind = MessageKind::PriorityUpdate;
    fn validate(&self) -> Result<(), String> {
        if self.updates.len() > MAX_PRIORITY_UPDATES {
            return Err(format!(
                "{} priority updates in one message",
                self.updates.len()
            ));
        }
        if self
            .updates
            .iter()
            .any(|u| !(u.priority.is_finite() && u.priority >= 0.0))
        {
            return Err("priority must be finite and ≥ 0".into());
        }
        Ok(())
    }
}

/// Learner → actors: a new version of the policy weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeightsAnnounce {
    pub task: Task,
    pub version: u64,
    /// Learner updates done when these weights were taken.
    pub updates: u64,
    /// Which network these weights are for (config name), checked by the receiver.
    pub network: String,
    /// safetensors bytes.
    pub weights: ByteBuf,
}

impl Message for WeightsAnnounce {
    const KIND: MessageKind = MessageKind::Weights;
    fn validate(&self) -> Result<(), String> {
        if self.network.len() > 256 {
            return Err("network name too long".into());
        }
        Ok(())
    }
}

/// Anyone → learner query: the latest weights of a task (a new actor asks once).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WeightsRequest {
    pub task: Task,
}

impl Message for WeightsRequest {
    const KIND: MessageKind = MessageKind::WeightsRequest;
}

/// One piece of a message larger than `bus.chunk_bytes`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Chunk {
    /// Unique per sender for the message being split.
    pub message_id: u64,
    pub index: u32,
    pub count: u32,
    /// Length of the whole message.
    pub total_len: u64,
    pub data: ByteBuf,
}

impl Message for Chunk {
    const KIND: MessageKind = MessageKind::Chunk;
    fn validate(&self) -> Result<(), String> {
        if self.count == 0 || self.index >= self.count {
            return Err(format!("chunk {} of {}", self.index, self.count));
        }
        if self.data.len() as u64 > self.total_len {
            return Err("chunk longer than its message".into());
        }
        Ok(())
    }
}

/// Anyone → replay query: table counters.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StatsRequest {
    pub task: Task,
}

impl Message for StatsRequest {
    const KIND: MessageKind = MessageKind::StatsRequest;
}

/// What the replay holds from one sender.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct SenderStats {
    /// Transitions stored (evicted ones included).
    pub stored: u64,
    pub first_seq: u64,
    pub last_seq: u64,
    /// Resent transitions that were recognised and dropped.
    pub duplicates: u64,
}

/// Replay → anyone: table counters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatsReply {
    pub task: Task,
    pub items: u64,
    pub inserts: u64,
    pub samples: u64,
    pub evictions: u64,
    pub bytes: u64,
    pub senders: BTreeMap<String, SenderStats>,
    /// Priority updates applied since the replay started.
    pub priority_updates: u64,
    /// Priority updates for keys no longer held (or invalid), ignored.
    pub stale_priority_updates: u64,
}

impl Message for StatsReply {
    const KIND: MessageKind = MessageKind::StatsReply;
}
