//! Prints one scripted pick-place episode step by step (debugging aid).
use armada_actor::tasks::pick_place::{ObjectEstimate, PickPlaceEnv};
use armada_common::config::{ObjectSource, PickPlaceSimConfig};
fn main() {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(0);
    let objs: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(1);
    let cfg = PickPlaceSimConfig {
        num_objects: objs,
        gripper_force: 20.0,
        object_source: if std::env::var("GT").is_ok() {
            ObjectSource::GroundTruth
        } else {
            ObjectSource::Stereo
        },
        ..Default::default()
    };
    let mut env = PickPlaceEnv::new(&cfg, 0);
    env.render_image = false;
    env.reset(seed);
    for k in 0..1500 {
        let a = env.expert_action();
        let Some(id) = env.target_id() else { break };
        let t = ObjectEstimate::ground_truth(&env.scene, id).unwrap();
        let hand = env.rig.tcp();
        let x = hand.rotation * nalgebra::Vector3::x();
        let rel = hand.inverse_transform_point(&t.centre.into());
        println!(
            "{k}: {:?} est {:.4?} truth {:.4?} fc {:?} op {:.3} yaw {:.2} rel {:.3?} hand {:.3?} q {:.2?}",
            env.expert_phase(),
            env.estimate()
                .map(|e| (e.centre.x, e.centre.y, e.centre.z, e.half_height, e.jaw_yaw)),
            (t.centre.x, t.centre.y, t.centre.z, t.half_height, t.jaw_yaw),
            env.rig.gripper.finger_contacts(&env.scene),
            env.rig.gripper.opening(&env.scene),
            x.y.atan2(x.x),
            rel.coords.as_slice(),
            hand.translation.vector.as_slice(),
            env.rig.q
        );
        for f in env.rig.gripper.finger_handles() {
            let b = &env.scene.world.bodies[f];
            let p = b.translation();
            let local = hand.inverse_transform_point(&nalgebra::Point3::new(
                p.x as f64, p.y as f64, p.z as f64,
            ));
            let r = b.rotation();
            let rel_rot = hand.rotation.inverse()
                * nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    r.w as f64, r.x as f64, r.y as f64, r.z as f64,
                ));
            println!(
                "    finger {:.4?} rot {:.3}",
                local.coords.as_slice(),
                rel_rot.angle()
            );
        }
        if env.step_pure(&a) {
            break;
        }
    }
}
