//! The two tasks Armada trains, as one small enum shared by every role.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A manipulation task. Its name is also a Zenoh key chunk and a replay table name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    /// Seed 000: UR5 push-grasp on cluttered blocks, pixel-wise DQN.
    PushGrasp,
    /// Seed 001: 7-DOF pick-and-place between two trays, SAC.
    PickPlace,
}

impl Task {
    /// Every task, in a fixed order.
    pub const ALL: [Task; 2] = [Task::PushGrasp, Task::PickPlace];

    /// The kebab-case name used on the command line, in keys and in table names.
    pub fn as_str(self) -> &'static str {
        match self {
            Task::PushGrasp => "push-grasp",
            Task::PickPlace => "pick-place",
        }
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Task {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "push-grasp" => Ok(Task::PushGrasp),
            "pick-place" => Ok(Task::PickPlace),
            other => Err(format!(
                "unknown task `{other}`: expected `push-grasp` or `pick-place`"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for t in Task::ALL {
            assert_eq!(t.as_str().parse::<Task>().unwrap(), t);
        }
        assert!("push_grasp".parse::<Task>().is_err());
    }
}
