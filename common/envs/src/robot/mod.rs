//! Robot kinematics shared by the tasks.

pub mod panda;
pub mod ur5;

pub use panda::{Panda, PandaIkError, PandaJoints};
pub use ur5::{IkError, Ur5};
