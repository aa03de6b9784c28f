//! Armada's environments, without networks or transport: what an actor steps, what
//! the evaluator tests, and what the Python package exposes.
//!
//! - [`sim`]: rapier scenes, block shapes, a ray-cast pinhole camera and heightmaps;
//! - [`robot`]: UR5 and Panda kinematics;
//! - [`tasks`]: the push-grasp and pick-place environments.

#![forbid(unsafe_code)]

pub mod robot;
pub mod sim;
pub mod tasks;
