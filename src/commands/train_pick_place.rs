//! `armada train --task pick-place`: replay, SAC learner and N actors in one process on
//! the in-process bus — the same roles and code paths as the multi-process run.
//! Episodes go to `<run>/episodes.jsonl`; the learning curves to `<run>/plots/`.

use super::in_process::InProcessRun;
use crate::cli::{CommonArgs, ModeArg, TrainArgs};
use crate::episode_log::Curves;
use anyhow::Context;
use armada_actor::{EpisodeRecord, PickPlaceRolloutOptions, run_pick_place};
use armada_core::Task;
use armada_core::config::PickPlaceMode;
use std::io::Write;
use std::time::Instant;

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
    let mut run = InProcessRun::start(cfg, Task::PickPlace, args.resume)?;
    let cfg = run.cfg.clone();
    let run_path = cfg.run_path();
    let log_path = run_path.join("episodes.jsonl");
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("cannot open {}", log_path.display()))?;
    let (tx, rx) = std::sync::mpsc::channel::<EpisodeRecord>();
    let actor_cfg = cfg.clone();
    run.spawn_actors(move |index, bus, stop| {
        run_pick_place(
            &actor_cfg,
            &bus,
            PickPlaceRolloutOptions {
                index,
                stop,
                records: Some(tx.clone()),
                demos: actor_cfg.train.demos,
                demo_every: actor_cfg.train.demo_every,
            },
        )
    })?;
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
    let lm = run.learner_metrics.clone();
    let started = Instant::now();
    let target = cfg.train.max_env_steps;
    let mut curves = if args.resume && log_path.is_file() {
        Curves::read(&log_path)?
    } else {
        Curves::default()
    };
    let steps_before = curves.steps();
    let mut updates_before = None;
    run.follow(rx, |r| {
        let line = serde_json::to_string(&r)?;
        writeln!(log, "{line}")?;
        curves.add(&serde_json::from_str(&line)?);
        let (steps, episodes, rate) = (curves.steps(), curves.episodes, curves.success_rate());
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
        Ok(target > 0 && steps >= target)
    })?;
    let done = run.finish();
    let plots = run_path.join("plots");
    if let Err(e) = curves.draw(&plots) {
        tracing::warn!("learning curves not drawn: {e:#}");
    }
    let (episodes, rate) = (curves.episodes, curves.success_rate());
    eprintln!(
        "done: {} environment steps, {episodes} episodes in {:.1} min, success {:.1}% over the last {} policy episodes; curves in {}",
        done.steps,
        started.elapsed().as_secs_f64() / 60.0,
        100.0 * rate,
        curves.window_len(),
        plots.display()
    );
    let summary = done.learner?;
    eprintln!(
        "learner: {} updates, weights version {}",
        summary.updates, summary.version
    );
    if done.interrupted {
        eprintln!("interrupted; continue with the same command and --resume");
    }
    match done.failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
