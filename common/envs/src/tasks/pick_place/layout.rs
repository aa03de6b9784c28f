//! The pick-place scene: a table, a source and a destination tray with walls, and
//! 1–5 objects at random upright poses in the source tray.

use crate::sim::scene::{Scene, SceneParams};
use crate::sim::shapes::{BlockShape, PALETTE};
use armada_core::config::PickPlaceSimConfig;
use rand::Rng;
use rapier3d::prelude::*;

/// Smallest distance between object centres when placing, metres.
const MIN_SEPARATION: f64 = 0.10;
/// Free margin between objects and the tray walls when placing, metres.
const WALL_MARGIN: f64 = 0.04;
/// Whole-layout restarts, and candidate spots per object in each.
const LAYOUT_ATTEMPTS: usize = 200;
const SPOT_TRIES: usize = 200;

impl From<&PickPlaceSimConfig> for SceneParams {
    fn from(c: &PickPlaceSimConfig) -> Self {
        let (x0, x1) = (
            c.source_tray[0].min(c.destination_tray[0]) - c.tray_inner[0],
            c.source_tray[0].max(c.destination_tray[0]) + c.tray_inner[0],
        );
        let (y0, y1) = (
            c.source_tray[1].min(c.destination_tray[1]) - c.tray_inner[1],
            c.source_tray[1].max(c.destination_tray[1]) + c.tray_inner[1],
        );
        Self {
            physics_dt: c.physics_dt,
            contact_stiffness_hz: c.contact_stiffness_hz,
            friction: c.friction,
            object_density: c.object_density,
            angular_damping: c.angular_damping,
            settle_max_steps: c.settle_max_steps,
            settle_linear_speed: c.settle_linear_speed,
            settle_angular_speed: c.settle_angular_speed,
            bounds_x: [x0, x1],
            bounds_y: [y0, y1],
            drop_height: 0.0,
            drop_margin: 0.0,
            table_centre: [(x0 + x1) / 2.0, (y0 + y1) / 2.0],
            table_half: [(x1 - x0) / 2.0 + 0.2, (y1 - y0) / 2.0 + 0.2],
        }
    }
}

/// A tray: centre and inner half sizes, floor top height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tray {
    pub centre: [f64; 2],
    pub half: [f64; 2],
    pub floor_top: f64,
    pub wall_top: f64,
}

impl Tray {
    /// Whether a point lies over the tray's floor (inside its walls).
    pub fn contains_xy(&self, x: f64, y: f64) -> bool {
        (x - self.centre[0]).abs() <= self.half[0] && (y - self.centre[1]).abs() <= self.half[1]
    }
}

/// The two trays of a configuration.
pub fn trays(c: &PickPlaceSimConfig) -> [Tray; 2] {
    let t = |centre: [f64; 2]| Tray {
        centre,
        half: [c.tray_inner[0] / 2.0, c.tray_inner[1] / 2.0],
        floor_top: c.tray_floor,
        wall_top: c.tray_floor + c.tray_wall_height,
    };
    [t(c.source_tray), t(c.destination_tray)]
}

fn add_tray(scene: &mut Scene, c: &PickPlaceSimConfig, tray: &Tray) {
    let f = c.friction as f32;
    let (hx, hy) = (tray.half[0] as f32, tray.half[1] as f32);
    let (fl, wh, wt) = (
        c.tray_floor as f32,
        c.tray_wall_height as f32,
        c.tray_wall_thickness as f32,
    );
    let (cx, cy) = (tray.centre[0] as f32, tray.centre[1] as f32);
    let mut parts = vec![(
        Pose::translation(0.0, 0.0, fl / 2.0),
        SharedShape::cuboid(hx + wt, hy + wt, fl / 2.0),
    )];
    let z = fl + wh / 2.0;
    for s in [-1.0f32, 1.0] {
        parts.push((
            Pose::translation(s * (hx + wt / 2.0), 0.0, z),
            SharedShape::cuboid(wt / 2.0, hy + wt, wh / 2.0),
        ));
        parts.push((
            Pose::translation(0.0, s * (hy + wt / 2.0), z),
            SharedShape::cuboid(hx, wt / 2.0, wh / 2.0),
        ));
    }
    scene.world.insert(
        RigidBodyBuilder::fixed().translation(Vector::new(cx, cy, 0.0)),
        ColliderBuilder::new(SharedShape::compound(parts)).friction(f),
    );
}

/// `n` object spots (x, y) in the tray, at least MIN_SEPARATION apart and WALL_MARGIN
/// inside its walls.
fn spots(src: &Tray, n: usize, rng: &mut impl Rng) -> Vec<(f64, f64)> {
    // Spots at least MIN_SEPARATION apart. Sequential rejection sampling can paint
    // itself into a corner with five objects, so a layout that fails starts over; after
    // LAYOUT_ATTEMPTS the best spot found for each object is kept (never a random one).
    let (mx, my) = (src.half[0] - WALL_MARGIN, src.half[1] - WALL_MARGIN);
    let mut placed: Vec<(f64, f64)> = vec![];
    for _ in 0..LAYOUT_ATTEMPTS {
        placed.clear();
        let mut ok = true;
        for _ in 0..n {
            let mut best = ((src.centre[0], src.centre[1]), f64::NEG_INFINITY);
            for _ in 0..SPOT_TRIES {
                let x = src.centre[0] + rng.random_range(-mx..mx);
                let y = src.centre[1] + rng.random_range(-my..my);
                let gap = placed
                    .iter()
                    .map(|(px, py)| (px - x).hypot(py - y))
                    .fold(f64::INFINITY, f64::min);
                if gap > best.1 {
                    best = ((x, y), gap);
                }
                if gap >= MIN_SEPARATION {
                    break;
                }
            }
            ok &= best.1 >= MIN_SEPARATION;
            placed.push(best.0);
        }
        if ok {
            break;
        }
    }
    placed
}

/// Builds the scene: table, trays and `c.num_objects` objects in the source tray,
/// settled. Object i gets a distinct palette colour.
pub fn build_scene(c: &PickPlaceSimConfig, rng: &mut impl Rng) -> Scene {
    let mut scene = Scene::new(c);
    let [src, dst] = trays(c);
    add_tray(&mut scene, c, &src);
    add_tray(&mut scene, c, &dst);
    let shapes: Vec<BlockShape> = (0..c.num_objects)
        .map(|_| BlockShape::PICK_PLACE[rng.random_range(0..BlockShape::PICK_PLACE.len())])
        .collect();
    let placed = spots(&src, c.num_objects, rng);
    for (i, (shape, spot)) in shapes.iter().zip(&placed).enumerate() {
        let yaw = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let half_z = shape.shape().compute_local_aabb().maxs.z;
        let pose = Pose::from_parts(
            Vector::new(spot.0 as f32, spot.1 as f32, src.floor_top as f32 + half_z),
            Rotation::from_rotation_z(yaw),
        );
        scene.add_object(*shape, PALETTE[i % PALETTE.len()], pose);
    }
    let objects = scene.objects.len();
    if let Some(look) =
        crate::sim::appearance::draw(objects, c.appearance, c.randomise_backdrop, rng)
    {
        scene.paint(look);
    }
    scene.settle();
    scene
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn five_objects_start_apart_inside_the_source_tray() {
        // Sequential rejection sampling used to give up and drop the fifth object next
        // to another one (7.5 cm apart in one seed); layouts now start over instead.
        let c = PickPlaceSimConfig {
            num_objects: 5,
            ..Default::default()
        };
        let src = trays(&c)[0];
        for seed in 0..200 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let xy = spots(&src, 5, &mut rng);
            assert_eq!(xy.len(), 5);
            for (i, a) in xy.iter().enumerate() {
                assert!(
                    (a.0 - src.centre[0]).abs() <= src.half[0] - WALL_MARGIN
                        && (a.1 - src.centre[1]).abs() <= src.half[1] - WALL_MARGIN,
                    "seed {seed}: {a:?} too near a wall"
                );
                for b in &xy[i + 1..] {
                    let d = (a.0 - b.0).hypot(a.1 - b.1);
                    assert!(d >= MIN_SEPARATION, "seed {seed}: {d:.3} m apart");
                }
            }
        }
    }
}
