//! Push-grasp (seed 000): scenes, scenarios and — as the issue progresses — the
//! UR5 primitives, rewards and the environment API.

pub mod primitives;
pub mod scenario;

pub use scenario::{PlacedObject, Scenario, ScenarioError};
