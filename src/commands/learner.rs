//! `armada learner`: the learner as its own process. It resumes from the newest
//! checkpoint of the run when there is one, and writes one on Ctrl-C / SIGTERM.

use crate::cli::{CommonArgs, LearnerArgs};
use crate::process;
use anyhow::Context;
use armada_common::{Metrics, Task};

pub fn run(common: &CommonArgs, _args: &LearnerArgs) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    process::prepare_run_dir(&cfg, "learner")?;
    let metrics = Metrics::new();
    process::serve_metrics(&cfg, &metrics)?;
    let bus = process::open_bus(&cfg, "learner", "learner", &metrics)?;
    let learner = match common.task.unwrap_or(Task::PushGrasp) {
        Task::PushGrasp => armada_learner::spawn_push_grasp(&cfg, &bus)?,
        Task::PickPlace => armada_learner::spawn_pick_place(&cfg, &bus)?,
    };
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = process::wait_for_shutdown();
        let _ = tx.send(());
    });
    while rx
        .recv_timeout(std::time::Duration::from_millis(500))
        .is_err()
    {
        if learner.is_finished() {
            break;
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
