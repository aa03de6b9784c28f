//! The tasks an actor can run.

pub mod push_grasp;
