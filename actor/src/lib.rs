//! The actor role: steps environments and sends what happened to the replay.
//!
//! This crate holds the [`adder`] (sequence numbers, shared observations, bounded outbox,
//! resend). The push-grasp and pick-place environments and the rollout loop join it as
//! their issues land.

pub mod adder;
pub mod robot;
pub mod sim;
pub mod tasks;

pub use adder::{Adder, AdderStats, Step};
