//! A scripted policy that reads ground-truth poses: it validates the physics (can the
//! simulated robot clear clutter at all?) and can serve as a baseline or demonstrator.

use super::env::{PgAction, PushGraspEnv};
use crate::sim::Scene;
use crate::sim::shapes::BlockShape;
use armada_common::wire::Primitive;
use rapier3d::prelude::*;
use std::collections::HashMap;

/// Jaw angle for a block: across its flat faces (the local axis that has them), or,
/// when that axis stands vertical, across its narrowest horizontal width.
pub fn grasp_angle(scene: &Scene, id: u32) -> f64 {
    let (Some(o), Some(pose)) = (scene.object(id), scene.pose(id)) else {
        return 0.0;
    };
    let local = match o.shape {
        BlockShape::Prism | BlockShape::Arch | BlockShape::HalfCylinder | BlockShape::Slab => {
            Vector::Y
        }
        _ => Vector::X,
    };
    let a = pose.rotation * local;
    if a.z.abs() < 0.7 {
        return (a.y as f64).atan2(a.x as f64);
    }
    let aabb = o.shape.shape().compute_local_aabb();
    let corners: Vec<Vector> = (0..8)
        .map(|i| {
            pose.transform_point(Vector::new(
                if i & 1 == 0 { aabb.mins.x } else { aabb.maxs.x },
                if i & 2 == 0 { aabb.mins.y } else { aabb.maxs.y },
                if i & 4 == 0 { aabb.mins.z } else { aabb.maxs.z },
            ))
        })
        .collect();
    let width = |t: f64| {
        let d = Vector::new(t.cos() as f32, t.sin() as f32, 0.0);
        let (lo, hi) = corners.iter().fold((f32::MAX, f32::MIN), |(lo, hi), c| {
            let p = c.dot(d);
            (lo.min(p), hi.max(p))
        });
        hi - lo
    };
    (0..64)
        .map(|k| k as f64 * std::f64::consts::PI / 64.0)
        .min_by(|a, b| width(*a).total_cmp(&width(*b)))
        .unwrap_or(0.0)
}

/// The oracle's clutter policy: grasp the highest block, at its centre, across its flat
/// faces; a block whose grasp failed `push_after` times is pushed away from the nearest
/// other block first. `failures` counts failed grasps per block id.
pub fn action(
    env: &PushGraspEnv,
    failures: &HashMap<u32, u32>,
    push_after: u32,
) -> Option<PgAction> {
    let scene = env.scene();
    let cfg = &env.cfg;
    let centre = |id: u32| scene.pose(id).map(|p| p.translation);
    let target = scene
        .objects
        .iter()
        .filter_map(|o| centre(o.id).map(|p| (o.id, p)))
        .max_by(|a, b| a.1.z.total_cmp(&b.1.z))?;
    let (id, p) = target;
    let res = cfg.heightmap_resolution;
    let to_cell = |x: f32, y: f32| {
        let col =
            ((x as f64 - cfg.workspace_x[0]) / res).clamp(0.0, env.observe().cols as f64 - 1.0);
        let row =
            ((y as f64 - cfg.workspace_y[0]) / res).clamp(0.0, env.observe().rows as f64 - 1.0);
        (row as usize, col as usize)
    };
    let step = std::f64::consts::TAU / cfg.num_rotations as f64;
    if failures.get(&id).copied().unwrap_or(0) >= push_after {
        // Push from the far side of the nearest neighbour through the block, away from it.
        let neighbour = scene
            .objects
            .iter()
            .filter(|o| o.id != id)
            .filter_map(|o| centre(o.id))
            .min_by(|a, b| (*a - p).length().total_cmp(&(*b - p).length()));
        let dir = match neighbour {
            Some(n) => (p - n).with_z(0.0).normalize_or_zero(),
            None => Vector::X,
        };
        let theta = (dir.y as f64).atan2(dir.x as f64);
        let start = p - dir * 0.06;
        let (row, col) = to_cell(start.x, start.y);
        let k =
            ((theta.rem_euclid(std::f64::consts::TAU)) / step).round() as u32 % cfg.num_rotations;
        return Some(PgAction {
            primitive: Primitive::Push,
            rotation: k,
            row,
            col,
        });
    }
    let theta = grasp_angle(scene, id).rem_euclid(std::f64::consts::TAU);
    let k = (theta / step).round() as u32 % cfg.num_rotations;
    let (row, col) = to_cell(p.x, p.y);
    Some(PgAction {
        primitive: Primitive::Grasp,
        rotation: k,
        row,
        col,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::push_grasp::Scenario;
    use armada_common::config::PushGraspSimConfig;

    /// One REFERENCE §11 run with the oracle: ends when the workspace is clear or after
    /// more than 10 consecutive actions without change. Returns (cleared, grasps, successes).
    fn run(seed: u64) -> (bool, u32, u32) {
        let cfg = PushGraspSimConfig::default();
        let mut env = PushGraspEnv::new(
            &cfg,
            Scenario::Random {
                count: 10,
                novel: false,
            },
            seed,
        )
        .expect("env");
        let n = env.scene().objects.len() as u32;
        let mut failures: HashMap<u32, u32> = HashMap::new();
        let (mut grasps, mut ok, mut no_change) = (0, 0, 0);
        for _ in 0..60 {
            let Some(a) = action(&env, &failures, 2) else {
                break;
            };
            let target = env
                .scene()
                .objects
                .iter()
                .map(|o| {
                    (
                        o.id,
                        env.scene().pose(o.id).map_or(0.0, |p| p.translation.z),
                    )
                })
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(id, _)| id);
            let out = env.step(&a).expect("valid action");
            if a.primitive == Primitive::Grasp {
                grasps += 1;
                if out.grasp_success {
                    ok += 1;
                } else if let Some(id) = target {
                    *failures.entry(id).or_default() += 1;
                }
            } else if let Some(id) = target {
                failures.remove(&id);
            }
            no_change = if out.change { 0 } else { no_change + 1 };
            if env.scene().objects.is_empty() || no_change > 10 {
                break;
            }
        }
        (ok >= n, grasps, ok)
    }

    /// The figure for the notes: `cargo test -p armada-actor --release
    /// oracle_clears_clutter_30 -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn oracle_clears_clutter_30() {
        let mut cleared = 0;
        let (mut g, mut s) = (0, 0);
        for seed in 0..30 {
            let (c, grasps, ok) = run(seed);
            cleared += c as u32;
            g += grasps;
            s += ok;
            eprintln!("run {seed}: cleared {c}, {ok}/{grasps} grasps");
        }
        eprintln!("oracle clutter: {cleared}/30 runs cleared; grasp success {s}/{g}");
    }

    #[test]
    fn oracle_makes_progress_on_clutter() {
        let (_, grasps, ok) = run(1);
        assert!(grasps > 0 && ok > 0, "{ok}/{grasps}");
    }
}
