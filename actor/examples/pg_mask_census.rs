//! tmp census: SCENARIO STEPS_JSONL RUNS
use armada_actor::eval::{perturbed, test_sim};
use armada_actor::tasks::push_grasp::{PgAction, PushGraspEnv, Scenario};
use armada_core::config::{PushGraspEvalConfig, PushGraspSimConfig};
use armada_core::wire::Primitive;
use armada_nets::ActionMask;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let base = PushGraspSimConfig {
        reset_min_cells: 10,
        ..Default::default()
    };
    let ev = PushGraspEvalConfig::default();
    let path = &args[0];
    let text = std::fs::read_to_string(path)?;
    let sc = Scenario::from_toml(&text, std::path::Path::new(path), &base)?;
    let sim = test_sim(&base, &ev, &sc);
    let log: Vec<serde_json::Value> = std::fs::read_to_string(&args[1])?
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let runs: u64 = args[2].parse()?;
    for run in 0..runs {
        let seed = 11 + run;
        let p = perturbed(&sc, &ev, &sim, seed);
        let mut env = PushGraspEnv::new(&sim, p, seed)?;
        let mut s = String::new();
        for v in log.iter().filter(|v| v["run"].as_u64() == Some(run)) {
            let h = env.observe();
            let m = ActionMask::new(
                &h.height,
                h.rows,
                h.cols,
                &sim.action_mask_params().unwrap(),
            );
            let a = PgAction {
                primitive: if v["primitive"] == "grasp" {
                    Primitive::Grasp
                } else {
                    Primitive::Push
                },
                rotation: v["rotation"].as_u64().unwrap() as u32,
                row: v["row"].as_u64().unwrap() as usize,
                col: v["col"].as_u64().unwrap() as usize,
            };
            let o = env.step(&a)?;
            s += &format!(
                " {}{}{}:{}{}",
                if m.push_only() { "[P]" } else { "" },
                if a.primitive == Primitive::Grasp {
                    "g"
                } else {
                    "p"
                },
                a.rotation,
                if o.change { "c" } else { "-" },
                if o.grasp_success { "S" } else { "" }
            );
            let logged = v["change"].as_bool() == Some(o.change);
            if !logged {
                s += "!";
            }
        }
        println!("run {run}:{s}");
    }
    Ok(())
}
