//! The actor role: steps environments and sends what happened to the replay.
//!
//! - [`adder`]: sequence numbers, shared observations, bounded outbox, resend;
//! - [`sim`], [`robot`], [`tasks`]: the physics scenes and environments;
//! - [`policy`]: ε-greedy over Q maps;
//! - [`eval`]: the push-grasp test protocol, its metrics and test policies;
//! - [`pacing`]: holds an actor to the learner's updates per environment step;
//! - [`rollout`], [`rollout_pick_place`]: the actor loops (observe → act → send → swap
//!   weights) of the two tasks.

#![forbid(unsafe_code)]

pub mod adder;
pub mod eval;
pub mod pacing;
pub mod policy;
pub mod robot;
pub mod rollout;
pub mod rollout_pick_place;
pub mod sim;
pub mod tasks;

pub use adder::{Adder, AdderStats, Step};
pub use rollout::{ActionRecord, RolloutError, RolloutOptions, run_push_grasp};
pub use rollout_pick_place::{EpisodeRecord, PickPlaceRolloutOptions, run_pick_place};
