//! Policies that choose actions: ε-greedy over the Q maps of the push-grasp networks,
//! and the reference's depth heuristics (heuristic bootstrap).

pub mod heuristic;
pub mod q_greedy;

pub use heuristic::Heuristic;
pub use q_greedy::{Choice, QGreedy};
