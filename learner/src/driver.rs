//! The learner driver, one for both tasks: resume → sample → update → priorities →
//! broadcast → checkpoint, on its own thread, until stopped. The same code runs inside
//! `armada train` and as `armada learner`; the algorithm ([`Algorithm`]: DQN or SAC)
//! is all that differs.

use crate::algorithm::Algorithm;
use crate::dqn::Dqn;
pub use crate::error::LearnerError;
use crate::metrics::LearnerMetrics;
use crate::prefetch::{BatchSource, Fetched, SampleOptions};
use crate::replay_client::ReplayClient;
use crate::sac::Sac;
use armada_bus::Bus;
use armada_bus::weights::WeightsPublisher;
use armada_core::wire::KeyPriority;
use armada_core::{Config, Task};
use armada_nets::NetworkId;
use armada_nets::checkpoint::{self, Checkpoint, CheckpointMeta};
use std::collections::BTreeMap;
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What a finished learner reports.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerSummary {
    pub updates: u64,
    pub version: u64,
    pub resumed_from: Option<u64>,
}

/// A running learner thread.
pub struct LearnerHandle {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Result<LearnerSummary, LearnerError>>,
}

impl LearnerHandle {
    /// Asks the loop to stop, waits for its final checkpoint, returns its summary.
    pub fn stop(self) -> Result<LearnerSummary, LearnerError> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .join()
            .unwrap_or_else(|_| Err(LearnerError::Io("the learner thread panicked".into())))
    }

    pub fn is_finished(&self) -> bool {
        self.thread.is_finished()
    }
}

/// Starts the learner of `task` on `bus`; it resumes from the newest checkpoint of the
/// run's checkpoint folder when there is one.
pub fn spawn(cfg: &Config, bus: &Bus, task: Task) -> Result<LearnerHandle, LearnerError> {
    let device = armada_nets::default_device();
    match task {
        Task::PushGrasp => {
            let sim = &cfg.sim.push_grasp;
            let dqn = Dqn::new(
                &cfg.net.push_grasp,
                &cfg.learner.push_grasp,
                sim.action_mask_params(),
                sim.heightmap_shape(),
                sim.num_rotations as usize,
                cfg.run.seed,
                &device,
            )?;
            spawn_with(cfg, bus, dqn)
        }
        Task::PickPlace => {
            let spec = armada_nets::SacSpec::from_config(
                &cfg.net.pick_place,
                cfg.sim.pick_place.image_size,
            );
            let sac = Sac::new(&spec, &cfg.learner.pick_place, cfg.run.seed, &device)?;
            spawn_with(cfg, bus, sac)
        }
    }
}

/// The push-grasp learner (DQN).
pub fn spawn_push_grasp(cfg: &Config, bus: &Bus) -> Result<LearnerHandle, LearnerError> {
    spawn(cfg, bus, Task::PushGrasp)
}

/// The pick-place learner (SAC).
pub fn spawn_pick_place(cfg: &Config, bus: &Bus) -> Result<LearnerHandle, LearnerError> {
    spawn(cfg, bus, Task::PickPlace)
}

/// Starts the driver around `algo`: resumes (so errors reach the caller), then loops
/// on its own thread.
pub fn spawn_with<A: Algorithm>(
    cfg: &Config,
    bus: &Bus,
    algo: A,
) -> Result<LearnerHandle, LearnerError> {
    let stop = Arc::new(AtomicBool::new(false));
    let mut driver = Driver::new(cfg, bus, algo)?;
    let flush = cfg.run.flush_denormals;
    let s = stop.clone();
    let task = driver.network.task();
    let thread = std::thread::Builder::new()
        .name(format!("learner-{}", task.as_str()))
        .spawn(move || {
            if flush {
                armada_core::denormals::flush_to_zero();
            }
            driver.run(&s)
        })
        .map_err(|e| LearnerError::Io(format!("cannot start the learner thread: {e}")))?;
    Ok(LearnerHandle { stop, thread })
}

struct Driver<A: Algorithm> {
    cfg: Config,
    algo: A,
    network: NetworkId,
    client: ReplayClient,
    publisher: WeightsPublisher,
    metrics: LearnerMetrics,
    version: u64,
    resumed_from: Option<u64>,
    log: Option<std::fs::File>,
}

impl<A: Algorithm> Driver<A> {
    fn new(cfg: &Config, bus: &Bus, mut algo: A) -> Result<Self, LearnerError> {
        let network = algo.network();
        let task = network.task();
        let mut version = 0;
        let mut resumed_from = None;
        if let Some(dir) = Checkpoint::find(&cfg.checkpoint_dir())? {
            let c = Checkpoint::load(&dir)?;
            let found = c
                .meta
                .task
                .parse::<Task>()
                .ok()
                .and_then(|t| NetworkId::parse(t, &c.meta.network));
            if found != Some(network) {
                return Err(LearnerError::WrongCheckpoint {
                    path: dir.display().to_string(),
                    found: format!("{} / {}", c.meta.task, c.meta.network),
                    expected: network.to_string(),
                });
            }
            let origin = dir.display().to_string();
            algo.restore(&c.model, c.optimizer, c.meta.updates, &origin)?;
            version = c.meta.version;
            resumed_from = Some(c.meta.updates);
            tracing::info!(
                "learner resumed from {origin} (update {}, weights version {version})",
                c.meta.updates
            );
        }
        let log_path = cfg.run_path().join("learner.jsonl");
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .map_err(|e| tracing::warn!("no learner log {}: {e}", log_path.display()))
            .ok();
        let metrics = LearnerMetrics::new(bus.metrics(), task.as_str());
        // The counter continues the run's update count (it only grows in this process).
        metrics.updates.inc_by(algo.updates());
        Ok(Self {
            metrics,
            client: ReplayClient::new(bus, task),
            publisher: WeightsPublisher::new(bus, task)?,
            cfg: cfg.clone(),
            algo,
            network,
            version,
            resumed_from,
            log,
        })
    }

    fn broadcast(&mut self) -> Result<(), LearnerError> {
        self.version += 1;
        let bytes = checkpoint::to_bytes(&self.algo.policy_weights()?)?;
        self.publisher.publish(
            self.version,
            self.algo.updates(),
            self.network.name(),
            bytes,
        )?;
        self.metrics.version.set(self.version as i64);
        Ok(())
    }

    fn save(&self) -> Result<(), LearnerError> {
        let (model, optimizer) = self.algo.state()?;
        let c = Checkpoint {
            meta: CheckpointMeta {
                task: self.network.task().as_str().into(),
                network: self.network.name().into(),
                updates: self.algo.updates(),
                version: self.version,
                counters: BTreeMap::new(),
            },
            model,
            optimizer,
        };
        let dir = c.save(
            &self.cfg.checkpoint_dir(),
            self.cfg.learner.keep_checkpoints,
        )?;
        self.metrics.checkpoints.inc();
        tracing::info!(
            "checkpoint {} (update {})",
            dir.display(),
            self.algo.updates()
        );
        Ok(())
    }

    fn run(&mut self, stop: &AtomicBool) -> Result<LearnerSummary, LearnerError> {
        // Actors start from these weights (the version continues after a resume).
        self.broadcast()?;
        let prefetch = self.algo.prefetch();
        let source = BatchSource::new(
            self.client.clone(),
            self.algo.batcher(),
            SampleOptions {
                batch_size: self.algo.batch_size(),
                query_timeout: Duration::from_millis(self.cfg.replay.sample_timeout_ms + 3000),
                // A prefetching thread retries at once; an inline request leaves the
                // actors' inserts a moment.
                retry: Duration::from_millis(if prefetch { 2 } else { 20 }),
            },
            prefetch,
        )
        .map_err(|e| LearnerError::Io(format!("cannot start the prefetch thread: {e}")))?;
        let patience = Duration::from_secs_f64(self.cfg.learner.sample_patience_s);
        let mut last_ckpt = Instant::now();
        let mut waiting_since = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            let t_wait = Instant::now();
            let sampled = match source.next(Duration::from_millis(100)) {
                Fetched::Batch(s) => s,
                Fetched::Skipped(e) => {
                    tracing::warn!("skipping a sampled batch: {e}");
                    self.metrics.skipped.inc();
                    continue;
                }
                Fetched::NotYet => {
                    if waiting_since.elapsed() > patience {
                        tracing::info!("learner waiting for replay data");
                        waiting_since = Instant::now();
                    }
                    continue;
                }
            };
            waiting_since = Instant::now();
            // Time the learner waited for this batch (the replay's rate limit, or
            // sampling slower than updating).
            let wait_seconds = t_wait.elapsed().as_secs_f64();
            let t0 = Instant::now();
            let update = self.algo.update(&sampled.batch)?;
            let seconds = t0.elapsed().as_secs_f64();
            self.metrics.update_seconds.observe(seconds);
            self.metrics.updates.inc();
            self.metrics.loss.set(update.loss);
            self.metrics.mean_q.set(update.mean_q);
            for v in &sampled.behaviour_versions {
                self.metrics
                    .policy_lag
                    .observe(self.version.saturating_sub(*v) as f64);
            }
            if let Some(tds) = &update.td_errors {
                let mut priorities = vec![];
                for (key, td) in sampled.keys.iter().zip(tds) {
                    match td {
                        Some(td) => priorities.push(KeyPriority {
                            key: *key,
                            priority: *td,
                        }),
                        None => self.metrics.skipped.inc(),
                    }
                }
                if let Err(e) = self.client.update_priorities(priorities) {
                    tracing::warn!("priority update not sent: {e}");
                }
            }
            if let Some(f) = &mut self.log {
                let mut line = serde_json::Map::new();
                line.insert("update".into(), self.algo.updates().into());
                line.insert("version".into(), self.version.into());
                line.extend(update.log);
                line.insert("seconds".into(), seconds.into());
                line.insert("wait_seconds".into(), wait_seconds.into());
                let _ = writeln!(f, "{}", serde_json::Value::Object(line));
            }
            if self
                .algo
                .updates()
                .is_multiple_of(self.cfg.learner.broadcast_every)
            {
                self.broadcast()?;
            }
            if last_ckpt.elapsed().as_secs_f64() > self.cfg.learner.checkpoint_interval_s {
                self.save()?;
                last_ckpt = Instant::now();
            }
        }
        self.save()?;
        Ok(LearnerSummary {
            updates: self.algo.updates(),
            version: self.version,
            resumed_from: self.resumed_from,
        })
    }
}
