//! Prints one scripted pick-place episode step by step, compactly (debugging aid):
//! `cargo run --release -p armada-actor --example pp_trace -- SEED OBJECTS` (`GT=1`:
//! ground-truth positions; `APPEARANCE=same-colour` etc.: the object looks; `ENV_SEED=S`: the seed the env is built with, `armada eval --seed S`'s).
use armada_actor::tasks::pick_place::{ObjectEstimate, PickPlaceEnv};
use armada_core::config::{ObjectSource, PickPlaceMode, PickPlaceSimConfig};
fn main() {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(0);
    let objs: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut cfg = PickPlaceSimConfig {
        num_objects: objs,
        mode: PickPlaceMode::Pure,
        object_source: if std::env::var("GT").is_ok() {
            ObjectSource::GroundTruth
        } else {
            ObjectSource::Stereo
        },
        ..Default::default()
    };
    if let Ok(a) = std::env::var("APPEARANCE") {
        cfg.appearance = serde_json::from_str(&format!("\"{a}\"")).expect("APPEARANCE");
    }
    if let Ok(n) = std::env::var("MAX_STEPS") {
        cfg.max_steps_per_object = n.parse().expect("MAX_STEPS");
    }
    let env_seed = std::env::var("ENV_SEED").map_or(0, |s| s.parse().expect("ENV_SEED"));
    let mut env = PickPlaceEnv::new(&cfg, env_seed);
    env.render_image = false;
    env.reset(seed);
    for o in &env.scene.objects {
        if let Some(t) = ObjectEstimate::ground_truth(&env.scene, o.id) {
            println!(
                "object {} {:?} centre {:.3?} jaw yaw {:.2}",
                o.id,
                o.shape,
                t.centre.as_slice(),
                t.jaw_yaw
            );
        }
    }
    for k in 0..1500 {
        let a = env.expert_action();
        let Some(id) = env.target_id() else { break };
        let t = ObjectEstimate::ground_truth(&env.scene, id).unwrap();
        let e = env.estimate().map(|e| e.centre);
        let hand = env.rig.tcp().translation.vector;
        let i = env.info();
        println!(
            "{k}: {:?} target {id} stage {} delivered {} lost {} contacts {:?} openings {:.3?} hand {:.3?} truth {:.3?} est {:.3?} q {:.2?}",
            env.expert_phase(),
            i.stage,
            i.delivered,
            i.lost,
            env.rig.gripper.finger_contacts(&env.scene),
            env.rig.gripper.finger_openings(&env.scene),
            hand.as_slice(),
            t.centre.as_slice(),
            e.map(|e| [e.x, e.y, e.z]),
            env.rig.q,
        );
        if std::env::var("PAIRS_AT")
            .ok()
            .and_then(|s| s.parse::<usize>().ok())
            == Some(k)
        {
            for (fi, f) in env.rig.gripper.finger_handles().iter().enumerate() {
                let ch = env.scene.world.bodies[*f].colliders()[0];
                for p in env.scene.world.contact_pairs_with(ch) {
                    let other = if p.collider1 == ch {
                        p.collider2
                    } else {
                        p.collider1
                    };
                    let d: Vec<f32> = p
                        .manifolds()
                        .iter()
                        .flat_map(|m| m.data.solver_contacts.iter().map(|c| c.dist))
                        .collect();
                    if !d.is_empty() {
                        println!(
                            "  finger {fi} pair with {other:?} object {:?} user {} dists {d:.4?}",
                            env.scene.object_of(other),
                            env.scene.world.colliders[other].user_data
                        );
                    }
                }
            }
        }
        if env.step(&a).done {
            break;
        }
    }
    println!("{:?}", env.info());
}
