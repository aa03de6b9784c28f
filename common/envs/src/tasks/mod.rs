//! The tasks an actor can run.

pub mod pick_place;
pub mod push_grasp;
