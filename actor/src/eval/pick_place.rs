//! Pick-place evaluation: seeded test episodes of a policy — the trained SAC actor's
//! mean action, the scripted expert, or uniform random actions — in the mode and with
//! the object count of the scene settings, each summarised as an [`EpisodeOutcome`]
//! (seed 001's Fig. 10 figures: success, grasp, stages, lift height, time to success,
//! smoothness, return).

use super::error::EvalError;
use super::evaluator::{NoEvent, TestRuns};
use super::pick_place_metrics::{EpisodeOutcome, rms_jerk};
use crate::tasks::pick_place::{ACTION_DIM, PickPlaceEnv};
use armada_core::config::PickPlaceSimConfig;
use armada_nets::sac::SacPolicy;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Who acts in a test episode.
pub enum EpisodePolicy {
    /// The trained actor's mean action.
    Learned(Box<SacPolicy>),
    /// The scripted expert (in hybrid mode it approaches and the scripted controller
    /// takes over, as for a policy).
    Expert,
    /// Uniform actions in [−1, 1].
    Random(Box<ChaCha8Rng>),
}

impl EpisodePolicy {
    fn act(
        &mut self,
        env: &mut PickPlaceEnv,
        image: &[u8],
        state: &[f32],
    ) -> Result<[f32; ACTION_DIM], EvalError> {
        Ok(match self {
            EpisodePolicy::Expert => env.expert_action(),
            EpisodePolicy::Learned(p) => {
                let a = p.act(image, state, None)?;
                if a.len() != ACTION_DIM {
                    return Err(EvalError::Policy(format!(
                        "the actor gave {} action values, the task takes {ACTION_DIM}",
                        a.len()
                    )));
                }
                std::array::from_fn(|i| a[i])
            }
            EpisodePolicy::Random(rng) => std::array::from_fn(|_| rng.random_range(-1.0..1.0)),
        })
    }
}

/// The test episodes to run: episode e uses seed · 1 000 003 + e.
#[derive(Debug, Clone)]
pub struct EpisodeSpec {
    pub sim: PickPlaceSimConfig,
    pub episodes: usize,
    pub seed: u64,
}

/// The test episodes of one policy, played by [`super::evaluate`].
pub struct PickPlaceTest<'p> {
    spec: EpisodeSpec,
    policy: &'p mut EpisodePolicy,
    env: PickPlaceEnv,
}

impl<'p> PickPlaceTest<'p> {
    /// The test; fails only when `object_source = "detector"` has no loadable weights.
    pub fn new(spec: &EpisodeSpec, policy: &'p mut EpisodePolicy) -> Result<Self, EvalError> {
        let mut env =
            crate::detector::pick_place_env(&spec.sim, spec.seed).map_err(EvalError::Policy)?;
        env.render_image = matches!(policy, EpisodePolicy::Learned(_));
        env.record_hand_trace(true);
        Ok(Self {
            spec: spec.clone(),
            policy,
            env,
        })
    }
}

impl TestRuns for PickPlaceTest<'_> {
    type Run = EpisodeOutcome;
    type Event<'a> = NoEvent;

    fn runs(&self) -> usize {
        self.spec.episodes
    }

    fn play<E: From<EvalError>>(
        &mut self,
        episode: usize,
        _on_event: &mut impl FnMut(NoEvent) -> Result<(), E>,
        _stop: &dyn Fn() -> bool,
    ) -> Result<EpisodeOutcome, E> {
        let dt = 1.0 / self.spec.sim.control_hz;
        let ep_seed = self
            .spec
            .seed
            .wrapping_mul(1_000_003)
            .wrapping_add(episode as u64);
        let env = &mut self.env;
        let mut obs = env.reset(ep_seed);
        let mut ret = 0.0;
        let last = loop {
            let a = self.policy.act(env, &obs.image, &obs.state)?;
            let out = env.step(&a);
            ret += out.reward;
            if out.done {
                break out;
            }
            obs = out.observation;
        };
        let i = last.info;
        Ok(EpisodeOutcome {
            episode,
            seed: ep_seed,
            success: i.success,
            grasped: i.grasps > 0,
            max_stage: i.max_stage,
            final_stage: i.stage,
            lift_height_m: i.lift_height,
            control_steps: i.steps,
            policy_steps: i.steps - i.scripted_steps,
            time_to_success_s: i.success.then_some(i.steps as f64 * dt),
            rms_jerk: rms_jerk(env.hand_trace(), dt),
            episode_return: ret,
            objects_delivered: i.delivered,
            objects_lost: i.lost,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::evaluate;
    use rand::SeedableRng;

    /// The same seed gives the same episodes; random actions do not succeed.
    #[test]
    fn episodes_repeat_by_seed() {
        let spec = EpisodeSpec {
            sim: PickPlaceSimConfig::default(),
            episodes: 1,
            seed: 3,
        };
        let run = |p: &mut EpisodePolicy| {
            let mut test = PickPlaceTest::new(&spec, p).unwrap();
            evaluate::<_, EvalError>(&mut test, &mut |_| Ok(()), &mut |_, _| Ok(()), &|| false)
                .unwrap()
        };
        let a = run(&mut EpisodePolicy::Expert);
        assert_eq!(a, run(&mut EpisodePolicy::Expert));
        assert_eq!(a.len(), 1);
        let r = run(&mut EpisodePolicy::Random(Box::new(
            ChaCha8Rng::seed_from_u64(1),
        )));
        assert!(!r[0].success, "{r:?}");
    }
}
