//! The block shapes: the reference training set (docs/reference.md §3) and a novel set for
//! generalisation tests, as convex or compound rapier shapes in their local frames.

use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

/// Distance between two colours (RGB, Euclidean).
pub fn colour_distance(a: [u8; 3], b: [u8; 3]) -> f64 {
    a.iter()
        .zip(&b)
        .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The 10-colour Tableau palette of docs/reference.md §3; object i gets `PALETTE[i % 10]`.
pub const PALETTE: [[u8; 3]; 10] = [
    [78, 121, 167],
    [89, 161, 79],
    [156, 117, 95],
    [242, 142, 43],
    [237, 201, 72],
    [186, 176, 172],
    [255, 87, 89],
    [176, 122, 161],
    [118, 183, 178],
    [255, 157, 167],
];

/// A block shape. The first eight are docs/reference.md §3's meshes 0–4 and 6–8 (there is no
/// 5.obj); the rest never appear in training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BlockShape {
    /// 0.obj: triangular prism ("roof"), 0.093 × 0.05 × 0.049.
    Prism,
    /// 1.obj: arch, 0.10 × 0.05 × 0.05 with a half-round notch of r = 0.025.
    Arch,
    /// 2.obj: square tile, 0.05 × 0.05 × 0.025 (thin along x, as the mesh).
    Tile,
    /// 3.obj: slab, 0.10 × 0.05 × 0.025.
    Slab,
    /// 4.obj: cube, 0.05.
    Cube,
    /// 6.obj: long block, 0.05 × 0.05 × 0.10.
    LongBlock,
    /// 7.obj: half-cylinder, r 0.025, length 0.05.
    HalfCylinder,
    /// 8.obj: cylinder, ⌀ 0.0448, height 0.05.
    Cylinder,
    // Novel shapes (generalisation tests only).
    /// An L of two 0.05-wide arms, 0.09 × 0.09 × 0.03.
    LShape,
    /// A wedge (ramp), 0.08 × 0.05 × 0.04.
    Wedge,
    /// A square ring of four bars, outer 0.08, 0.02 thick.
    Ring,
    /// A flattened ellipsoid, semi-axes 0.035 × 0.025 × 0.02.
    Ellipsoid,
    /// A small open cup, outer 0.05, walls 0.006, height 0.045.
    Cup,
    /// A plus-shaped cross, 0.09 × 0.09 × 0.025, arms 0.03 wide.
    Cross,
    // Pick-place objects (seed 001: cubes of 4–5 cm, and other blocks).
    /// A 0.04 cube.
    Cube40,
    /// A 0.045 cube.
    Cube45,
    /// A bar, 0.04 × 0.06 × 0.04.
    Bar,
    /// A 0.008-radius ball: a calibration marker.
    Marker,
    /// A generated training block, drawn from its seed ([`super::generated`]): two to
    /// four cuboids joined face to face, at most 0.10 across.
    Generated(u32),
}

impl BlockShape {
    /// The reference training set, in mesh-file order (0, 1, 2, 3, 4, 6, 7, 8).
    pub const TRAINING: [BlockShape; 8] = [
        BlockShape::Prism,
        BlockShape::Arch,
        BlockShape::Tile,
        BlockShape::Slab,
        BlockShape::Cube,
        BlockShape::LongBlock,
        BlockShape::HalfCylinder,
        BlockShape::Cylinder,
    ];

    /// Shapes absent from training.
    pub const NOVEL: [BlockShape; 6] = [
        BlockShape::LShape,
        BlockShape::Wedge,
        BlockShape::Ring,
        BlockShape::Ellipsoid,
        BlockShape::Cup,
        BlockShape::Cross,
    ];

    /// The pick-place object set.
    pub const PICK_PLACE: [BlockShape; 5] = [
        BlockShape::Cube40,
        BlockShape::Cube45,
        BlockShape::Cube,
        BlockShape::Bar,
        BlockShape::Cylinder,
    ];

    /// The shape of a reference mesh file name (`0.obj` … `8.obj`).
    pub fn from_mesh_name(name: &str) -> Option<Self> {
        let idx = name.strip_suffix(".obj")?.parse::<u32>().ok()?;
        Some(match idx {
            0 => BlockShape::Prism,
            1 => BlockShape::Arch,
            2 => BlockShape::Tile,
            3 => BlockShape::Slab,
            4 => BlockShape::Cube,
            6 => BlockShape::LongBlock,
            7 => BlockShape::HalfCylinder,
            8 => BlockShape::Cylinder,
            _ => return None,
        })
    }

    /// The collision shape in the block's local frame (centred on its bounding box).
    pub fn shape(self) -> SharedShape {
        match self {
            BlockShape::Prism => hull(&extrude_y(
                &[(-0.0467, -0.0246), (0.0467, -0.0246), (0.0, 0.024)],
                0.025,
            )),
            BlockShape::Arch => {
                // Two pillars and a roof over a half-disc notch (r = 0.025 at z = −0.025),
                // the roof cut in slices that follow the arc.
                let mut parts = vec![
                    (
                        Pose::translation(-0.0375, 0.0, 0.0),
                        SharedShape::cuboid(0.0125, 0.025, 0.025),
                    ),
                    (
                        Pose::translation(0.0375, 0.0, 0.0),
                        SharedShape::cuboid(0.0125, 0.025, 0.025),
                    ),
                ];
                let slices = 8;
                let r = 0.025f32;
                for k in 0..slices {
                    let x0 = -r + 2.0 * r * k as f32 / slices as f32;
                    let x1 = -r + 2.0 * r * (k + 1) as f32 / slices as f32;
                    let arc = |x: f32| -0.025 + (r * r - x * x).max(0.0).sqrt();
                    let pts = extrude_y(
                        &[(x0, arc(x0)), (x1, arc(x1)), (x1, 0.025), (x0, 0.025)],
                        0.025,
                    );
                    parts.push((Pose::identity(), hull(&pts)));
                }
                SharedShape::compound(parts)
            }
            BlockShape::Tile => SharedShape::cuboid(0.0125, 0.025, 0.025),
            BlockShape::Slab => SharedShape::cuboid(0.05, 0.025, 0.0125),
            BlockShape::Cube => SharedShape::cuboid(0.025, 0.025, 0.025),
            BlockShape::LongBlock => SharedShape::cuboid(0.025, 0.025, 0.05),
            BlockShape::HalfCylinder => {
                let n = 16;
                let mut profile = vec![];
                for k in 0..=n {
                    let a = std::f32::consts::PI * k as f32 / n as f32;
                    profile.push((0.025 * a.cos(), -0.0125 + 0.025 * a.sin()));
                }
                hull(&extrude_y(&profile, 0.025))
            }
            BlockShape::Cylinder => {
                let n = 24;
                let mut pts = vec![];
                for k in 0..n {
                    let a = std::f32::consts::TAU * k as f32 / n as f32;
                    for z in [-0.025, 0.025] {
                        pts.push(Vector::new(0.0224 * a.cos(), 0.0224 * a.sin(), z));
                    }
                }
                hull(&pts)
            }
            BlockShape::LShape => SharedShape::compound(vec![
                (
                    Pose::translation(0.0, -0.02, 0.0),
                    SharedShape::cuboid(0.045, 0.025, 0.015),
                ),
                (
                    Pose::translation(-0.02, 0.0225, 0.0),
                    SharedShape::cuboid(0.025, 0.0225, 0.015),
                ),
            ]),
            BlockShape::Wedge => hull(&extrude_y(
                &[(-0.04, -0.02), (0.04, -0.02), (-0.04, 0.02)],
                0.025,
            )),
            BlockShape::Ring => SharedShape::compound(vec![
                (
                    Pose::translation(0.0, 0.03, 0.0),
                    SharedShape::cuboid(0.04, 0.01, 0.01),
                ),
                (
                    Pose::translation(0.0, -0.03, 0.0),
                    SharedShape::cuboid(0.04, 0.01, 0.01),
                ),
                (
                    Pose::translation(0.03, 0.0, 0.0),
                    SharedShape::cuboid(0.01, 0.02, 0.01),
                ),
                (
                    Pose::translation(-0.03, 0.0, 0.0),
                    SharedShape::cuboid(0.01, 0.02, 0.01),
                ),
            ]),
            BlockShape::Ellipsoid => {
                let mut pts = vec![];
                let (nu, nv) = (16, 9);
                for i in 0..nu {
                    for j in 0..=nv {
                        let u = std::f32::consts::TAU * i as f32 / nu as f32;
                        let v = std::f32::consts::PI * j as f32 / nv as f32
                            - std::f32::consts::FRAC_PI_2;
                        pts.push(Vector::new(
                            0.035 * v.cos() * u.cos(),
                            0.025 * v.cos() * u.sin(),
                            0.02 * v.sin(),
                        ));
                    }
                }
                hull(&pts)
            }
            BlockShape::Cup => {
                let (h, t) = (0.0225f32, 0.003f32);
                SharedShape::compound(vec![
                    (
                        Pose::translation(0.0, 0.0, -h + t),
                        SharedShape::cuboid(0.025, 0.025, t),
                    ),
                    (
                        Pose::translation(0.025 - t, 0.0, 0.0),
                        SharedShape::cuboid(t, 0.025, h),
                    ),
                    (
                        Pose::translation(-0.025 + t, 0.0, 0.0),
                        SharedShape::cuboid(t, 0.025, h),
                    ),
                    (
                        Pose::translation(0.0, 0.025 - t, 0.0),
                        SharedShape::cuboid(0.025 - 2.0 * t, t, h),
                    ),
                    (
                        Pose::translation(0.0, -0.025 + t, 0.0),
                        SharedShape::cuboid(0.025 - 2.0 * t, t, h),
                    ),
                ])
            }
            BlockShape::Cross => SharedShape::compound(vec![
                (Pose::identity(), SharedShape::cuboid(0.045, 0.015, 0.0125)),
                (Pose::identity(), SharedShape::cuboid(0.015, 0.045, 0.0125)),
            ]),
            BlockShape::Cube40 => SharedShape::cuboid(0.02, 0.02, 0.02),
            BlockShape::Cube45 => SharedShape::cuboid(0.0225, 0.0225, 0.0225),
            BlockShape::Bar => SharedShape::cuboid(0.02, 0.03, 0.02),
            BlockShape::Marker => SharedShape::ball(0.008),
            BlockShape::Generated(seed) => super::generated::shape(seed),
        }
    }
}

/// A 2-D profile in the x–z plane extruded along y by ±`half`.
fn extrude_y(profile: &[(f32, f32)], half: f32) -> Vec<Vector> {
    profile
        .iter()
        .flat_map(|&(x, z)| [Vector::new(x, -half, z), Vector::new(x, half, z)])
        .collect()
}

fn hull(points: &[Vector]) -> SharedShape {
    SharedShape::convex_hull(points).expect("block points span a volume")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn extents(s: BlockShape) -> Vector {
        let aabb = s.shape().compute_local_aabb();
        aabb.maxs - aabb.mins
    }

    #[test]
    fn reference_sizes() {
        let close = |a: Vector, b: [f32; 3]| {
            (a.x - b[0]).abs() < 1e-3 && (a.y - b[1]).abs() < 1e-3 && (a.z - b[2]).abs() < 1e-3
        };
        assert!(close(extents(BlockShape::Prism), [0.0934, 0.05, 0.0486]));
        assert!(close(extents(BlockShape::Arch), [0.10, 0.05, 0.05]));
        assert!(close(extents(BlockShape::Slab), [0.10, 0.05, 0.025]));
        assert!(close(extents(BlockShape::Cube), [0.05, 0.05, 0.05]));
        assert!(close(extents(BlockShape::LongBlock), [0.05, 0.05, 0.10]));
        assert!(close(
            extents(BlockShape::HalfCylinder),
            [0.05, 0.05, 0.025]
        ));
        assert!(close(extents(BlockShape::Cylinder), [0.0448, 0.0448, 0.05]));
        for s in BlockShape::NOVEL {
            let e = extents(s);
            assert!(e.x > 0.01 && e.y > 0.01 && e.z > 0.01, "{s:?}");
        }
    }

    #[test]
    fn mesh_names_map_to_the_training_set() {
        assert_eq!(BlockShape::from_mesh_name("4.obj"), Some(BlockShape::Cube));
        assert_eq!(BlockShape::from_mesh_name("5.obj"), None);
        assert_eq!(
            BlockShape::from_mesh_name("8.obj"),
            Some(BlockShape::Cylinder)
        );
    }
}
