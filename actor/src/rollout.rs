//! The push-grasp actor loop: observe → Q maps → ε-greedy action → physics → transition
//! to the replay, swapping in newer weights between actions. The same loop runs as a
//! thread of `armada train` and as the process `armada actor`.

use crate::adder::{Adder, Step};
use crate::pacing::{Pacer, PacingInputs, PacingPlan};
use crate::policy::{Heuristic, QGreedy};
use crate::tasks::push_grasp::{EnvError, PushGraspEnv, Scenario};
use armada_core::weights::{WeightsCheck, WeightsReceiver};
use armada_core::wire::{HeightmapObs, Observation, Primitive};
use armada_core::{Bus, BusError, Config, Task};
use armada_nets::checkpoint;
use armada_nets::{ActionMask, ActionMaskParams, PushGraspNet, QMaps};
use prometheus::{IntCounter, IntGauge};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum RolloutError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("network: {0}")]
    Net(#[from] candle_core::Error),
    #[error("heightmap: {0}")]
    Observation(String),
}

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
    let Observation::PushGrasp(h) = o else {
        return Err(RolloutError::Observation("not a heightmap".into()));
    };
    let c = h.colour().map_err(RolloutError::Observation)?;
    let d = h.depth_m().map_err(RolloutError::Observation)?;
    Ok(Scored {
        maps: net.q_maps(&net.prepare(&c, &d))?,
        mask: mask.map(|p| ActionMask::new(&d, h.height as usize, h.width as usize, &p)),
    })
}

/// Swaps in newer weights if the learner published some; bad weights are refused and
/// the actor goes on with what it has.
/// The receiver's check of incoming weights: this network's tensors, all finite.
pub(crate) fn layout_check(vars: &[(String, candle_core::Var)]) -> WeightsCheck {
    let layout = checkpoint::Layout::of(vars);
    Arc::new(move |w| {
        layout
            .check_bytes(&w.weights, &format!("weights v{}", w.version))
            .map_err(|e| e.to_string())
    })
}

/// Swaps in newer weights; `version` moves only when they were taken.
fn refresh(net: &PushGraspNet, rx: &WeightsReceiver, version: &mut u64) {
    rx.resync(Duration::from_millis(500));
    let Some(w) = rx.newer_than(*version) else {
        return;
    };
    let origin = format!("weights v{}", w.version);
    // The receiver checked these bytes against the network when they arrived.
    let res = checkpoint::from_bytes(&w.weights, &origin)
        .and_then(|t| checkpoint::set(&net.variables(), &t, &origin));
    match res {
        Ok(()) => {
            tracing::debug!("acting with weights v{}", w.version);
            *version = w.version;
        }
        Err(e) => tracing::warn!("refused {origin}: {e}"),
    }
}

/// Runs the push-grasp actor until `opts.stop` is set.
pub fn run_push_grasp(cfg: &Config, bus: &Bus, opts: RolloutOptions) -> Result<u64, RolloutError> {
    let sim = &cfg.sim.push_grasp;
    let (rows, cols) = sim.heightmap_shape();
    let spec = armada_nets::push_grasp::PushGraspNetSpec::from_config(
        &cfg.net.push_grasp,
        sim.num_rotations as usize,
    );
    let device = armada_nets::default_device();
    // The run seed, as the learner: before the first broadcast the actor acts with
    // the learner's initial weights.
    let net = PushGraspNet::new(&spec, rows, cols, cfg.run.seed, &device)?;
    let metrics = ActorMetrics::new(bus);
    let seed = cfg
        .run
        .seed
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(opts.index + 1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let acfg = &cfg.actor.push_grasp;
    let discount = cfg.learner.push_grasp.discount as f32;

    // The learner's latest weights, if it answers in time.
    let rx = WeightsReceiver::new(
        bus,
        Task::PushGrasp,
        &net.spec().name,
        layout_check(&net.variables()),
    )?;
    let mut version = 0;
    let deadline = Instant::now() + Duration::from_secs_f64(acfg.initial_weights_wait_s);
    while !opts.stop.load(Ordering::Relaxed) {
        if rx.fetch(Duration::from_millis(500)).is_ok() {
            break;
        }
        if Instant::now() >= deadline {
            tracing::warn!("no weights from a learner yet; acting with initial weights");
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    refresh(&net, &rx, &mut version);
    metrics.version.set(version as i64);
    let mut swapped_at = Instant::now();
    let mut after_push = false;
    let mut episode_return = 0.0f64;

    let mut adder = Adder::new(bus, Task::PushGrasp, &cfg.adder)?;
    let scenario = Scenario::Random {
        count: sim.num_objects,
        novel: false,
    };
    let mut env = PushGraspEnv::new(sim, scenario, rng.random())?;
    let mut obs = to_obs(&env);
    adder.begin_episode(obs.clone());
    let mut episode = 1;
    let mask = sim.action_mask_params();
    let mut scored = score(&net, &obs, mask)?;
    let mut t: u64 = opts.start_action;
    let heuristic = Heuristic::default();
    // Consecutive no-change outcomes per primitive [push, grasp] (docs/reference.md §8: the
    // training counters start at the threshold, so the first of each is heuristic).
    let mut no_change = [acfg.bootstrap_after; 2];
    let table = &cfg.replay.push_grasp;
    let pacer = (acfg.max_actions_ahead > 0).then(|| {
        let batch = cfg.learner.push_grasp.batch_size as usize;
        let plan = PacingPlan::new(&PacingInputs::new(
            cfg,
            table,
            batch,
            batch as f64 / table.samples_per_insert,
            0,
            acfg.max_actions_ahead as u64,
        ));
        Pacer::new(&rx, plan, cfg.train.actors)
    });
    let mut session_actions = 0u64;
    while !opts.stop.load(Ordering::Relaxed) {
        if let Some(p) = &pacer {
            p.wait(&rx, session_actions, &opts.stop);
        }
        session_actions += 1;
        let started = Instant::now();
        let epsilon = acfg.epsilon(t);
        let maps = &scored.maps;
        let mut c = QGreedy::choose(maps, scored.mask.as_ref(), epsilon, acfg.explore, &mut rng);
        let slot = |p: Primitive| if p == Primitive::Push { 0 } else { 1 };
        let mut used_heuristic = false;
        if acfg.heuristic_bootstrap && no_change[slot(c.primitive)] >= acfg.bootstrap_after {
            let h = env.observe();
            if let Some(hc) =
                heuristic.choose(c.primitive, &h.height, h.rows, h.cols, maps.rotations)
            {
                // Keep the network's Q of that pixel as the prediction (priority).
                let i = (hc.rotation * maps.rows + hc.row) * maps.cols + hc.col;
                let q = match c.primitive {
                    Primitive::Push => maps.push[i],
                    Primitive::Grasp => maps.grasp[i],
                };
                c = crate::policy::Choice {
                    q,
                    explored: c.explored,
                    ..hc
                };
                used_heuristic = true;
            }
        }
        let height = {
            let h = env.observe();
            let v = h.height[c.row * h.cols + c.col];
            if v.is_finite() { v } else { 0.0 }
        };
        let out = env.step(&c.action())?;
        t += 1;
        no_change[slot(c.primitive)] = if out.change {
            0
        } else {
            no_change[slot(c.primitive)] + 1
        };
        let next = to_obs(&env);
        let cleared = out.objects_left == 0;
        // Ape-X: the actor's own |TD| estimate as the initial priority; the next state's
        // maps are needed for the next action anyway.
        let next_scored = if out.needs_reset {
            None
        } else {
            Some(score(&net, &next, mask)?)
        };
        let future = match &next_scored {
            Some(n) if out.change || out.grasp_success => {
                discount * n.maps.best_value(n.mask.as_ref())
            }
            _ => 0.0,
        };
        let priority = (out.reward + future - c.q).abs().max(1e-3);
        adder.add(Step {
            action: c.wire_action(),
            reward: out.reward,
            next_obs: next.clone(),
            done: out.needs_reset && cleared,
            truncated: out.needs_reset && !cleared,
            change: out.change,
            success: out.grasp_success,
            priority,
            policy_version: version,
        })?;
        metrics.actions.inc();
        metrics.env_steps.inc();
        episode_return += out.reward as f64;
        if c.primitive == Primitive::Grasp {
            metrics.grasps.inc();
            if out.grasp_success {
                metrics.grasps_ok.inc();
            }
            if after_push {
                metrics.ptg.inc();
                if out.grasp_success {
                    metrics.ptg_ok.inc();
                }
            }
        }
        after_push = c.primitive == Primitive::Push && !out.needs_reset;
        let record = ActionRecord {
            actor: bus.id().to_string(),
            action: t,
            episode,
            primitive: match c.primitive {
                Primitive::Push => "push",
                Primitive::Grasp => "grasp",
            },
            rotation: c.rotation,
            row: c.row,
            col: c.col,
            explored: c.explored,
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
            cleared,
            policy_version: version,
            seconds: started.elapsed().as_secs_f64(),
        };
        if let Some(tx) = &opts.records {
            let _ = tx.send(record);
        }
        // Newer weights are swapped in between actions.
        let before = version;
        refresh(&net, &rx, &mut version);
        metrics.version.set(version as i64);
        if version != before {
            swapped_at = Instant::now();
        }
        metrics.weights_age.set(swapped_at.elapsed().as_secs_f64());
        if out.needs_reset {
            metrics.episodes.inc();
            metrics.episode_return.set(episode_return);
            episode_return = 0.0;
            env.reset(rng.random())?;
            no_change = [0, 0];
            obs = to_obs(&env);
            adder.begin_episode(obs.clone());
            episode += 1;
            scored = score(&net, &obs, mask)?;
        } else {
            obs = next;
            // Recompute when the weights changed since the maps were made.
            scored = match next_scored {
                Some(n) if version == before => n,
                _ => score(&net, &obs, mask)?,
            };
        }
    }
    if !adder.flush(Duration::from_secs(5)) {
        tracing::warn!(
            "actor stopped with unacknowledged transitions: {:?}",
            adder.stats()
        );
    }
    Ok(t)
}
