//! Replays the logged runs of one push-grasp arrangement and prints, for each action,
//! whether the action mask was push-only before it (debugging aid for action
//! efficiency): `cargo run --release -p armada-actor --example pg_mask_census --
//! SCENARIO STEPS_JSONL RUNS [SEED]`. STEPS_JSONL is the `steps.jsonl` of
//! `armada eval --seed SEED --scenario SCENARIO --runs N` (SEED 11 when left out), run
//! with the default `eval.push-grasp` perturbation. Each action prints as
//! `[P]` (the mask was push-only), `p` or `g` and its rotation, then `c` (the scene
//! changed) or `-`, and `S` for a successful grasp; `!` marks an action whose replayed
//! change differs from the logged one.
use armada_actor::eval::{perturbed, test_sim};
use armada_actor::tasks::push_grasp::{PgAction, PushGraspEnv, Scenario};
use armada_core::config::{PushGraspEvalConfig, PushGraspSimConfig};
use armada_core::wire::Primitive;
use armada_nets::ActionMask;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: pg_mask_census SCENARIO STEPS_JSONL RUNS [SEED]".into());
    }
    let base = PushGraspSimConfig {
        reset_min_cells: 10,
        ..Default::default()
    };
    let eval = PushGraspEvalConfig::default();
    let scenario = Scenario::load(Path::new(&args[0]), &base)?;
    let sim = test_sim(&base, &eval, &scenario);
    let params = sim
        .action_mask_params()
        .ok_or("the default config has the action mask off")?;
    let log = std::fs::read_to_string(&args[1])?
        .lines()
        .map(serde_json::from_str)
        .collect::<Result<Vec<serde_json::Value>, _>>()?;
    let runs: u64 = args[2].parse()?;
    let seed: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(11);
    let field = |v: &serde_json::Value, k: &str| v[k].as_u64().ok_or(format!("no {k} in a step"));
    if std::env::var("TIME").is_ok() {
        let env = PushGraspEnv::new(&sim, perturbed(&scenario, &eval, &sim, seed), seed)?;
        let h = env.observe();
        for fp in [0.0, sim.mask_push_footprint] {
            let mut other = sim.clone();
            other.mask_push_footprint = fp;
            let p = other.action_mask_params().ok_or("no mask")?;
            let t = std::time::Instant::now();
            for _ in 0..20 {
                std::hint::black_box(ActionMask::new(&h.height, h.rows, h.cols, &p));
            }
            println!(
                "footprint {fp}: {:.2} ms per mask",
                t.elapsed().as_secs_f64() * 1000.0 / 20.0
            );
        }
        return Ok(());
    }
    if let Ok(spec) = std::env::var("SWEEP") {
        // SWEEP=run:row:col: every rotation's push from that cell on a fresh scene.
        let v: Vec<u64> = spec.split(':').map(|x| x.parse().unwrap()).collect();
        for k in 0..16u32 {
            let run_seed = seed + v[0];
            let mut env =
                PushGraspEnv::new(&sim, perturbed(&scenario, &eval, &sim, run_seed), run_seed)?;
            let before: Vec<_> = env
                .scene()
                .objects
                .iter()
                .filter_map(|ob| env.scene().pose(ob.id))
                .collect();
            let a = PgAction {
                primitive: Primitive::Push,
                rotation: k,
                row: v[1] as usize,
                col: v[2] as usize,
            };
            let o = env.step(&a)?;
            let after: Vec<_> = env
                .scene()
                .objects
                .iter()
                .filter_map(|ob| env.scene().pose(ob.id))
                .collect();
            let moved: Vec<String> = before
                .iter()
                .zip(&after)
                .map(|(b, a)| format!("{:.1}", (a.translation - b.translation).length() * 1000.0))
                .collect();
            println!(
                "k {k:2}: change {} note {} moved mm {:?}",
                o.change, o.note, moved
            );
        }
        return Ok(());
    }
    for run in 0..runs {
        let run_seed = seed + run;
        let mut env =
            PushGraspEnv::new(&sim, perturbed(&scenario, &eval, &sim, run_seed), run_seed)?;
        let mut line = String::new();
        for v in log.iter().filter(|v| v["run"].as_u64() == Some(run)) {
            let h = env.observe();
            let mask = ActionMask::new(&h.height, h.rows, h.cols, &params);
            let grasp = v["primitive"] == "grasp";
            let a = PgAction {
                primitive: if grasp {
                    Primitive::Grasp
                } else {
                    Primitive::Push
                },
                rotation: field(v, "rotation")? as u32,
                row: field(v, "row")? as usize,
                col: field(v, "col")? as usize,
            };
            if std::env::var("PROBE").ok().as_deref()
                == Some(&format!("{run}:{}", v["action"].as_u64().unwrap_or(0)))
            {
                let theta = a.rotation as f64 * std::f64::consts::TAU / sim.num_rotations as f64;
                let (dc, dr) = (theta.cos(), theta.sin());
                println!("probe run {run} action {:?} at ({}, {})", a, a.row, a.col);
                for side in [-6.0, -3.0, 0.0, 3.0, 6.0] {
                    let mut s = String::new();
                    for t in -10..=50 {
                        let r = (a.row as f64 + t as f64 * dr - side * dc).round() as i64;
                        let c = (a.col as f64 + t as f64 * dc + side * dr).round() as i64;
                        let inside = r >= 0 && c >= 0 && r < h.rows as i64 && c < h.cols as i64;
                        s += &if inside {
                            format!(
                                "{:>3}",
                                (h.height[r as usize * h.cols + c as usize] * 1000.0).round()
                                    as i64
                            )
                        } else {
                            "  ?".into()
                        };
                    }
                    println!(" side {side:+}: {s}");
                }
            }
            let before: Vec<_> = env
                .scene()
                .objects
                .iter()
                .filter_map(|ob| env.scene().pose(ob.id))
                .collect();
            let o = env.step(&a)?;
            if std::env::var("POSES").is_ok() && a.primitive == Primitive::Push {
                let after: Vec<_> = env
                    .scene()
                    .objects
                    .iter()
                    .filter_map(|ob| env.scene().pose(ob.id))
                    .collect();
                let moved: Vec<String> = before
                    .iter()
                    .zip(&after)
                    .map(|(b, a)| {
                        format!("{:.1}mm", (a.translation - b.translation).length() * 1000.0)
                    })
                    .collect();
                println!(
                    "  run {run} action {}: change {} moved {:?}",
                    v["action"], o.change, moved
                );
            }
            line += &format!(
                " {}{}{}:{}{}{}",
                if mask.push_only() { "[P]" } else { "" },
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
    Ok(())
}
