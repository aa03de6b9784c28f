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
//! that heightmap as little-endian f32, row by row. With `SWEEP_GRASPS=1` the sweep
//! grasps instead of pushing and marks the rotations the mask forbids; `GRID=STEP` with
//! it grasps every STEP cells within 50 of the cell (on objects, every rotation modulo
//! π) and counts the grasps that hold among those the mask allows and forbids.
//! `GRASPS=1` prints each grasp with the nearest block, the grasp point in that block's
//! frame and the jaw's angle from its x axis.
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

/// The block nearest (in the plane) to grasp `a`'s point, with that point in the
/// block's frame (millimetres) and the jaw's angle from the block's x axis (degrees,
/// 0–180; the jaw closes along its axis).
fn grasp_in_block_frame(
    env: &PushGraspEnv,
    sim: &PushGraspSimConfig,
    a: &PgAction,
) -> Option<(String, f64, f64, f64)> {
    let p = [
        a.col as f64 * sim.heightmap_resolution + sim.workspace_x[0],
        a.row as f64 * sim.heightmap_resolution + sim.workspace_y[0],
    ];
    let scene = env.scene();
    let (obj, t, q) = scene
        .objects
        .iter()
        .filter_map(|o| {
            scene.pose(o.id).map(|pose| {
                let r = pose.rotation;
                (o, pose.translation.to_array(), [r.x, r.y, r.z, r.w])
            })
        })
        .min_by(|(_, x, _), (_, y, _)| {
            let d = |t: &[f32; 3]| (t[0] as f64 - p[0]).powi(2) + (t[1] as f64 - p[1]).powi(2);
            d(x).total_cmp(&d(y))
        })?;
    let [x, y, z, w] = q.map(|v| v as f64);
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    let (dx, dy) = (p[0] - t[0] as f64, p[1] - t[1] as f64);
    let (c, s) = (yaw.cos(), yaw.sin());
    let theta = a.rotation as f64 * 360.0 / sim.num_rotations as f64;
    let rel = (theta - yaw.to_degrees()).rem_euclid(180.0);
    Some((
        format!("{:?}", obj.shape),
        (c * dx + s * dy) * 1000.0,
        (-s * dx + c * dy) * 1000.0,
        rel,
    ))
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
        let sweep_grasps = std::env::var("SWEEP_GRASPS").is_ok();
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
        if let Ok(step) = std::env::var("GRID") {
            // Every `step` cells within 50 of (row, col), every rotation modulo π:
            // which grasps succeed, and whether the mask allows them.
            let step: usize = step.parse()?;
            let mut counts = [[0usize; 2]; 2]; // [allowed][success]
            for r in (row.saturating_sub(50)..=(row + 50).min(h.rows - 1)).step_by(step) {
                for c in (col.saturating_sub(50)..=(col + 50).min(h.cols - 1)).step_by(step) {
                    if h.height[r * h.cols + c] < 0.01 {
                        continue;
                    }
                    for k in 0..sim.num_rotations / 2 {
                        let allowed = mask.allows(true, k as usize, r, c);
                        let mut env = scene_at_step()?;
                        let o = env.step(&PgAction {
                            primitive: Primitive::Grasp,
                            rotation: k,
                            row: r,
                            col: c,
                        })?;
                        counts[allowed as usize][o.grasp_success as usize] += 1;
                        if o.grasp_success || allowed {
                            println!(
                                "grasp row {r} col {c} rotation {k}: {}{}",
                                o.note,
                                if allowed { " (allowed)" } else { "" }
                            );
                        }
                    }
                }
            }
            println!(
                "masked: {} failed, {} held; allowed: {} failed, {} held",
                counts[0][0], counts[0][1], counts[1][0], counts[1][1]
            );
            return Ok(());
        }
        for k in 0..sim.num_rotations {
            let mut env = scene_at_step()?;
            let before = positions(&env);
            let a = PgAction {
                primitive: if sweep_grasps {
                    Primitive::Grasp
                } else {
                    Primitive::Push
                },
                rotation: k,
                row,
                col,
            };
            let allowed = mask.allows(sweep_grasps, k as usize, row, col);
            let o = env.step(&a)?;
            println!(
                "rotation {k:2}{}: change {} ({}), blocks moved {}",
                if allowed { "" } else { " (masked)" },
                o.change,
                o.note,
                moves(&before, &positions(&env))
            );
        }
        return Ok(());
    }
    let print_moves = std::env::var("MOVED").is_ok();
    let print_grasps = std::env::var("GRASPS").is_ok();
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
            let nearest = if print_grasps && grasp {
                Some(grasp_in_block_frame(&env, &sim, &a))
            } else {
                None
            };
            let o = env.step(&a)?;
            if let Some(Some((shape, dx, dy, rel))) = nearest {
                println!(
                    "  run {run} action {} grasp {}: {shape} at ({dx:.0}, {dy:.0}) mm in its frame, jaw {rel:.0}° from its x axis: {}",
                    v["action"],
                    if o.grasp_success { "ok" } else { "FAILED" },
                    o.note
                );
            }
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
