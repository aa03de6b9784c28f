//! Debugging aid: one oracle grasp of an isolated block, printed step by step:
//! `cargo run --release -p armada-actor --example pg_grasp_debug -- SHAPE_INDEX SEED`.
use armada_actor::sim::arm::{ArmRig, Stop, hand_rotation};
use armada_actor::sim::shapes::{BlockShape, PALETTE};
use armada_actor::sim::{Camera, Heightmap, Scene};
use armada_actor::tasks::push_grasp::oracle::grasp_angle;
use armada_actor::tasks::push_grasp::primitives::{HOME, cell_point};
use armada_common::config::PushGraspSimConfig;
use nalgebra::{Isometry3, Translation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

fn main() {
    let mut args = std::env::args().skip(1);
    let shape_idx: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(0);
    let seed: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(0);
    let cfg = PushGraspSimConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let shape = BlockShape::TRAINING[shape_idx];
    let mut scene = Scene::new(&cfg);
    let x = rng.random_range(-0.62..-0.38);
    let y = rng.random_range(-0.12..0.12);
    let yaw = rng.random_range(0.0..std::f32::consts::TAU);
    let id = scene.add_object(
        shape,
        PALETTE[0],
        Pose::from_parts(Vector::new(x, y, 0.08), Rotation::from_rotation_z(yaw)),
    );
    scene.settle();
    let mut rig = ArmRig::new(&mut scene, &cfg, Vector3::from(HOME)).expect("home");
    scene.update_queries();
    let cam = Camera::from_config(&cfg);
    let hm = Heightmap::from_camera(&cam.render(&scene, 0.0, &mut rng), &cam, &cfg);
    let p = scene.pose(id).unwrap();
    println!("{shape:?} at {:.3?} rot {:.3?}", p.translation, p.rotation);
    let col = ((p.translation.x as f64 - cfg.workspace_x[0]) / cfg.heightmap_resolution) as usize;
    let row = ((p.translation.y as f64 - cfg.workspace_y[0]) / cfg.heightmap_resolution) as usize;
    let theta = grasp_angle(&scene, id);
    let step = std::f64::consts::TAU / 16.0;
    let theta_q = (theta.rem_euclid(std::f64::consts::TAU) / step).round() * step;
    println!("jaw angle {theta:.3} quantised {theta_q:.3}");
    let surface = cell_point(&hm, &cfg, row, col);
    let mut target = surface;
    target.z = (surface.z - cfg.grasp_depth).max(cfg.workspace_z[0] + cfg.grasp_min_height);
    println!("surface {:.4?} target {:.4?}", surface, target);
    let pose =
        |p: Vector3<f64>| Isometry3::from_parts(Translation3::from(p), hand_rotation(theta_q));
    rig.open(&mut scene);
    println!("open: {:.4}", rig.opening(&scene));
    let above = target + Vector3::new(0.0, 0.0, cfg.grasp_approach_height);
    println!("above: {:?}", rig.move_to(&mut scene, &pose(above), false));
    let d = rig.move_to(&mut scene, &pose(target), true);
    println!(
        "descent: {d:?} tcp z {:.4} contacts {:?}",
        rig.tcp().translation.vector.z,
        rig.gripper.finger_contacts(&scene)
    );
    rig.gripper.drive(&mut scene, true);
    for i in 0..200 {
        rig.move_to(&mut scene, &rig.tcp(), false);
        if (20..36).contains(&i) {
            let ob = &scene.world.bodies[scene.object(id).unwrap().body];
            let oh = ob.colliders()[0];
            for pr in scene.world.contact_pairs_with(oh) {
                let other = if pr.collider1 == oh {
                    pr.collider2
                } else {
                    pr.collider1
                };
                let ob2 = scene.world.colliders[other].parent();
                for m in pr.manifolds() {
                    for c in &m.data.solver_contacts {
                        println!(
                            "  step {i} obj contact with {:?} (body {:?}) dist {:.5} point {:.4?} impulse {:.4}",
                            other, ob2, c.dist, c.anchor1, 0.0
                        );
                    }
                }
            }
            let fl: Vec<_> = rig
                .gripper
                .finger_handles()
                .iter()
                .map(|f| scene.world.bodies[*f].colliders()[0])
                .collect();
            println!("  fingers colliders {fl:?}");
        }
        if i % 10 == 0 {
            let pp = scene.pose(id).unwrap();
            println!(
                "close {i}: openings {:.4?} contacts {:?} obj {:.3?}",
                rig.gripper.finger_openings(&scene),
                rig.gripper.finger_contacts(&scene),
                pp.translation
            );
            for (k, f) in rig.gripper.finger_handles().iter().enumerate() {
                let b = &scene.world.bodies[*f];
                let fc = &scene.world.colliders[b.colliders()[0]];
                let ob = &scene.world.bodies[scene.object(id).unwrap().body];
                let oc = &scene.world.colliders[ob.colliders()[0]];
                let d = rapier3d::parry::query::distance(
                    fc.position(),
                    fc.shape(),
                    oc.position(),
                    oc.shape(),
                )
                .unwrap();
                let pairs: Vec<_> = scene
                    .world
                    .contact_pairs_with(b.colliders()[0])
                    .map(|p| {
                        (
                            p.collider1 == b.colliders()[0],
                            scene.object_of(p.collider1),
                            scene.object_of(p.collider2),
                            p.manifolds()
                                .iter()
                                .map(|m| {
                                    m.data
                                        .solver_contacts
                                        .iter()
                                        .map(|c| c.dist)
                                        .collect::<Vec<_>>()
                                })
                                .collect::<Vec<_>>(),
                        )
                    })
                    .collect();
                println!(
                    "   finger {k} at {:.4?} linvel {:.4?} dist {d:?} pairs {pairs:?}",
                    b.translation(),
                    b.linvel()
                );
            }
            println!(
                "   obj rot {:.4?} angvel {:.3?}",
                pp.rotation,
                scene
                    .world
                    .bodies
                    .iter()
                    .find(|(_, b)| b.is_dynamic() && b.gravity_scale() > 0.5)
                    .map(|(_, b)| b.angvel())
            );
        }
    }
    let _ = Stop::Reached;
}
