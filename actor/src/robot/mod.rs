//! Robot kinematics shared by the tasks.

pub mod ur5;

pub use ur5::{IkError, Ur5};
