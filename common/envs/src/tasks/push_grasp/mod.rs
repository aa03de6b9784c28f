//! Push-grasp (seed 000): scenarios, the UR5 push and grasp primitives, change
//! detection and rewards, and the environment API.

pub mod change;
pub mod env;
pub mod oracle;
pub mod primitives;
pub mod scenario;
pub mod structured;

pub use env::{EnvError, Outcome, PgAction, PushGraspEnv};
pub use scenario::{PlacedObject, Scenario, ScenarioError};
