//! `armada eval --task push-grasp`: the reference test protocol (docs/reference.md
//! §11–12) run by [`armada_actor::eval`]. This file parses the flags, builds the
//! policy (the checkpoint's network, or a baseline), and writes `report.md`,
//! `metrics.json`, `steps.jsonl` and the Q-map pictures.

use super::report::{Evaluated, write_report};
use crate::cli::{CommonArgs, EvalArgs, EvalPolicy};
use anyhow::{Context, bail};
use armada_actor::eval::{
    self, Decision, EvalError, Executed, Greedy, HeuristicPolicy, MaskedGrasp, PushGraspTest,
    RandomAction, RunCounts, TestMetrics, TestPolicy, TestSpec, TestStep, greedy_decision, packed,
};
use armada_actor::policy::FailedActions;
use armada_actor::sim::Heightmap;
use armada_actor::tasks::push_grasp::Scenario;
use armada_core::Task;
use armada_core::config::{Config, NetPreset, PushGraspNetConfig};
use armada_core::wire::{Observation, Primitive, SampledItem, StoredTransition};
use armada_learner::dqn::Dqn;
use armada_nets::{
    ActionMaskParams, Checkpoint, NetworkId, PushGraspNet, checkpoint, default_device,
};
use candle_core::Tensor;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::sync::Arc;

/// Clutter figures quoted in seed 000's comparison table (completion, grasp success,
/// action efficiency), for the report.
const PUBLISHED: &[(&str, &str)] = &[
    ("seed 000, proposed (2024)", "100.0 | – | 87.0 | 91.0 | –"),
    (
        "VPG as quoted by seed 000 (2018, ref. 10)",
        "100.0 | – | 65.4 | 59.7 | –",
    ),
];

pub fn run(cfg: Config, common: &CommonArgs, args: &EvalArgs) -> anyhow::Result<Evaluated> {
    let cfg = test_config(cfg, args);
    let mut policy = build_policy(&cfg, args, args.policy)?;
    if args.scenario.len() > 1 {
        let files = args.scenario.clone();
        let json = evaluate_arrangements(&cfg, common, args, policy.as_mut(), &files, &args.out)?;
        return Ok(Evaluated {
            json,
            summary: args.out.join("report.md").display().to_string(),
        });
    }
    let scenario = match (args.scenario.first(), args.random, args.novel) {
        (Some(path), None, None) => Scenario::load(path, &cfg.sim.push_grasp)?,
        (None, Some(n), None) => Scenario::Random {
            count: n,
            novel: false,
        },
        (None, None, Some(n)) => Scenario::Random {
            count: n,
            novel: true,
        },
        (None, None, None) => Scenario::Random {
            count: cfg.sim.push_grasp.num_objects,
            novel: false,
        },
        _ => bail!("give one of --scenario FILE, --random N, --novel N"),
    };
    let json = evaluate(&cfg, common, args, policy.as_mut(), scenario, &args.out)?;
    let m = &json["metrics"];
    let f = |k: &str| m[k].as_f64().map_or("–".into(), |x| format!("{x:.1}"));
    let summary = format!(
        "completion {}% ({} of {} runs), grasp success {}% (raw, all runs: {}%), action efficiency {}% — {}",
        f("completion"),
        m["completed"],
        m["runs"],
        f("grasp_success"),
        f("raw_grasp_success"),
        f("action_efficiency"),
        args.out.join("report.md").display()
    );
    Ok(Evaluated {
        json: m.clone(),
        summary,
    })
}

/// The configuration of test runs: the clear-workspace test of `--clear-cells`
/// (docs/reference.md §10: 10 cells when testing) and `--no-perturb`.
pub fn test_config(mut cfg: Config, args: &EvalArgs) -> Config {
    cfg.sim.push_grasp.reset_min_cells = args.clear_cells;
    if args.no_perturb {
        cfg.eval.push_grasp.perturb = false;
    }
    cfg
}

/// The network preset a checkpoint was saved with.
fn preset_of(name: &str) -> Option<NetPreset> {
    match NetworkId::parse(Task::PushGrasp, name)? {
        NetworkId::PushGrasp(p) => Some(p),
        NetworkId::PickPlace(_) => None,
    }
}

/// The network of `--checkpoint`: its configuration and weights.
fn load_network(
    cfg: &Config,
    args: &EvalArgs,
) -> anyhow::Result<(PushGraspNetConfig, BTreeMap<String, Tensor>, String)> {
    let dir = args
        .checkpoint
        .as_ref()
        .context("--checkpoint DIR is needed for this policy")?;
    let found =
        Checkpoint::find(dir)?.with_context(|| format!("no checkpoint in {}", dir.display()))?;
    let c = Checkpoint::load(&found)?;
    let mut ncfg = cfg.net.push_grasp.clone();
    ncfg.preset = preset_of(&c.meta.network)
        .with_context(|| format!("{}: unknown network `{}`", found.display(), c.meta.network))?;
    eprintln!(
        "policy: {} network from {} (update {})",
        c.meta.network,
        found.display(),
        c.meta.updates
    );
    Ok((ncfg, c.model, found.display().to_string()))
}

/// The policy `which` as `args` configure it.
pub fn build_policy(
    cfg: &Config,
    args: &EvalArgs,
    which: EvalPolicy,
) -> anyhow::Result<Box<dyn TestPolicy>> {
    let sim = &cfg.sim.push_grasp;
    let rotations = sim.num_rotations as usize;
    let (rows, cols) = sim.heightmap_shape();
    if args.adapt && which != EvalPolicy::Learned {
        bail!("--adapt trains the learned network: use it with --policy learned");
    }
    Ok(match which {
        EvalPolicy::Learned | EvalPolicy::GraspOnly => {
            let (ncfg, model, origin) = load_network(cfg, args)?;
            if args.adapt {
                Box::new(Adapting {
                    cfg: cfg.clone(),
                    net: ncfg,
                    model,
                    origin,
                    dqn: None,
                    failed: args.avoid_repeats.map(FailedActions::new),
                })
            } else {
                let net = PushGraspNet::new(
                    &armada_nets::push_grasp::PushGraspNetSpec::from_config(&ncfg, rotations),
                    rows,
                    cols,
                    cfg.run.seed,
                    &default_device(),
                )?;
                checkpoint::assign(&net.variables(), &model, &origin)?;
                Box::new(Greedy {
                    net,
                    mask: sim.action_mask_params(),
                    grasp_only: which == EvalPolicy::GraspOnly,
                    failed: args.avoid_repeats.map(FailedActions::new),
                })
            }
        }
        EvalPolicy::Heuristic => Box::new(HeuristicPolicy { rotations }),
        EvalPolicy::Random => Box::new(RandomAction { rotations }),
        EvalPolicy::MaskedGrasp => Box::new(MaskedGrasp {
            mask: sim.action_mask_params().unwrap_or(ActionMaskParams {
                grasp_min_height_m: sim.mask_grasp_min_height as f32,
                grasp_inset_cells: 0,
                push_radius_cells: 0,
                rotations,
                fingers: None,
                blocked: armada_core::config::BlockedGrasps::Objects,
                push_edge: None,
                push_contact: None,
                enclosing: true,
                part_grasps: None,
                faces: None,
            }),
        }),
    })
}

/// `--adapt`: the reference's test-time training — one learner update on each
/// executed action, the checkpoint's weights restored (optimizer state empty) at the
/// start of every run (docs/reference.md §11).
struct Adapting {
    cfg: Config,
    net: PushGraspNetConfig,
    model: BTreeMap<String, Tensor>,
    origin: String,
    dqn: Option<Dqn>,
    failed: Option<FailedActions>,
}

impl TestPolicy for Adapting {
    fn name(&self) -> String {
        "learned".into()
    }

    fn begin_run(&mut self) -> Result<(), EvalError> {
        let sim = &self.cfg.sim.push_grasp;
        let policy_error = |e: &dyn std::fmt::Display| EvalError::Policy(e.to_string());
        let d = Dqn::new(
            &self.net,
            &self.cfg.learner.push_grasp,
            sim.action_mask_params(),
            sim.heightmap_shape(),
            sim.num_rotations as usize,
            self.cfg.run.seed,
            &default_device(),
        )
        .map_err(|e| policy_error(&e))?;
        checkpoint::assign(&d.net.variables(), &self.model, &self.origin)
            .map_err(|e| policy_error(&e))?;
        self.dqn = Some(d);
        if let Some(f) = self.failed.as_mut() {
            f.clear();
        }
        Ok(())
    }

    fn decide(&mut self, h: &Heightmap, rng: &mut ChaCha8Rng) -> Result<Decision, EvalError> {
        let dqn = self
            .dqn
            .as_ref()
            .ok_or(EvalError::Policy("no run begun".into()))?;
        let mask = self.cfg.sim.push_grasp.action_mask_params();
        greedy_decision(&dqn.net, h, mask, false, self.failed.as_ref(), rng)
    }

    fn after_step(&mut self, s: &Executed<'_>) -> Result<(), EvalError> {
        if let Some(f) = self.failed.as_mut() {
            f.record(s.choice, s.outcome.change);
        }
        let dqn = self
            .dqn
            .as_mut()
            .ok_or(EvalError::Policy("no run begun".into()))?;
        let item = SampledItem {
            key: 0,
            probability: 1.0,
            weight: 1.0,
            behaviour_version: 0,
            transition: StoredTransition {
                obs: Arc::new(Observation::PushGrasp(packed(s.before))),
                action: s.choice.wire_action(),
                reward: s.outcome.reward,
                next_obs: Arc::new(Observation::PushGrasp(packed(s.after))),
                done: s.outcome.terminal(),
                truncated: s.outcome.truncated(),
                change: s.outcome.change,
                success: s.outcome.grasp_success,
            },
        };
        dqn.update(&[item])
            .map_err(|e| EvalError::Policy(e.to_string()))?;
        Ok(())
    }
}

/// The scenario's name in reports.
fn scenario_name(s: &Scenario) -> String {
    match s {
        Scenario::Random { count, novel } => {
            format!("random {count}{}", if *novel { " novel" } else { "" })
        }
        Scenario::Training { count, .. } => format!("training {count}"),
        Scenario::Fixed { name, .. } => name.clone(),
    }
}

/// "83.3 (25/30, 95% CI 66.4–92.7)".
pub fn with_interval(value: Option<f64>, k: usize, n: usize, ci: Option<[f64; 2]>) -> String {
    match (value, ci) {
        (Some(v), Some([lo, hi])) => format!("{v:.1} ({k}/{n}, {lo:.1}–{hi:.1})"),
        _ => "–".into(),
    }
}

fn f1(v: Option<f64>) -> String {
    v.map_or("–".into(), |x| format!("{x:.1}"))
}

/// One evaluation of `policy` on `scenario` into `out`; returns what `metrics.json`
/// holds.
pub fn evaluate(
    cfg: &Config,
    common: &CommonArgs,
    args: &EvalArgs,
    policy: &mut dyn TestPolicy,
    scenario: Scenario,
    out: &Path,
) -> anyhow::Result<serde_json::Value> {
    let sim = &cfg.sim.push_grasp;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let seed = common.seed.unwrap_or(cfg.run.seed);
    let name = scenario_name(&scenario);
    let spec = TestSpec {
        sim: sim.clone(),
        scenario,
        perturbation: cfg.eval.push_grasp.clone(),
        runs: args.runs,
        max_actions: args.max_actions,
        seed,
    };
    let mut steps = std::fs::File::create(out.join("steps.jsonl"))?;
    let pictures = out.join("steps");
    let policy_name = policy.name();
    let res = sim.heightmap_resolution;
    let mut on_event = |e: TestStep<'_>| -> anyhow::Result<()> {
        let TestStep {
            run,
            counts,
            heightmap: h,
            decision,
            outcome,
        } = e;
        let c = &decision.choice;
        let primitive = if c.primitive == Primitive::Grasp {
            "grasp"
        } else {
            "push"
        };
        if let (Some(maps), false) = (&decision.maps, args.no_pictures) {
            if counts.actions == 1 {
                std::fs::create_dir_all(&pictures)?;
            }
            let png = pictures.join(format!("run{run:03}_step{:03}.png", counts.actions));
            crate::qmap_picture::draw(
                &png,
                &h.colour,
                h.rows,
                h.cols,
                maps,
                &crate::qmap_picture::Decision {
                    choice: c,
                    push_px: sim.push_length / res,
                    jaw_px: sim.gripper_max_opening / res,
                    caption: format!(
                        "run {run}, action {}: {primitive} at ({}, {}), rotation {}, Q {:.3}",
                        counts.actions, c.row, c.col, c.rotation, c.q
                    ),
                },
            )?;
        }
        let line = serde_json::json!({
            "run": run, "action": counts.actions, "primitive": primitive,
            "rotation": c.rotation, "row": c.row, "col": c.col, "q": c.q,
            "grasp_success": outcome.grasp_success, "change": outcome.change,
            "objects_left": outcome.objects_left, "outcome": outcome.note,
            "sim_restarted": outcome.restarted,
            "target": outcome.target,
        });
        writeln!(steps, "{line}")?;
        Ok(())
    };
    let mut on_run = |counts: &RunCounts, all: &[RunCounts]| -> anyhow::Result<()> {
        eprintln!(
            "{policy_name} on {name}: run {}/{}: {} objects, {} actions, {} grasps, {} successful{}",
            all.len(),
            args.runs,
            counts.objects,
            counts.actions,
            counts.grasps,
            counts.successes,
            if counts.completed() {
                " — completed"
            } else if counts.sim_restarted {
                " — simulator unstable, restarted"
            } else {
                ""
            }
        );
        Ok(())
    };
    let runs: Vec<RunCounts> = eval::evaluate(
        &mut PushGraspTest::new(&spec, policy),
        &mut on_event,
        &mut on_run,
        &crate::smoke::expired,
    )?;
    let m = eval::metrics(&runs);
    let perturbed = spec.perturbation.perturb && matches!(spec.scenario, Scenario::Fixed { .. });
    let json = serde_json::json!({
        "task": "push-grasp",
        "policy": policy_name,
        "adapt": args.adapt,
        "avoid_repeats": args.avoid_repeats,
        "scenario": name,
        "perturbed": perturbed,
        "seed": seed,
        "metrics": m,
        "runs": runs,
    });
    write_report(out, &json, &report(&json, &m, args))?;
    Ok(json)
}

/// report.md of one evaluation.
fn report(json: &serde_json::Value, m: &TestMetrics, args: &EvalArgs) -> String {
    let mut md = String::from("# Push-grasp evaluation\n\n");
    md += &format!(
        "Scenario: {}{}; policy: {}{}; {} runs; seed {}. Metrics as docs/reference.md §12 \
         (percent; grasp success and efficiency are means over completed runs); beside \
         them the raw grasp success over every run. Counts and 95% Wilson intervals in \
         brackets.\n\n",
        json["scenario"].as_str().unwrap_or(""),
        if json["perturbed"].as_bool() == Some(true) {
            " (perturbed per run, `eval.push-grasp`)"
        } else {
            ""
        },
        json["policy"].as_str().unwrap_or(""),
        if args.adapt {
            " with test-time training (--adapt)"
        } else {
            ""
        },
        m.runs,
        json["seed"],
    );
    md += "| | completion | raw grasp success | grasp success | action efficiency | grasp-to-push |\n|---|---|---|---|---|---|\n";
    md += &format!(
        "| Armada (this run) | {} | {} | {} | {} | {} |\n",
        with_interval(Some(m.completion), m.completed, m.runs, m.completion_ci95),
        with_interval(
            m.raw_grasp_success,
            m.successes,
            m.grasps,
            m.raw_grasp_success_ci95
        ),
        f1(m.grasp_success),
        f1(m.action_efficiency),
        f1(m.grasp_to_push_ratio)
    );
    for (name, row) in PUBLISHED {
        md += &format!("| {name} | {row} |\n");
    }
    if m.sim_restarts > 0 {
        md += &format!(
            "\n{} of {} runs ended when the simulator went unstable (a block thrown by the \
             solver; docs/reference.md §10 restarts the simulation); they count as they stood.\n",
            m.sim_restarts, m.runs
        );
    }
    md
}

/// Pooled figures over several evaluations: completion and raw grasp success from the
/// summed counts (with intervals), the other figures as means of the evaluations'.
pub fn pooled(all: &[&serde_json::Value]) -> serde_json::Value {
    let sum = |k: &str| all.iter().filter_map(|m| m[k].as_u64()).sum::<u64>() as usize;
    let (runs, completed, grasps, successes) = (
        sum("runs"),
        sum("completed"),
        sum("grasps"),
        sum("successes"),
    );
    let mean = |k: &str| {
        let v: Vec<f64> = all.iter().filter_map(|m| m[k].as_f64()).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    serde_json::json!({
        "runs": runs,
        "completed": completed,
        "completion": (runs > 0).then(|| 100.0 * completed as f64 / runs as f64),
        "completion_ci95": eval::wilson_95(completed, runs),
        "mean_completion": mean("completion"),
        "grasps": grasps,
        "successes": successes,
        "raw_grasp_success": (grasps > 0).then(|| 100.0 * successes as f64 / grasps as f64),
        "raw_grasp_success_ci95": eval::wilson_95(successes, grasps),
        "grasp_success": mean("grasp_success"),
        "action_efficiency": mean("action_efficiency"),
        "grasp_to_push_ratio": mean("grasp_to_push_ratio"),
    })
}

/// A cell "value (k/n, lo–hi)" from pooled or single metrics.
fn cell(m: &serde_json::Value, value: &str, k: &str, n: &str, ci: &str) -> String {
    let ci = m[ci]
        .as_array()
        .and_then(|a| Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?]));
    with_interval(
        m[value].as_f64(),
        m[k].as_u64().unwrap_or(0) as usize,
        m[n].as_u64().unwrap_or(0) as usize,
        ci,
    )
}

/// The completion cell of pooled or single metrics.
pub fn completion_cell(m: &serde_json::Value) -> String {
    cell(m, "completion", "completed", "runs", "completion_ci95")
}

/// The raw grasp success cell of pooled or single metrics.
pub fn raw_grasp_cell(m: &serde_json::Value) -> String {
    cell(
        m,
        "raw_grasp_success",
        "successes",
        "grasps",
        "raw_grasp_success_ci95",
    )
}

/// Several arrangement files: each into `<out>/<file stem>/`, then one table (a row per
/// arrangement and the pooled figures, as seed 000's hard-case table) in
/// `<out>/report.md` and `<out>/metrics.json`. Returns `{"scenarios": {name: metrics},
/// "mean": pooled}`.
pub fn evaluate_arrangements(
    cfg: &Config,
    common: &CommonArgs,
    args: &EvalArgs,
    policy: &mut dyn TestPolicy,
    files: &[std::path::PathBuf],
    out: &Path,
) -> anyhow::Result<serde_json::Value> {
    let mut rows = vec![];
    for path in files {
        let name = path
            .file_stem()
            .and_then(|n| n.to_str())
            .with_context(|| format!("{}: not a file name", path.display()))?
            .to_string();
        let scenario = Scenario::load(path, &cfg.sim.push_grasp)?;
        let json = evaluate(cfg, common, args, policy, scenario, &out.join(&name))?;
        rows.push((name, json["metrics"].clone()));
        if crate::smoke::expired() {
            break;
        }
    }
    let all: Vec<&serde_json::Value> = rows.iter().map(|(_, m)| m).collect();
    let mean = pooled(&all);
    let mut md = format!(
        "# Push-grasp evaluation: {} arrangements\n\nPolicy: {}{}; {} runs each{}. Metrics \
         as docs/reference.md §12 (percent); raw grasp success over every run; counts and \
         95% Wilson intervals in brackets. The last row pools the runs. Each \
         arrangement's report, metrics and steps are in its folder.\n\n\
         | arrangement | completion | raw grasp success | grasp success | action efficiency |\n|---|---|---|---|---|\n",
        rows.len(),
        policy.name(),
        if args.adapt { " with --adapt" } else { "" },
        args.runs,
        if cfg.eval.push_grasp.perturb {
            ", perturbed per run"
        } else {
            ""
        },
    );
    for (name, m) in &rows {
        md += &format!(
            "| [{name}]({name}/report.md) | {} | {} | {} | {} |\n",
            completion_cell(m),
            raw_grasp_cell(m),
            f1(m["grasp_success"].as_f64()),
            f1(m["action_efficiency"].as_f64()),
        );
    }
    md += &format!(
        "| **all runs** | {} | {} | {} (mean) | {} (mean) |\n",
        completion_cell(&mean),
        raw_grasp_cell(&mean),
        f1(mean["grasp_success"].as_f64()),
        f1(mean["action_efficiency"].as_f64()),
    );
    let scenarios: serde_json::Map<String, serde_json::Value> = rows.into_iter().collect();
    let json = serde_json::json!({ "scenarios": scenarios, "mean": mean });
    write_report(out, &json, &md)?;
    Ok(json)
}
