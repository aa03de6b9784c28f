//! A scripted policy that reads ground-truth poses: it validates the physics (can the
//! simulated robot clear clutter at all?) and can serve as a baseline or demonstrator.

use super::env::{PgAction, PushGraspEnv};
use crate::sim::Scene;
use crate::sim::gripper::FINGER;
use crate::sim::shapes::BlockShape;
use armada_core::wire::Primitive;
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
    let cs = corners(scene, id);
    let width = |t: f64| {
        let (behind, ahead) = extent(
            &cs,
            pose.translation,
            Vector::new(t.cos() as f32, t.sin() as f32, 0.0),
        );
        behind + ahead
    };
    (0..64)
        .map(|k| k as f64 * std::f64::consts::PI / 64.0)
        .min_by(|a, b| width(*a).total_cmp(&width(*b)))
        .unwrap_or(0.0)
}

/// The rotation index (of angle step `step`) nearest block `id`'s [`grasp_angle`],
/// modulo a half turn.
fn best_rotation(scene: &Scene, id: u32, step: f64) -> u32 {
    (grasp_angle(scene, id).rem_euclid(std::f64::consts::PI) / step).round() as u32
}

/// Margin kept between a finger and any other block on the way down, metres.
const FINGER_MARGIN: f32 = 0.003;
/// Widest block the open jaw takes, as a share of the stroke (room for the fingers'
/// approach error).
const MAX_WIDTH_SHARE: f32 = 0.88;
/// Half size of the closed fingers' footprint that must be clear where a push starts
/// (fingers 2 × 1 cm thick, 2 cm wide, plus margin), metres.
const PUSH_FOOTPRINT: f32 = 0.013;
/// Gap between the block and the fingers where a push starts, metres (the push height is
/// the maximum over ±1 cm around the start: this keeps the block out of that window).
const PUSH_GAP: f32 = 0.016;
/// How far a push moves the block it meets, roughly (push length minus the gap), metres.
const PUSH_TRAVEL: f32 = 0.07;
/// Margin a pushed block keeps from the workspace edge, metres.
const EDGE_MARGIN: f32 = 0.03;

/// The corners of a block's bounding box in the world.
fn corners(scene: &Scene, id: u32) -> Vec<Vector> {
    let (Some(o), Some(pose)) = (scene.object(id), scene.pose(id)) else {
        return vec![];
    };
    let aabb = o.shape.shape().compute_local_aabb();
    (0..8)
        .map(|i| {
            pose.transform_point(Vector::new(
                if i & 1 == 0 { aabb.mins.x } else { aabb.maxs.x },
                if i & 2 == 0 { aabb.mins.y } else { aabb.maxs.y },
                if i & 4 == 0 { aabb.mins.z } else { aabb.maxs.z },
            ))
        })
        .collect()
}

/// Extent of a block from its centre along the horizontal direction `d`: (behind, ahead).
fn extent(corners: &[Vector], centre: Vector, d: Vector) -> (f32, f32) {
    corners.iter().fold((0f32, 0f32), |(lo, hi), c| {
        let p = (*c - centre).dot(d);
        (lo.max(-p), hi.max(p))
    })
}

/// Whether a vertical box (half sizes `hx` along `x_dir`, `hy` across, from `z0` up to
/// `z1`) centred at (x, y) is free of every block but `except`.
fn column_clear(
    scene: &Scene,
    at: Vector,
    x_dir: Vector,
    half: [f32; 2],
    z: [f32; 2],
    except: Option<u32>,
) -> bool {
    let theta = x_dir.y.atan2(x_dir.x);
    let centre = Vector::new(at.x, at.y, (z[0] + z[1]) / 2.0);
    let pose = Pose::from_parts(centre, Rotation::from_rotation_z(theta));
    let cuboid = Cuboid::new(Vector::new(half[0], half[1], (z[1] - z[0]) / 2.0));
    let q = scene.query_pipeline();
    q.intersect_shape(pose, &cuboid)
        .filter_map(|(h, _)| scene.object_of(h))
        .all(|other| Some(other) == except)
}

/// Whether both open fingers' paths down to `tip`, either side of `at` along the jaw
/// axis `d`, are free of every block but `except` (with `FINGER_MARGIN`).
fn fingers_clear(env: &PushGraspEnv, at: Vector, d: Vector, tip: f32, except: Option<u32>) -> bool {
    let offset = env.cfg.gripper_max_opening as f32 / 2.0 + FINGER[0] / 2.0;
    [1.0f32, -1.0].iter().all(|side| {
        column_clear(
            env.scene(),
            at + d * (side * offset),
            d,
            [
                FINGER[0] / 2.0 + FINGER_MARGIN,
                FINGER[1] / 2.0 + FINGER_MARGIN,
            ],
            [tip, tip + 0.3],
            except,
        )
    })
}

/// A grasp of block `id` the oracle expects to work: jaw rotation index and cell, with
/// the block narrower than the stroke across the jaw and both open fingers' paths down
/// clear of every other block. Jaw angles are tried from the block's best one outwards.
fn clear_grasp(env: &PushGraspEnv, id: u32) -> Option<(u32, Vector)> {
    let scene = env.scene();
    let cfg = &env.cfg;
    let p = scene.pose(id)?.translation;
    let cs = corners(scene, id);
    let top = cs.iter().map(|c| c.z).fold(0f32, f32::max);
    let tip =
        (top - cfg.grasp_depth as f32).max((cfg.workspace_z[0] + cfg.grasp_min_height) as f32);
    let n = cfg.num_rotations;
    let step = std::f64::consts::TAU / n as f64;
    let best = best_rotation(scene, id, step);
    let open = cfg.gripper_max_opening as f32;
    // The jaw is symmetric: rotations k and k + n/2 are the same grasp.
    let half_turn = (n / 2).max(1);
    (0..half_turn)
        .map(|i| {
            // best, best + 1, best − 1, best + 2, … (mod n/2)
            let off = i.div_ceil(2);
            let k = if i % 2 == 1 {
                best + off
            } else {
                best + half_turn - off
            };
            k % half_turn
        })
        .find_map(|k| {
            let theta = k as f64 * step;
            let d = Vector::new(theta.cos() as f32, theta.sin() as f32, 0.0);
            let (lo, hi) = extent(&cs, p, d);
            if lo + hi > MAX_WIDTH_SHARE * open {
                return None;
            }
            fingers_clear(env, p, d, tip, Some(id)).then_some((k, p))
        })
        .or_else(|| part_grasp(env, id))
}

/// Spacing of the points on a block that [`part_grasp`] tries, metres.
const PART_STEP: f32 = 0.005;

/// A grasp of one part of block `id` when no grasp across the whole block fits the jaw
/// (a ring's bar with one finger in its hole, a cross's arm, a cup's wall): at the jaw
/// angle nearest square to the block's faces, the point on it nearest its centre whose
/// two open fingers' paths down are clear of every block (this one included), whose
/// closing span meets no other block and, next to the fingers, not this one either (the
/// part grasped is narrower than the stroke). Returns the jaw rotation index and the
/// grasped point.
fn part_grasp(env: &PushGraspEnv, id: u32) -> Option<(u32, Vector)> {
    let scene = env.scene();
    let cfg = &env.cfg;
    let centre = scene.pose(id)?.translation;
    let cs = corners(scene, id);
    let (lo, hi) = cs.iter().fold(
        (Vector::splat(f32::MAX), Vector::splat(f32::MIN)),
        |(lo, hi), c| (lo.min(*c), hi.max(*c)),
    );
    let q = scene.query_pipeline();
    let top = cfg.workspace_z[1] as f32 + 0.1;
    // Points on the block's top surface, nearest its centre first.
    let mut points: Vec<Vector> = vec![];
    let (nx, ny) = (
        ((hi.x - lo.x) / PART_STEP).ceil() as usize,
        ((hi.y - lo.y) / PART_STEP).ceil() as usize,
    );
    for i in 0..=nx {
        for j in 0..=ny {
            let (x, y) = (lo.x + i as f32 * PART_STEP, lo.y + j as f32 * PART_STEP);
            let ray = Ray::new(Vector::new(x, y, top), -Vector::Z);
            if let Some((h, hit)) = q.cast_ray(&ray, 10.0, true)
                && scene.object_of(h) == Some(id)
            {
                points.push(Vector::new(x, y, top - hit));
            }
        }
    }
    let flat = |v: Vector| v.with_z(0.0);
    points.sort_by(|a, b| {
        (flat(*a) - flat(centre))
            .length()
            .total_cmp(&(flat(*b) - flat(centre)).length())
    });
    let n = cfg.num_rotations;
    let half_turn = (n / 2).max(1);
    let step = std::f64::consts::TAU / n as f64;
    let open = cfg.gripper_max_opening as f32;
    let floor = (cfg.workspace_z[0] + cfg.grasp_min_height) as f32;
    // Jaw angles square to the block's faces first (its best angle and the one across
    // it): closing obliquely on a bar's edges lets it turn out of the fingers. Within
    // one angle, points nearest the centre first.
    let best = best_rotation(scene, id, step);
    let quarter = (half_turn / 2).max(1);
    let off_square = |k: u32| {
        let d = (k + half_turn - best % half_turn) % quarter;
        d.min(quarter - d)
    };
    let mut angles: Vec<u32> = (0..half_turn).collect();
    angles.sort_by_key(|k| off_square(*k));
    angles.iter().find_map(|&k| {
        let theta = k as f64 * step;
        points.iter().find_map(|p| {
            let tip = (p.z - cfg.grasp_depth as f32).max(floor);
            let d = Vector::new(theta.cos() as f32, theta.sin() as f32, 0.0);
            // The block spans at most MAX_WIDTH_SHARE of the opening: the outer ends
            // of the span, next to each finger, are free of it too.
            let end = open / 2.0 * (1.0 - MAX_WIDTH_SHARE) / 2.0;
            let ends_clear = [1.0f32, -1.0].iter().all(|side| {
                column_clear(
                    scene,
                    *p + d * (side * (open / 2.0 - end)),
                    d,
                    [end, FINGER[1] / 2.0],
                    [tip, tip + 0.3],
                    None,
                )
            });
            let span_only_this = column_clear(
                scene,
                *p,
                d,
                [open / 2.0, FINGER[1] / 2.0],
                [tip, tip + 0.3],
                Some(id),
            );
            (fingers_clear(env, *p, d, tip, None) && ends_clear && span_only_this)
                .then_some((k, p.with_z(centre.z)))
        })
    })
}

/// A push that moves block `id` into free space: direction index, the start point and a
/// score (the distance from the block's expected new position to the nearest other block).
fn separating_push(env: &PushGraspEnv, id: u32) -> Option<(u32, Vector, f32)> {
    let scene = env.scene();
    let cfg = &env.cfg;
    let p = scene.pose(id)?.translation;
    let cs = corners(scene, id);
    let others: Vec<Vector> = scene
        .objects
        .iter()
        .filter(|o| o.id != id)
        .filter_map(|o| scene.pose(o.id).map(|q| q.translation))
        .collect();
    let n = cfg.num_rotations;
    let step = std::f64::consts::TAU / n as f64;
    (0..n)
        .filter_map(|k| {
            let theta = k as f64 * step;
            let d = Vector::new(theta.cos() as f32, theta.sin() as f32, 0.0);
            let (behind, ahead) = extent(&cs, p, d);
            let start = p - d * (behind + PUSH_GAP + PUSH_FOOTPRINT);
            let moved = p + d * PUSH_TRAVEL;
            let inside = |v: f32, r: [f64; 2], m: f32| v > r[0] as f32 + m && v < r[1] as f32 - m;
            let edge = EDGE_MARGIN + ahead.max(behind);
            if !(inside(moved.x, cfg.workspace_x, edge)
                && inside(moved.y, cfg.workspace_y, edge)
                && inside(start.x, cfg.workspace_x, PUSH_FOOTPRINT)
                && inside(start.y, cfg.workspace_y, PUSH_FOOTPRINT))
            {
                return None;
            }
            if !column_clear(
                scene,
                start,
                d,
                [PUSH_FOOTPRINT + 0.01, PUSH_FOOTPRINT + 0.01],
                [0.002, 0.4],
                None,
            ) {
                return None;
            }
            let room = others
                .iter()
                .map(|o| (o.with_z(0.0) - moved.with_z(0.0)).length())
                .fold(f32::MAX, f32::min);
            Some((k, start, room))
        })
        .max_by(|a, b| a.2.total_cmp(&b.2))
}

/// The oracle's clutter policy, from ground-truth poses: grasp the highest block whose
/// grasp is clear (narrow enough across the jaw, both fingers' paths down free of other
/// blocks) and that has not failed `push_after` times; when none is, push the block that
/// the best push moves into the most free space. `failures` counts failed grasps per
/// block id. Returns the action and the block it is aimed at.
pub fn action(
    env: &PushGraspEnv,
    failures: &HashMap<u32, u32>,
    push_after: u32,
) -> Option<(PgAction, u32)> {
    let scene = env.scene();
    let cfg = &env.cfg;
    let res = cfg.heightmap_resolution;
    let to_cell = |p: Vector| {
        let col =
            ((p.x as f64 - cfg.workspace_x[0]) / res).clamp(0.0, env.observe().cols as f64 - 1.0);
        let row =
            ((p.y as f64 - cfg.workspace_y[0]) / res).clamp(0.0, env.observe().rows as f64 - 1.0);
        (row.round() as usize, col.round() as usize)
    };
    let mut by_height: Vec<(u32, f32)> = scene
        .objects
        .iter()
        .filter_map(|o| scene.pose(o.id).map(|p| (o.id, p.translation.z)))
        .collect();
    by_height.sort_by(|a, b| b.1.total_cmp(&a.1));
    let grasp = by_height
        .iter()
        .filter(|(id, _)| failures.get(id).copied().unwrap_or(0) < push_after)
        .find_map(|(id, _)| clear_grasp(env, *id).map(|g| (*id, g)));
    if let Some((id, (k, p))) = grasp {
        let (row, col) = to_cell(p);
        let a = PgAction {
            primitive: Primitive::Grasp,
            rotation: k,
            row,
            col,
        };
        return Some((a, id));
    }
    let (id, (k, start, _)) = by_height
        .iter()
        .filter_map(|(id, _)| separating_push(env, *id).map(|s| (*id, s)))
        .max_by(|a, b| a.1.2.total_cmp(&b.1.2))?;
    let (row, col) = to_cell(start);
    let a = PgAction {
        primitive: Primitive::Push,
        rotation: k,
        row,
        col,
    };
    Some((a, id))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::push_grasp::Scenario;
    use armada_core::config::PushGraspSimConfig;

    /// One docs/reference.md §11 run with the oracle: ends when the workspace is clear or after
    /// more than 10 consecutive actions without change. Returns (cleared, grasps, successes).
    fn run(seed: u64, novel: bool) -> (bool, u32, u32) {
        let cfg = PushGraspSimConfig::default();
        let mut env =
            PushGraspEnv::new(&cfg, Scenario::Random { count: 10, novel }, seed).expect("env");
        let n = env.scene().objects.len() as u32;
        let mut failures: HashMap<u32, u32> = HashMap::new();
        let (mut grasps, mut ok, mut no_change) = (0, 0, 0);
        for _ in 0..60 {
            let Some((a, target)) = action(&env, &failures, 2) else {
                break;
            };
            let target = Some(target);
            let out = env.step(&a).expect("valid action");
            if std::env::var("ORACLE_TRACE").is_ok() {
                eprintln!(
                    "  {:?} k{} ({}, {}) target {target:?} {:?}: {} left {} out {:?} change {}",
                    a.primitive,
                    a.rotation,
                    a.row,
                    a.col,
                    target.and_then(|t| env.scene().object(t)).map(|o| o.shape),
                    out.note,
                    out.objects_left,
                    out.left_workspace,
                    out.change
                );
            }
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

    /// Oracle runs of seeds 0–29: (runs cleared, grasps, successful grasps), each run
    /// printed.
    fn thirty_runs(novel: bool) -> (u32, u32, u32) {
        let (mut cleared, mut g, mut s) = (0, 0, 0);
        for seed in 0..30 {
            let (c, grasps, ok) = run(seed, novel);
            cleared += c as u32;
            g += grasps;
            s += ok;
            eprintln!("run {seed}: cleared {c}, {ok}/{grasps} grasps");
        }
        (cleared, g, s)
    }

    /// The figure for the notes: `cargo test -p armada-envs --release
    /// oracle_clears_clutter_30 -- --ignored --nocapture` (`ORACLE_TRACE=1` prints every
    /// action).
    #[test]
    #[ignore]
    fn oracle_clears_clutter_30() {
        let (cleared, g, s) = thirty_runs(false);
        eprintln!("oracle clutter: {cleared}/30 runs cleared; grasp success {s}/{g}");
        // The goal the README quotes: at least 90% of clutter runs cleared.
        assert!(cleared >= 27, "only {cleared}/30 clutter runs cleared");
    }

    /// Can the simulated robot clear clutter of the novel shapes (rings, cups, crosses,
    /// L shapes, wedges, ellipsoids) at all? The oracle grasps a part of a block where the
    /// whole does not fit the jaw. `cargo test -p armada-envs --release
    /// oracle_clears_novel_clutter_30 -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn oracle_clears_novel_clutter_30() {
        let (cleared, g, s) = thirty_runs(true);
        eprintln!("oracle novel clutter: {cleared}/30 runs cleared; grasp success {s}/{g}");
        // The same goal as for the training shapes: at least 90% of the runs cleared
        // (28 of 30 clear, grasp success 70%). A ring is held when the jaw closes square
        // across one bar, one finger in its hole (`a_ring_grasped_by_one_bar_holds`);
        // closing obliquely, it turns out of the fingers.
        assert!(
            cleared >= 27,
            "only {cleared}/30 novel clutter runs cleared"
        );
    }

    /// Regression guard: the oracle clears two 10-object scenes (28 of seeds 0–29 clear).
    #[test]
    fn oracle_clears_clutter() {
        for seed in [0, 4] {
            let (cleared, grasps, ok) = run(seed, false);
            assert!(cleared, "seed {seed}: {ok}/{grasps} grasps");
        }
    }
}
