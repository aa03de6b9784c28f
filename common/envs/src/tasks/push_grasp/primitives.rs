//! The push and grasp primitives of docs/reference.md §4 (simulation variants), executed as arm
//! motions through inverse kinematics on a physical scene.

use crate::sim::arm::{ArmRig, Stop, hand_rotation};
use crate::sim::{Heightmap, Scene};
use armada_core::config::PushGraspSimConfig;
use nalgebra::{Isometry3, Translation3, Vector3};

/// Where the hand waits between primitives: beyond the far edge of the workspace, out
/// of the camera's view of it.
pub const HOME: [f64; 3] = [-0.2, 0.0, 0.35];

/// What a primitive did.
#[derive(Debug, Clone, PartialEq)]
pub struct PrimitiveResult {
    /// Grasp: an object was held between the fingers after the lift.
    pub success: bool,
    /// The block that was held (and then removed from the scene).
    pub removed: Option<u32>,
    /// A motion could not be completed (out of reach).
    pub unreachable: bool,
    /// How it went, for logs: e.g. "descent blocked", "closed on nothing", "dropped".
    pub note: &'static str,
}

/// The world point of heightmap cell (row, col) at its height (docs/reference.md §1).
pub fn cell_point(
    hm: &Heightmap,
    cfg: &PushGraspSimConfig,
    row: usize,
    col: usize,
) -> Vector3<f64> {
    let h = hm.valid_heights()[row * hm.cols + col] as f64;
    Vector3::new(
        col as f64 * hm.resolution + cfg.workspace_x[0],
        row as f64 * hm.resolution + cfg.workspace_y[0],
        h + cfg.workspace_z[0],
    )
}

fn pose(p: Vector3<f64>, theta: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(p), hand_rotation(theta))
}

/// Back home, opening the fingers on the way (the next primitive starts open or closes
/// them on its way).
fn go_home(rig: &mut ArmRig, scene: &mut Scene) -> bool {
    let home = pose(Vector3::from(HOME), 0.0);
    rig.gripper.drive(scene, false);
    // Rise first so the hand never sweeps low across the table.
    let mut up = rig.tcp();
    up.translation.vector.z = up.translation.vector.z.max(HOME[2]);
    let ok = rig.transit_to(scene, &up) != Stop::Unreachable
        && rig.transit_to(scene, &home) != Stop::Unreachable;
    rig.unwind();
    ok
}

/// docs/reference.md §4 push: closed fingers, fingertip at the maximum height of the window around
/// the cell, 10 cm along (cos θ, sin θ), clamped to the workspace.
pub fn push(
    rig: &mut ArmRig,
    scene: &mut Scene,
    hm: &Heightmap,
    cfg: &PushGraspSimConfig,
    row: usize,
    col: usize,
    theta: f64,
) -> PrimitiveResult {
    let heights = hm.valid_heights();
    let w = cfg.push_window_half_cells as isize;
    let mut top = 0f32;
    for r in (row as isize - w)..=(row as isize + w) {
        for c in (col as isize - w)..=(col as isize + w) {
            if r >= 0 && c >= 0 && (r as usize) < hm.rows && (c as usize) < hm.cols {
                top = top.max(heights[r as usize * hm.cols + c as usize]);
            }
        }
    }
    let mut start = cell_point(hm, cfg, row, col);
    start.z = top as f64 + cfg.workspace_z[0] + cfg.push_clearance;
    let dir = Vector3::new(theta.cos(), theta.sin(), 0.0);
    let mut end = start + cfg.push_length * dir;
    end.x = end.x.clamp(cfg.workspace_x[0], cfg.workspace_x[1]);
    end.y = end.y.clamp(cfg.workspace_y[0], cfg.workspace_y[1]);
    let above = |p: Vector3<f64>| p + Vector3::new(0.0, 0.0, cfg.push_approach_height);
    // The fingers close on the way; the push waits until they are closed.
    rig.gripper.drive(scene, true);
    let mut unreachable = rig.transit_to(scene, &pose(above(start), theta)) == Stop::Unreachable;
    rig.close_fully_now(scene);
    if !unreachable {
        // Descend with a guard: a finger landing on a block stops there, as a compliant
        // arm would, instead of driving it through the table.
        let d = rig.move_to(scene, &pose(start, theta), true);
        unreachable = d == Stop::Unreachable;
        if !unreachable {
            let mut from = rig.tcp().translation.vector;
            from.z = from.z.max(start.z);
            let mut to = end;
            to.z = from.z;
            unreachable = rig.move_to(scene, &pose(to, theta), false) == Stop::Unreachable;
            if !unreachable {
                unreachable =
                    rig.move_to(scene, &pose(above(to), theta), false) == Stop::Unreachable;
            }
        }
    }
    unreachable |= !go_home(rig, scene);
    PrimitiveResult {
        success: false,
        removed: None,
        unreachable,
        note: if unreachable {
            "out of reach"
        } else {
            "pushed"
        },
    }
}

/// docs/reference.md §4 grasp: open, descend to 4 cm below the surface (at least 2 cm above the
/// table), close with a bounded squeeze, lift 15 cm. Success: the fingers are not fully
/// closed and a block is held between them; that block is the one removed.
pub fn grasp(
    rig: &mut ArmRig,
    scene: &mut Scene,
    hm: &Heightmap,
    cfg: &PushGraspSimConfig,
    row: usize,
    col: usize,
    theta: f64,
) -> PrimitiveResult {
    let surface = cell_point(hm, cfg, row, col);
    let mut target = surface;
    target.z = (surface.z - cfg.grasp_depth).max(cfg.workspace_z[0] + cfg.grasp_min_height);
    let above = target + Vector3::new(0.0, 0.0, cfg.grasp_approach_height);
    rig.gripper.drive(scene, false);
    let mut unreachable = rig.transit_to(scene, &pose(above, theta)) == Stop::Unreachable;
    rig.open(scene);
    let mut removed = None;
    let mut note = "out of reach";
    if !unreachable {
        let descent = rig.move_to(scene, &pose(target, theta), true);
        unreachable = descent == Stop::Unreachable;
        if !unreachable {
            let closing = rig.close(scene);
            note = match (descent, closing.contact) {
                (Stop::Blocked, false) => "descent blocked, closed on nothing",
                (Stop::Blocked, true) => "descent blocked, then pinched",
                (_, false) => "closed on nothing",
                _ => "pinched",
            };
            let lift =
                rig.tcp().translation.vector + Vector3::new(0.0, 0.0, cfg.grasp_approach_height);
            unreachable = rig.move_to(scene, &pose(lift, theta), false) == Stop::Unreachable;
            // Let the held block hang for a moment: a slipping grasp shows here.
            let here = rig.tcp();
            for _ in 0..20 {
                rig.move_to(scene, &here, false);
            }
            if closing.contact && !rig.fully_closed(scene) {
                removed = rig.held(scene);
                if removed.is_none() {
                    note = "dropped during the lift";
                }
            }
        }
    }
    // A grasped block leaves the scene while the fingers still hold it (docs/reference.md §3
    // moves it out of the workspace): opened first, it fell back from the lift height onto
    // the blocks below and could knock one out of the workspace. Then open above the table
    // either way: anything caught in a failed grasp drops back here instead of riding home
    // with the hand, out of the workspace.
    if let Some(id) = removed {
        scene.remove(id);
    }
    rig.open(scene);
    unreachable |= !go_home(rig, scene);
    PrimitiveResult {
        success: removed.is_some(),
        removed,
        unreachable,
        note: if removed.is_some() { "grasped" } else { note },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Camera;
    use crate::sim::shapes::{BlockShape, PALETTE};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rapier3d::prelude::*;

    /// A grasp at the heightmap cell under block `id`'s centre, jaw at `theta`, from the
    /// home pose with one camera render.
    fn grasp_at_centre(
        scene: &mut Scene,
        cfg: &PushGraspSimConfig,
        id: u32,
        theta: f64,
        rng: &mut ChaCha8Rng,
    ) -> PrimitiveResult {
        let mut rig =
            ArmRig::new(scene, cfg, nalgebra::Vector3::from(HOME)).expect("home reachable");
        scene.update_queries();
        let cam = Camera::from_config(cfg);
        let frame = cam.render(scene, 0.0, rng);
        let hm = Heightmap::from_camera(&frame, &cam, cfg);
        let p = scene
            .pose(id)
            .expect("the block is in the scene")
            .translation;
        let col = ((p.x as f64 - cfg.workspace_x[0]) / cfg.heightmap_resolution) as usize;
        let row = ((p.y as f64 - cfg.workspace_y[0]) / cfg.heightmap_resolution) as usize;
        grasp(&mut rig, scene, &hm, cfg, row, col, theta)
    }

    /// Runs `trials` oracle grasps of isolated blocks (every training shape in turn, random
    /// position and yaw); returns the successes and the failures.
    fn oracle_grasps(trials: usize, seed: u64) -> (usize, Vec<(BlockShape, &'static str)>) {
        let cfg = PushGraspSimConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut ok = 0;
        let mut failures = vec![];
        let mut n = 0;
        let mut done = 0;
        while done < trials {
            n += 1;
            let shape = BlockShape::TRAINING[done % 8];
            let mut scene = Scene::new(&cfg);
            let x = rng.random_range(-0.62..-0.38);
            let y = rng.random_range(-0.12..0.12);
            let yaw = rng.random_range(0.0..std::f32::consts::TAU);
            let id = scene.add_object(
                shape,
                PALETTE[n % 10],
                Pose::from_parts(Vector::new(x, y, 0.08), Rotation::from_rotation_z(yaw)),
            );
            scene.settle();
            if scene.object(id).is_none() {
                continue; // it rolled out of the workspace while settling: place another
            }
            done += 1;
            let theta = super::super::oracle::grasp_angle(&scene, id);
            let r = grasp_at_centre(&mut scene, &cfg, id, theta, &mut rng);
            if r.success && r.removed == Some(id) && scene.object(id).is_none() {
                ok += 1;
            } else {
                failures.push((shape, r.note));
            }
        }
        (ok, failures)
    }

    /// A grasped block leaves the scene while the fingers hold it. Opened first, at the
    /// lift height (15 cm), the hand dropped it back where it had stood, onto whatever
    /// had leant on it: here a cylinder leaning on the cube's face, which slides about
    /// 1 cm when the cube is lifted, and which the falling cube knocked 13 cm away.
    #[test]
    fn a_grasped_block_is_not_dropped_back_onto_what_leant_on_it() {
        let cfg = PushGraspSimConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut scene = Scene::new(&cfg);
        let (x, y) = (-0.5f32, 0.0f32);
        let cube = scene.add_object(
            BlockShape::Cube,
            PALETTE[1],
            Pose::from_parts(Vector::new(x, y, 0.025), Rotation::IDENTITY),
        );
        scene.settle();
        // The cylinder (⌀ 4.5 cm, 5 cm long) on its side, its axis along x tilted up
        // 0.45 rad, one end on the table and the other on the cube's +x face.
        let (tilt, length) = (0.45f32, 0.05);
        let cylinder = scene.add_object(
            BlockShape::Cylinder,
            PALETTE[0],
            Pose::from_parts(
                Vector::new(
                    x + 0.015 + 0.5 * length * tilt.cos(),
                    y,
                    0.02 + 0.5 * length * tilt.sin(),
                ),
                Rotation::from_rotation_y(tilt - std::f32::consts::FRAC_PI_2),
            ),
        );
        scene.settle();
        let start = scene.pose(cylinder).expect("the cylinder").translation;
        // The jaw across the lean (along y) leaves the cylinder to the cube.
        let r = grasp_at_centre(
            &mut scene,
            &cfg,
            cube,
            std::f64::consts::FRAC_PI_2,
            &mut rng,
        );
        assert!(r.success && r.removed == Some(cube), "{r:?}");
        let moved = (scene.pose(cylinder).expect("the cylinder").translation - start).length();
        assert!(moved < 0.03, "the cylinder moved {:.1} mm", 1000.0 * moved);
    }

    /// Regression guard for the grasp physics (the goal, ≥ 95% over ≥ 200
    /// grasps, is measured by `oracle_grasp_rate_200`: 200/200).
    #[test]
    fn oracle_grasps_isolated_blocks() {
        let (ok, failures) = oracle_grasps(24, 9);
        assert!(ok >= 23, "{ok}/24 grasps; failures {failures:?}");
    }

    /// The figure for the notes: `cargo test -p armada-envs --release oracle_grasp_rate_200
    /// -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn oracle_grasp_rate_200() {
        let (ok, failures) = oracle_grasps(200, 2024);
        let mut by_shape = std::collections::BTreeMap::new();
        for (s, note) in &failures {
            *by_shape.entry(format!("{s:?}: {note}")).or_insert(0) += 1;
        }
        eprintln!("oracle grasps: {ok}/200 succeeded; failures {by_shape:?}");
        // The goal the README quotes: at least 95% of isolated grasps.
        assert!(
            ok >= 190,
            "only {ok}/200 oracle grasps succeeded: {by_shape:?}"
        );
    }

    /// The training prism grasped at its centre, `trials` random poses: closing along
    /// its ridge (onto the vertical triangular ends) and across it (onto the two 46°
    /// faces). Returns the successes of each.
    fn prism_grasps(trials: usize, seed: u64) -> (usize, usize) {
        let cfg = PushGraspSimConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut along, mut across) = (0, 0);
        for n in 0..2 * trials {
            let mut scene = Scene::new(&cfg);
            let x = rng.random_range(-0.58..-0.42);
            let y = rng.random_range(-0.08..0.08);
            let yaw = rng.random_range(0.0..std::f32::consts::PI);
            let id = scene.add_object(
                BlockShape::Prism,
                PALETTE[n % 10],
                Pose::from_parts(Vector::new(x, y, 0.03), Rotation::from_rotation_z(yaw)),
            );
            scene.settle();
            // The prism's local x (its base) runs across the sloped faces.
            let ridge = n % 2 == 0;
            let turn = if ridge {
                std::f64::consts::FRAC_PI_2
            } else {
                0.0
            };
            let r = grasp_at_centre(&mut scene, &cfg, id, yaw as f64 + turn, &mut rng);
            let held = r.success && r.removed == Some(id);
            if ridge {
                along += held as usize;
            } else {
                across += held as usize;
            }
        }
        (along, across)
    }

    /// The figure for the notes: `cargo test -p armada-envs --release
    /// prism_grasps_along_and_across -- --ignored --nocapture`. Grasps along the ridge
    /// must hold; the rate across the sloped faces is printed.
    #[test]
    #[ignore]
    fn prism_grasps_along_and_across() {
        let (along, across) = prism_grasps(20, 46);
        eprintln!(
            "prism grasps at the centre: along the ridge {along}/20, across the 46° faces {across}/20"
        );
        assert!(along >= 18, "along the ridge only {along}/20 held");
    }

    /// A push moves the block it meets along (cos θ, sin θ), waking it from sleep.
    #[test]
    fn push_moves_a_block_along_the_push_direction() {
        let cfg = PushGraspSimConfig::default();
        let mut scene = Scene::new(&cfg);
        let id = scene.add_object(
            BlockShape::Cube,
            PALETTE[0],
            Pose::from_parts(Vector::new(-0.5, 0.0, 0.03), Rotation::IDENTITY),
        );
        scene.settle();
        // Let the cube fall asleep: the arm must wake it by touching it.
        let body = scene.object(id).unwrap().body;
        for _ in 0..2000 {
            if scene.world.bodies[body].is_sleeping() {
                break;
            }
            scene.world.step();
        }
        assert!(
            scene.world.bodies[body].is_sleeping(),
            "the cube never slept"
        );
        let mut rig = ArmRig::new(&mut scene, &cfg, nalgebra::Vector3::from(HOME)).unwrap();
        scene.update_queries();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let cam = Camera::from_config(&cfg);
        let hm = Heightmap::from_camera(&cam.render(&scene, 0.0, &mut rng), &cam, &cfg);
        // Start 5 cm on the −y side of the cube, push towards +y (θ = 90°).
        let col = ((-0.5 - cfg.workspace_x[0]) / cfg.heightmap_resolution) as usize;
        let row = ((-0.06 - cfg.workspace_y[0]) / cfg.heightmap_resolution) as usize;
        let before = scene.pose(id).unwrap().translation;
        let r = push(
            &mut rig,
            &mut scene,
            &hm,
            &cfg,
            row,
            col,
            std::f64::consts::FRAC_PI_2,
        );
        assert!(!r.unreachable, "{r:?}");
        scene.settle();
        let after = scene.pose(id).unwrap().translation;
        assert!(after.y - before.y > 0.02, "moved {:?}", after - before);
        assert!(
            (after.x - before.x).abs() < 0.03,
            "moved {:?}",
            after - before
        );
    }
}
