//! The Zenoh key space. Every key lives under `armada/<run-id>/`:
//!
//! | key | direction |
//! |---|---|
//! | `transitions/<task>` | actor → replay (put, Block, reliable) |
//! | `acks/<sender>` | replay → actor |
//! | `replay/<task>/sample` | learner → replay (query; the reply is a batch) |
//! | `replay/<task>/priorities` | learner → replay |
//! | `replay/<task>/stats` | anyone → replay (query; table counters) |
//! | `weights/<task>` | learner → actors (put per version, plus a queryable for the latest) |
//! | `alive/<role>/<id>` | liveliness token of each process |

use crate::task::Task;

/// Checks that a run id (or any id used as one key chunk) is safe inside a key.
pub fn validate_run_id(id: &str) -> Result<(), String> {
    validate_chunk(id, "run id")
}

/// Checks one key chunk: 1–64 characters of `[A-Za-z0-9_.-]`.
pub fn validate_chunk(id: &str, what: &str) -> Result<(), String> {
    if id.is_empty() || id.len() > 64 {
        return Err(format!("{what} `{id}` must have 1 to 64 characters"));
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')))
    {
        return Err(format!(
            "{what} `{id}` contains `{c}`: only letters, digits, `_`, `-` and `.` are allowed"
        ));
    }
    Ok(())
}

/// Builds the keys of one run.
#[derive(Debug, Clone)]
pub struct KeySpace {
    root: String,
}

impl KeySpace {
    /// The key space of run `run_id` (already validated by the config).
    pub fn new(run_id: &str) -> Self {
        Self {
            root: format!("armada/{run_id}"),
        }
    }

    pub fn root(&self) -> &str {
        &self.root
    }
    pub fn transitions(&self, task: Task) -> String {
        format!("{}/transitions/{task}", self.root)
    }
    pub fn acks(&self, sender: &str) -> String {
        format!("{}/acks/{sender}", self.root)
    }
    pub fn sample(&self, task: Task) -> String {
        format!("{}/replay/{task}/sample", self.root)
    }
    pub fn priorities(&self, task: Task) -> String {
        format!("{}/replay/{task}/priorities", self.root)
    }
    pub fn stats(&self, task: Task) -> String {
        format!("{}/replay/{task}/stats", self.root)
    }
    pub fn weights(&self, task: Task) -> String {
        format!("{}/weights/{task}", self.root)
    }
    pub fn alive(&self, role: &str, id: &str) -> String {
        format!("{}/alive/{role}/{id}", self.root)
    }
    pub fn alive_all(&self) -> String {
        format!("{}/alive/**", self.root)
    }
    /// A free key for benchmarks and tests.
    pub fn bench(&self, name: &str) -> String {
        format!("{}/bench/{name}", self.root)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_under_the_run() {
        let k = KeySpace::new("r1");
        assert_eq!(
            k.transitions(Task::PushGrasp),
            "armada/r1/transitions/push-grasp"
        );
        assert_eq!(
            k.sample(Task::PickPlace),
            "armada/r1/replay/pick-place/sample"
        );
        assert_eq!(k.alive("actor", "a0"), "armada/r1/alive/actor/a0");
    }

    #[test]
    fn chunks_are_checked() {
        assert!(validate_run_id("run-1_a.b").is_ok());
        for bad in ["", "a/b", "a*", "$x", "a b", &"x".repeat(65)] {
            assert!(validate_run_id(bad).is_err(), "{bad}");
        }
    }
}
