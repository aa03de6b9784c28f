//! Runs the scripted pick-place expert over seeded episodes and prints the success
//! rate and steps/s: `cargo run --release -p armada-actor --example pp_expert -- N
//! OBJECTS [gt]`; `PP_TOML='gripper_force = 10.0'` overrides `[sim.pick-place]` keys.
use armada_actor::tasks::pick_place::PickPlaceEnv;
use armada_core::config::{ObjectSource, PickPlaceSimConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    let objs: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let gt = args.get(3).is_some_and(|s| s == "gt");
    let mut cfg: PickPlaceSimConfig = match std::env::var("PP_TOML") {
        Ok(t) => toml::from_str(&t).expect("PP_TOML must be [sim.pick-place] keys"),
        Err(_) => PickPlaceSimConfig::default(),
    };
    cfg.num_objects = objs;
    if gt {
        cfg.object_source = ObjectSource::GroundTruth;
    }
    let mut env = PickPlaceEnv::new(&cfg, 0);
    env.render_image = false;
    let t0 = std::time::Instant::now();
    let (mut ok, mut steps) = (0, 0);
    for s in 0..n {
        env.reset(s);
        let r = env.run_expert_episode();
        steps += r.info.steps;
        ok += r.info.success as u32;
        println!(
            "seed {s}: success {} stage {} grasps {} delivered {} lost {} lift {:.3} steps {}",
            r.info.success,
            r.info.max_stage,
            r.info.grasps,
            r.info.delivered,
            r.info.lost,
            r.info.lift_height,
            r.info.steps
        );
    }
    println!(
        "{ok}/{n} success, {:.0} steps/s",
        steps as f64 / t0.elapsed().as_secs_f64()
    );
}
