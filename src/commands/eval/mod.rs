//! `armada eval`: one command for both tasks. The task's module parses its flags, builds
//! the policy and runs the test protocol of [`armada_actor::eval`]; every evaluation
//! ends here the same way: `metrics.json` and `report.md` in `--out`, then the metrics
//! as one JSON object on stdout (`--json`) or a summary line.

mod pick_place;
mod push_grasp;
mod suite;

use crate::cli::{CommonArgs, EvalArgs};
use anyhow::Context;
use armada_core::Task;
use std::path::Path;

/// A finished evaluation: the object `--json` prints and the summary printed otherwise.
pub struct Evaluated {
    pub json: serde_json::Value,
    pub summary: String,
}

pub fn run(common: &CommonArgs, args: &EvalArgs) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    let done = match (args.suite, common.task.unwrap_or(Task::PushGrasp)) {
        (true, Task::PushGrasp) => suite::run(cfg, common, args)?,
        (true, Task::PickPlace) => {
            anyhow::bail!("--suite evaluates push-grasp policies (drop --task pick-place)")
        }
        (false, Task::PushGrasp) => push_grasp::run(cfg, common, args)?,
        (false, Task::PickPlace) => pick_place::run(cfg, common, args)?,
    };
    if args.json {
        println!("{}", serde_json::to_string(&done.json)?);
    } else {
        eprintln!("{}", done.summary);
    }
    Ok(())
}

/// Writes one evaluation's `metrics.json` (pretty JSON) and `report.md` into `out`.
pub fn write_report(out: &Path, json: &serde_json::Value, md: &str) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let write = |name: &str, text: &str| {
        std::fs::write(out.join(name), text)
            .with_context(|| format!("cannot write {}", out.join(name).display()))
    };
    write("metrics.json", &serde_json::to_string_pretty(json)?)?;
    write("report.md", md)
}
