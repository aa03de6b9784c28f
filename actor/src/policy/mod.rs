//! Policies that choose actions: ε-greedy over the Q maps of the push-grasp networks.

pub mod q_greedy;

pub use q_greedy::{Choice, QGreedy};
