//! `armada eval`: one command for both tasks. The task's module parses its flags, builds
//! the policy and runs the test protocol of [`armada_actor::eval`]; every evaluation
//! ends here the same way: `metrics.json` and `report.md` in `--out`, then the metrics
//! as one JSON object on stdout (`--json`) or a summary line.

mod pick_place;
mod push_grasp;
mod report;
mod suite;

use crate::cli::{CommonArgs, EvalArgs};
use armada_core::Task;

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
