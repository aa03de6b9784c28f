//! `armada learner`: the learner as its own process. It resumes from the newest
//! checkpoint of the run when there is one, and writes one on Ctrl-C / SIGTERM.

use crate::cli::{CommonArgs, LearnerArgs};
use crate::process;
use anyhow::Context;
use armada_core::{Metrics, Task};
use std::time::{Duration, Instant};

pub fn run(common: &CommonArgs, _args: &LearnerArgs) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    process::prepare_run_dir(&cfg, "learner")?;
    let metrics = Metrics::new();
    process::serve_metrics(&cfg, &metrics)?;
    let bus = process::open_bus(&cfg, "learner", "learner", &metrics)?;
    let task = common.task.unwrap_or(Task::PushGrasp);
    let learner = armada_learner::spawn(&cfg, &bus, task)?;
    let lm = armada_learner::metrics::LearnerMetrics::new(&metrics, task.as_str());
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = process::wait_for_shutdown();
        let _ = tx.send(());
    });
    // A progress line every 10 s: what `deploy/local.sh` follows beside the actors'.
    let (mut last_t, mut last_updates) = (Instant::now(), lm.updates.get());
    while rx.recv_timeout(Duration::from_millis(500)).is_err() {
        if learner.is_finished() {
            break;
        }
        if last_t.elapsed() >= Duration::from_secs(10) {
            let updates = lm.updates.get();
            let per_s = (updates - last_updates) as f64 / last_t.elapsed().as_secs_f64();
            eprintln!(
                "learner [{task}] {updates} updates ({per_s:.2}/s)  loss {:.4}  weights version {}",
                lm.loss.get(),
                lm.version.get()
            );
            (last_t, last_updates) = (Instant::now(), updates);
        }
    }
    let s = learner.stop().context("learner failed")?;
    tracing::info!(
        "learner stopped after {} updates (weights version {})",
        s.updates,
        s.version
    );
    Ok(())
}
