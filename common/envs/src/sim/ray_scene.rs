//! A ray caster for camera renders: a scene's colliders flattened into world-space
//! convex pieces, each behind its bounding box. Cuboids and convex hulls (every block
//! but the ball marker, the table, trays, palm and fingers) become sets of half-spaces and
//! are intersected in closed form; anything else (the arm's capsules, balls) keeps its
//! parry shape. The answers equal the query pipeline's ray casts up to float rounding,
//! several times faster: parry casts rays against hulls iteratively (GJK), and a frame is
//! 300 000 rays.
//!
//! Build one per frame, after the bodies moved: it is a snapshot. Pieces of colliders
//! on fixed bodies (the table, the trays) are marked, so that a camera can keep what
//! its rays hit among them from one frame to the next ([`Self::fixed_key`]).

use super::scene::Scene;
use rapier3d::prelude::*;

/// A convex piece of a collider, in world space.
struct Piece {
    collider: ColliderHandle,
    /// The collider has no body or a fixed one.
    fixed: bool,
    mins: Vector,
    maxs: Vector,
    geom: Geom,
}

enum Geom {
    /// Outward normals `n` and offsets `d`: the piece is { x : n·x ≤ d for every plane }.
    Planes(Vec<(Vector, f32)>),
    /// Any other shape, cast by parry.
    Shape(Pose, SharedShape),
}

/// The scene's colliders as pieces for ray casting.
pub struct RayScene {
    pieces: Vec<Piece>,
}

impl RayScene {
    /// A snapshot of every collider of `scene` at its current pose.
    pub fn new(scene: &Scene) -> Self {
        let mut pieces = vec![];
        for (handle, c) in scene.world.colliders.iter() {
            if c.is_sensor() || !c.is_enabled() {
                continue;
            }
            let fixed = c
                .parent()
                .and_then(|b| scene.world.bodies.get(b))
                .is_none_or(|b| b.is_fixed());
            add_pieces(&mut pieces, handle, fixed, *c.position(), c.shared_shape());
        }
        Self { pieces }
    }

    /// Whether piece `i` belongs to a collider without a body or on a fixed one.
    pub fn is_fixed(&self, i: usize) -> bool {
        self.pieces[i].fixed
    }

    /// The fixed pieces' exact geometry as bits (collider handle, box, planes or pose):
    /// equal keys mean every ray meets the fixed pieces as before.
    pub fn fixed_key(&self) -> Vec<u32> {
        let mut key = vec![];
        let vector = |key: &mut Vec<u32>, v: Vector| {
            key.extend(v.to_array().map(f32::to_bits));
        };
        for p in self.pieces.iter().filter(|p| p.fixed) {
            let (index, generation) = p.collider.into_raw_parts();
            key.extend([index, generation]);
            vector(&mut key, p.mins);
            vector(&mut key, p.maxs);
            match &p.geom {
                Geom::Planes(planes) => {
                    key.push(planes.len() as u32);
                    for &(n, d) in planes {
                        vector(&mut key, n);
                        key.push(d.to_bits());
                    }
                }
                // A parry shape (capsule, ball) is keyed by its pose and box: a shape
                // swapped in place for one with the same box would go unseen.
                Geom::Shape(pose, _) => {
                    key.push(u32::MAX);
                    vector(&mut key, pose.translation);
                    key.extend(pose.rotation.to_array().map(f32::to_bits));
                }
            }
        }
        key
    }

    /// The nearest hit along `ray` within `max_toi` (in units of the ray's direction):
    /// the collider, the time of impact and the outward surface normal.
    pub fn cast(&self, ray: &Ray, max_toi: f32) -> Option<(ColliderHandle, f32, Vector)> {
        self.cast_among(ray, max_toi, self.pieces.iter())
    }

    /// Each piece's world bounding box (mins, maxs), in piece order.
    pub fn boxes(&self) -> impl Iterator<Item = (Vector, Vector)> + '_ {
        self.pieces.iter().map(|p| (p.mins, p.maxs))
    }

    /// As [`Self::cast`], over the pieces whose index is in `among`.
    pub fn cast_subset(
        &self,
        ray: &Ray,
        max_toi: f32,
        among: impl Iterator<Item = usize>,
    ) -> Option<(ColliderHandle, f32, Vector)> {
        self.cast_among(ray, max_toi, among.map(|i| &self.pieces[i]))
    }

    fn cast_among<'a>(
        &'a self,
        ray: &Ray,
        max_toi: f32,
        pieces: impl Iterator<Item = &'a Piece>,
    ) -> Option<(ColliderHandle, f32, Vector)> {
        let inv = Vector::ONE / ray.dir;
        let mut best: Option<(ColliderHandle, f32, Vector)> = None;
        let mut limit = max_toi;
        for p in pieces {
            if !slab_hit(ray.origin, inv, p.mins, p.maxs, limit) {
                continue;
            }
            let hit = match &p.geom {
                Geom::Planes(planes) => clip(ray, planes, limit),
                Geom::Shape(pose, shape) => shape
                    .cast_ray_and_get_normal(pose, ray, limit, true)
                    .map(|h| (h.time_of_impact, h.normal)),
            };
            if let Some((t, n)) = hit
                && t <= limit
            {
                limit = t;
                best = Some((p.collider, t, n));
            }
        }
        best
    }
}

fn add_pieces(
    pieces: &mut Vec<Piece>,
    collider: ColliderHandle,
    fixed: bool,
    pose: Pose,
    shape: &SharedShape,
) {
    if let Some(compound) = shape.as_compound() {
        for (local, part) in compound.shapes() {
            add_pieces(pieces, collider, fixed, pose * *local, part);
        }
        return;
    }
    let aabb = shape.compute_aabb(&pose);
    let geom = if let Some(c) = shape.as_cuboid() {
        let h = c.half_extents;
        let axes = [Vector::X, Vector::Y, Vector::Z];
        let mut planes = Vec::with_capacity(6);
        for (i, axis) in axes.iter().enumerate() {
            let n = pose.rotation * *axis;
            let o = n.dot(pose.translation);
            planes.push((n, o + h[i]));
            planes.push((-n, -o + h[i]));
        }
        Geom::Planes(planes)
    } else if let Some(hull) = shape.as_convex_polyhedron() {
        // Each face's offset is the hull's support value along its normal: parry merges
        // nearly coplanar triangles into one face, whose first vertex need not be the
        // outermost.
        let planes = hull
            .faces()
            .iter()
            .map(|f| {
                let d = hull
                    .points()
                    .iter()
                    .map(|p| f.normal.dot(*p))
                    .fold(f32::MIN, f32::max);
                let n = pose.rotation * f.normal;
                (n, d + n.dot(pose.translation))
            })
            .collect();
        Geom::Planes(planes)
    } else {
        Geom::Shape(pose, shape.clone())
    };
    pieces.push(Piece {
        collider,
        fixed,
        mins: aabb.mins,
        maxs: aabb.maxs,
        geom,
    });
}

/// Whether the ray meets the box [mins, maxs] before `limit` (`inv`: 1 / direction).
fn slab_hit(origin: Vector, inv: Vector, mins: Vector, maxs: Vector, limit: f32) -> bool {
    let t1 = (mins - origin) * inv;
    let t2 = (maxs - origin) * inv;
    let enter = t1.min(t2).max_element().max(0.0);
    let exit = t1.max(t2).min_element().min(limit);
    enter <= exit
}

/// Ray against a convex set of half-spaces (solid: a ray starting inside hits at 0).
fn clip(ray: &Ray, planes: &[(Vector, f32)], limit: f32) -> Option<(f32, Vector)> {
    let (mut enter, mut exit) = (0f32, limit);
    let mut normal = None;
    for &(n, d) in planes {
        let along = n.dot(ray.dir);
        let inside = d - n.dot(ray.origin);
        if along.abs() < 1e-12 {
            if inside < 0.0 {
                return None;
            }
            continue;
        }
        let t = inside / along;
        if along < 0.0 {
            if t > enter {
                enter = t;
                normal = Some(n);
            }
        } else if t < exit {
            exit = t;
        }
        if enter > exit {
            return None;
        }
    }
    // No entering face: the origin is inside (solid hit at 0, normal unknown: use −dir).
    Some((enter, normal.unwrap_or(-ray.dir.normalize_or_zero())))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Camera;
    use crate::tasks::push_grasp::Scenario;
    use armada_core::config::PushGraspSimConfig;

    /// Rays over a 10-block scene (the training shapes, then the novel ones): every hit
    /// is right — 0.2 mm past it the ray is inside the collider it names, 0.2 mm before
    /// it inside no other —, and the hits agree with the query pipeline's ray casts
    /// within 2 mm. (Parry casts rays against convex hulls by GJK, to about a millimetre:
    /// the points just past some of its hits are outside the hull. Ours cannot be early:
    /// each plane is a support plane of the hull's points.)
    #[test]
    fn hits_are_exact_and_agree_with_the_query_pipeline() {
        let cfg = PushGraspSimConfig::default();
        for novel in [false, true] {
            let scene = Scenario::Random { count: 10, novel }.build(&cfg, 3);
            let cam = Camera::from_config(&cfg);
            let fast = RayScene::new(&scene);
            let q = scene.query_pipeline();
            let (mut n, mut exact, mut agree, mut hits) = (0, 0, 0, 0);
            for v in (0..cam.height).step_by(3) {
                for u in (0..cam.width).step_by(3) {
                    let ray = cam.ray(u as f32, v as f32);
                    n += 1;
                    let ours = fast.cast(&ray, 10.0);
                    let parry = q.cast_ray_and_get_normal(&ray, 10.0, true);
                    if let Some((h, t, _)) = ours {
                        hits += 1;
                        let c = &scene.world.colliders[h];
                        let after = ray.point_at(t + 2e-4);
                        let before = ray.point_at(t - 2e-4);
                        // Another collider in front would have been hit first. (The hit
                        // collider itself is not asked: parry's point-in-hull test is
                        // GJK-based and off by up to a millimetre on the many-faced
                        // ellipsoid, where a support plane of the hull's own points
                        // proves the point outside.)
                        let inside_any = q.intersect_point(before).any(|(o, _)| o != h);
                        if c.shape().contains_point(c.position(), after) && !inside_any {
                            exact += 1;
                        }
                    }
                    match (parry, ours) {
                        (None, None) => agree += 1,
                        (Some((ha, hit)), Some((hb, t, _)))
                            if ha == hb && (hit.time_of_impact - t).abs() < 2e-3 =>
                        {
                            agree += 1
                        }
                        _ => {}
                    }
                }
            }
            assert!(hits > n / 2, "{hits}/{n} rays hit");
            // Rays grazing an edge leave the shape within 0.2 mm.
            assert!(
                exact * 1000 >= hits * 998,
                "{exact}/{hits} exact hits (novel {novel})"
            );
            // Parry's ellipsoid is off by more than 2 mm on about 1% of these rays.
            assert!(
                agree * 100 >= n * 98,
                "{agree}/{n} rays agree (novel {novel})"
            );
        }
    }
}
