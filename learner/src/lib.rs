//! The learner role: samples from the replay, updates networks, sends priorities back
//! and broadcasts weights.
//!
//! - [`driver`]: the learner loop of both tasks (resume → sample → update → priorities
//!   → broadcast → checkpoint);
//! - [`algorithm`]: what the driver needs of an algorithm (batch, update, weights,
//!   save and restore);
//! - [`dqn`]: deep Q-learning of the push-grasp networks, one update top to bottom;
//! - [`sac`]: soft actor-critic of the pick-place networks, one update top to bottom;
//! - [`sac_batch`]: sampled pick-place items to tensors;
//! - [`prefetch`]: batches made before each update or one ahead on a thread;
//! - [`error`]: the learner's errors;
//! - [`replay_client`]: typed access to a replay table over the bus.

#![forbid(unsafe_code)]

pub mod algorithm;
pub mod dqn;
pub mod driver;
pub mod error;
pub mod metrics;
pub mod prefetch;
pub mod replay_client;
pub mod sac;
pub mod sac_batch;

pub use algorithm::{Algorithm, Update};
pub use driver::{
    LearnerError, LearnerHandle, LearnerSummary, spawn, spawn_pick_place, spawn_push_grasp,
    spawn_with,
};
pub use replay_client::{ClientError, Pipelined, ReplayClient};
