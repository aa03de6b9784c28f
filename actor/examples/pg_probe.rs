//! Replays one logged push-grasp test run and prints the heightmap under one action's
//! jaw or push line (debugging aid): `cargo run --release -p armada-actor --example
//! pg_probe -- SEED STEPS_JSONL ACTION [novel]`. STEPS_JSONL is the `steps.jsonl` of
//! `armada eval --seed SEED --random 10 --runs 1` (`--novel 10` with `novel`), whose
//! actions are replayed; run r of `--seed S --runs N` is that with SEED = S + r. Before
//! the 1-based ACTION runs it prints the heights along its axis through its pixel,
//! ±6 cm, with the lines 6 mm to either side, and the action mask's verdict
//! (`ANGLE=DEG`: also the grasps allowed with `mask_contact_max_angle_deg = DEG`).
use armada_actor::eval::test_sim;
use armada_actor::tasks::push_grasp::{PgAction, PushGraspEnv, Scenario};
use armada_core::config::{PushGraspEvalConfig, PushGraspSimConfig};
use armada_core::wire::Primitive;
use armada_nets::ActionMask;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: pg_probe SEED STEPS_JSONL ACTION [novel]".into());
    }
    let seed: u64 = args[0].parse()?;
    let log = std::fs::read_to_string(&args[1])?;
    let probe: usize = args[2].parse()?;
    let novel = args.get(3).is_some_and(|a| a == "novel");
    let scenario = Scenario::Random { count: 10, novel };
    let base = PushGraspSimConfig {
        reset_min_cells: 10,
        ..Default::default()
    };
    let sim = test_sim(&base, &PushGraspEvalConfig::default(), &scenario);
    let mut env = PushGraspEnv::new(&sim, scenario, seed)?;
    for line in log.lines() {
        let v: serde_json::Value = serde_json::from_str(line)?;
        if v["run"].as_u64() != Some(0) {
            continue;
        }
        let n = v["action"].as_u64().unwrap_or(0) as usize;
        let a = PgAction {
            primitive: if v["primitive"] == "grasp" {
                Primitive::Grasp
            } else {
                Primitive::Push
            },
            rotation: v["rotation"].as_u64().unwrap_or(0) as u32,
            row: v["row"].as_u64().unwrap_or(0) as usize,
            col: v["col"].as_u64().unwrap_or(0) as usize,
        };
        if n == probe {
            let h = env.observe();
            let theta = a.rotation as f64 * std::f64::consts::TAU / sim.num_rotations as f64;
            let (dc, dr) = (theta.cos(), theta.sin());
            println!(
                "action {n}: {:?} k {} at ({}, {}), block {:?}; cell height {:.4}",
                a.primitive,
                a.rotation,
                a.row,
                a.col,
                env.shape_at(a.row, a.col),
                h.height[a.row * h.cols + a.col]
            );
            for side in [-3.0, 0.0, 3.0] {
                let mut s = String::new();
                for t in -30..=30 {
                    let r = a.row as f64 + t as f64 * dr - side * dc;
                    let c = a.col as f64 + t as f64 * dc + side * dr;
                    let (r, c) = (r.round() as i64, c.round() as i64);
                    let v = if r < 0 || c < 0 || r >= h.rows as i64 || c >= h.cols as i64 {
                        f32::NAN
                    } else {
                        h.height[r as usize * h.cols + c as usize]
                    };
                    s += &if v.is_finite() {
                        format!("{:>3}", (v * 1000.0).round() as i64)
                    } else {
                        "  ?".into()
                    };
                }
                println!("  side {side:+} cells, mm every 2 mm along the jaw:\n {s}");
            }
            if let Ok(deg) = std::env::var("ANGLE") {
                let mut other = sim.clone();
                other.mask_contact_max_angle_deg = deg.parse()?;
                if let Some(p) = other.action_mask_params() {
                    let m = ActionMask::new(&h.height, h.rows, h.cols, &p);
                    println!("  ANGLE {deg}: grasps allowed {}", m.grasp_cells());
                }
            }
            if let Some(p) = sim.action_mask_params() {
                let m = ActionMask::new(&h.height, h.rows, h.cols, &p);
                println!(
                    "  mask allows it: {}; grasps allowed {}, push-only {}",
                    m.allows(
                        a.primitive == Primitive::Grasp,
                        a.rotation as usize,
                        a.row,
                        a.col
                    ),
                    m.grasp_cells(),
                    m.push_only()
                );
            }
        }
        let o = env.step(&a)?;
        if n == probe {
            println!("  outcome: change {} success {}", o.change, o.grasp_success);
            break;
        }
    }
    Ok(())
}
