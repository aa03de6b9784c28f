//! The single-process run both tasks' `armada train` share: replay, learner and N
//! actor threads on one in-process bus — the same roles and code paths as the
//! multi-process run, without a network. The task's command builds the actors and
//! reads their records; this file owns everything around them.

use crate::process;
use anyhow::{Context, bail};
use armada_bus::Bus;
use armada_core::config::BusMode;
use armada_core::{Config, Metrics, Task};
use armada_learner::metrics::LearnerMetrics;
use armada_learner::{LearnerHandle, LearnerSummary};
use armada_nets::Checkpoint;
use armada_replay::ReplayService;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::thread::JoinHandle;
use std::time::Duration;

/// An actor thread: its step count, or why it failed.
type ActorThread = JoinHandle<Result<u64, armada_actor::RolloutError>>;

/// A started run: replay and learner running, actors added by the task.
pub struct InProcessRun {
    pub cfg: Config,
    /// The registry `/metrics` serves, held for the run.
    _metrics: Metrics,
    pub learner_metrics: LearnerMetrics,
    bus: Bus,
    replay: ReplayService,
    learner: LearnerHandle,
    actors: Vec<ActorThread>,
    pub stop: Arc<AtomicBool>,
    interrupted: Arc<AtomicBool>,
}

/// What a finished run reports.
pub struct Finished {
    pub learner: anyhow::Result<LearnerSummary>,
    /// An actor that failed.
    pub failure: Option<anyhow::Error>,
    /// Ctrl-C / SIGTERM ended it.
    pub interrupted: bool,
}

impl InProcessRun {
    /// Refuses to overwrite a run without `resume`, clears a fresh run's replay, then
    /// starts the replay and `task`'s learner on the in-process bus.
    pub fn start(mut cfg: Config, task: Task, resume: bool) -> anyhow::Result<Self> {
        cfg.bus.mode = BusMode::InProcess;
        cfg.validate()?;
        if Checkpoint::find(&cfg.checkpoint_dir())?.is_some() && !resume {
            bail!(
                "{} already holds checkpoints of run `{}`: pass --resume to continue it, or choose another --run-id",
                cfg.checkpoint_dir().display(),
                cfg.run.id
            );
        }
        if !resume && cfg.replay_data_dir().exists() {
            // A fresh run starts with an empty replay.
            std::fs::remove_dir_all(cfg.replay_data_dir())
                .with_context(|| format!("cannot clear {}", cfg.replay_data_dir().display()))?;
        }
        process::prepare_run_dir(&cfg, "train")?;
        let metrics = Metrics::new();
        process::serve_metrics(&cfg, &metrics)?;
        let bus = process::open_bus(&cfg, "replay", "replay", &metrics)?;
        let replay = ReplayService::start(&cfg, &bus)?;
        let learner = armada_learner::spawn(&cfg, &bus.attach(&cfg, "learner", "learner")?, task)?;
        let stop = Arc::new(AtomicBool::new(false));
        let interrupted = Arc::new(AtomicBool::new(false));
        {
            let (stop, interrupted) = (stop.clone(), interrupted.clone());
            std::thread::spawn(move || {
                if process::wait_for_shutdown().is_ok() {
                    interrupted.store(true, Ordering::Relaxed);
                    stop.store(true, Ordering::Relaxed);
                }
            });
        }
        Ok(Self {
            learner_metrics: LearnerMetrics::new(&metrics, task.as_str()),
            cfg,
            _metrics: metrics,
            bus,
            replay,
            learner,
            actors: vec![],
            stop,
            interrupted,
        })
    }

    /// Starts `count` actor threads named `<prefix>-0`, `<prefix>-1`, …; `actor(index,
    /// bus, stop)` runs one, with indices from `first_index` on (each index its own
    /// seed).
    pub fn spawn_actors(
        &mut self,
        count: usize,
        first_index: u64,
        prefix: &str,
        actor: impl Fn(u64, Bus, Arc<AtomicBool>) -> Result<u64, armada_actor::RolloutError>
        + Send
        + Sync
        + 'static,
    ) -> anyhow::Result<()> {
        let actor = Arc::new(actor);
        for i in 0..count {
            let id = format!("{prefix}-{i}");
            let index = first_index + i as u64;
            let bus = self.bus.attach(&self.cfg, "actor", &id)?;
            let (stop, actor) = (self.stop.clone(), actor.clone());
            self.actors.push(
                std::thread::Builder::new()
                    .name(id)
                    .spawn(move || actor(index, bus, stop))
                    .context("cannot start an actor thread")?,
            );
        }
        Ok(())
    }

    /// Hands every record to `on_record` until the run stops: `on_record` returns true
    /// when the run reached its target, a finished learner or Ctrl-C stops it too.
    pub fn follow<R>(
        &self,
        rx: Receiver<R>,
        mut on_record: impl FnMut(R) -> anyhow::Result<bool>,
    ) -> anyhow::Result<()> {
        loop {
            match rx.recv_timeout(Duration::from_millis(500)) {
                Ok(r) => {
                    if on_record(r)? {
                        self.stop.store(true, Ordering::Relaxed);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    if self.learner.is_finished() {
                        self.stop.store(true, Ordering::Relaxed);
                    }
                }
                Err(RecvTimeoutError::Disconnected) => return Ok(()),
            }
            if self.stop.load(Ordering::Relaxed) && self.actors.iter().all(|a| a.is_finished()) {
                // Drain what is left.
                while let Ok(r) = rx.try_recv() {
                    on_record(r)?;
                }
                return Ok(());
            }
        }
    }

    /// Stops the actors, the learner (final checkpoint) and the replay.
    pub fn finish(self) -> Finished {
        self.stop.store(true, Ordering::Relaxed);
        let mut failure = None;
        for a in self.actors {
            match a.join() {
                Ok(Ok(_)) => {}
                Ok(Err(e)) => failure = Some(anyhow::anyhow!("actor failed: {e}")),
                Err(_) => failure = Some(anyhow::anyhow!("an actor thread panicked")),
            }
        }
        let learner = self.learner.stop().context("learner failed");
        self.replay.shutdown();
        Finished {
            learner,
            failure,
            interrupted: self.interrupted.load(Ordering::Relaxed),
        }
    }
}
