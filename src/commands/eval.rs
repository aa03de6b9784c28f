//! `armada eval --task push-grasp`: the reference test protocol (docs/reference.md §11–12).
//! ε = 0; a run ends when the workspace is clear (fewer than 10 occupied cells) or after
//! more than 10 consecutive actions without change, or at `--max-actions`; the metrics
//! are `evaluate.py`'s. Policies: the learned network (`--checkpoint`), `heuristic`
//! (docs/reference.md §8's depth heuristics), `grasp-only` (the learned grasp map only) and
//! `random`.

use crate::cli::{CommonArgs, EvalArgs, EvalPolicy};
use crate::eval_metrics::{RunCounts, metrics};
use anyhow::{Context, bail};
use armada_actor::policy::{Choice, FailedActions, Heuristic, QGreedy};
use armada_actor::tasks::push_grasp::{PushGraspEnv, Scenario};
use armada_common::Task;
use armada_common::config::Config;
use armada_common::nets::{
    ActionMask, ActionMaskParams, Checkpoint, PushGraspNet, checkpoint, default_device,
};
use armada_common::wire::{HeightmapObs, Observation, Primitive, SampledItem, StoredTransition};
use armada_learner::dqn::Dqn;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::sync::Arc;

/// Clutter figures quoted in seed 000's comparison table (completion, grasp success,
/// action efficiency), for the report.
const PUBLISHED: &[(&str, &str)] = &[
    ("seed 000, proposed (2024)", "100.0 | 87.0 | 91.0 | –"),
    (
        "VPG as quoted by seed 000 (2018, ref. 10)",
        "100.0 | 65.4 | 59.7 | –",
    ),
];

pub fn run(common: &CommonArgs, args: &EvalArgs) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    if common.task.unwrap_or(Task::PushGrasp) == Task::PickPlace {
        return super::eval_pick_place::run(cfg, common, args);
    }
    if args.scenario.len() > 1 {
        return run_scenarios(cfg, common, args);
    }
    push_grasp(
        cfg,
        common,
        args,
        args.scenario.first().map(|p| p.as_path()),
        &args.out,
        args.json,
    )
    .map(|_| ())
}

/// Several `--scenario` files: each into `<out>/<file stem>/`, then one table (a row per
/// arrangement and their mean, as seed 000's hard-case table) in `<out>/report.md` and
/// `<out>/metrics.json`; `--json` prints `{"scenarios": {name: metrics}, "mean": …}`.
fn run_scenarios(cfg: Config, common: &CommonArgs, args: &EvalArgs) -> anyhow::Result<()> {
    let mut rows = vec![];
    for path in &args.scenario {
        let name = path
            .file_stem()
            .and_then(|n| n.to_str())
            .with_context(|| format!("{}: not a file name", path.display()))?
            .to_string();
        let out = args.out.join(&name);
        let json = push_grasp(cfg.clone(), common, args, Some(path), &out, false)?;
        rows.push((name, json["metrics"].clone()));
    }
    let keys = [
        "completion",
        "grasp_success",
        "action_efficiency",
        "grasp_to_push_ratio",
    ];
    let mean: serde_json::Map<String, serde_json::Value> = keys
        .iter()
        .map(|k| {
            let v: Vec<f64> = rows.iter().filter_map(|(_, m)| m[*k].as_f64()).collect();
            let m = (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
            (k.to_string(), serde_json::json!(m))
        })
        .collect();
    let f = |v: &serde_json::Value| v.as_f64().map_or("–".into(), |x| format!("{x:.1}"));
    let mut md = format!(
        "# Push-grasp evaluation: {} arrangements\n\nPolicy: {}{}; {} runs each. Metrics as docs/reference.md §12 (percent; means over completed runs). Each arrangement's report, metrics and steps are in its folder.\n\n| arrangement | completion | grasp success | action efficiency | grasp-to-push |\n|---|---|---|---|---|\n",
        rows.len(),
        format!("{:?}", args.policy).to_lowercase(),
        if args.adapt { " with --adapt" } else { "" },
        args.runs
    );
    for (name, m) in &rows {
        md += &format!(
            "| [{name}]({name}/report.md) | {} | {} | {} | {} |\n",
            f(&m["completion"]),
            f(&m["grasp_success"]),
            f(&m["action_efficiency"]),
            f(&m["grasp_to_push_ratio"])
        );
    }
    let mean = serde_json::Value::Object(mean);
    md += &format!(
        "| **mean** | {} | {} | {} | {} |\n",
        f(&mean["completion"]),
        f(&mean["grasp_success"]),
        f(&mean["action_efficiency"]),
        f(&mean["grasp_to_push_ratio"])
    );
    let scenarios: serde_json::Map<String, serde_json::Value> = rows.into_iter().collect();
    let json = serde_json::json!({ "scenarios": scenarios, "mean": mean });
    std::fs::write(
        args.out.join("metrics.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    std::fs::write(args.out.join("report.md"), md)?;
    if args.json {
        println!("{}", serde_json::to_string(&json)?);
    } else {
        eprintln!("{}", args.out.join("report.md").display());
    }
    Ok(())
}

/// One push-grasp evaluation into `out`; returns what `metrics.json` holds.
fn push_grasp(
    mut cfg: Config,
    common: &CommonArgs,
    args: &EvalArgs,
    scenario_file: Option<&std::path::Path>,
    out: &std::path::Path,
    print_json: bool,
) -> anyhow::Result<serde_json::Value> {
    // docs/reference.md §10: the empty-workspace test uses 10 cells when testing.
    cfg.sim.push_grasp.reset_min_cells = args.clear_cells;
    let sim = cfg.sim.push_grasp.clone();
    let (rows, cols) = sim.heightmap_shape();
    let rotations = sim.num_rotations as usize;
    let scenario = match (scenario_file, args.random, args.novel) {
        (Some(path), None, None) => Scenario::load(path, &sim)?,
        (None, Some(n), None) => Scenario::Random {
            count: n,
            novel: false,
        },
        (None, None, Some(n)) => Scenario::Random {
            count: n,
            novel: true,
        },
        (None, None, None) => Scenario::Random {
            count: sim.num_objects,
            novel: false,
        },
        _ => bail!("give one of --scenario FILE, --random N, --novel N"),
    };
    if args.adapt && args.policy != EvalPolicy::Learned {
        bail!("--adapt trains the learned network: use it with --policy learned");
    }
    // The checkpoint's weights, for --adapt to restore at every run.
    let mut adapt_from = None;
    let net = match args.policy {
        EvalPolicy::Learned | EvalPolicy::GraspOnly => {
            let dir = args
                .checkpoint
                .as_ref()
                .context("--checkpoint DIR is needed for this policy")?;
            let found = Checkpoint::find(dir)?
                .with_context(|| format!("no checkpoint in {}", dir.display()))?;
            let c = Checkpoint::load(&found)?;
            let mut ncfg = cfg.net.push_grasp.clone();
            ncfg.preset = match c.meta.network.as_str() {
                "reference" => armada_common::config::NetPreset::Reference,
                "compact" => armada_common::config::NetPreset::Compact,
                "tiny" => armada_common::config::NetPreset::Tiny,
                other => bail!("{}: unknown network `{other}`", found.display()),
            };
            let net = PushGraspNet::new(
                &ncfg.spec(rotations),
                rows,
                cols,
                cfg.run.seed,
                &default_device(),
            )?;
            checkpoint::assign(&net.variables(), &c.model, &found.display().to_string())?;
            adapt_from = Some((ncfg.clone(), c.model.clone(), found.display().to_string()));
            eprintln!(
                "policy: {} network from {} (update {})",
                c.meta.network,
                found.display(),
                c.meta.updates
            );
            Some(net)
        }
        _ => None,
    };
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let seed = common.seed.unwrap_or(cfg.run.seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xe7a1);
    let heuristic = Heuristic::default();
    let mut runs = vec![];
    let mut steps = std::fs::File::create(out.join("steps.jsonl"))?;
    let pictures = out.join("steps");
    if net.is_some() && !args.no_pictures {
        std::fs::create_dir_all(&pictures)?;
    }
    for run in 0..args.runs {
        if run > 0 && crate::smoke::expired() {
            break;
        }
        let mut env = PushGraspEnv::new(&sim, scenario.clone(), seed.wrapping_add(run as u64))?;
        let objects = env.scene().objects.len();
        // --adapt: a fresh learner (weights from the checkpoint, optimizer state empty)
        // for every run, as the reference restores its weights before each test run.
        let mut dqn = match (&adapt_from, args.adapt) {
            (Some((ncfg, model, origin)), true) => {
                let d = Dqn::new(
                    ncfg,
                    &cfg.learner.push_grasp,
                    sim.action_mask_params(),
                    (rows, cols),
                    rotations,
                    cfg.run.seed,
                    &default_device(),
                )?;
                checkpoint::assign(&d.net.variables(), model, origin)?;
                Some(d)
            }
            _ => None,
        };
        let mut counts = RunCounts {
            objects,
            ..Default::default()
        };
        let mut failed = args.avoid_repeats.map(FailedActions::new);
        loop {
            let h = env.observe();
            let o = HeightmapObs::pack(h.rows as u16, h.cols as u16, &h.colour, &h.height, false);
            let acting = dqn.as_ref().map(|d| &d.net).or(net.as_ref());
            let choice: Choice = match (&args.policy, acting) {
                (EvalPolicy::Learned, Some(net)) | (EvalPolicy::GraspOnly, Some(net)) => {
                    let depth = o.depth_m().map_err(anyhow::Error::msg)?;
                    let input = net.prepare(&o.colour().map_err(anyhow::Error::msg)?, &depth);
                    let mut maps = net.q_maps(&input)?;
                    if args.policy == EvalPolicy::GraspOnly {
                        maps.push.iter_mut().for_each(|v| *v = f32::NEG_INFINITY);
                    }
                    if let Some(f) = &failed {
                        f.suppress(&mut maps);
                    }
                    let mask = sim
                        .action_mask_params()
                        .map(|p| ActionMask::new(&depth, h.rows, h.cols, &p));
                    let c = QGreedy::choose(&maps, mask.as_ref(), 0.0, &mut rng);
                    if !args.no_pictures {
                        let png =
                            pictures.join(format!("run{run:03}_step{:03}.png", counts.actions + 1));
                        let res = sim.heightmap_resolution;
                        crate::qmap_picture::draw(
                            &png,
                            &h.colour,
                            h.rows,
                            h.cols,
                            &maps,
                            &crate::qmap_picture::Decision {
                                choice: &c,
                                push_px: sim.push_length / res,
                                jaw_px: sim.gripper_max_opening / res,
                                caption: format!(
                                    "run {run}, action {}: {} at ({}, {}), rotation {}, Q {:.3}",
                                    counts.actions + 1,
                                    if c.primitive == Primitive::Push {
                                        "push"
                                    } else {
                                        "grasp"
                                    },
                                    c.row,
                                    c.col,
                                    c.rotation,
                                    c.q
                                ),
                            },
                        )?;
                    }
                    c
                }
                (EvalPolicy::Heuristic, _) => heuristic
                    .choose(Primitive::Grasp, &h.height, h.rows, h.cols, rotations)
                    .or_else(|| {
                        heuristic.choose(Primitive::Push, &h.height, h.rows, h.cols, rotations)
                    })
                    .unwrap_or(Choice {
                        primitive: Primitive::Push,
                        rotation: 0,
                        row: rows / 2,
                        col: cols / 2,
                        q: 0.0,
                        explored: false,
                    }),
                (EvalPolicy::Random, _) => Choice {
                    primitive: if rng.random::<bool>() {
                        Primitive::Push
                    } else {
                        Primitive::Grasp
                    },
                    rotation: rng.random_range(0..rotations),
                    row: rng.random_range(0..rows),
                    col: rng.random_range(0..cols),
                    q: 0.0,
                    explored: true,
                },
                (EvalPolicy::MaskedGrasp, _) => {
                    let p = sim.action_mask_params().unwrap_or(ActionMaskParams {
                        grasp_min_height_m: sim.mask_grasp_min_height as f32,
                        grasp_inset_cells: 0,
                        push_radius_cells: 0,
                        rotations,
                        fingers: None,
                    });
                    let mask = ActionMask::new(&h.height, h.rows, h.cols, &p);
                    let allowed: Vec<(usize, usize, usize)> = (0..rotations)
                        .flat_map(|k| {
                            (0..h.rows).flat_map(move |r| (0..h.cols).map(move |c| (k, r, c)))
                        })
                        .filter(|&(k, r, c)| mask.allows(true, k, r, c))
                        .collect();
                    let (rotation, row, col) = allowed[rng.random_range(0..allowed.len())];
                    Choice {
                        primitive: Primitive::Grasp,
                        rotation,
                        row,
                        col,
                        q: 0.0,
                        explored: true,
                    }
                }
                _ => unreachable!("learned policies have a network"),
            };
            let out = env.step(&choice.action())?;
            counts.actions += 1;
            if let Some(f) = failed.as_mut() {
                f.record(&choice, out.change);
            }
            if let Some(d) = dqn.as_mut() {
                let n = env.observe();
                let next =
                    HeightmapObs::pack(n.rows as u16, n.cols as u16, &n.colour, &n.height, false);
                let cleared = out.objects_left == 0;
                let item = SampledItem {
                    key: 0,
                    probability: 1.0,
                    weight: 1.0,
                    behaviour_version: 0,
                    transition: StoredTransition {
                        obs: Arc::new(Observation::PushGrasp(o.clone())),
                        action: choice.wire_action(),
                        reward: out.reward,
                        next_obs: Arc::new(Observation::PushGrasp(next)),
                        done: out.needs_reset && cleared,
                        truncated: out.needs_reset && !cleared,
                        change: out.change,
                        success: out.grasp_success,
                    },
                };
                d.update(&[item])?;
            }
            if choice.primitive == Primitive::Grasp {
                counts.grasps += 1;
                counts.successes += out.grasp_success as usize;
            }
            let line = serde_json::json!({
                "run": run, "action": counts.actions,
                "primitive": if choice.primitive == Primitive::Grasp { "grasp" } else { "push" },
                "rotation": choice.rotation, "row": choice.row, "col": choice.col, "q": choice.q,
                "grasp_success": out.grasp_success, "change": out.change, "objects_left": out.objects_left,
                "outcome": out.note, "sim_restarted": out.restarted,
            });
            writeln!(steps, "{line}")?;
            if out.restarted {
                // The scene was rebuilt from scratch: what follows is not this run.
                counts.sim_restarted = true;
                break;
            }
            if out.needs_reset || counts.actions >= args.max_actions || crate::smoke::expired() {
                break;
            }
        }
        eprintln!(
            "run {}/{}: {} objects, {} actions, {} grasps, {} successful{}",
            run + 1,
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
        runs.push(counts);
    }
    let m = metrics(&runs);
    let json = serde_json::json!({
        "task": "push-grasp",
        "policy": format!("{:?}", args.policy).to_lowercase(),
        "adapt": args.adapt,
        "avoid_repeats": args.avoid_repeats,
        "scenario": match &scenario { Scenario::Random { count, novel } => format!("random {count}{}", if *novel { " novel" } else { "" }), Scenario::Fixed { name, .. } => name.clone() },
        "seed": seed,
        "metrics": m,
        "runs": runs,
    });
    std::fs::write(
        out.join("metrics.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    let f = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.1}"));
    let mut md = String::from("# Push-grasp evaluation\n\n");
    md += &format!(
        "Scenario: {}; policy: {}{}; {} runs; seed {seed}. Metrics as docs/reference.md §12 (percent; means over completed runs).\n\n",
        json["scenario"].as_str().unwrap_or(""),
        json["policy"].as_str().unwrap_or(""),
        if args.adapt {
            " with test-time training (--adapt)"
        } else {
            ""
        },
        m.runs
    );
    md += "| | completion | grasp success | action efficiency | grasp-to-push |\n|---|---|---|---|---|\n";
    md += &format!(
        "| Armada (this run) | {:.1} | {} | {} | {} |\n",
        m.completion,
        f(m.grasp_success),
        f(m.action_efficiency),
        f(m.grasp_to_push_ratio)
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
    std::fs::write(out.join("report.md"), md)?;
    if print_json {
        println!("{}", serde_json::to_string(&json["metrics"])?);
    } else {
        eprintln!(
            "completion {:.1}%, grasp success {}%, action efficiency {}%, grasp-to-push {}% — {}",
            m.completion,
            f(m.grasp_success),
            f(m.action_efficiency),
            f(m.grasp_to_push_ratio),
            out.join("report.md").display()
        );
    }
    Ok(json)
}
