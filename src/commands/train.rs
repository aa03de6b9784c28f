//! `armada train`: replay, learner and N actors in one process on the in-process bus —
//! the same roles and code paths as the multi-process run, without a network.

use crate::action_log::ActionLog;
use crate::cli::{CommonArgs, TrainArgs};
use crate::process;
use anyhow::{Context, bail};
use armada_actor::{RolloutOptions, run_push_grasp};
use armada_core::config::BusMode;
use armada_core::{Metrics, Task};
use armada_learner::metrics::LearnerMetrics;
use armada_nets::Checkpoint;
use armada_replay::ReplayService;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub fn run(common: &CommonArgs, args: &TrainArgs) -> anyhow::Result<()> {
    let mut cfg = common.load_config()?;
    match common.task.unwrap_or(Task::PushGrasp) {
        Task::PushGrasp => {}
        Task::PickPlace => return crate::commands::train_pick_place::run(common, args),
    }
    if args.mode.is_some() || args.demos.is_some() || args.max_steps.is_some() {
        bail!("--mode, --demos and --max-steps are pick-place options (add --task pick-place)");
    }
    if let Some(n) = args.actors {
        cfg.train.actors = n;
    }
    if let Some(n) = args.max_actions {
        cfg.train.max_actions = n;
    }
    cfg.bus.mode = BusMode::InProcess;
    cfg.validate()?;
    let has_checkpoint = Checkpoint::find(&cfg.checkpoint_dir())?.is_some();
    if has_checkpoint && !args.resume {
        bail!(
            "{} already holds checkpoints of run `{}`: pass --resume to continue it, or choose another --run-id",
            cfg.checkpoint_dir().display(),
            cfg.run.id
        );
    }
    if !args.resume && cfg.replay_data_dir().exists() {
        // A fresh run starts with an empty replay.
        std::fs::remove_dir_all(cfg.replay_data_dir())
            .with_context(|| format!("cannot clear {}", cfg.replay_data_dir().display()))?;
    }
    process::prepare_run_dir(&cfg, "train")?;
    let run_path = cfg.run_path();
    let metrics = Metrics::new();
    process::serve_metrics(&cfg, &metrics)?;
    let bus = process::open_bus(&cfg, "replay", "replay", &metrics)?;
    let replay = ReplayService::start(&cfg, &bus)?;
    let learner = armada_learner::spawn_push_grasp(&cfg, &bus.attach(&cfg, "learner", "learner")?)?;

    let mut log = ActionLog::open(
        &run_path.join("actions.jsonl"),
        cfg.train.success_window,
        args.resume,
    )?;
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let mut actors = vec![];
    for i in 0..cfg.train.actors {
        let id = format!("actor-{i}");
        let actor_bus = bus.attach(&cfg, "actor", &id)?;
        let opts = RolloutOptions {
            index: i as u64,
            stop: stop.clone(),
            records: Some(tx.clone()),
            start_action: log.resumed_actions / cfg.train.actors as u64,
        };
        let c = cfg.clone();
        actors.push(
            std::thread::Builder::new()
                .name(id.clone())
                .spawn(move || run_push_grasp(&c, &actor_bus, opts))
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
    eprintln!(
        "training push-grasp: {} actor(s), network `{}`, run folder {}",
        cfg.train.actors,
        armada_nets::push_grasp::PushGraspNetSpec::from_config(
            &cfg.net.push_grasp,
            cfg.sim.push_grasp.num_rotations as usize
        )
        .name,
        run_path.display()
    );
    let lm = LearnerMetrics::new(&metrics, Task::PushGrasp.as_str());
    let started = Instant::now();
    let updates0 = lm.updates.get();
    // max_actions counts the whole run, so --resume goes on to the same total.
    let target = cfg.train.max_actions;
    if target > 0 && log.stats.actions >= target {
        stop.store(true, Ordering::Relaxed);
        eprintln!(
            "the run already has {} actions (train.max_actions = {target})",
            log.stats.actions
        );
    }
    let mut session_actions = 0u64;
    loop {
        match rx.recv_timeout(Duration::from_millis(500)) {
            Ok(r) => {
                log.record(&r)?;
                session_actions += 1;
                if log.stats.actions.is_multiple_of(cfg.train.progress_every) {
                    let ups =
                        (lm.updates.get() - updates0) as f64 / started.elapsed().as_secs_f64();
                    eprintln!(
                        "{}",
                        log.progress(target, Some((lm.updates.get(), ups, lm.loss.get())))
                    );
                }
                if target > 0 && log.stats.actions >= target {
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
            // Drain what is left.
            while let Ok(r) = rx.try_recv() {
                log.record(&r)?;
                session_actions += 1;
            }
            break;
        }
    }
    stop.store(true, Ordering::Relaxed);
    let mut failure = None;
    for a in actors {
        match a.join() {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => failure = Some(anyhow::anyhow!("actor failed: {e}")),
            Err(_) => failure = Some(anyhow::anyhow!("an actor thread panicked")),
        }
    }
    let summary = learner.stop();
    replay.shutdown();
    let plot = run_path.join("plots").join("learning_curve.png");
    if let Err(e) = log.plot(&plot, cfg.train.success_window) {
        tracing::warn!("learning curve not drawn: {e:#}");
    }
    let s = &log.stats;
    eprintln!(
        "done: {session_actions} actions this session ({} in the run), grasp success {:.1}% over the last {} grasps, {} episodes ({} cleared); curve {}",
        s.actions,
        100.0 * s.grasp_success(),
        s.grasps_in_window(),
        s.episodes,
        s.clears,
        plot.display()
    );
    let summary = summary.context("learner failed")?;
    eprintln!(
        "learner: {} updates, weights version {}{}",
        summary.updates,
        summary.version,
        summary
            .resumed_from
            .map(|u| format!(", resumed from update {u}"))
            .unwrap_or_default()
    );
    if interrupted.load(Ordering::Relaxed) {
        eprintln!("interrupted; continue with the same command and --resume");
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
