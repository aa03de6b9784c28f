//! The learner loop of the pick-place task: sample → SAC update → broadcast actor
//! weights → checkpoint, on its own thread, until stopped. The same code runs inside
//! `armada train --task pick-place` and as `armada learner --task pick-place`. The
//! replay's rate limiter (`replay.pick-place.samples_per_insert`) sets the ratio of
//! gradient steps to environment steps.

use crate::metrics::LearnerMetrics;
use crate::replay_client::ReplayClient;
use crate::run::{LearnerError, LearnerHandle, LearnerSummary};
use crate::sac::Sac;
use crate::sac_prefetch::{Fetched, PrefetchOptions, Prefetcher};
use armada_core::weights::WeightsPublisher;
use armada_core::{Bus, Config, Task};
use armada_nets::checkpoint::{self, Checkpoint, CheckpointMeta};
use armada_nets::sac::{named_vars, snapshot};
use candle_core::{Device, Tensor};
use std::collections::BTreeMap;
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Name of the actor network in weight broadcasts and checkpoints.
pub fn network_name(cfg: &Config) -> String {
    armada_nets::sac::network_name(cfg.net.pick_place.extractor)
}

fn net_err(e: candle_core::Error) -> LearnerError {
    LearnerError::Io(format!("network: {e}"))
}

/// Starts the pick-place learner on `bus`, resuming from the newest checkpoint.
pub fn spawn_pick_place(cfg: &Config, bus: &Bus) -> Result<LearnerHandle, LearnerError> {
    let stop = Arc::new(AtomicBool::new(false));
    let (cfg, bus, s) = (cfg.clone(), bus.clone(), stop.clone());
    let mut state = PickPlaceLearner::new(&cfg, &bus)?;
    let flush = cfg.run.flush_denormals;
    let thread = std::thread::Builder::new()
        .name("learner-pick-place".into())
        .spawn(move || {
            if flush {
                armada_core::denormals::flush_to_zero();
            }
            state.run(&s)
        })
        .map_err(|e| LearnerError::Io(format!("cannot start the learner thread: {e}")))?;
    Ok(LearnerHandle::new(stop, thread))
}

struct PickPlaceLearner {
    cfg: Config,
    sac: Sac,
    client: ReplayClient,
    publisher: WeightsPublisher,
    metrics: LearnerMetrics,
    version: u64,
    resumed_from: Option<u64>,
    log: Option<std::fs::File>,
    device: Device,
}

impl PickPlaceLearner {
    fn new(cfg: &Config, bus: &Bus) -> Result<Self, LearnerError> {
        let device = armada_nets::default_device();
        let spec =
            armada_nets::SacSpec::from_config(&cfg.net.pick_place, cfg.sim.pick_place.image_size);
        let mut sac =
            Sac::new(&spec, &cfg.learner.pick_place, cfg.run.seed, &device).map_err(net_err)?;
        let mut version = 0;
        let mut resumed_from = None;
        if let Some(dir) = Checkpoint::find(&cfg.checkpoint_dir())? {
            let c = Checkpoint::load(&dir)?;
            let name = network_name(cfg);
            if c.meta.task != Task::PickPlace.as_str() || c.meta.network != name {
                return Err(LearnerError::WrongCheckpoint {
                    path: dir.display().to_string(),
                    found: format!("{} / {}", c.meta.task, c.meta.network),
                    expected: format!("pick-place / {name}"),
                });
            }
            let origin = dir.display().to_string();
            let pick = |prefix: &str| -> BTreeMap<String, Tensor> {
                c.model
                    .iter()
                    .filter_map(|(k, v)| k.strip_prefix(prefix).map(|k| (k.to_string(), v.clone())))
                    .collect()
            };
            checkpoint::assign(&named_vars(&sac.nets.actor_vars), &pick("actor/"), &origin)?;
            checkpoint::assign(
                &named_vars(&sac.nets.critic_vars),
                &pick("critic/"),
                &origin,
            )?;
            checkpoint::assign(
                &named_vars(&sac.nets.target_vars),
                &pick("target/"),
                &origin,
            )?;
            sac.restore_temperature(&pick("temperature/"))
                .map_err(|e| LearnerError::Io(format!("{origin}: {e}")))?;
            if c.optimizer.is_empty() {
                // Checkpoints written before Adam's moments were stored hold none.
                tracing::warn!("{origin} holds no optimizer state; Adam's moments restart");
            } else {
                sac.restore_optimizers(&c.optimizer)
                    .map_err(|e| LearnerError::Io(format!("{origin}: optimizer {e}")))?;
            }
            sac.updates = c.meta.updates;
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
            .ok();
        let metrics = LearnerMetrics::new(bus.metrics(), Task::PickPlace.as_str());
        metrics.updates.inc_by(sac.updates);
        Ok(Self {
            metrics,
            client: ReplayClient::new(bus, Task::PickPlace),
            publisher: WeightsPublisher::new(bus, Task::PickPlace)?,
            cfg: cfg.clone(),
            sac,
            version,
            resumed_from,
            log,
            device,
        })
    }

    fn broadcast(&mut self) -> Result<(), LearnerError> {
        self.version += 1;
        let bytes = checkpoint::to_bytes(&snapshot(&self.sac.nets.actor_vars).map_err(net_err)?)?;
        self.publisher.publish(
            self.version,
            self.sac.updates,
            &network_name(&self.cfg),
            bytes,
        )?;
        self.metrics.version.set(self.version as i64);
        Ok(())
    }

    fn save(&self) -> Result<(), LearnerError> {
        let mut model = BTreeMap::new();
        for (prefix, m) in [
            ("actor/", &self.sac.nets.actor_vars),
            ("critic/", &self.sac.nets.critic_vars),
            ("target/", &self.sac.nets.target_vars),
        ] {
            for (k, v) in snapshot(m).map_err(net_err)? {
                model.insert(format!("{prefix}{k}"), v);
            }
        }
        for (k, v) in self.sac.temperature().map_err(net_err)? {
            model.insert(format!("temperature/{k}"), v);
        }
        let c = Checkpoint {
            meta: CheckpointMeta {
                task: Task::PickPlace.as_str().into(),
                network: network_name(&self.cfg),
                updates: self.sac.updates,
                version: self.version,
                counters: BTreeMap::new(),
            },
            model,
            optimizer: self.sac.optimizer_state().map_err(net_err)?,
        };
        let dir = c.save(
            &self.cfg.checkpoint_dir(),
            self.cfg.learner.keep_checkpoints,
        )?;
        self.metrics.checkpoints.inc();
        tracing::info!("checkpoint {} (update {})", dir.display(), self.sac.updates);
        Ok(())
    }

    fn run(&mut self, stop: &AtomicBool) -> Result<LearnerSummary, LearnerError> {
        self.broadcast()?;
        let prefetch_stop = Arc::new(AtomicBool::new(false));
        let prefetcher = Prefetcher::spawn(
            self.client.clone(),
            self.sac.nets.spec.clone(),
            self.device.clone(),
            PrefetchOptions {
                batch_size: self.cfg.learner.pick_place.batch_size as u32,
                query_timeout: Duration::from_millis(self.cfg.replay.sample_timeout_ms + 3000),
                reward_scale: self.cfg.learner.pick_place.reward_scale as f32,
                retry: Duration::from_millis(2),
            },
            prefetch_stop,
        )
        .map_err(|e| LearnerError::Io(format!("cannot start the prefetch thread: {e}")))?;
        let mut last_ckpt = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            let t_wait = Instant::now();
            let (b, behaviour_versions) = match prefetcher.next(Duration::from_millis(100)) {
                Some(Fetched::Batch(p)) => (p.batch, p.behaviour_versions),
                Some(Fetched::Skipped(e)) => {
                    tracing::warn!("skipping a batch: {e}");
                    self.metrics.skipped.inc();
                    continue;
                }
                None => continue,
            };
            // Time the learner waited for a batch (the replay's rate limit, or sampling
            // slower than updating).
            let wait_seconds = t_wait.elapsed().as_secs_f64();
            let t0 = Instant::now();
            let st = self.sac.update(&b).map_err(net_err)?;
            self.metrics
                .update_seconds
                .observe(t0.elapsed().as_secs_f64());
            self.metrics.updates.inc();
            self.metrics.loss.set(st.critic_loss);
            self.metrics.mean_q.set(st.q_mean);
            for v in &behaviour_versions {
                self.metrics
                    .policy_lag
                    .observe(self.version.saturating_sub(*v) as f64);
            }
            if let Some(f) = &mut self.log {
                let line = serde_json::json!({
                    "update": self.sac.updates,
                    "version": self.version,
                    "critic_loss": st.critic_loss,
                    "actor_loss": st.actor_loss,
                    "alpha": st.alpha,
                    "entropy": st.entropy,
                    "mean_q": st.q_mean,
                    "seconds": t0.elapsed().as_secs_f64(),
                    "wait_seconds": wait_seconds,
                });
                let _ = writeln!(f, "{line}");
            }
            if self
                .sac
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
            updates: self.sac.updates,
            version: self.version,
            resumed_from: self.resumed_from,
        })
    }
}
