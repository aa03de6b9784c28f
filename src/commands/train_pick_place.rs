//! `armada train --task pick-place`: replay, SAC learner and N actors in one process on
//! the in-process bus — the same roles and code paths as the multi-process run.
//! Episodes go to `<run>/episodes.jsonl`; the learning curves to `<run>/plots/`.

use crate::cli::{CommonArgs, ModeArg, TrainArgs};
use crate::episode_log::Curves;
use crate::process;
use anyhow::{Context, bail};
use armada_actor::{EpisodeRecord, PickPlaceRolloutOptions, run_pick_place};
use armada_core::config::{BusMode, PickPlaceMode};
use armada_core::{Metrics, Task};
use armada_learner::metrics::LearnerMetrics;
use armada_nets::Checkpoint;
use armada_replay::ReplayService;
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub fn run(common: &CommonArgs, args: &TrainArgs) -> anyhow::Result<()> {
    let mut cfg = common.load_config()?;
    if let Some(n) = args.actors {
        cfg.train.actors = n;
    }
    if let Some(m) = args.mode {
        cfg.sim.pick_place.mode = match m {
            ModeArg::Hybrid => PickPlaceMode::Hybrid,
            ModeArg::Pure => PickPlaceMode::Pure,
        };
    }
    if let Some(n) = args.demos {
        cfg.train.demos = n;
    }
    if let Some(n) = args.max_steps {
        cfg.train.max_env_steps = n;
    }
    cfg.bus.mode = BusMode::InProcess;
    cfg.validate()?;
    if Checkpoint::find(&cfg.checkpoint_dir())?.is_some() && !args.resume {
        bail!(
            "{} already holds checkpoints of run `{}`: pass --resume to continue it, or choose another --run-id",
            cfg.checkpoint_dir().display(),
            cfg.run.id
        );
    }
    if !args.resume && cfg.replay_data_dir().exists() {
        std::fs::remove_dir_all(cfg.replay_data_dir())
            .with_context(|| format!("cannot clear {}", cfg.replay_data_dir().display()))?;
    }
    process::prepare_run_dir(&cfg, "train")?;
    let run_path = cfg.run_path();
    let metrics = Metrics::new();
    process::serve_metrics(&cfg, &metrics)?;
    let bus = process::open_bus(&cfg, "replay", "replay", &metrics)?;
    let replay = ReplayService::start(&cfg, &bus)?;
    let learner = armada_learner::spawn_pick_place(&cfg, &bus.attach(&cfg, "learner", "learner")?)?;
    let log_path = run_path.join("episodes.jsonl");
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("cannot open {}", log_path.display()))?;
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel::<EpisodeRecord>();
    let mut actors = vec![];
    for i in 0..cfg.train.actors {
        let id = format!("actor-{i}");
        let actor_bus = bus.attach(&cfg, "actor", &id)?;
        let opts = PickPlaceRolloutOptions {
            index: i as u64,
            stop: stop.clone(),
            records: Some(tx.clone()),
            demos: cfg.train.demos,
            demo_every: cfg.train.demo_every,
        };
        let c = cfg.clone();
        actors.push(
            std::thread::Builder::new()
                .name(id)
                .spawn(move || run_pick_place(&c, &actor_bus, opts))
                .context("cannot start an actor thread")?,
        );
    }
    drop(tx);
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
    let mode = match cfg.sim.pick_place.mode {
        PickPlaceMode::Hybrid => "hybrid",
        PickPlaceMode::Pure => "pure",
    };
    eprintln!(
        "training pick-place ({mode}, {} object(s), {} demo episode(s) per actor): {} actor(s), SAC batch {}, run folder {}",
        cfg.sim.pick_place.num_objects,
        cfg.train.demos,
        cfg.train.actors,
        cfg.learner.pick_place.batch_size,
        run_path.display()
    );
    let lm = LearnerMetrics::new(&metrics, Task::PickPlace.as_str());
    let started = Instant::now();
    let target = cfg.train.max_env_steps;
    // On --resume the curves go on from the run's earlier episodes.
    let mut curves = if args.resume && log_path.is_file() {
        Curves::read(&log_path)?
    } else {
        Curves::default()
    };
    let steps_before = curves.steps();
    // The learner's count when this session's first episode ended (a resumed learner
    // starts from its checkpoint's), for this session's update rate.
    let mut updates_before = None;
    loop {
        match rx.recv_timeout(Duration::from_millis(500)) {
            Ok(r) => {
                let line = serde_json::to_string(&r)?;
                writeln!(log, "{line}")?;
                curves.add(&serde_json::from_str(&line)?);
                let (steps, episodes, rate) =
                    (curves.steps(), curves.episodes, curves.success_rate());
                let updates_before = *updates_before.get_or_insert(lm.updates.get());
                if episodes.is_multiple_of(cfg.train.progress_every) {
                    let secs = started.elapsed().as_secs_f64();
                    eprintln!(
                        "{steps}/{target} steps, {episodes} episodes, success {:.1}% over the last {} policy episodes, {} updates ({:.1}/s), critic loss {:.3}, {:.1} steps/s",
                        100.0 * rate,
                        curves.window_len(),
                        lm.updates.get(),
                        lm.updates.get().saturating_sub(updates_before) as f64 / secs,
                        lm.loss.get(),
                        (steps - steps_before) as f64 / secs
                    );
                }
                if target > 0 && steps >= target {
                    stop.store(true, Ordering::Relaxed);
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                if learner.is_finished() {
                    stop.store(true, Ordering::Relaxed);
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if stop.load(Ordering::Relaxed) && actors.iter().all(|a| a.is_finished()) {
            break;
        }
    }
    stop.store(true, Ordering::Relaxed);
    let mut failure = None;
    let mut steps = 0;
    for a in actors {
        match a.join() {
            Ok(Ok(n)) => steps += n,
            Ok(Err(e)) => failure = Some(anyhow::anyhow!("actor failed: {e}")),
            Err(_) => failure = Some(anyhow::anyhow!("an actor thread panicked")),
        }
    }
    let summary = learner.stop();
    replay.shutdown();
    let plots = run_path.join("plots");
    if let Err(e) = curves.draw(&plots) {
        tracing::warn!("learning curves not drawn: {e:#}");
    }
    let (episodes, rate) = (curves.episodes, curves.success_rate());
    eprintln!(
        "done: {steps} environment steps, {episodes} episodes in {:.1} min, success {:.1}% over the last {} policy episodes; curves in {}",
        started.elapsed().as_secs_f64() / 60.0,
        100.0 * rate,
        curves.window_len(),
        plots.display()
    );
    let summary = summary.context("learner failed")?;
    eprintln!(
        "learner: {} updates, weights version {}",
        summary.updates, summary.version
    );
    if interrupted.load(Ordering::Relaxed) {
        eprintln!("interrupted; continue with the same command and --resume");
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
