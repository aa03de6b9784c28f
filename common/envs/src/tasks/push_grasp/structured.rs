//! Procedurally generated structured training scenes (not in docs/reference.md, whose
//! training scenes are random drops only): rows, grids, tight clusters and pairs of
//! blocks pressed against each other, where no single block can be grasped until a
//! push separates it. Every scene is drawn from the seed; nothing is read from the
//! test arrangements.

use super::PlacedObject;
use crate::sim::shapes::{BlockShape, PALETTE};
use armada_core::config::PushGraspSimConfig;
use rand::Rng;
use rapier3d::prelude::*;

/// The kinds of structure a scene is drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pattern {
    /// 3–6 blocks in a line, touching or a few millimetres apart.
    Row,
    /// A 2×2 to 3×3 grid of blocks, touching or a few millimetres apart.
    Grid,
    /// 4–8 blocks packed at random into a small disc.
    Cluster,
    /// Two or three pairs of blocks, each pair side by side.
    Pairs,
}

impl Pattern {
    pub const ALL: [Pattern; 4] = [
        Pattern::Row,
        Pattern::Grid,
        Pattern::Cluster,
        Pattern::Pairs,
    ];
}

/// Largest gap between neighbouring blocks of a row or grid, metres.
const MAX_GAP_M: f64 = 0.004;
/// Blocks' centres keep this distance from the workspace edges, metres.
const EDGE_MARGIN_M: f64 = 0.06;

/// How a group's cuboids rest on the table: as their mesh does, or turned 90° about
/// their own x or y axis (`sim.push-grasp.structured_turned_faces_fraction`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RestingFace {
    Mesh,
    TurnedX,
    TurnedY,
}

impl RestingFace {
    /// The turn (about x, then y; radians) that `shape` gets: cuboids only, whose every
    /// face is a stable one; other shapes rest as their mesh does.
    fn tilt(self, shape: BlockShape) -> [f64; 2] {
        let cuboid = matches!(
            shape,
            BlockShape::Tile | BlockShape::Slab | BlockShape::Cube | BlockShape::LongBlock
        );
        match (cuboid, self) {
            (false, _) | (_, RestingFace::Mesh) => [0.0, 0.0],
            (_, RestingFace::TurnedX) => [std::f64::consts::FRAC_PI_2, 0.0],
            (_, RestingFace::TurnedY) => [0.0, std::f64::consts::FRAC_PI_2],
        }
    }
}

/// The rotation of a block tilted by `tilt` (about x, then y) and turned by `yaw`
/// about the vertical.
fn rotation(tilt: [f64; 2], yaw: f64) -> Rotation {
    Rotation::from_rotation_z(yaw as f32)
        * Rotation::from_rotation_x(tilt[0] as f32)
        * Rotation::from_rotation_y(tilt[1] as f32)
}

/// Footprint (x, y extents, metres) of `shape` tilted by `tilt` and turned by `yaw`
/// about the vertical.
fn footprint(shape: BlockShape, tilt: [f64; 2], yaw: f64) -> (f64, f64) {
    let aabb = shape
        .shape()
        .compute_aabb(&Pose::from_rotation(rotation(tilt, yaw)));
    (
        (aabb.maxs.x - aabb.mins.x) as f64,
        (aabb.maxs.y - aabb.mins.y) as f64,
    )
}

/// One block of a group in the group's own frame.
struct Local {
    shape: BlockShape,
    /// The turn about the block's x, then y axis that sets the face it rests on.
    tilt: [f64; 2],
    x: f64,
    y: f64,
    yaw: f64,
}

/// Draws one structured group of at most `max_objects` blocks (at least one) from
/// `shapes`, placed and turned at random inside the workspace.
pub fn generate(
    cfg: &PushGraspSimConfig,
    shapes: &[BlockShape],
    max_objects: usize,
    rng: &mut impl Rng,
) -> Vec<PlacedObject> {
    let pattern = Pattern::ALL[rng.random_range(0..Pattern::ALL.len())];
    generate_pattern(cfg, shapes, pattern, max_objects, rng)
}

/// As [`generate`] for one `pattern`.
pub fn generate_pattern(
    cfg: &PushGraspSimConfig,
    shapes: &[BlockShape],
    pattern: Pattern,
    max_objects: usize,
    rng: &mut impl Rng,
) -> Vec<PlacedObject> {
    let max_objects = max_objects.max(1);
    // Half the groups use one shape throughout (the hardest to tell apart).
    let single = rng
        .random_bool(0.5)
        .then(|| shapes[rng.random_range(0..shapes.len())]);
    let draw = |rng: &mut dyn rand::RngCore| {
        single.unwrap_or_else(|| shapes[rng.random_range(0..shapes.len())])
    };
    // Blocks of a row or grid are axis-aligned in the group's frame, all at 0 or 90°.
    let yaw0 = if rng.random_bool(0.5) {
        0.0
    } else {
        std::f64::consts::FRAC_PI_2
    };
    let turned = cfg.structured_turned_faces_fraction.clamp(0.0, 1.0);
    let face = if turned > 0.0 && rng.random_bool(turned) {
        if rng.random_bool(0.5) {
            RestingFace::TurnedX
        } else {
            RestingFace::TurnedY
        }
    } else {
        RestingFace::Mesh
    };
    let mut local = vec![];
    match pattern {
        Pattern::Row | Pattern::Grid => {
            let (nr, nc) = match pattern {
                Pattern::Row => (1, rng.random_range(3..=6usize)),
                _ => (rng.random_range(2..=3usize), rng.random_range(2..=3usize)),
            };
            let cells: Vec<BlockShape> = (0..nr * nc).map(|_| draw(rng)).collect();
            // One pitch per axis: the largest footprint plus a gap.
            let (mut px, mut py) = (0.0f64, 0.0f64);
            for &s in &cells {
                let (fx, fy) = footprint(s, face.tilt(s), yaw0);
                px = px.max(fx);
                py = py.max(fy);
            }
            let gap_x = rng.random_range(0.0..MAX_GAP_M);
            let gap_y = rng.random_range(0.0..MAX_GAP_M);
            // The centres must fit the workspace at any turn: columns, then rows, are
            // dropped until the group's half-diagonal does (six long blocks lying in a
            // row would not).
            let limit = ((cfg.workspace_x[1] - cfg.workspace_x[0])
                .min(cfg.workspace_y[1] - cfg.workspace_y[0])
                / 2.0
                - EDGE_MARGIN_M)
                .max(0.0);
            let half = |n: usize, pitch: f64| (n - 1) as f64 / 2.0 * pitch;
            let (mut nr, mut nc) = (nr, nc);
            while nr * nc > 1 && half(nc, px + gap_x).hypot(half(nr, py + gap_y)) > limit {
                if nc >= nr {
                    nc -= 1;
                } else {
                    nr -= 1;
                }
            }
            for (i, &shape) in cells.iter().take(nr * nc).enumerate().take(max_objects) {
                let (r, c) = (i / nc, i % nc);
                local.push(Local {
                    shape,
                    tilt: face.tilt(shape),
                    x: (c as f64 - (nc - 1) as f64 / 2.0) * (px + gap_x),
                    y: (r as f64 - (nr - 1) as f64 / 2.0) * (py + gap_y),
                    yaw: yaw0,
                });
            }
        }
        Pattern::Cluster => {
            let n = rng.random_range(4..=8usize).min(max_objects);
            let radius = 0.03 + 0.012 * n as f64;
            for _ in 0..n {
                let shape = draw(rng);
                let yaw = rng.random_range(0.0..std::f64::consts::TAU);
                let tilt = face.tilt(shape);
                let (fx, fy) = footprint(shape, tilt, yaw);
                // Touching is allowed, overlapping footprints are not.
                for _ in 0..60 {
                    let (x, y) = (
                        rng.random_range(-radius..radius),
                        rng.random_range(-radius..radius),
                    );
                    let free = local.iter().all(|o: &Local| {
                        let (ox, oy) = footprint(o.shape, o.tilt, o.yaw);
                        (x - o.x).abs() >= (fx + ox) / 2.0 || (y - o.y).abs() >= (fy + oy) / 2.0
                    });
                    if free {
                        local.push(Local {
                            shape,
                            tilt,
                            x,
                            y,
                            yaw,
                        });
                        break;
                    }
                }
            }
        }
        Pattern::Pairs => {
            let pairs = rng.random_range(2..=3usize);
            let spread = 0.12;
            'pairs: for _ in 0..pairs {
                let (a, b) = (draw(rng), draw(rng));
                let yaw = rng.random_range(0.0..std::f64::consts::PI);
                let (ax, _) = footprint(a, face.tilt(a), 0.0);
                let (bx, _) = footprint(b, face.tilt(b), 0.0);
                let half = (ax + bx) / 4.0 + rng.random_range(0.0..MAX_GAP_M) / 2.0;
                for _ in 0..60 {
                    let (cx, cy) = (
                        rng.random_range(-spread..spread),
                        rng.random_range(-spread..spread),
                    );
                    let far = local
                        .iter()
                        .all(|o: &Local| (o.x - cx).hypot(o.y - cy) > 0.11);
                    if far {
                        let (s, c) = yaw.sin_cos();
                        for (shape, d) in [(a, -half), (b, half)] {
                            local.push(Local {
                                shape,
                                tilt: face.tilt(shape),
                                x: cx + c * d,
                                y: cy + s * d,
                                yaw,
                            });
                        }
                        if local.len() + 2 > max_objects {
                            break 'pairs;
                        }
                        continue 'pairs;
                    }
                }
            }
        }
    }
    local.truncate(max_objects);
    place(cfg, &local, rng)
}

/// Largest offset of an aligned group's turn from the jaw's angle, radians (2°).
const ALIGNED_JITTER_RAD: f64 = 0.035;

/// Turns the group about its centre and moves it to a random point that keeps every
/// block inside the workspace (the centre of the workspace when none does). With
/// probability `structured_aligned_fraction` the turn is one of the jaw's angles
/// (a multiple of 360°/`num_rotations`, within ±2°), otherwise uniform.
fn place(cfg: &PushGraspSimConfig, local: &[Local], rng: &mut impl Rng) -> Vec<PlacedObject> {
    let aligned = cfg.structured_aligned_fraction.clamp(0.0, 1.0);
    let turn = if aligned > 0.0 && rng.random_bool(aligned) {
        let step = std::f64::consts::TAU / cfg.num_rotations.max(1) as f64;
        rng.random_range(0..cfg.num_rotations.max(1)) as f64 * step
            + rng.random_range(-ALIGNED_JITTER_RAD..=ALIGNED_JITTER_RAD)
    } else {
        rng.random_range(0.0..std::f64::consts::TAU)
    };
    let (s, c) = turn.sin_cos();
    let reach = local.iter().map(|o| o.x.hypot(o.y)).fold(0.0f64, f64::max);
    let mut span = |lim: [f64; 2]| {
        let (lo, hi) = (
            lim[0] + EDGE_MARGIN_M + reach,
            lim[1] - EDGE_MARGIN_M - reach,
        );
        if lo < hi {
            rng.random_range(lo..hi)
        } else {
            (lim[0] + lim[1]) / 2.0
        }
    };
    let (cx, cy) = (span(cfg.workspace_x), span(cfg.workspace_y));
    local
        .iter()
        .enumerate()
        .map(|(i, o)| {
            // Rz(world_turn)·Rx·Ry·Rz(euler[2]): a tilted block is turned about the
            // world's vertical after its tilt, as `rotation` has it.
            let (euler, world_turn) = if o.tilt == [0.0, 0.0] {
                ([0.0, 0.0, o.yaw + turn], 0.0)
            } else {
                ([o.tilt[0], o.tilt[1], 0.0], o.yaw + turn)
            };
            PlacedObject {
                shape: o.shape,
                colour: PALETTE[i % PALETTE.len()],
                position: [cx + c * o.x - s * o.y, cy + s * o.x + c * o.y, 0.0],
                euler,
                world_turn,
                lower_to_table: true,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn every_pattern_stays_inside_the_workspace_and_the_seed_repeats_it() {
        for (pattern, turned) in Pattern::ALL.into_iter().flat_map(|p| [(p, 0.0), (p, 0.5)]) {
            let cfg = PushGraspSimConfig {
                structured_turned_faces_fraction: turned,
                ..Default::default()
            };
            for seed in 0..20 {
                let draw = |seed| {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    generate_pattern(&cfg, &BlockShape::TRAINING, pattern, 10, &mut rng)
                };
                let objects = draw(seed);
                assert_eq!(objects, draw(seed), "{pattern:?}");
                assert!(!objects.is_empty() && objects.len() <= 10, "{pattern:?}");
                for o in &objects {
                    let [x, y, _] = o.position;
                    assert!(
                        (cfg.workspace_x[0]..=cfg.workspace_x[1]).contains(&x)
                            && (cfg.workspace_y[0]..=cfg.workspace_y[1]).contains(&y),
                        "{pattern:?} seed {seed}: ({x}, {y})"
                    );
                }
            }
        }
    }

    /// With `structured_aligned_fraction = 1` every row and grid is turned to one of
    /// the jaw's angles, within 2°; with 0 the turns spread over the whole circle.
    #[test]
    fn aligned_groups_are_turned_to_the_jaws_angles() {
        let off_grid = |cfg: &PushGraspSimConfig, seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let o = &generate_pattern(cfg, &[BlockShape::Cube], Pattern::Grid, 4, &mut rng)[0];
            let step = std::f64::consts::TAU / cfg.num_rotations as f64;
            // The turn about the vertical: `euler[2]`, or `world_turn` for a tilted cube.
            let r = (o.euler[2] + o.world_turn).rem_euclid(step);
            r.min(step - r)
        };
        let mut cfg = PushGraspSimConfig {
            structured_aligned_fraction: 1.0,
            ..Default::default()
        };
        for seed in 0..50 {
            assert!(
                off_grid(&cfg, seed) <= ALIGNED_JITTER_RAD + 1e-9,
                "seed {seed}"
            );
        }
        cfg.structured_aligned_fraction = 0.0;
        let far = (0..50)
            .filter(|&seed| off_grid(&cfg, seed) > ALIGNED_JITTER_RAD)
            .count();
        assert!(
            far > 25,
            "only {far} of 50 uniform turns off the jaw's angles"
        );
    }

    /// With `structured_turned_faces_fraction = 1` every group's cuboids rest on another
    /// face: a grid of long blocks lies (5 cm tall, packed at the lying pitch), and the
    /// non-cuboids keep their mesh's face; with 0 the long blocks stand.
    #[test]
    fn turned_faces_lay_long_blocks_down_and_leave_other_shapes() {
        let height = |o: &PlacedObject| {
            let aabb = o
                .shape
                .shape()
                .compute_aabb(&Pose::from_rotation(o.rotation()));
            (aabb.maxs.z - aabb.mins.z) as f64
        };
        let mut cfg = PushGraspSimConfig {
            structured_turned_faces_fraction: 1.0,
            ..Default::default()
        };
        for seed in 0..10 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let grid = generate_pattern(&cfg, &[BlockShape::LongBlock], Pattern::Grid, 9, &mut rng);
            assert!(
                grid.iter().all(|o| (height(o) - 0.05).abs() < 1e-4),
                "seed {seed}"
            );
            // Neighbours in a row are at most the lying length plus the gap apart, and
            // never overlap.
            let d = (grid[0].position[0] - grid[1].position[0])
                .hypot(grid[0].position[1] - grid[1].position[1]);
            assert!(
                (0.05 - 1e-6..0.10 + MAX_GAP_M + 1e-6).contains(&d),
                "pitch {d}"
            );
            let arches = generate_pattern(&cfg, &[BlockShape::Arch], Pattern::Row, 4, &mut rng);
            assert!(arches.iter().all(|o| o.euler[..2] == [0.0, 0.0]));
        }
        cfg.structured_turned_faces_fraction = 0.0;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let grid = generate_pattern(&cfg, &[BlockShape::LongBlock], Pattern::Grid, 9, &mut rng);
        assert!(grid.iter().all(|o| (height(o) - 0.10).abs() < 1e-4));
    }

    /// Rows and grids are packed: some neighbours are closer than a block's width.
    #[test]
    fn rows_are_packed_and_respect_the_object_cap() {
        let cfg = PushGraspSimConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let row = generate_pattern(&cfg, &[BlockShape::Cube], Pattern::Row, 10, &mut rng);
        let d = (row[0].position[0] - row[1].position[0])
            .hypot(row[0].position[1] - row[1].position[1]);
        assert!((0.05..0.05 + MAX_GAP_M + 1e-6).contains(&d), "pitch {d}");
        let capped = generate_pattern(&cfg, &[BlockShape::Cube], Pattern::Grid, 2, &mut rng);
        assert_eq!(capped.len(), 2);
    }
}
