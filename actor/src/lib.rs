//! The actor role: steps environments and sends what happened to the replay.
//!
//! - [`adder`]: sequence numbers, shared observations, bounded outbox, resend;
//! - [`sim`], [`robot`], [`tasks`]: the physics scenes and environments;
//! - [`policy`]: ε-greedy over Q maps;
//! - [`eval`]: the push-grasp test protocol, its metrics and test policies;
//! - [`pacing`]: holds an actor to the learner's updates per environment step;
//! - [`actor_loop`]: the actor skeleton of both tasks (weights, pacing, adder, stop);
//! - [`rollout`], [`rollout_pick_place`]: the two tasks' steps (observe → act → send)
//!   as [`actor_loop::ActorTask`]s.

#![forbid(unsafe_code)]

pub mod actor_loop;
pub mod adder;
pub mod error;
pub mod eval;
pub mod pacing;
pub mod policy;
pub mod robot;
pub mod rollout;
pub mod rollout_pick_place;
pub mod sim;
pub mod tasks;

pub use adder::{ACK_BUCKETS, Adder, AdderStats, Step};
pub use rollout::{ActionRecord, RolloutError, RolloutOptions, run_push_grasp};
pub use rollout_pick_place::{EpisodeRecord, PickPlaceRolloutOptions, run_pick_place};
