//! Transitions the benchmarks send and the fuzzer mutates.

use armada_core::Task;
use armada_core::wire::{Action, Observation, Primitive, Transition};

/// A successful push-grasp grasp with observation `obs`; `first` steps also carry s_0
/// (the transition `bench replay` sizes and `bench fuzz` mutates).
pub fn grasp_transition(obs: &Observation, first: bool) -> Transition {
    Transition {
        task: Task::PushGrasp,
        episode: 1,
        step: if first { 0 } else { 1 },
        obs: first.then(|| obs.clone()),
        action: Action::PushGrasp {
            primitive: Primitive::Grasp,
            rotation: 3,
            row: 100,
            col: 120,
        },
        reward: 1.0,
        next_obs: obs.clone(),
        done: false,
        truncated: false,
        change: true,
        success: true,
        initial_priority: 1.0,
        oldest_unacked: 1,
    }
}
