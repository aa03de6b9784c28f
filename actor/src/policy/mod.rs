//! Policies that choose actions: ε-greedy over the Q maps of the push-grasp networks,
//! the reference's depth heuristics (heuristic bootstrap), and a memory of failed
//! actions for greedy test runs.

pub mod failed_actions;
pub mod heuristic;
pub mod q_greedy;

pub use failed_actions::FailedActions;
pub use heuristic::Heuristic;
pub use q_greedy::{Choice, QGreedy};
