//! `armada actor`: one actor as its own process; logs every action to
//! `<run>/actions-<id>.jsonl` and prints progress.

use crate::action_log::ActionLog;
use crate::cli::{ActorArgs, CommonArgs};
use crate::process;
use anyhow::{Context, bail};
use armada_actor::{RolloutOptions, run_push_grasp};
use armada_core::{Metrics, Task};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

pub fn run(common: &CommonArgs, args: &ActorArgs) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    if common.task.unwrap_or(Task::PushGrasp) == Task::PickPlace {
        if args.prior {
            bail!("--prior is a push-grasp option");
        }
        return run_pick_place_actor(&cfg, args);
    }
    let prefix = if args.prior { "prior" } else { "actor" };
    let id = args
        .id
        .clone()
        .unwrap_or_else(|| format!("{prefix}-{}", args.index));
    armada_core::keys::validate_chunk(&id, "actor id").map_err(anyhow::Error::msg)?;
    process::prepare_run_dir(&cfg, &id)?;
    let metrics = Metrics::new();
    process::serve_metrics(&cfg, &metrics)?;
    let bus = process::open_bus(&cfg, "actor", &id, &metrics)?;
    let log_path = cfg.run_path().join(format!("actions-{id}.jsonl"));
    let mut log = ActionLog::open(&log_path, cfg.train.success_window, true)?;
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let opts = RolloutOptions {
        index: args.index,
        stop: stop.clone(),
        records: Some(tx),
        start_action: log.resumed_actions,
        prior: args.prior,
    };
    let c = cfg.clone();
    let worker = std::thread::Builder::new()
        .name(id.clone())
        .spawn(move || run_push_grasp(&c, &bus, opts))
        .context("cannot start the actor thread")?;
    {
        let stop = stop.clone();
        std::thread::spawn(move || {
            if process::wait_for_shutdown().is_ok() {
                stop.store(true, Ordering::Relaxed);
            }
        });
    }
    let mut session = 0u64;
    for r in rx {
        log.record(&r)?;
        session += 1;
        if log.stats.actions.is_multiple_of(cfg.train.progress_every) {
            eprintln!("{id} {}", log.progress(0, None, None));
        }
        if args.max_actions > 0 && session >= args.max_actions {
            stop.store(true, Ordering::Relaxed);
        }
    }
    match worker.join() {
        Ok(r) => {
            r.context("actor failed")?;
        }
        Err(_) => bail!("the actor thread panicked"),
    }
    Ok(())
}

/// `armada actor --task pick-place`: logs every episode to
/// `<run>/episodes-<id>.jsonl` and prints a line per episode.
fn run_pick_place_actor(cfg: &armada_core::Config, args: &ActorArgs) -> anyhow::Result<()> {
    use std::io::Write;
    let id = args
        .id
        .clone()
        .unwrap_or_else(|| format!("actor-{}", args.index));
    armada_core::keys::validate_chunk(&id, "actor id").map_err(anyhow::Error::msg)?;
    process::prepare_run_dir(cfg, &id)?;
    let metrics = Metrics::new();
    process::serve_metrics(cfg, &metrics)?;
    let bus = process::open_bus(cfg, "actor", &id, &metrics)?;
    let log_path = cfg.run_path().join(format!("episodes-{id}.jsonl"));
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("cannot open {}", log_path.display()))?;
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let opts = armada_actor::PickPlaceRolloutOptions {
        index: args.index,
        stop: stop.clone(),
        records: Some(tx),
        demos: cfg.train.demos,
        demo_every: cfg.train.demo_every,
    };
    let c = cfg.clone();
    let worker = std::thread::Builder::new()
        .name(id.clone())
        .spawn(move || armada_actor::run_pick_place(&c, &bus, opts))
        .context("cannot start the actor thread")?;
    {
        let stop = stop.clone();
        std::thread::spawn(move || {
            if process::wait_for_shutdown().is_ok() {
                stop.store(true, Ordering::Relaxed);
            }
        });
    }
    for r in rx {
        writeln!(log, "{}", serde_json::to_string(&r)?)?;
        eprintln!(
            "{id} episode {} ({} steps): return {:.1}, success {}, stage {}",
            r.episode, r.env_steps, r.episode_return, r.success, r.max_stage
        );
        if args.max_actions > 0 && r.env_steps >= args.max_actions {
            stop.store(true, Ordering::Relaxed);
        }
    }
    match worker.join() {
        Ok(r) => {
            r.context("actor failed")?;
        }
        Err(_) => bail!("the actor thread panicked"),
    }
    Ok(())
}
