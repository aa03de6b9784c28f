//! Replays the logged runs of one push-grasp arrangement and prints, for each action,
//! whether the action mask was push-only before it (debugging aid for action
//! efficiency): `cargo run --release -p armada-actor --example pg_mask_census --
//! SCENARIO STEPS_JSONL RUNS [SEED]`. STEPS_JSONL is the `steps.jsonl` of
//! `armada eval --seed SEED --scenario SCENARIO --runs N` (SEED 11 when left out), run
//! with the default `eval.push-grasp` perturbation and mask. SCENARIO `random:N` or
//! `novel:N` stands for `--random N` or `--novel N`. Each action prints as
//! `[P]` (the mask was push-only) or `(N)` (its N grasp regions,
//! [`ActionMask::grasp_regions`]), `p` or `g` and its rotation, then `c` (the scene
//! changed) or `-`, and `S` for a successful grasp; `!` marks an action whose replayed
//! change differs from the logged one.
//!
//! `SET="key=value ..."` replays with those `--set` overrides; `ALT="key=value ..."`
//! also asks a second action mask, built with those overrides, about every logged
//! action, marks the ones it would forbid with `x` and counts the pushes it forbids
//! among those that changed the scene and those that did not.
//!
//! `MOVED=1` also prints how far each block moved in every action. `SWEEP=RUN:ROW:COL[:STEP]`
//! instead pushes from that cell at every rotation, each on a fresh copy of run RUN's
//! scene after its first STEP logged actions (0 when left out), and prints the blocks'
//! moves, the objects left and the heights around the cell; `DUMP=FILE` also writes
//! that heightmap as little-endian f32, row by row.
use armada_actor::eval::{perturbed, test_sim};
use armada_actor::tasks::push_grasp::{PgAction, PushGraspEnv, Scenario};
use armada_core::config::{Config, PushGraspSimConfig};
use armada_core::wire::Primitive;
use armada_nets::ActionMask;
use std::path::Path;

type Error = Box<dyn std::error::Error>;

/// Every block's position, metres.
fn positions(env: &PushGraspEnv) -> Vec<(u32, [f32; 3])> {
    let scene = env.scene();
    scene
        .objects
        .iter()
        .filter_map(|o| scene.pose(o.id).map(|p| (o.id, p.translation.to_array())))
        .collect()
}

/// How far each block moved between `before` and `after`, millimetres ("gone" for a
/// block no longer in the scene: grasped, or out of the workspace).
fn moves(before: &[(u32, [f32; 3])], after: &[(u32, [f32; 3])]) -> String {
    let mm: Vec<String> = before
        .iter()
        .map(|(id, b)| match after.iter().find(|(a_id, _)| a_id == id) {
            Some((_, a)) => {
                let d = (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f32>().sqrt();
                format!("{:.1}", d * 1000.0)
            }
            None => "gone".to_string(),
        })
        .collect();
    format!("[{}] mm", mm.join(", "))
}

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: pg_mask_census SCENARIO STEPS_JSONL RUNS [SEED]".into());
    }
    let overrides = |var: &str| -> Result<Option<Config>, Error> {
        let Ok(sets) = std::env::var(var) else {
            return Ok(None);
        };
        let sets: Vec<String> = sets.split_whitespace().map(String::from).collect();
        Ok(Some(Config::default().with_overrides(&sets)?))
    };
    let cfg = overrides("SET")?.unwrap_or_default();
    let base = PushGraspSimConfig {
        reset_min_cells: 10,
        ..cfg.sim.push_grasp.clone()
    };
    let eval = cfg.eval.push_grasp.clone();
    let scenario = match args[0].split_once(':') {
        Some((set @ ("random" | "novel"), count)) => Scenario::Random {
            count: count.parse()?,
            novel: set == "novel",
        },
        _ => Scenario::load(Path::new(&args[0]), &base)?,
    };
    let sim = test_sim(&base, &eval, &scenario);
    let params = sim
        .action_mask_params()
        .ok_or("the default config has the action mask off")?;
    let alt = match overrides("ALT")? {
        Some(c) => Some(
            test_sim(&c.sim.push_grasp, &eval, &scenario)
                .action_mask_params()
                .ok_or("ALT turns the action mask off")?,
        ),
        None => None,
    };
    let mut alt_counts = [[0usize; 2]; 2];
    let runs: u64 = args[2].parse()?;
    let seed: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(11);
    let scene_of = |run: u64| -> Result<PushGraspEnv, Error> {
        let s = seed + run;
        Ok(PushGraspEnv::new(
            &sim,
            perturbed(&scenario, &eval, &sim, s),
            s,
        )?)
    };
    let log = std::fs::read_to_string(&args[1])?
        .lines()
        .map(serde_json::from_str)
        .collect::<Result<Vec<serde_json::Value>, _>>()?;
    let field = |v: &serde_json::Value, k: &str| v[k].as_u64().ok_or(format!("no {k} in a step"));
    let logged = |v: &serde_json::Value| -> Result<PgAction, Error> {
        Ok(PgAction {
            primitive: if v["primitive"] == "grasp" {
                Primitive::Grasp
            } else {
                Primitive::Push
            },
            rotation: field(v, "rotation")? as u32,
            row: field(v, "row")? as usize,
            col: field(v, "col")? as usize,
        })
    };
    if let Ok(spec) = std::env::var("SWEEP") {
        let v = spec
            .split(':')
            .map(|x| x.parse::<u64>())
            .collect::<Result<Vec<_>, _>>()?;
        let (run, row, col, step) = match v[..] {
            [run, row, col] => (run, row, col, 0),
            [run, row, col, step] => (run, row, col, step as usize),
            _ => return Err("SWEEP=RUN:ROW:COL[:STEP]".into()),
        };
        let before_step: Vec<PgAction> = log
            .iter()
            .filter(|v| v["run"].as_u64() == Some(run))
            .take(step)
            .map(logged)
            .collect::<Result<_, _>>()?;
        let scene_at_step = || -> Result<PushGraspEnv, Error> {
            let mut env = scene_of(run)?;
            for a in &before_step {
                env.step(a)?;
            }
            Ok(env)
        };
        let env = scene_at_step()?;
        let cell = |p: &[f32; 3], lim: [f64; 2], v: usize| {
            (p[v] as f64 - lim[0]) / sim.heightmap_resolution
        };
        for (o, (_, p)) in env.scene().objects.iter().zip(positions(&env)) {
            println!(
                "{:?} at row {:.0}, col {:.0}, height {:.3} m",
                o.shape,
                cell(&p, sim.workspace_y, 1),
                cell(&p, sim.workspace_x, 0),
                p[2]
            );
        }
        let h = env.observe();
        let mask = ActionMask::new(&h.height, h.rows, h.cols, &params);
        let (row, col) = (row as usize, col as usize);
        println!(
            "push-only {}; pushes allowed from this cell at rotations {:?}",
            mask.push_only(),
            (0..sim.num_rotations as usize)
                .filter(|&k| mask.allows(false, k, row, col))
                .collect::<Vec<_>>()
        );
        if let Ok(path) = std::env::var("DUMP") {
            let bytes: Vec<u8> = h.height.iter().flat_map(|v| v.to_le_bytes()).collect();
            std::fs::write(path, bytes)?;
        }
        for dr in -6i64..=6 {
            let line: Vec<String> = (-6i64..=6)
                .map(|dc| {
                    let (r, c) = (row as i64 + dr * 3, col as i64 + dc * 3);
                    if r < 0 || c < 0 || r >= h.rows as i64 || c >= h.cols as i64 {
                        return "  .".into();
                    }
                    format!(
                        "{:3.0}",
                        h.height[r as usize * h.cols + c as usize] * 1000.0
                    )
                })
                .collect();
            println!("  {}", line.join(""));
        }
        for k in 0..sim.num_rotations {
            let mut env = scene_at_step()?;
            let before = positions(&env);
            let a = PgAction {
                primitive: Primitive::Push,
                rotation: k,
                row,
                col,
            };
            let o = env.step(&a)?;
            println!(
                "rotation {k:2}: change {} ({}), blocks moved {}",
                o.change,
                o.note,
                moves(&before, &positions(&env))
            );
        }
        return Ok(());
    }
    let print_moves = std::env::var("MOVED").is_ok();
    for run in 0..runs {
        let mut env = scene_of(run)?;
        let mut line = String::new();
        for v in log.iter().filter(|v| v["run"].as_u64() == Some(run)) {
            let h = env.observe();
            let mask = ActionMask::new(&h.height, h.rows, h.cols, &params);
            let a = logged(v)?;
            let grasp = a.primitive == Primitive::Grasp;
            let alt_allows = alt.as_ref().map(|p| {
                ActionMask::new(&h.height, h.rows, h.cols, p).allows(
                    grasp,
                    a.rotation as usize,
                    a.row,
                    a.col,
                )
            });
            let before = positions(&env);
            let o = env.step(&a)?;
            if let (Some(allowed), false) = (alt_allows, grasp) {
                alt_counts[o.change as usize][allowed as usize] += 1;
            }
            if print_moves {
                println!(
                    "  run {run} action {} ({}): change {}, blocks moved {}",
                    v["action"],
                    if grasp { "grasp" } else { "push" },
                    o.change,
                    moves(&before, &positions(&env))
                );
            }
            let regions = mask.grasp_regions();
            line += &format!(
                " {}{}{}{}:{}{}{}",
                if alt_allows == Some(false) { "x" } else { "" },
                if mask.push_only() {
                    "[P]".to_string()
                } else {
                    format!("({regions})")
                },
                if grasp { "g" } else { "p" },
                a.rotation,
                if o.change { "c" } else { "-" },
                if o.grasp_success { "S" } else { "" },
                if v["change"].as_bool() == Some(o.change) {
                    ""
                } else {
                    "!"
                }
            );
        }
        println!("run {run}:{line}");
    }
    if alt.is_some() {
        let [[kept_still, masked_still], [kept_moved, masked_moved]] =
            alt_counts.map(|c| [c[1], c[0]]);
        println!(
            "ALT mask: of the pushes that changed nothing, {masked_still} masked and \
             {kept_still} kept; of those that changed the scene, {masked_moved} masked and \
             {kept_moved} kept"
        );
    }
    Ok(())
}
