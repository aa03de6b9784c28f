//! Each task's step of the shared actor loop ([`crate::actor_loop`]) as an
//! [`crate::actor_loop::ActorTask`]: observe → act → send.
//!
//! - [`push_grasp`]: heightmaps → ε-greedy over the Q maps (or masked exploration) →
//!   one push or grasp → a transition;
//! - [`pick_place`]: image and state → a SAC sample → one control step → a transition.

pub mod pick_place;
pub mod push_grasp;

pub use pick_place::{EpisodeRecord, PickPlaceRolloutOptions, run_pick_place};
pub use push_grasp::{ActionRecord, RolloutError, RolloutOptions, run_push_grasp};
