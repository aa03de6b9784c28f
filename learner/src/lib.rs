//! The learner role: samples from the replay, updates networks, sends priorities back
//! and broadcasts weights.
//!
//! - [`dqn`]: deep Q-learning of the push-grasp networks, one update top to bottom;
//! - [`sac`]: soft actor-critic of the pick-place networks, one update top to bottom;
//! - [`sac_batch`], [`sac_prefetch`]: sampled items to tensors, one batch ahead;
//! - [`run`]: the learner loop (sample → update → priorities → broadcast → checkpoint);
//! - [`replay_client`]: typed access to a replay table over the bus.

#![forbid(unsafe_code)]

pub mod dqn;
pub mod metrics;
pub mod replay_client;
pub mod run;
pub mod sac;
pub mod sac_batch;
pub mod sac_prefetch;
pub mod sac_run;

pub use replay_client::{ClientError, ReplayClient};
pub use run::{LearnerError, LearnerHandle, LearnerSummary, spawn_push_grasp};
pub use sac_run::spawn_pick_place;
