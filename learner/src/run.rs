//! The learner loop of the push-grasp task: sample → update → priorities → broadcast →
//! checkpoint, on its own thread, until stopped. The same code runs inside `armada
//! train` and as `armada learner`.

use crate::dqn::{Dqn, DqnError};
use crate::metrics::LearnerMetrics;
use crate::replay_client::ReplayClient;
use armada_core::weights::WeightsPublisher;
use armada_core::wire::{KeyPriority, SampleStatus};
use armada_core::{Bus, BusError, Config, Task};
use armada_nets::checkpoint::{self, Checkpoint, CheckpointMeta};
use std::collections::BTreeMap;
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum LearnerError {
    #[error(transparent)]
    Dqn(#[from] DqnError),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    #[error("checkpoint {path} is for {found}, this learner runs {expected}")]
    WrongCheckpoint {
        path: String,
        found: String,
        expected: String,
    },
    #[error("{0}")]
    Io(String),
}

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
    pub(crate) fn new(
        stop: Arc<AtomicBool>,
        thread: std::thread::JoinHandle<Result<LearnerSummary, LearnerError>>,
    ) -> Self {
        Self { stop, thread }
    }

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

/// Starts the push-grasp learner on `bus`; resumes from the newest checkpoint in the
/// run's checkpoint folder when there is one.
pub fn spawn_push_grasp(cfg: &Config, bus: &Bus) -> Result<LearnerHandle, LearnerError> {
    let stop = Arc::new(AtomicBool::new(false));
    let (cfg, bus, s) = (cfg.clone(), bus.clone(), stop.clone());
    // Build (and resume) before returning, so errors reach the caller.
    let mut state = PushGraspLearner::new(&cfg, &bus)?;
    let flush = cfg.run.flush_denormals;
    let thread = std::thread::Builder::new()
        .name("learner-push-grasp".into())
        .spawn(move || {
            if flush {
                armada_core::denormals::flush_to_zero();
            }
            state.run(&s)
        })
        .map_err(|e| LearnerError::Io(format!("cannot start the learner thread: {e}")))?;
    Ok(LearnerHandle { stop, thread })
}

struct PushGraspLearner {
    cfg: Config,
    dqn: Dqn,
    client: ReplayClient,
    publisher: WeightsPublisher,
    metrics: LearnerMetrics,
    version: u64,
    resumed_from: Option<u64>,
    log: Option<std::fs::File>,
}

impl PushGraspLearner {
    fn new(cfg: &Config, bus: &Bus) -> Result<Self, LearnerError> {
        let sim = &cfg.sim.push_grasp;
        let (rows, cols) = sim.heightmap_shape();
        let device = armada_nets::default_device();
        let mut dqn = Dqn::new(
            &cfg.net.push_grasp,
            &cfg.learner.push_grasp,
            sim.action_mask_params(),
            (rows, cols),
            sim.num_rotations as usize,
            cfg.run.seed,
            &device,
        )?;
        let mut version = 0;
        let mut resumed_from = None;
        if let Some(dir) = Checkpoint::find(&cfg.checkpoint_dir())? {
            let c = Checkpoint::load(&dir)?;
            let name = dqn.net.spec().name.clone();
            if c.meta.task != Task::PushGrasp.as_str() || c.meta.network != name {
                return Err(LearnerError::WrongCheckpoint {
                    path: dir.display().to_string(),
                    found: format!("{} / {}", c.meta.task, c.meta.network),
                    expected: format!("push-grasp / {name}"),
                });
            }
            dqn.restore(&c.model, c.optimizer, &dir.display().to_string())?;
            dqn.updates = c.meta.updates;
            version = c.meta.version;
            resumed_from = Some(c.meta.updates);
            tracing::info!(
                "learner resumed from {} (update {}, weights version {})",
                dir.display(),
                c.meta.updates,
                version
            );
        }
        let log_path = cfg.run_path().join("learner.jsonl");
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .map_err(|e| LearnerError::Io(format!("{}: {e}", log_path.display())))
            .ok();
        let metrics = LearnerMetrics::new(bus.metrics(), Task::PushGrasp.as_str());
        // The counter continues the run's update count (it only grows in this process).
        metrics.updates.inc_by(dqn.updates);
        Ok(Self {
            metrics,
            client: ReplayClient::new(bus, Task::PushGrasp),
            publisher: WeightsPublisher::new(bus, Task::PushGrasp)?,
            cfg: cfg.clone(),
            dqn,
            version,
            resumed_from,
            log,
        })
    }

    fn broadcast(&mut self) -> Result<(), LearnerError> {
        self.version += 1;
        let bytes = checkpoint::to_bytes(&self.dqn.net.snapshot().map_err(DqnError::from)?)?;
        self.publisher.publish(
            self.version,
            self.dqn.updates,
            &self.dqn.net.spec().name,
            bytes,
        )?;
        self.metrics.version.set(self.version as i64);
        Ok(())
    }

    fn save(&self) -> Result<(), LearnerError> {
        let (model, optimizer) = self.dqn.state()?;
        let c = Checkpoint {
            meta: CheckpointMeta {
                task: Task::PushGrasp.as_str().into(),
                network: self.dqn.net.spec().name.clone(),
                updates: self.dqn.updates,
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
        tracing::info!("checkpoint {} (update {})", dir.display(), self.dqn.updates);
        Ok(())
    }

    fn run(&mut self, stop: &AtomicBool) -> Result<LearnerSummary, LearnerError> {
        // Actors start from these weights (version continues after a resume).
        self.broadcast()?;
        let batch = self.cfg.learner.push_grasp.batch_size;
        let query_timeout = Duration::from_millis(self.cfg.replay.sample_timeout_ms + 3000);
        let mut last_ckpt = Instant::now();
        let mut waiting_since = Instant::now();
        let patience = Duration::from_secs_f64(self.cfg.learner.sample_patience_s);
        while !stop.load(Ordering::Relaxed) {
            let reply = match self.client.try_sample(batch, query_timeout) {
                Ok(r) if r.status == SampleStatus::Ok => r,
                other => {
                    if waiting_since.elapsed() > patience {
                        tracing::info!(
                            "learner waiting for replay data: {other:?}",
                            other = other.map(|r| r.status)
                        );
                        waiting_since = Instant::now();
                    }
                    std::thread::sleep(Duration::from_millis(20));
                    continue;
                }
            };
            waiting_since = Instant::now();
            let t0 = Instant::now();
            let report = self.dqn.update(&reply.items)?;
            self.metrics
                .update_seconds
                .observe(t0.elapsed().as_secs_f64());
            self.metrics.updates.inc();
            self.metrics.loss.set(report.loss as f64);
            self.metrics.mean_q.set(report.mean_q as f64);
            let mut updates = vec![];
            for (it, td) in reply.items.iter().zip(&report.td_errors) {
                self.metrics
                    .policy_lag
                    .observe(self.version.saturating_sub(it.behaviour_version) as f64);
                match td {
                    Some(td) => updates.push(KeyPriority {
                        key: it.key,
                        priority: *td,
                    }),
                    None => self.metrics.skipped.inc(),
                }
            }
            if let Err(e) = self.client.update_priorities(updates) {
                tracing::warn!("priority update not sent: {e}");
            }
            if let Some(f) = &mut self.log {
                let line = serde_json::json!({
                    "update": self.dqn.updates,
                    "version": self.version,
                    "loss": report.loss,
                    "mean_q": report.mean_q,
                    "mean_target": report.mean_target,
                    "seconds": t0.elapsed().as_secs_f64(),
                });
                let _ = writeln!(f, "{line}");
            }
            if self
                .dqn
                .updates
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
            updates: self.dqn.updates,
            version: self.version,
            resumed_from: self.resumed_from,
        })
    }
}
