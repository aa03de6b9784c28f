//! Push-grasp's side of `armada train`: its flags, its actors and the per-action log
//! (`<run>/actions.jsonl`, progress line, learning curve).

use super::run_log::{LearnerProgress, RunLog};
use crate::action_log::ActionLog;
use crate::cli::TrainArgs;
use crate::commands::in_process::InProcessRun;
use anyhow::bail;
use armada_actor::{ActionRecord, RolloutOptions, run_push_grasp};
use armada_core::Config;
use std::path::PathBuf;
use std::sync::mpsc::Receiver;

pub fn apply_args(cfg: &mut Config, args: &TrainArgs) -> anyhow::Result<()> {
    if args.mode.is_some() || args.demos.is_some() || args.max_steps.is_some() {
        bail!("--mode, --demos and --max-steps are pick-place options (add --task pick-place)");
    }
    if let Some(n) = args.max_actions {
        cfg.train.max_actions = n;
    }
    Ok(())
}

/// Opens the action log and starts the actors.
pub fn start(
    run: &mut InProcessRun,
    resume: bool,
) -> anyhow::Result<(Receiver<ActionRecord>, PushGraspLog)> {
    let cfg = run.cfg.clone();
    let run_path = cfg.run_path();
    let log = ActionLog::open(
        &run_path.join("actions.jsonl"),
        cfg.train.success_window,
        resume,
    )?;
    let (tx, rx) = std::sync::mpsc::channel();
    // ε continues from the network actors' own actions.
    let network_actions = log.resumed_actions - log.resumed_prior_actions;
    let start_action = network_actions / cfg.train.actors as u64;
    let (actors, priors) = (cfg.train.actors, cfg.train.prior_actors);
    for (count, first_index, prefix, prior) in [
        (actors, 0, "actor", false),
        (priors, actors as u64, "prior", true),
    ] {
        let (actor_cfg, tx) = (cfg.clone(), tx.clone());
        run.spawn_actors(count, first_index, prefix, move |index, bus, stop| {
            run_push_grasp(
                &actor_cfg,
                &bus,
                RolloutOptions {
                    index,
                    stop,
                    records: Some(tx.clone()),
                    start_action: if prior { 0 } else { start_action },
                    prior,
                },
            )
        })?;
    }
    drop(tx);
    let priors = if priors > 0 {
        format!(" and {priors} prior actor(s) (no network)")
    } else {
        String::new()
    };
    eprintln!(
        "training push-grasp: {actors} actor(s){priors}, network `{}`, run folder {}",
        armada_nets::push_grasp::PushGraspNetSpec::from_config(
            &cfg.net.push_grasp,
            cfg.sim.push_grasp.num_rotations as usize
        )
        .name,
        run_path.display()
    );
    Ok((
        rx,
        PushGraspLog {
            log,
            // max_actions counts the whole run, so --resume goes on to the same total.
            target: cfg.train.max_actions,
            progress_every: cfg.train.progress_every,
            window: cfg.train.success_window,
            plot: run_path.join("plots").join("learning_curve.png"),
        },
    ))
}

pub struct PushGraspLog {
    log: ActionLog,
    target: u64,
    progress_every: u64,
    window: usize,
    plot: PathBuf,
}

impl RunLog for PushGraspLog {
    type Record = ActionRecord;

    fn record(&mut self, r: ActionRecord) -> anyhow::Result<bool> {
        self.log.record(&r)?;
        Ok(self.target > 0 && self.log.stats.actions >= self.target)
    }

    fn already_done(&self) -> Option<String> {
        let actions = self.log.stats.actions;
        (self.target > 0 && actions >= self.target).then(|| {
            format!(
                "the run already has {actions} actions (train.max_actions = {})",
                self.target
            )
        })
    }

    fn progress(&self, l: &LearnerProgress) -> Option<String> {
        self.log
            .stats
            .actions
            .is_multiple_of(self.progress_every)
            .then(|| {
                self.log.progress(
                    self.target,
                    l.budget_left_s,
                    Some((l.updates, l.updates_per_s, l.loss)),
                )
            })
    }

    fn finish(&self, session_records: u64, minutes: f64) -> String {
        if let Err(e) = self.log.plot(&self.plot, self.window) {
            tracing::warn!("learning curve not drawn: {e:#}");
        }
        let s = &self.log.stats;
        format!(
            "done: {session_records} actions this session ({} in the run) in {minutes:.1} min, grasp success {:.1}% over the last {} grasps, {} episodes ({} cleared); curve {}",
            s.actions,
            100.0 * s.grasp_success(),
            s.grasps_in_window(),
            s.episodes,
            s.clears,
            self.plot.display()
        )
    }
}
