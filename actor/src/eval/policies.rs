//! The policies a test runs: the learned network, greedy (ε = 0), optionally on its
//! grasp map only and with a memory of failed actions; and the baselines that use no
//! network — the reference's depth heuristics, a random grasp inside the action mask,
//! and a random action.

use super::error::EvalError;
use crate::policy::{Choice, FailedActions, Heuristic, QGreedy};
use crate::sim::Heightmap;
use crate::tasks::push_grasp::Outcome;
use armada_core::config::{BlockedGrasps, Exploration};
use armada_core::wire::{HeightmapObs, Primitive};
use armada_nets::{ActionMask, ActionMaskParams, PushGraspNet, QMaps};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// What a policy chose, and the Q maps it chose from (learned policies).
pub struct Decision {
    pub choice: Choice,
    pub maps: Option<QMaps>,
}

/// One executed action, as a policy sees it afterwards.
pub struct Executed<'a> {
    pub before: &'a Heightmap,
    pub after: &'a Heightmap,
    pub choice: &'a Choice,
    pub outcome: &'a Outcome,
}

/// A push-grasp test policy.
pub trait TestPolicy {
    /// The name reports give it (`learned`, `heuristic`, …).
    fn name(&self) -> String;
    /// Called before each run's first action.
    fn begin_run(&mut self) -> Result<(), EvalError> {
        Ok(())
    }
    /// The next action in this heightmap.
    fn decide(&mut self, h: &Heightmap, rng: &mut ChaCha8Rng) -> Result<Decision, EvalError>;
    /// Called after each action (memories, test-time training).
    fn after_step(&mut self, _step: &Executed<'_>) -> Result<(), EvalError> {
        Ok(())
    }
}

/// The heightmap as the learner and the acting network see it: packed (quantised).
pub fn packed(h: &Heightmap) -> HeightmapObs {
    HeightmapObs::pack(h.rows as u16, h.cols as u16, &h.colour, &h.height, false)
}

/// The greedy decision of `net` on `h` under the action mask `mask`; `grasp_only`
/// leaves the push map out, `failed` takes its remembered actions out.
pub fn greedy_decision(
    net: &PushGraspNet,
    h: &Heightmap,
    mask: Option<ActionMaskParams>,
    grasp_only: bool,
    failed: Option<&FailedActions>,
    rng: &mut ChaCha8Rng,
) -> Result<Decision, EvalError> {
    let o = packed(h);
    let depth = o.depth_m().map_err(EvalError::Observation)?;
    let colour = o.colour().map_err(EvalError::Observation)?;
    let mut maps = net.q_maps(&net.prepare(&colour, &depth))?;
    let mut mask = mask;
    if grasp_only {
        maps.push.iter_mut().for_each(|v| *v = f32::NEG_INFINITY);
        // A policy that never pushes grasps on the objects when no grasp has room.
        if let Some(p) = mask.as_mut() {
            p.blocked = BlockedGrasps::Objects;
        }
    }
    if let Some(f) = failed {
        f.suppress(&mut maps);
    }
    // The mask reads the heightmap with its unseen cells (NaN), as packed.
    let mask = mask.map(|p| ActionMask::new(&h.height, h.rows, h.cols, &p));
    let choice = QGreedy::choose(&maps, mask.as_ref(), 0.0, Exploration::Primitive, rng);
    Ok(Decision {
        choice,
        maps: Some(maps),
    })
}

/// The learned network, greedy.
pub struct Greedy {
    pub net: PushGraspNet,
    pub mask: Option<ActionMaskParams>,
    pub grasp_only: bool,
    /// `--avoid-repeats`: a memory of failed actions (a departure from the protocol).
    pub failed: Option<FailedActions>,
}

impl TestPolicy for Greedy {
    fn name(&self) -> String {
        if self.grasp_only {
            "grasp-only"
        } else {
            "learned"
        }
        .into()
    }

    fn begin_run(&mut self) -> Result<(), EvalError> {
        if let Some(f) = self.failed.as_mut() {
            f.clear();
        }
        Ok(())
    }

    fn decide(&mut self, h: &Heightmap, rng: &mut ChaCha8Rng) -> Result<Decision, EvalError> {
        greedy_decision(
            &self.net,
            h,
            self.mask,
            self.grasp_only,
            self.failed.as_ref(),
            rng,
        )
    }

    fn after_step(&mut self, step: &Executed<'_>) -> Result<(), EvalError> {
        if let Some(f) = self.failed.as_mut() {
            f.record(step.choice, step.outcome.change);
        }
        Ok(())
    }
}

fn no_network(primitive: Primitive, rotation: usize, row: usize, col: usize) -> Decision {
    Decision {
        choice: Choice::without_q(primitive, rotation, row, col),
        maps: None,
    }
}

/// docs/reference.md §8's depth heuristics: the best grasp, else the best push, else a
/// push at the centre.
pub struct HeuristicPolicy {
    pub rotations: usize,
}

impl TestPolicy for HeuristicPolicy {
    fn name(&self) -> String {
        "heuristic".into()
    }

    fn decide(&mut self, h: &Heightmap, _rng: &mut ChaCha8Rng) -> Result<Decision, EvalError> {
        let heuristic = Heuristic::default();
        let choice = heuristic
            .choose(Primitive::Grasp, &h.height, h.rows, h.cols, self.rotations)
            .or_else(|| {
                heuristic.choose(Primitive::Push, &h.height, h.rows, h.cols, self.rotations)
            });
        Ok(match choice {
            Some(choice) => Decision { choice, maps: None },
            None => no_network(Primitive::Push, 0, h.rows / 2, h.cols / 2),
        })
    }
}

/// A random grasp among those the action mask allows: what the mask alone is worth.
pub struct MaskedGrasp {
    pub mask: ActionMaskParams,
}

impl TestPolicy for MaskedGrasp {
    fn name(&self) -> String {
        "masked-grasp".into()
    }

    fn decide(&mut self, h: &Heightmap, rng: &mut ChaCha8Rng) -> Result<Decision, EvalError> {
        let mask = ActionMask::new(&h.height, h.rows, h.cols, &self.mask);
        let (k, r, c) = mask.sample(true, rng).unwrap_or_else(|| {
            (
                rng.random_range(0..self.mask.rotations),
                rng.random_range(0..h.rows),
                rng.random_range(0..h.cols),
            )
        });
        Ok(no_network(Primitive::Grasp, k, r, c))
    }
}

/// A random primitive at a random pixel and rotation.
pub struct RandomAction {
    pub rotations: usize,
}

impl TestPolicy for RandomAction {
    fn name(&self) -> String {
        "random".into()
    }

    fn decide(&mut self, h: &Heightmap, rng: &mut ChaCha8Rng) -> Result<Decision, EvalError> {
        let primitive = if rng.random::<bool>() {
            Primitive::Push
        } else {
            Primitive::Grasp
        };
        Ok(no_network(
            primitive,
            rng.random_range(0..self.rotations),
            rng.random_range(0..h.rows),
            rng.random_range(0..h.cols),
        ))
    }
}
