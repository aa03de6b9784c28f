//! `armada train`: replay, learner and N actors in one process on the in-process bus
//! ([`super::in_process`]). One driver for both tasks: it starts the run, hands every
//! actor record to the task's [`RunLog`] (log file, progress line, curves) and ends the
//! run; each task's module only applies its flags, starts its actors and keeps its log.

mod pick_place;
mod push_grasp;
mod run_log;

use super::in_process::InProcessRun;
use crate::cli::{CommonArgs, TrainArgs};
use armada_core::Task;
use run_log::{LearnerProgress, RunLog};
use std::sync::atomic::Ordering;
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

pub fn run(common: &CommonArgs, args: &TrainArgs) -> anyhow::Result<()> {
    let mut cfg = common.load_config()?;
    let task = common.task.unwrap_or(Task::PushGrasp);
    match task {
        Task::PushGrasp => push_grasp::apply_args(&mut cfg, args)?,
        Task::PickPlace => pick_place::apply_args(&mut cfg, args),
    }
    if let Some(n) = args.actors {
        cfg.train.actors = n;
    }
    let mut run = InProcessRun::start(cfg, task, args.resume)?;
    match task {
        Task::PushGrasp => {
            let (rx, log) = push_grasp::start(&mut run, args.resume)?;
            drive(run, rx, log)
        }
        Task::PickPlace => {
            let (rx, log) = pick_place::start(&mut run, args.resume)?;
            drive(run, rx, log)
        }
    }
}

/// Follows the run to its end: records to the log, progress lines, then the curves,
/// the learner's summary and the outcome.
fn drive<L: RunLog>(run: InProcessRun, rx: Receiver<L::Record>, mut log: L) -> anyhow::Result<()> {
    if let Some(line) = log.already_done() {
        run.stop.store(true, Ordering::Relaxed);
        eprintln!("{line}");
    }
    let lm = run.learner_metrics.clone();
    let started = Instant::now();
    let minutes = run.cfg.train.max_minutes;
    let budget = (minutes > 0.0).then(|| Duration::from_secs_f64(minutes * 60.0));
    let mut out_of_time = false;
    let mut updates_before = None;
    let mut session_records = 0u64;
    run.follow(rx, |r| {
        let done = log.record(r)?;
        session_records += 1;
        let before = *updates_before.get_or_insert(lm.updates.get());
        let progress = LearnerProgress {
            updates: lm.updates.get(),
            updates_per_s: lm.updates.get().saturating_sub(before) as f64
                / started.elapsed().as_secs_f64().max(1e-9),
            loss: lm.loss.get(),
            budget_left_s: budget.map(|b| b.as_secs_f64() - started.elapsed().as_secs_f64()),
        };
        if let Some(line) = log.progress(&progress) {
            eprintln!("{line}");
        }
        if !done && !out_of_time && budget.is_some_and(|b| started.elapsed() >= b) {
            out_of_time = true;
            eprintln!("train.max_minutes = {minutes} reached: stopping");
        }
        Ok(done || out_of_time)
    })?;
    let done = run.finish();
    eprintln!(
        "{}",
        log.finish(session_records, started.elapsed().as_secs_f64() / 60.0)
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
    } else if out_of_time {
        eprintln!("out of time; continue with the same command and --resume");
    }
    match done.failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
