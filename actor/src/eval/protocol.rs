//! The test protocol (docs/reference.md §11): ε = 0; a run ends when the workspace is
//! clear, after more than `reset_no_change` consecutive actions without change, or at
//! `max_actions`; each run is a new scene from the run's seed (preset arrangements
//! perturbed by [`super::perturbed`]).

use super::error::EvalError;
use super::evaluator::TestRuns;
use super::metrics::RunCounts;
use super::perturb::{perturbed, test_sim};
use super::policies::{Decision, Executed, TestPolicy};
use crate::sim::Heightmap;
use crate::tasks::push_grasp::{Outcome, PushGraspEnv, Scenario};
use armada_core::config::{PushGraspEvalConfig, PushGraspSimConfig};
use armada_core::wire::Primitive;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// One test: a scene, how many runs, and the seed they derive from.
#[derive(Debug, Clone)]
pub struct TestSpec {
    /// The scene settings; `reset_min_cells` is the clear-workspace test
    /// (docs/reference.md §10: 10 cells when testing).
    pub sim: PushGraspSimConfig,
    pub scenario: Scenario,
    pub perturbation: PushGraspEvalConfig,
    pub runs: usize,
    pub max_actions: usize,
    /// Run r uses seed + r (its scene, its perturbation, its depth noise).
    pub seed: u64,
}

/// An executed action of a test run, as it happens; `heightmap` is what the policy saw.
pub struct TestStep<'a> {
    pub run: usize,
    pub counts: &'a RunCounts,
    pub heightmap: &'a Heightmap,
    pub decision: &'a Decision,
    pub outcome: &'a Outcome,
}

/// The protocol's runs of one policy, played by [`super::evaluate`].
pub struct PushGraspTest<'p> {
    spec: TestSpec,
    /// The scene settings of test runs ([`test_sim`]).
    sim: PushGraspSimConfig,
    policy: &'p mut dyn TestPolicy,
    rng: ChaCha8Rng,
}

impl<'p> PushGraspTest<'p> {
    pub fn new(spec: &TestSpec, policy: &'p mut dyn TestPolicy) -> Self {
        Self {
            sim: test_sim(&spec.sim, &spec.perturbation, &spec.scenario),
            rng: ChaCha8Rng::seed_from_u64(spec.seed ^ 0xe7a1),
            spec: spec.clone(),
            policy,
        }
    }
}

impl TestRuns for PushGraspTest<'_> {
    type Run = RunCounts;
    type Event<'a> = TestStep<'a>;

    fn runs(&self) -> usize {
        self.spec.runs
    }

    fn play<E: From<EvalError>>(
        &mut self,
        run: usize,
        on_event: &mut impl FnMut(TestStep<'_>) -> Result<(), E>,
        stop: &dyn Fn() -> bool,
    ) -> Result<RunCounts, E> {
        let spec = &self.spec;
        let seed = spec.seed.wrapping_add(run as u64);
        let scenario = perturbed(&spec.scenario, &spec.perturbation, &self.sim, seed);
        let mut env = PushGraspEnv::new(&self.sim, scenario, seed).map_err(EvalError::from)?;
        let mut counts = RunCounts {
            objects: env.scene().objects.len(),
            ..Default::default()
        };
        self.policy.begin_run()?;
        loop {
            let before = env.observe().clone();
            let decision = self.policy.decide(&before, &mut self.rng)?;
            let outcome = env
                .step(&decision.choice.action())
                .map_err(EvalError::from)?;
            counts.actions += 1;
            if decision.choice.primitive == Primitive::Grasp {
                counts.grasps += 1;
                counts.successes += outcome.grasp_success as usize;
            }
            counts.sim_restarted |= outcome.restarted;
            self.policy.after_step(&Executed {
                before: &before,
                after: env.observe(),
                choice: &decision.choice,
                outcome: &outcome,
            })?;
            on_event(TestStep {
                run,
                counts: &counts,
                heightmap: &before,
                decision: &decision,
                outcome: &outcome,
            })?;
            // A restart rebuilt the scene from scratch: what follows is not this run.
            if outcome.restarted
                || outcome.needs_reset
                || counts.actions >= spec.max_actions
                || stop()
            {
                return Ok(counts);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::evaluate;
    use crate::eval::policies::HeuristicPolicy;
    use crate::sim::shapes::BlockShape;
    use crate::tasks::push_grasp::PlacedObject;

    fn spec(perturb: bool) -> TestSpec {
        let sim = PushGraspSimConfig {
            reset_min_cells: 10,
            ..Default::default()
        };
        let cube = |x: f64| PlacedObject {
            shape: BlockShape::Cube,
            colour: [200, 40, 40],
            position: [x, 0.0, 0.0],
            euler: [0.0; 3],
            world_turn: 0.0,
            lower_to_table: true,
        };
        TestSpec {
            sim,
            scenario: Scenario::Fixed {
                name: "two cubes".into(),
                objects: vec![cube(-0.55), cube(-0.45)],
            },
            perturbation: PushGraspEvalConfig {
                perturb,
                ..Default::default()
            },
            runs: 2,
            max_actions: 6,
            seed: 5,
        }
    }

    /// The first heightmap and the actions of each run, and the counts.
    type Views = (
        Vec<Vec<f32>>,
        Vec<Vec<(usize, usize, usize)>>,
        Vec<RunCounts>,
    );

    fn first_views(spec: &TestSpec) -> Views {
        let (mut firsts, mut actions) = (vec![], vec![vec![]; spec.runs]);
        let mut policy = HeuristicPolicy { rotations: 16 };
        let runs = evaluate::<_, EvalError>(
            &mut PushGraspTest::new(spec, &mut policy),
            &mut |e| {
                if e.counts.actions == 1 {
                    firsts.push(e.heightmap.height.clone());
                }
                let c = &e.decision.choice;
                actions[e.run].push((c.rotation, c.row, c.col));
                Ok(())
            },
            &mut |_, _| Ok(()),
            &|| false,
        )
        .unwrap();
        (firsts, actions, runs)
    }

    /// The largest height difference over cells both maps see.
    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    /// Without the perturbation two runs of an arrangement are the same run (the same
    /// scene to rounding, the same actions and counts); with it they start from scenes
    /// that differ by millimetres. The heuristic clears two isolated cubes.
    #[test]
    fn perturbed_runs_differ_and_unperturbed_runs_repeat() {
        let (same, actions, runs) = first_views(&spec(false));
        assert_eq!(same.len(), 2);
        assert!(max_diff(&same[0], &same[1]) < 1e-4);
        assert_eq!(actions[0], actions[1]);
        assert_eq!(runs[0], runs[1]);
        assert!(runs.iter().all(|r| r.completed()), "{runs:?}");
        let (moved, _, runs) = first_views(&spec(true));
        assert!(max_diff(&moved[0], &moved[1]) > 0.005);
        assert_eq!(runs.len(), 2);
        // The same seed gives the same perturbed runs.
        assert_eq!(first_views(&spec(true)).2, runs);
    }
}
