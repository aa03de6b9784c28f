//! The actor skeleton both tasks share (Acme's environment loop): the learner's latest
//! weights (checked against the acting network, swapped in between steps), the adder,
//! the pacer that holds the update-to-data ratio, and the stop flag. The task — its
//! environment, policy, metrics and records — is an [`ActorTask`] that makes one step
//! at a time: [`crate::rollout::push_grasp`] and [`crate::rollout::pick_place`].

use crate::adder::{Adder, Step};
use crate::error::RolloutError;
use crate::pacing::{Pacer, PacingPlan};
use armada_bus::Bus;
use armada_bus::weights::{WeightsCheck, WeightsReceiver};
use armada_core::wire::Observation;
use armada_core::{Config, Task};
use armada_nets::checkpoint;
use candle_core::Var;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// One task's side of an actor.
pub trait ActorTask {
    fn task(&self) -> Task;
    /// The acting network's variables: incoming weights are checked against them and
    /// set into them.
    fn variables(&self) -> Vec<(String, Var)>;
    /// The network name the learner broadcasts under.
    fn network_name(&self) -> String;
    /// How long a new actor waits for the learner's first weights (0: one request).
    fn initial_wait(&self) -> Duration;
    /// The pacer's plan and the number of actors that share it (None: never wait for
    /// the learner).
    fn pacing(&self) -> Option<(PacingPlan, usize)>;
    /// The first observation of the next episode (the first one: of the environment
    /// as built).
    fn begin_episode(&mut self) -> Result<Observation, RolloutError>;
    /// One environment step with the weights of `version`: what goes to the replay,
    /// and whether the episode ended with it.
    fn step(&mut self, version: u64) -> Result<(Step, bool), RolloutError>;
    /// Newer weights were set into [`ActorTask::variables`].
    fn weights_changed(&mut self, version: u64);
    /// Environment steps (or actions) taken, what the actor returns.
    fn steps(&self) -> u64;
}

/// The random generator of actor `index`: derived from the run seed and the index, so
/// actors differ and a run repeats.
pub fn actor_rng(cfg: &Config, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(
        cfg.run
            .seed
            .wrapping_mul(0x9e37_79b9_7f4a_7c15)
            .wrapping_add(index + 1),
    )
}

/// The receiver's check of incoming weights: this network's tensors, all finite.
pub fn layout_check(vars: &[(String, Var)]) -> WeightsCheck {
    let layout = checkpoint::Layout::of(vars);
    Arc::new(move |w| {
        layout
            .check_bytes(&w.weights, &format!("weights v{}", w.version))
            .map_err(|e| e.to_string())
    })
}

/// Sets newer weights into `vars`; true when it did. `version` moves only then.
fn refresh(vars: &[(String, Var)], rx: &WeightsReceiver, version: &mut u64) -> bool {
    rx.resync(Duration::from_millis(500));
    let Some(w) = rx.newer_than(*version) else {
        return false;
    };
    let origin = format!("weights v{}", w.version);
    // The receiver checked these bytes against the network when they arrived.
    let res = checkpoint::from_bytes(&w.weights, &origin)
        .and_then(|t| checkpoint::set(vars, &t, &origin));
    match res {
        Ok(()) => {
            tracing::debug!("acting with weights v{}", w.version);
            *version = w.version;
            true
        }
        Err(e) => {
            tracing::warn!("refused {origin}: {e}");
            false
        }
    }
}

/// Runs `task` until `stop` is set; returns its step count.
pub fn run_actor(
    cfg: &Config,
    bus: &Bus,
    stop: &AtomicBool,
    task: &mut impl ActorTask,
) -> Result<u64, RolloutError> {
    let vars = task.variables();
    let rx = WeightsReceiver::new(bus, task.task(), &task.network_name(), layout_check(&vars))?;
    // The learner's latest weights, if it answers in time; before them the actor acts
    // with the learner's initial weights (both are built from the run seed).
    let wait = task.initial_wait();
    let deadline = Instant::now() + wait;
    while !stop.load(Ordering::Relaxed) {
        if rx.fetch(Duration::from_millis(500)).is_ok() {
            break;
        }
        if Instant::now() >= deadline {
            if !wait.is_zero() {
                tracing::warn!("no weights from a learner yet; acting with initial weights");
            }
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let mut version = 0;
    if refresh(&vars, &rx, &mut version) {
        task.weights_changed(version);
    }
    let mut adder = Adder::new(bus, task.task(), &cfg.adder)?;
    adder.begin_episode(task.begin_episode()?);
    let pacer = task
        .pacing()
        .map(|(plan, actors)| Pacer::new(&rx, plan, actors));
    let mut session_steps = 0u64;
    while !stop.load(Ordering::Relaxed) {
        if let Some(p) = &pacer {
            p.wait(&rx, session_steps, stop);
        }
        session_steps += 1;
        let (step, episode_ended) = task.step(version)?;
        adder.add(step)?;
        // Newer weights are swapped in between steps.
        if refresh(&vars, &rx, &mut version) {
            task.weights_changed(version);
        }
        if episode_ended {
            adder.begin_episode(task.begin_episode()?);
        }
    }
    if !adder.flush(Duration::from_secs(5)) {
        tracing::warn!(
            "actor stopped with unacknowledged transitions: {:?}",
            adder.stats()
        );
    }
    Ok(task.steps())
}
