//! Debugging aid: closes and opens the pick-place gripper in free air and prints both
//! finger openings per control step: `cargo run --release -p armada-actor --example pp_fingers`.
use armada_actor::tasks::pick_place::PickPlaceEnv;
use armada_core::config::{PickPlaceMode, PickPlaceSimConfig};
fn main() {
    let cfg = PickPlaceSimConfig {
        num_objects: 1,
        mode: PickPlaceMode::Pure,
        ..Default::default()
    };
    let mut env = PickPlaceEnv::new(&cfg, 0);
    env.render_image = false;
    env.reset(1);
    for k in 0..24 {
        let g = if k < 12 { -1.0 } else { 1.0 };
        env.step(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, g]);
        println!(
            "{k}: grip {g} openings {:.4?}",
            env.rig.gripper.finger_openings(&env.scene)
        );
    }
}
