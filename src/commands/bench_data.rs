//! Transitions and heightmaps the benchmarks send and the fuzzer mutates.

use armada_actor::sim::{Camera, Heightmap};
use armada_actor::tasks::push_grasp::Scenario;
use armada_core::wire::{Action, Observation, Primitive, Transition};
use armada_core::{Config, Task};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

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

/// The heightmaps of a random scene of `sim.push-grasp.num_objects` blocks, as the
/// simulator renders them (seeded by `run.seed`).
pub(crate) fn rendered_heightmap(cfg: &Config) -> Heightmap {
    let sim = &cfg.sim.push_grasp;
    let scene = Scenario::Random {
        count: sim.num_objects,
        novel: false,
    }
    .build(sim, cfg.run.seed);
    let cam = Camera::from_config(sim);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed);
    Heightmap::from_camera(&cam.render(&scene, 0.0, &mut rng), &cam, sim)
}

/// A push-grasp action that cycles through primitives, rotations and pixels.
pub(crate) fn push_grasp_action(i: usize) -> Action {
    Action::PushGrasp {
        primitive: if i.is_multiple_of(2) {
            Primitive::Push
        } else {
            Primitive::Grasp
        },
        rotation: (i % 16) as u8,
        row: (i % 224) as u16,
        col: (i * 7 % 224) as u16,
    }
}
