//! Replays the logged runs of one push-grasp arrangement and prints, for each action,
//! whether the action mask was push-only before it (debugging aid for action
//! efficiency): `cargo run --release -p armada-actor --example pg_mask_census --
//! SCENARIO STEPS_JSONL RUNS [SEED]`. STEPS_JSONL is the `steps.jsonl` of
//! `armada eval --seed SEED --scenario SCENARIO --runs N` (SEED 11 when left out), run
//! with the default `eval.push-grasp` perturbation and mask. Each action prints as
//! `[P]` (the mask was push-only), `p` or `g` and its rotation, then `c` (the scene
//! changed) or `-`, and `S` for a successful grasp; `!` marks an action whose replayed
//! change differs from the logged one.
//!
//! `MOVED=1` also prints how far each block moved in every push. `SWEEP=RUN:ROW:COL`
//! instead pushes from that cell of run RUN's first scene at every rotation, each on a
//! fresh scene, and prints the blocks' moves.
use armada_actor::eval::{perturbed, test_sim};
use armada_actor::tasks::push_grasp::{PgAction, PushGraspEnv, Scenario};
use armada_core::config::{PushGraspEvalConfig, PushGraspSimConfig};
use armada_core::wire::Primitive;
use armada_nets::ActionMask;
use std::path::Path;

type Error = Box<dyn std::error::Error>;

/// Every block's position, metres.
fn positions(env: &PushGraspEnv) -> Vec<[f32; 3]> {
    let scene = env.scene();
    scene
        .objects
        .iter()
        .filter_map(|o| scene.pose(o.id))
        .map(|p| p.translation.to_array())
        .collect()
}

/// How far each block moved between `before` and `after`, millimetres.
fn moves(before: &[[f32; 3]], after: &[[f32; 3]]) -> String {
    let mm: Vec<String> = before
        .iter()
        .zip(after)
        .map(|(b, a)| {
            let d = (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f32>().sqrt();
            format!("{:.1}", d * 1000.0)
        })
        .collect();
    format!("[{}] mm", mm.join(", "))
}

fn main() -> Result<(), Error> {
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
    if let Ok(spec) = std::env::var("SWEEP") {
        let v = spec
            .split(':')
            .map(|x| x.parse::<u64>())
            .collect::<Result<Vec<_>, _>>()?;
        let [run, row, col] = v[..] else {
            return Err("SWEEP=RUN:ROW:COL".into());
        };
        for k in 0..sim.num_rotations {
            let mut env = scene_of(run)?;
            let before = positions(&env);
            let a = PgAction {
                primitive: Primitive::Push,
                rotation: k,
                row: row as usize,
                col: col as usize,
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
    let log = std::fs::read_to_string(&args[1])?
        .lines()
        .map(serde_json::from_str)
        .collect::<Result<Vec<serde_json::Value>, _>>()?;
    let field = |v: &serde_json::Value, k: &str| v[k].as_u64().ok_or(format!("no {k} in a step"));
    let print_moves = std::env::var("MOVED").is_ok();
    for run in 0..runs {
        let mut env = scene_of(run)?;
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
            let before = positions(&env);
            let o = env.step(&a)?;
            if print_moves && !grasp {
                println!(
                    "  run {run} action {}: change {}, blocks moved {}",
                    v["action"],
                    o.change,
                    moves(&before, &positions(&env))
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
