//! The push-grasp actor: observe → Q maps → ε-greedy action (or the depth heuristic
//! after repeated no-change outcomes; an explored action drawn inside the action mask
//! skips the network) → physics → transition to the replay with the
//! actor's |TD| estimate as priority, as an [`ActorTask`] of the shared actor loop
//! ([`crate::actor_loop`]: weights, pacing, adder). The same code runs as a thread of
//! `armada train` and as the process `armada actor`; a *prior actor*
//! ([`RolloutOptions::prior`]) is this actor at ε = 1 on a pace of its own.

use crate::actor_loop::{ActorTask, actor_rng, run_actor};
use crate::adder::Step;
pub use crate::error::RolloutError;
use crate::pacing::{PacingInputs, PacingPlan};
use crate::policy::{Heuristic, QGreedy};
use crate::tasks::push_grasp::{PushGraspEnv, Scenario};
use armada_bus::Bus;
use armada_core::config::Exploration;
use armada_core::wire::{HeightmapObs, Observation, Primitive, valid_depth};
use armada_core::{Config, Task};
use armada_nets::{ActionMask, ActionMaskParams, PushGraspNet, QMaps};
use prometheus::{IntCounter, IntGauge};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;
use std::time::Instant;

/// One executed action, as the per-action log and the progress line see it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActionRecord {
    pub actor: String,
    /// Actions of this actor so far, this one included.
    pub action: u64,
    pub episode: u64,
    pub primitive: &'static str,
    pub rotation: usize,
    pub row: usize,
    pub col: usize,
    pub explored: bool,
    /// Taken by a prior actor (the priors alone, no network: `train.prior_actors`).
    pub prior: bool,
    /// Chosen by the depth heuristic (heuristic bootstrap).
    pub heuristic: bool,
    pub epsilon: f64,
    pub q: f32,
    pub reward: f32,
    pub grasp_success: bool,
    pub change: bool,
    pub objects_left: usize,
    /// How the primitive went ("grasped", "closed on nothing", "pushed", …).
    pub outcome: &'static str,
    /// Height of the heightmap at the chosen pixel, metres (0: the table).
    pub height: f32,
    /// The scene was reset after this action (cleared, or too long without change).
    pub reset: bool,
    /// The workspace was cleared.
    pub cleared: bool,
    pub policy_version: u64,
    pub seconds: f64,
}

struct ActorMetrics {
    actions: IntCounter,
    env_steps: IntCounter,
    grasps_ok: IntCounter,
    grasps: IntCounter,
    version: IntGauge,
    weights_age: prometheus::Gauge,
    ptg: IntCounter,
    ptg_ok: IntCounter,
    episode_return: prometheus::Gauge,
    episodes: IntCounter,
}

impl ActorMetrics {
    fn new(bus: &Bus) -> Self {
        let m = bus.metrics();
        let l = &["push-grasp", bus.id()][..];
        Self {
            env_steps: m
                .int_counter_vec(
                    "armada_env_steps_total",
                    "Environment steps taken.",
                    &["task", "actor"],
                )
                .with_label_values(l),
            actions: m
                .int_counter_vec(
                    "armada_actor_actions_total",
                    "Actions executed.",
                    &["task", "actor"],
                )
                .with_label_values(l),
            grasps: m
                .int_counter_vec(
                    "armada_actor_grasps_total",
                    "Grasps attempted.",
                    &["task", "actor"],
                )
                .with_label_values(l),
            grasps_ok: m
                .int_counter_vec(
                    "armada_actor_grasp_successes_total",
                    "Grasps that lifted an object.",
                    &["task", "actor"],
                )
                .with_label_values(l),
            episodes: m
                .int_counter_vec(
                    "armada_actor_episodes_total",
                    "Episodes finished.",
                    &["task", "actor"],
                )
                .with_label_values(l),
            ptg: m
                .int_counter_vec(
                    "armada_actor_push_then_grasps_total",
                    "Grasps right after a push (push-then-grasp attempts).",
                    &["task", "actor"],
                )
                .with_label_values(l),
            ptg_ok: m
                .int_counter_vec(
                    "armada_actor_push_then_grasp_successes_total",
                    "Successful grasps right after a push.",
                    &["task", "actor"],
                )
                .with_label_values(l),
            episode_return: m
                .gauge_vec(
                    "armada_actor_episode_return",
                    "Sum of rewards of the actor's last finished episode.",
                    &["task", "actor"],
                )
                .with_label_values(l),
            weights_age: m
                .gauge_vec(
                    "armada_actor_weights_age_seconds",
                    "Seconds since the actor last swapped in newer weights.",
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

/// How to run one actor.
pub struct RolloutOptions {
    /// Index of this actor (its seed is derived from the run seed and this).
    pub index: u64,
    pub stop: Arc<AtomicBool>,
    /// Receives every action record (progress, logs); a closed receiver is ignored.
    pub records: Option<std::sync::mpsc::Sender<ActionRecord>>,
    /// Actions this actor did in an earlier session of the run (ε continues from there).
    pub start_action: u64,
    /// Act with the priors alone (ε = 1: every action drawn inside the action mask, the
    /// depth heuristic after repeated no-change outcomes), paced by
    /// `actor.push-grasp.prior_actions_per_update` (`train.prior_actors`).
    pub prior: bool,
}

fn to_obs(env: &PushGraspEnv) -> Observation {
    let h = env.observe();
    Observation::PushGrasp(HeightmapObs::pack(
        h.rows as u16,
        h.cols as u16,
        &h.colour,
        &h.height,
        true,
    ))
}

/// The Q maps of an observation and the action mask they are chosen under.
struct Scored {
    maps: QMaps,
    mask: Option<ActionMask>,
}

/// The network and the mask see exactly what the learner will see: the packed
/// (quantised) maps.
fn score(
    net: &PushGraspNet,
    o: &Observation,
    mask: Option<ActionMaskParams>,
) -> Result<Scored, RolloutError> {
    let h = heightmap(o)?;
    let c = h.colour().map_err(RolloutError::Observation)?;
    let seen = h.seen_depth_m().map_err(RolloutError::Observation)?;
    let mask = mask.map(|p| ActionMask::new(&seen, h.height as usize, h.width as usize, &p));
    Ok(Scored {
        maps: net.q_maps(&net.prepare(&c, &valid_depth(&seen)))?,
        mask,
    })
}

fn heightmap(o: &Observation) -> Result<&HeightmapObs, RolloutError> {
    match o {
        Observation::PushGrasp(h) => Ok(h),
        _ => Err(RolloutError::Observation("not a heightmap".into())),
    }
}

/// The action mask of an observation alone (an explored action needs no Q maps).
fn mask_of(o: &Observation, p: &ActionMaskParams) -> Result<ActionMask, RolloutError> {
    let h = heightmap(o)?;
    let d = h.seen_depth_m().map_err(RolloutError::Observation)?;
    Ok(ActionMask::new(&d, h.height as usize, h.width as usize, p))
}

/// Initial priority of a transition whose Q estimate the actor did not compute (an
/// explored action chosen without the network): the |TD error| of a wrong prediction
/// of a full reward, so that the learner soon samples it and sets its own.
const UNSCORED_PRIORITY: f32 = 1.0;

impl PushGraspActor<'_> {
    /// Whether an action that `explores` is drawn inside the action mask without Q
    /// maps (masked exploration, or a prior actor, with a mask).
    fn skips_network(&self, explores: bool) -> bool {
        explores
            && (self.prior || self.cfg.actor.push_grasp.explore == Exploration::Masked)
            && self.mask.is_some()
    }

    /// ε after `t` actions (1 for a prior actor).
    fn epsilon(&self, t: u64) -> f64 {
        if self.prior {
            1.0
        } else {
            self.cfg.actor.push_grasp.epsilon(t)
        }
    }
}

/// The push-grasp side of an actor ([`ActorTask`]).
struct PushGraspActor<'a> {
    cfg: &'a Config,
    actor_id: String,
    /// Acts with the priors alone ([`RolloutOptions::prior`]).
    prior: bool,
    net: PushGraspNet,
    metrics: ActorMetrics,
    records: Option<std::sync::mpsc::Sender<ActionRecord>>,
    rng: ChaCha8Rng,
    env: PushGraspEnv,
    obs: Observation,
    /// The Q maps of `obs` under the current weights, when already computed.
    scored: Option<Scored>,
    /// Whether the next action explores, drawn right after the previous action so
    /// that the actor skips the network for the next state of an explored one.
    next_explores: Option<bool>,
    mask: Option<ActionMaskParams>,
    heuristic: Heuristic,
    /// This actor's actions in the run (ε follows them).
    t: u64,
    episode: u64,
    /// An episode ended: the next `begin_episode` resets the scene.
    ended: bool,
    episode_return: f64,
    after_push: bool,
    /// Consecutive no-change outcomes per primitive [push, grasp] (docs/reference.md §8:
    /// the training counters start at the threshold, so the first of each is heuristic).
    no_change: [u32; 2],
    swapped_at: Instant,
}

impl ActorTask for PushGraspActor<'_> {
    fn task(&self) -> Task {
        Task::PushGrasp
    }

    fn variables(&self) -> Vec<(String, candle_core::Var)> {
        self.net.variables()
    }

    fn network_name(&self) -> String {
        self.net.spec().name.clone()
    }

    fn initial_wait(&self) -> Duration {
        if self.prior {
            // The network only breaks ties where the mask allows nothing.
            return Duration::ZERO;
        }
        Duration::from_secs_f64(self.cfg.actor.push_grasp.initial_weights_wait_s)
    }

    fn pacing(&self) -> Option<(PacingPlan, usize)> {
        let acfg = &self.cfg.actor.push_grasp;
        let table = &self.cfg.replay.push_grasp;
        if self.prior {
            let plan = PacingPlan::extra(
                acfg.prior_actions_per_update,
                acfg.prior_warmup_actions,
                self.cfg.learner.broadcast_every,
            );
            return Some((plan, self.cfg.train.prior_actors.max(1)));
        }
        (acfg.max_actions_ahead > 0).then(|| {
            let batch = self.cfg.learner.push_grasp.batch_size as usize;
            let plan = PacingPlan::new(&PacingInputs::new(
                self.cfg,
                table,
                batch,
                batch as f64 / table.samples_per_insert,
                0,
                acfg.max_actions_ahead as u64,
            ));
            (plan, self.cfg.train.actors)
        })
    }

    fn begin_episode(&mut self) -> Result<Observation, RolloutError> {
        if self.ended {
            self.env.reset(self.rng.random())?;
            self.no_change = [0, 0];
            self.episode += 1;
            self.ended = false;
            self.scored = None;
        }
        self.obs = to_obs(&self.env);
        Ok(self.obs.clone())
    }

    fn weights_changed(&mut self, version: u64) {
        self.metrics.version.set(version as i64);
        self.swapped_at = Instant::now();
        // The maps were made with the old weights.
        self.scored = None;
    }

    fn steps(&self) -> u64 {
        self.t
    }

    fn step(&mut self, version: u64) -> Result<(Step, bool), RolloutError> {
        let acfg = &self.cfg.actor.push_grasp;
        let discount = self.cfg.learner.push_grasp.discount as f32;
        let started = Instant::now();
        let epsilon = self.epsilon(self.t);
        let explores = match self.next_explores.take() {
            Some(e) => e,
            None => self.rng.random::<f64>() < epsilon,
        };
        // An explored action drawn inside the mask needs no Q maps (unless they are
        // already there).
        let drawn = match (&self.mask, &self.scored) {
            (Some(p), None) if self.skips_network(explores) => {
                QGreedy::explore_in_mask(&mask_of(&self.obs, p)?, &mut self.rng)
            }
            _ => None,
        };
        let (mut c, scored) = match drawn {
            Some(c) => (c, None),
            None => {
                let s = match self.scored.take() {
                    Some(s) => s,
                    None => score(&self.net, &self.obs, self.mask)?,
                };
                let c = QGreedy::choose(
                    &s.maps,
                    s.mask.as_ref(),
                    if explores { 1.0 } else { 0.0 },
                    acfg.explore,
                    &mut self.rng,
                );
                (c, Some(s))
            }
        };
        let slot = |p: Primitive| if p == Primitive::Push { 0 } else { 1 };
        let mut used_heuristic = false;
        if acfg.heuristic_bootstrap && self.no_change[slot(c.primitive)] >= acfg.bootstrap_after {
            let h = self.env.observe();
            let rotations = self.cfg.sim.push_grasp.num_rotations as usize;
            if let Some(hc) =
                self.heuristic
                    .choose(c.primitive, &h.height, h.rows, h.cols, rotations)
            {
                // Keep the network's Q of that pixel as the prediction (priority).
                let q = scored.as_ref().map_or(0.0, |s| {
                    let m = &s.maps;
                    let i = (hc.rotation * m.rows + hc.row) * m.cols + hc.col;
                    match c.primitive {
                        Primitive::Push => m.push[i],
                        Primitive::Grasp => m.grasp[i],
                    }
                });
                c = crate::policy::Choice {
                    q,
                    explored: c.explored,
                    ..hc
                };
                used_heuristic = true;
            }
        }
        let height = {
            let h = self.env.observe();
            let v = h.height[c.row * h.cols + c.col];
            if v.is_finite() { v } else { 0.0 }
        };
        let out = self.env.step(&c.action())?;
        self.t += 1;
        let s = slot(c.primitive);
        self.no_change[s] = if out.change { 0 } else { self.no_change[s] + 1 };
        let next = to_obs(&self.env);
        // Ape-X: the actor's own |TD| estimate as the initial priority; the next state's
        // maps are needed for the next action anyway, unless it explores.
        let next_explores = self.rng.random::<f64>() < self.epsilon(self.t);
        self.next_explores = Some(next_explores);
        let next_scored = if out.needs_reset || self.skips_network(next_explores) {
            None
        } else {
            Some(score(&self.net, &next, self.mask)?)
        };
        let wants_future = (out.change || out.grasp_success) && !out.needs_reset;
        let priority = match (&scored, &next_scored) {
            (Some(_), Some(n)) if wants_future => {
                let future = discount * n.maps.best_value(n.mask.as_ref());
                (out.reward + future - c.q).abs().max(1e-3)
            }
            (Some(_), _) if !wants_future => (out.reward - c.q).abs().max(1e-3),
            _ => UNSCORED_PRIORITY.max(out.reward.abs()),
        };
        let step = Step {
            action: c.wire_action(),
            reward: out.reward,
            next_obs: next.clone(),
            done: out.terminal(),
            truncated: out.truncated(),
            change: out.change,
            success: out.grasp_success,
            priority,
            policy_version: version,
        };
        let m = &self.metrics;
        m.actions.inc();
        m.env_steps.inc();
        self.episode_return += out.reward as f64;
        if c.primitive == Primitive::Grasp {
            m.grasps.inc();
            if out.grasp_success {
                m.grasps_ok.inc();
            }
            if self.after_push {
                m.ptg.inc();
                if out.grasp_success {
                    m.ptg_ok.inc();
                }
            }
        }
        self.after_push = c.primitive == Primitive::Push && !out.needs_reset;
        m.weights_age.set(self.swapped_at.elapsed().as_secs_f64());
        if let Some(tx) = &self.records {
            let _ = tx.send(ActionRecord {
                actor: self.actor_id.clone(),
                action: self.t,
                episode: self.episode,
                primitive: match c.primitive {
                    Primitive::Push => "push",
                    Primitive::Grasp => "grasp",
                },
                rotation: c.rotation,
                row: c.row,
                col: c.col,
                explored: c.explored,
                prior: self.prior,
                heuristic: used_heuristic,
                epsilon,
                q: c.q,
                reward: out.reward,
                grasp_success: out.grasp_success,
                change: out.change,
                objects_left: out.objects_left,
                outcome: out.note,
                height,
                reset: out.needs_reset,
                cleared: out.terminal(),
                policy_version: version,
                seconds: started.elapsed().as_secs_f64(),
            });
        }
        if out.needs_reset {
            m.episodes.inc();
            m.episode_return.set(self.episode_return);
            self.episode_return = 0.0;
            self.ended = true;
        } else {
            self.obs = next;
            self.scored = next_scored;
        }
        Ok((step, out.needs_reset))
    }
}

/// Runs the push-grasp actor until `opts.stop` is set; returns its actions in the run.
pub fn run_push_grasp(cfg: &Config, bus: &Bus, opts: RolloutOptions) -> Result<u64, RolloutError> {
    let sim = &cfg.sim.push_grasp;
    let (rows, cols) = sim.heightmap_shape();
    let spec = armada_nets::push_grasp::PushGraspNetSpec::from_config(
        &cfg.net.push_grasp,
        sim.num_rotations as usize,
    );
    // The run seed, as the learner: before the first broadcast the actor acts with
    // the learner's initial weights.
    let net = PushGraspNet::new(
        &spec,
        rows,
        cols,
        cfg.run.seed,
        &armada_nets::default_device(),
    )?;
    let mask = sim.action_mask_params();
    if opts.prior && mask.is_none() {
        return Err(RolloutError::Config(
            "a prior actor draws its actions inside the action mask: turn on sim.push-grasp.action_mask".into(),
        ));
    }
    let mut rng = actor_rng(cfg, opts.index);
    let scenario = Scenario::training(sim, sim.num_objects);
    let env = PushGraspEnv::new(sim, scenario, rng.random())?;
    let obs = to_obs(&env);
    let mut actor = PushGraspActor {
        cfg,
        actor_id: bus.id().to_string(),
        prior: opts.prior,
        net,
        metrics: ActorMetrics::new(bus),
        records: opts.records,
        rng,
        env,
        obs,
        scored: None,
        next_explores: None,
        mask,
        heuristic: Heuristic::default(),
        t: opts.start_action,
        episode: 1,
        ended: false,
        episode_return: 0.0,
        after_push: false,
        no_change: [cfg.actor.push_grasp.bootstrap_after; 2],
        swapped_at: Instant::now(),
    };
    actor.metrics.version.set(0);
    run_actor(cfg, bus, &opts.stop, &mut actor)
}
