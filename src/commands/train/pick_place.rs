//! Pick-place's side of `armada train --task pick-place`: its flags, its actors and
//! the episode log (`<run>/episodes.jsonl`, progress line, learning curves in
//! `<run>/plots/`).

use super::run_log::{LearnerProgress, RunLog};
use crate::cli::{ModeArg, TrainArgs};
use crate::commands::in_process::InProcessRun;
use crate::episode_log::Curves;
use anyhow::Context;
use armada_actor::{EpisodeRecord, PickPlaceRolloutOptions, run_pick_place};
use armada_core::Config;
use armada_core::config::PickPlaceMode;
use std::io::Write;
use std::path::PathBuf;
use std::sync::mpsc::Receiver;
use std::time::Instant;

pub fn apply_args(cfg: &mut Config, args: &TrainArgs) {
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
}

/// Opens the episode log and starts the actors.
pub fn start(
    run: &mut InProcessRun,
    resume: bool,
) -> anyhow::Result<(Receiver<EpisodeRecord>, PickPlaceLog)> {
    let cfg = run.cfg.clone();
    let run_path = cfg.run_path();
    let log_path = run_path.join("episodes.jsonl");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("cannot open {}", log_path.display()))?;
    let curves = if resume && log_path.is_file() {
        Curves::read(&log_path)?
    } else {
        Curves::default()
    };
    let (tx, rx) = std::sync::mpsc::channel::<EpisodeRecord>();
    let actor_cfg = cfg.clone();
    let actors = cfg.train.actors;
    run.spawn_actors(actors, 0, "actor", move |index, bus, stop| {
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
    Ok((
        rx,
        PickPlaceLog {
            file,
            steps_before: curves.steps(),
            curves,
            target: cfg.train.max_env_steps,
            progress_every: cfg.train.progress_every,
            plots: run_path.join("plots"),
            started: Instant::now(),
        },
    ))
}

pub struct PickPlaceLog {
    file: std::fs::File,
    curves: Curves,
    /// Environment steps of earlier sessions of the run.
    steps_before: u64,
    target: u64,
    progress_every: u64,
    plots: PathBuf,
    started: Instant,
}

impl RunLog for PickPlaceLog {
    type Record = EpisodeRecord;

    fn record(&mut self, r: EpisodeRecord) -> anyhow::Result<bool> {
        let line = serde_json::to_string(&r)?;
        writeln!(self.file, "{line}")?;
        self.curves.add(&serde_json::from_str(&line)?);
        Ok(self.target > 0 && self.curves.steps() >= self.target)
    }

    fn already_done(&self) -> Option<String> {
        None
    }

    fn progress(&self, l: &LearnerProgress) -> Option<String> {
        let c = &self.curves;
        c.episodes.is_multiple_of(self.progress_every).then(|| {
            let secs = self.started.elapsed().as_secs_f64().max(1e-9);
            format!(
                "{}/{} steps, {} episodes, success {:.1}% over the last {} policy episodes, {} updates ({:.1}/s), critic loss {:.3}, {:.1} steps/s",
                c.steps(),
                self.target,
                c.episodes,
                100.0 * c.success_rate(),
                c.window_len(),
                l.updates,
                l.updates_per_s,
                l.loss,
                (c.steps() - self.steps_before) as f64 / secs
            )
        })
    }

    fn finish(&self, _session_episodes: u64, minutes: f64) -> String {
        if let Err(e) = self.curves.draw(&self.plots) {
            tracing::warn!("learning curves not drawn: {e:#}");
        }
        let c = &self.curves;
        format!(
            "done: {} environment steps this session, {} episodes in {minutes:.1} min, success {:.1}% over the last {} policy episodes; curves in {}",
            c.steps() - self.steps_before,
            c.episodes,
            100.0 * c.success_rate(),
            c.window_len(),
            self.plots.display()
        )
    }
}
