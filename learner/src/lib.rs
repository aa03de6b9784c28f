//! The learner role: samples from the replay, updates networks, sends priorities back
//! and broadcasts weights.
//!
//! This crate holds the [`replay_client`]; the DQN and SAC learners join it as their
//! issues land.

pub mod replay_client;

pub use replay_client::{ClientError, ReplayClient};
