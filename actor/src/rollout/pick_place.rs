//! The pick-place actor loop: observe → SAC policy (a sample; uniform random actions
//! before the learner's first weights) → environment step (in hybrid mode the scripted
//! controller finishes a pick inside it) → transition to the replay, swapping in newer
//! weights between steps. Optional demonstrations: the first `demos` episodes are the
//! scripted expert's, sent like any other transitions. The same loop runs as a thread of
//! `armada train --task pick-place` and as `armada actor --task pick-place`, as an
//! [`ActorTask`] of the shared actor loop ([`crate::actor_loop`]: weights, pacing,
//! adder).

use crate::actor_loop::{ActorTask, actor_rng, run_actor};
use crate::adder::Step;
use crate::error::RolloutError;
use crate::pacing::{PacingInputs, PacingPlan};
use crate::tasks::pick_place::{PickPlaceEnv, PpObservation};
use armada_bus::Bus;
use armada_core::sampling::standard_normal as normal;
use armada_core::wire::{Action, ImageStateObs, Observation};
use armada_core::{Config, Task};
use armada_nets::sac::{SacPolicy, named_vars};
use prometheus::{IntCounter, IntGauge};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// One finished episode, as the training log and progress line see it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeRecord {
    pub actor: String,
    pub episode: u64,
    /// Environment steps of this actor so far (policy steps; the scripted steps of the
    /// hybrid mode are inside them).
    pub env_steps: u64,
    pub steps: usize,
    pub scripted_steps: usize,
    pub episode_return: f64,
    pub success: bool,
    pub max_stage: u8,
    pub grasps: usize,
    pub lift_height: f64,
    /// A scripted-expert demonstration.
    pub demo: bool,
    pub policy_version: u64,
    pub seconds: f64,
}

/// How the loop runs.
pub struct PickPlaceRolloutOptions {
    pub index: u64,
    pub stop: Arc<AtomicBool>,
    pub records: Option<std::sync::mpsc::Sender<EpisodeRecord>>,
    /// Expert demonstration episodes before the policy takes over.
    pub demos: u64,
    /// Then one demonstration after every this many policy episodes (0: none).
    pub demo_every: u64,
}

impl PickPlaceRolloutOptions {
    /// Whether episode `episode` (from 1) is a demonstration.
    pub fn is_demo(&self, episode: u64) -> bool {
        episode <= self.demos
            || (self.demo_every > 0 && (episode - self.demos).is_multiple_of(self.demo_every + 1))
    }
}

struct Metrics {
    steps: IntCounter,
    episodes: IntCounter,
    successes: IntCounter,
    episode_return: prometheus::Gauge,
    version: IntGauge,
}

impl Metrics {
    fn new(bus: &Bus) -> Self {
        let m = bus.metrics();
        let l = &["pick-place", bus.id()][..];
        let c = |n: &str, h: &str| {
            m.int_counter_vec(n, h, &["task", "actor"])
                .with_label_values(l)
        };
        Self {
            steps: c("armada_env_steps_total", "Environment steps taken."),
            episodes: c("armada_actor_episodes_total", "Episodes finished."),
            successes: c(
                "armada_actor_pick_place_successes_total",
                "Pick-place episodes that succeeded.",
            ),
            episode_return: m
                .gauge_vec(
                    "armada_actor_episode_return",
                    "Sum of rewards of the actor's last finished episode.",
                    &["task", "actor"],
                )
                .with_label_values(l),
            version: m
                .int_gauge_vec(
                    "armada_actor_weights_version",
                    "Weights version the actor acts with.",
                    &["task", "actor"],
                )
                .with_label_values(l),
        }
    }
}

fn to_obs(o: &PpObservation, side: u32) -> Observation {
    Observation::PickPlace(ImageStateObs::pack(side as u16, &o.image, &o.state, false))
}

/// The pick-place side of an actor ([`ActorTask`]).
struct PickPlaceActor<'a> {
    cfg: &'a Config,
    opts: PickPlaceRolloutOptions,
    actor_id: String,
    policy: SacPolicy,
    metrics: Metrics,
    rng: ChaCha8Rng,
    env: PickPlaceEnv,
    obs: PpObservation,
    /// The learner has made updates (weights after its first broadcast).
    trained: bool,
    env_steps: u64,
    episode: u64,
    ended: bool,
    episode_return: f64,
    started: Instant,
}

impl ActorTask for PickPlaceActor<'_> {
    fn task(&self) -> Task {
        Task::PickPlace
    }

    fn variables(&self) -> Vec<(String, candle_core::Var)> {
        named_vars(&self.policy.vars)
    }

    fn network_name(&self) -> String {
        armada_nets::NetworkId::PickPlace(self.policy.spec.extractor)
            .name()
            .into()
    }

    fn initial_wait(&self) -> Duration {
        Duration::ZERO
    }

    fn pacing(&self) -> Option<(PacingPlan, usize)> {
        // Keep near `updates_per_step` gradient steps per environment step.
        let sac = &self.cfg.learner.pick_place;
        (sac.max_steps_ahead > 0 && sac.updates_per_step > 0.0).then(|| {
            let plan = PacingPlan::new(&PacingInputs::new(
                self.cfg,
                &self.cfg.replay.pick_place,
                sac.batch_size,
                1.0 / sac.updates_per_step,
                sac.learning_starts,
                sac.max_steps_ahead,
            ));
            (plan, self.cfg.train.actors)
        })
    }

    fn begin_episode(&mut self) -> Result<Observation, RolloutError> {
        if self.ended {
            self.episode += 1;
            self.episode_return = 0.0;
            self.started = Instant::now();
            self.obs = self.env.reset(self.rng.random());
            self.ended = false;
        }
        Ok(to_obs(&self.obs, self.cfg.sim.pick_place.image_size))
    }

    fn weights_changed(&mut self, version: u64) {
        self.trained = version > 1;
        self.metrics.version.set(version as i64);
    }

    fn steps(&self) -> u64 {
        self.env_steps
    }

    fn step(&mut self, version: u64) -> Result<(Step, bool), RolloutError> {
        // Random actions until the learner has made updates (SB3's learning_starts).
        let random_steps = self.cfg.learner.pick_place.learning_starts as u64;
        let demo = self.opts.is_demo(self.episode);
        let action: [f32; 7] = if demo {
            self.env.expert_action()
        } else if !self.trained || self.env_steps < random_steps {
            std::array::from_fn(|_| self.rng.random_range(-1.0..1.0))
        } else {
            let eps: Vec<f32> = (0..7).map(|_| normal(&mut self.rng)).collect();
            let a = self
                .policy
                .act(&self.obs.image, &self.obs.state, Some(&eps))?;
            std::array::from_fn(|i| a[i])
        };
        let out = self.env.step(&action);
        self.env_steps += 1;
        self.metrics.steps.inc();
        self.episode_return += out.reward;
        let truncated = out.truncated();
        let step = Step {
            action: Action::PickPlace { action },
            reward: out.reward as f32,
            next_obs: to_obs(&out.observation, self.cfg.sim.pick_place.image_size),
            done: out.done && !truncated,
            truncated,
            // Pick-place uses `change` to mark demonstration steps (the wire format's
            // field doc).
            change: demo,
            success: out.info.success,
            priority: 1.0,
            policy_version: version,
        };
        if out.done {
            let m = &self.metrics;
            m.episodes.inc();
            if out.info.success {
                m.successes.inc();
            }
            m.episode_return.set(self.episode_return);
            if let Some(tx) = &self.opts.records {
                let _ = tx.send(EpisodeRecord {
                    actor: self.actor_id.clone(),
                    episode: self.episode,
                    env_steps: self.env_steps,
                    steps: out.info.steps,
                    scripted_steps: out.info.scripted_steps,
                    episode_return: self.episode_return,
                    success: out.info.success,
                    max_stage: out.info.max_stage,
                    grasps: out.info.grasps,
                    lift_height: out.info.lift_height,
                    demo,
                    policy_version: version,
                    seconds: self.started.elapsed().as_secs_f64(),
                });
            }
            self.ended = true;
        } else {
            self.obs = out.observation;
        }
        Ok((step, out.done))
    }
}

/// Runs until `opts.stop`; returns the environment steps taken.
pub fn run_pick_place(
    cfg: &Config,
    bus: &Bus,
    opts: PickPlaceRolloutOptions,
) -> Result<u64, RolloutError> {
    let sim = &cfg.sim.pick_place;
    // The run seed, as the learner: before the first broadcast the actor acts with
    // the learner's initial weights.
    let policy = SacPolicy::new(
        &armada_nets::SacSpec::from_config(&cfg.net.pick_place, sim.image_size),
        cfg.run.seed,
        &armada_nets::default_device(),
    )?;
    let mut rng = actor_rng(cfg, opts.index);
    let mut env =
        crate::detector::pick_place_env(sim, rng.random()).map_err(RolloutError::Config)?;
    let obs = env.reset(rng.random());
    let stop = opts.stop.clone();
    let mut actor = PickPlaceActor {
        cfg,
        opts,
        actor_id: bus.id().to_string(),
        policy,
        metrics: Metrics::new(bus),
        rng,
        env,
        obs,
        trained: false,
        env_steps: 0,
        episode: 1,
        ended: false,
        episode_return: 0.0,
        started: Instant::now(),
    };
    actor.metrics.version.set(0);
    run_actor(cfg, bus, &stop, &mut actor)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demonstrations_come_first_then_every_few_policy_episodes() {
        let opts = |demos, demo_every| PickPlaceRolloutOptions {
            index: 0,
            stop: Arc::new(AtomicBool::new(false)),
            records: None,
            demos,
            demo_every,
        };
        let pattern =
            |o: &PickPlaceRolloutOptions| (1..=10).map(|e| o.is_demo(e)).collect::<Vec<_>>();
        let (t, f) = (true, false);
        assert_eq!(pattern(&opts(2, 0)), [t, t, f, f, f, f, f, f, f, f]);
        assert_eq!(pattern(&opts(2, 3)), [t, t, f, f, f, t, f, f, f, t]);
        assert_eq!(pattern(&opts(0, 1)), [f, t, f, t, f, t, f, t, f, t]);
    }
}
