//! `armada train`: replay, learner and N actors in one process on the in-process bus
//! ([`super::in_process`]); this file adds push-grasp's actors, action log, progress
//! line and learning curve (pick-place: `train_pick_place.rs`).

use super::in_process::InProcessRun;
use crate::action_log::ActionLog;
use crate::cli::{CommonArgs, TrainArgs};
use anyhow::bail;
use armada_actor::{RolloutOptions, run_push_grasp};
use armada_core::Task;
use std::sync::atomic::Ordering;
use std::time::Instant;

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
    let mut run = InProcessRun::start(cfg, Task::PushGrasp, args.resume)?;
    let cfg = run.cfg.clone();
    let run_path = cfg.run_path();
    let mut log = ActionLog::open(
        &run_path.join("actions.jsonl"),
        cfg.train.success_window,
        args.resume,
    )?;
    let (tx, rx) = std::sync::mpsc::channel();
    let start_action = log.resumed_actions / cfg.train.actors as u64;
    let actor_cfg = cfg.clone();
    run.spawn_actors(move |index, bus, stop| {
        let records = Some(tx.clone());
        run_push_grasp(
            &actor_cfg,
            &bus,
            RolloutOptions {
                index,
                stop,
                records,
                start_action,
            },
        )
    })?;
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
    let lm = run.learner_metrics.clone();
    let started = Instant::now();
    let updates0 = lm.updates.get();
    // max_actions counts the whole run, so --resume goes on to the same total.
    let target = cfg.train.max_actions;
    if target > 0 && log.stats.actions >= target {
        run.stop.store(true, Ordering::Relaxed);
        eprintln!(
            "the run already has {} actions (train.max_actions = {target})",
            log.stats.actions
        );
    }
    let mut session_actions = 0u64;
    run.follow(rx, |r| {
        log.record(&r)?;
        session_actions += 1;
        if log.stats.actions.is_multiple_of(cfg.train.progress_every) {
            let ups = (lm.updates.get() - updates0) as f64 / started.elapsed().as_secs_f64();
            eprintln!(
                "{}",
                log.progress(target, Some((lm.updates.get(), ups, lm.loss.get())))
            );
        }
        Ok(target > 0 && log.stats.actions >= target)
    })?;
    let done = run.finish();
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
    let summary = done.learner?;
    eprintln!(
        "learner: {} updates, weights version {}{}",
        summary.updates,
        summary.version,
        summary
            .resumed_from
            .map(|u| format!(", resumed from update {u}"))
            .unwrap_or_default()
    );
    if done.interrupted {
        eprintln!("interrupted; continue with the same command and --resume");
    }
    match done.failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
