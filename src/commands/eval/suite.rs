//! `armada eval --suite`: the three push-grasp test sets — random clutter, every preset
//! arrangement, novel objects — for the learned policy and the baselines, into one
//! table (`report.md`, `metrics.json`) with each evaluation's own report beside it
//! (`<out>/<policy>/<set>/`).

use super::push_grasp::{
    build_policy, completion_cell, evaluate, evaluate_arrangements, raw_grasp_cell, test_config,
};
use super::report::{Evaluated, write_report};
use crate::cli::{CommonArgs, EvalArgs, EvalPolicy};
use anyhow::{Context, bail};
use armada_actor::tasks::push_grasp::Scenario;
use armada_core::config::Config;
use clap::ValueEnum;

fn policy_name(p: EvalPolicy) -> String {
    p.to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default()
}

/// The arrangement files of the suite: `--scenario` if given, else every `.toml` and
/// `.txt` of `--scenario-dir`, sorted.
fn arrangement_files(args: &EvalArgs) -> anyhow::Result<Vec<std::path::PathBuf>> {
    if !args.scenario.is_empty() {
        return Ok(args.scenario.clone());
    }
    let dir = &args.scenario_dir;
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list --scenario-dir {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("toml" | "txt")))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("no .toml or .txt arrangement in {}", dir.display());
    }
    Ok(files)
}

pub fn run(cfg: Config, common: &CommonArgs, args: &EvalArgs) -> anyhow::Result<Evaluated> {
    let cfg = test_config(cfg, args);
    let files = arrangement_files(args)?;
    let policies = if args.suite_policies.is_empty() {
        let mut p = vec![];
        if args.checkpoint.is_some() {
            p.extend([EvalPolicy::Learned, EvalPolicy::GraspOnly]);
        }
        p.extend([EvalPolicy::Heuristic, EvalPolicy::MaskedGrasp]);
        p
    } else {
        args.suite_policies.clone()
    };
    let random = args.random.unwrap_or(cfg.sim.push_grasp.num_objects);
    let novel = args.novel.unwrap_or(cfg.sim.push_grasp.num_objects);
    let mut rows = serde_json::Map::new();
    for &which in &policies {
        let name = policy_name(which);
        let mut policy = build_policy(&cfg, args, which)?;
        let root = args.out.join(&name);
        let clutter = evaluate(
            &cfg,
            common,
            args,
            policy.as_mut(),
            Scenario::Random {
                count: random,
                novel: false,
            },
            &root.join("random"),
        )?;
        let hard = evaluate_arrangements(
            &cfg,
            common,
            args,
            policy.as_mut(),
            &files,
            &root.join("arrangements"),
        )?;
        let novel_json = evaluate(
            &cfg,
            common,
            args,
            policy.as_mut(),
            Scenario::Random {
                count: novel,
                novel: true,
            },
            &root.join("novel"),
        )?;
        rows.insert(
            name,
            serde_json::json!({
                "random": clutter["metrics"],
                "arrangements": hard["mean"],
                "novel": novel_json["metrics"],
            }),
        );
    }
    let json = serde_json::json!({
        "runs": args.runs,
        "random_objects": random,
        "novel_objects": novel,
        "arrangements": files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
        "perturbed": cfg.eval.push_grasp.perturb,
        "adapt": args.adapt,
        "seed": common.seed.unwrap_or(cfg.run.seed),
        "policies": rows,
    });
    let md = suite_table(&json, args);
    write_report(&args.out, &json, &md)?;
    Ok(Evaluated { json, summary: md })
}

/// The suite's table: a row per policy, per set completion, raw grasp success and
/// action efficiency.
fn suite_table(json: &serde_json::Value, args: &EvalArgs) -> String {
    let f = |v: &serde_json::Value| v.as_f64().map_or("–".into(), |x| format!("{x:.1}"));
    let mut md = format!(
        "# Push-grasp test suite\n\n{} runs per set and arrangement (seed {}){}{}. Per set: \
         completion, raw grasp success (every run) and action efficiency (completed \
         runs), percent; counts and 95% Wilson intervals in brackets. Arrangements pool \
         the runs of all {} files{}.\n\n\
         | policy | random {} blocks: completion | grasp | efficiency | arrangements: completion | grasp | efficiency | novel {} blocks: completion | grasp | efficiency |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
        json["runs"],
        json["seed"],
        if args.adapt {
            ", learned with --adapt"
        } else {
            ""
        },
        if args.avoid_repeats.is_some() {
            ", with --avoid-repeats"
        } else {
            ""
        },
        json["arrangements"].as_array().map_or(0, |a| a.len()),
        if json["perturbed"].as_bool() == Some(true) {
            ", each run perturbed"
        } else {
            ""
        },
        json["random_objects"],
        json["novel_objects"],
    );
    if let Some(rows) = json["policies"].as_object() {
        for (name, sets) in rows {
            md += &format!("| {name} |");
            for set in ["random", "arrangements", "novel"] {
                let m = &sets[set];
                md += &format!(
                    " {} | {} | {} |",
                    completion_cell(m),
                    raw_grasp_cell(m),
                    f(&m["action_efficiency"]),
                );
            }
            md += "\n";
        }
    }
    md
}
