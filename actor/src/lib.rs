//! The actor role: steps environments and sends what happened to the replay.
//!
//! - [`adder`]: sequence numbers, shared observations, bounded outbox, resend;
//! - [`sim`], [`robot`], [`tasks`]: the physics scenes and environments (crate
//!   `armada-envs`, re-exported);
//! - [`policy`]: ε-greedy over Q maps;
//! - [`detector`]: the learned pick-place detector behind the environment's trait
//!   (crate `armada-detector`, re-exported);
//! - [`eval`]: one evaluator for both tasks' tests, their metrics and test policies;
//! - [`pacing`]: holds an actor to the learner's updates per environment step;
//! - [`actor_loop`]: the actor skeleton of both tasks (weights, pacing, adder, stop);
//! - [`rollout`]: the two tasks' steps (observe → act → send) as
//!   [`actor_loop::ActorTask`]s.

#![forbid(unsafe_code)]

pub mod actor_loop;
pub mod adder;
pub mod error;
pub mod eval;
pub mod pacing;
pub mod policy;
pub mod rollout;

pub use armada_detector as detector;
pub use armada_envs::{robot, sim, tasks};

pub use adder::{ACK_BUCKETS, Adder, AdderStats, Step};
pub use rollout::{
    ActionRecord, EpisodeRecord, PickPlaceRolloutOptions, RolloutError, RolloutOptions,
    run_pick_place, run_push_grasp,
};
