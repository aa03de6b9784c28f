//! A pinhole RGB-D camera rendered by ray casting the rapier scene: depth (z-depth in
//! metres), shaded colour and a per-pixel object id.
//!
//! Camera frame as OpenCV: x right, y down, z forward. Pixel (u, v) looks along
//! `((u − cx)/fx, (v − cy)/fy, 1)`, exactly the back-projection of docs/reference.md §2, so the
//! heightmap built from the point cloud inverts the render.

use super::appearance::Look;
use super::background::{self, BackgroundCache};
use super::ray_scene::RayScene;
use super::scene::Scene;
use armada_core::config::PushGraspSimConfig;
use armada_core::sampling::standard_normal as gaussian;
use rand::Rng;
use rapier3d::prelude::*;
use rayon::prelude::*;

/// Intrinsics and pose (camera → world).
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub pose: Pose,
    /// What the fixed colliders show this camera, kept between frames
    /// (`Default::default()` to build a camera).
    pub background: BackgroundCache,
}

/// One rendered frame, row-major, `height × width`.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdFrame {
    pub width: u32,
    pub height: u32,
    /// RGB, 3 bytes per pixel.
    pub colour: Vec<u8>,
    /// z-depth in metres; 0 where the ray hit nothing.
    pub depth: Vec<f32>,
    /// Object id per pixel; 0 for the table, the robot or nothing.
    pub ids: Vec<u32>,
}

/// Farthest distance a ray travels, metres.
const MAX_RANGE: f32 = 10.0;

impl Camera {
    /// The camera of the push-grasp configuration (docs/reference.md §2 intrinsics and pose).
    pub fn from_config(c: &PushGraspSimConfig) -> Self {
        let v = |a: [f64; 3]| Vector::new(a[0] as f32, a[1] as f32, a[2] as f32);
        Self {
            width: c.camera_width,
            height: c.camera_height,
            fx: c.camera_fx as f32,
            fy: c.camera_fy as f32,
            cx: c.camera_cx as f32,
            cy: c.camera_cy as f32,
            pose: look_at(v(c.camera_eye), v(c.camera_target)),
            background: Default::default(),
        }
    }

    /// Every camera of the push-grasp configuration: the reference's first, then one per
    /// `extra_camera_eyes` entry with the same intrinsics, looking at `camera_target`.
    pub fn all_from_config(c: &PushGraspSimConfig) -> Vec<Self> {
        let v = |a: [f64; 3]| Vector::new(a[0] as f32, a[1] as f32, a[2] as f32);
        let first = Self::from_config(c);
        let extras = c.extra_camera_eyes.iter().map(|&eye| Self {
            pose: look_at(v(eye), v(c.camera_target)),
            background: Default::default(),
            ..first.clone()
        });
        std::iter::once(first.clone()).chain(extras).collect()
    }

    /// The pixel (u, v) a world point projects to; `None` at or behind the camera plane.
    pub fn project(&self, p: Vector) -> Option<(f32, f32)> {
        let c = self.pose.inverse_transform_point(p);
        (c.z > 1e-6).then(|| (self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy))
    }

    /// The world ray of pixel (u, v) (direction not normalised: its camera z is 1).
    pub fn ray(&self, u: f32, v: f32) -> Ray {
        let d = Vector::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0);
        Ray::new(self.pose.translation, self.pose.rotation * d)
    }

    /// Renders the scene at the bodies' current poses.
    pub fn render(&self, scene: &Scene, depth_noise_std: f32, rng: &mut impl Rng) -> RgbdFrame {
        self.render_region(scene, depth_noise_std, rng, [0, self.width, 0, self.height])
    }

    /// The pixel rectangle [u_min, u_max, v_min, v_max] the box `mins`–`maxs` projects
    /// into (its 8 corners), unclamped; `None` when a corner is behind the camera.
    pub fn box_rect(&self, mins: Vector, maxs: Vector) -> Option<[f32; 4]> {
        let mut r = [f32::MAX, f32::MIN, f32::MAX, f32::MIN];
        for i in 0..8 {
            let c = Vector::new(
                if i & 1 == 0 { mins.x } else { maxs.x },
                if i & 2 == 0 { mins.y } else { maxs.y },
                if i & 4 == 0 { mins.z } else { maxs.z },
            );
            let (u, v) = self.project(c)?;
            r = [r[0].min(u), r[1].max(u), r[2].min(v), r[3].max(v)];
        }
        Some(r)
    }

    /// The pixel rectangle [u0, u1) × [v0, v1) that can see the box `mins`–`maxs`
    /// (clamped to the image; the whole image when a corner is behind the camera).
    pub fn region_of(&self, mins: Vector, maxs: Vector) -> [u32; 4] {
        let Some(r) = self.box_rect(mins, maxs) else {
            return [0, self.width, 0, self.height];
        };
        let clamp = |x: f32, n: u32| (x.max(0.0) as u32).min(n);
        [
            clamp(r[0].floor() - 1.0, self.width),
            clamp(r[1].ceil() + 2.0, self.width),
            clamp(r[2].floor() - 1.0, self.height),
            clamp(r[3].ceil() + 2.0, self.height),
        ]
    }

    /// Renders only the pixels of `region` ([u0, u1, v0, v1], as [`Self::region_of`]);
    /// the others stay empty (depth 0, black, id 0), as pixels that see nothing.
    pub fn render_region(
        &self,
        scene: &Scene,
        depth_noise_std: f32,
        rng: &mut impl Rng,
        region: [u32; 4],
    ) -> RgbdFrame {
        self.render_pixels(scene, depth_noise_std, rng, region, None)
    }

    /// The pixels (row-major, `height × width`) that see some point of the vertical
    /// prism over each of `cells` (x, y centres, `half` the cell's side) between heights
    /// `z[0]` and `z[1]`: the bounding rectangle of its 8 projected corners, one pixel
    /// wider on each side.
    pub fn pixels_seeing(&self, cells: &[(f32, f32)], half: f32, z: [f32; 2]) -> Vec<bool> {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut wanted = vec![false; w * h];
        for &(x, y) in cells {
            let (lo, hi) = (
                Vector::new(x - half, y - half, z[0]),
                Vector::new(x + half, y + half, z[1]),
            );
            let Some(r) = self.box_rect(lo, hi) else {
                continue;
            };
            let clamp = |v: f32, n: usize| (v.max(0.0) as usize).min(n);
            let (u0, u1) = (clamp(r[0].floor() - 1.0, w), clamp(r[1].ceil() + 2.0, w));
            let (v0, v1) = (clamp(r[2].floor() - 1.0, h), clamp(r[3].ceil() + 2.0, h));
            for v in v0..v1 {
                wanted[v * w + u0..v * w + u1].fill(true);
            }
        }
        wanted
    }

    /// [`Self::render_region`], and within it, with `wanted` (row-major, `height ×
    /// width`), only the pixels it marks.
    pub fn render_pixels(
        &self,
        scene: &Scene,
        depth_noise_std: f32,
        rng: &mut impl Rng,
        region: [u32; 4],
        wanted: Option<&[bool]>,
    ) -> RgbdFrame {
        let (w, h) = (self.width as usize, self.height as usize);
        if let Some(m) = wanted {
            assert_eq!(m.len(), w * h, "one flag per pixel");
        }
        let [u0, u1, v0, v1] = region.map(|x| x as usize);
        let rays = RayScene::new(scene);
        // Each piece is tested only on the pixels its bounding box can cover (one pixel
        // of margin for rounding).
        let everywhere = [f32::MIN, f32::MAX, f32::MIN, f32::MAX];
        let rects: Vec<[f32; 4]> = rays
            .boxes()
            .map(|(lo, hi)| self.box_rect(lo, hi).unwrap_or(everywhere))
            .collect();
        let covers = |i: usize, uf: f32, vf: f32| {
            let r = &rects[i];
            r[0] - 1.0 <= uf && uf <= r[1] + 1.0 && r[2] - 1.0 <= vf && vf <= r[3] + 1.0
        };
        let (u0, u1, v0, v1) = (u0.min(w), u1.min(w), v0.min(h), v1.min(h));
        let key = background::key(
            [self.fx, self.fy, self.cx, self.cy],
            [self.width, self.height],
            &self.pose,
            &rays,
        );
        let fixed: Vec<usize> = (0..rects.len()).filter(|&i| rays.is_fixed(i)).collect();
        let moving: Vec<usize> = (0..rects.len()).filter(|&i| !rays.is_fixed(i)).collect();
        let bg = self.background.get_or_build(key, [u0, u1, v0, v1], || {
            let background_row = |v: usize| {
                let vf = v as f32;
                (u0..u1)
                    .map(|u| {
                        let uf = u as f32;
                        let here = fixed.iter().copied().filter(|&i| covers(i, uf, vf));
                        rays.cast_subset(&self.ray(uf, vf), MAX_RANGE, here)
                    })
                    .collect::<Vec<_>>()
            };
            map_rows(v0..v1, background_row)
                .into_iter()
                .flatten()
                .collect()
        });
        let rows: Vec<(Vec<u8>, Vec<f32>, Vec<u32>)> = map_rows(0..h, |v| {
            let mut colour = vec![0u8; w * 3];
            let mut depth = vec![0f32; w];
            let mut ids = vec![0u32; w];
            if v < v0 || v >= v1 {
                return (colour, depth, ids);
            }
            let vf = v as f32;
            let in_row: Vec<usize> = moving
                .iter()
                .copied()
                .filter(|&i| rects[i][2] - 1.0 <= vf && vf <= rects[i][3] + 1.0)
                .collect();
            for u in u0..u1 {
                if wanted.is_some_and(|m| !m[v * w + u]) {
                    continue;
                }
                let uf = u as f32;
                let here = in_row
                    .iter()
                    .copied()
                    .filter(|&i| rects[i][0] - 1.0 <= uf && uf <= rects[i][1] + 1.0);
                let ray = self.ray(uf, vf);
                // The moving pieces, each no farther than the fixed ones' hit.
                let behind = bg.at(u, v);
                let limit = behind.map_or(MAX_RANGE, |(_, t, _)| t);
                let hit = rays.cast_subset(&ray, limit, here).or(behind);
                // With camera-z of the direction equal to 1, time of impact is z-depth.
                if let Some((handle, toi, normal)) = hit {
                    depth[u] = toi;
                    let id = scene.object_of(handle);
                    ids[u] = id.unwrap_or(0);
                    let base = id
                        .and_then(|i| scene.object(i))
                        .map_or(scene.look.backdrop, |o| match o.stripes {
                            Some(s) => {
                                let hit = ray.origin + ray.dir * toi;
                                let local = scene.world.bodies[o.body]
                                    .position()
                                    .inverse_transform_point(hit);
                                s.colour_at(o.colour, local)
                            }
                            None => o.colour,
                        });
                    let c = scene.look.shade(base, normal);
                    colour[u * 3..u * 3 + 3].copy_from_slice(&c);
                }
            }
            (colour, depth, ids)
        });
        let mut frame = RgbdFrame {
            width: self.width,
            height: self.height,
            colour: Vec::with_capacity(w * h * 3),
            depth: Vec::with_capacity(w * h),
            ids: Vec::with_capacity(w * h),
        };
        for (c, d, i) in rows {
            frame.colour.extend_from_slice(&c);
            frame.depth.extend_from_slice(&d);
            frame.ids.extend_from_slice(&i);
        }
        if depth_noise_std > 0.0 {
            for d in frame.depth.iter_mut().filter(|d| **d > 0.0) {
                *d = (*d + depth_noise_std * gaussian(rng)).max(1e-4);
            }
        }
        frame
    }
}

/// `row(v)` for every row of `rows`, in order: on the current rayon pool when it has more
/// than one thread, else on the calling thread. A one-thread pool would only hand every
/// frame to its worker and back (Python's single environment under
/// `RAYON_NUM_THREADS=1`, or the vector environment's threads all queueing on that one
/// worker), which costs more than the rows' work.
fn map_rows<T: Send>(
    rows: std::ops::Range<usize>,
    row: impl Fn(usize) -> T + Sync + Send,
) -> Vec<T> {
    if rayon::current_num_threads() > 1 {
        rows.into_par_iter().map(row).collect()
    } else {
        rows.map(row).collect()
    }
}

/// Lambert shading of a base colour by a surface normal under the default light.
pub fn shade(base: [u8; 3], normal: Vector) -> [u8; 3] {
    Look::default().shade(base, normal)
}

/// A camera pose at `eye` looking at `target` (OpenCV axes; world z is up).
pub fn look_at(eye: Vector, target: Vector) -> Pose {
    let z = (target - eye).normalize();
    let up = Vector::Z;
    let x = {
        let c = z.cross(up);
        if c.length() < 1e-6 {
            Vector::X
        } else {
            c.normalize()
        }
    };
    let y = z.cross(x);
    let m = glamx::Mat3::from_cols(x, y, z);
    Pose::from_parts(eye, Rotation::from_mat3(&m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::push_grasp::Scenario;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Every pixel of `frame` equals a cast against all pieces of `scene`; the number of
    /// block pixels.
    fn assert_equals_full_casts(cam: &Camera, scene: &Scene, frame: &RgbdFrame) -> usize {
        let rays = RayScene::new(scene);
        let mut hits = 0;
        for v in 0..cam.height {
            for u in 0..cam.width {
                let i = (v * cam.width + u) as usize;
                let full = rays.cast(&cam.ray(u as f32, v as f32), MAX_RANGE);
                let (depth, id) =
                    full.map_or((0.0, 0), |(h, t, _)| (t, scene.object_of(h).unwrap_or(0)));
                assert_eq!(
                    (frame.depth[i], frame.ids[i]),
                    (depth, id),
                    "pixel ({u}, {v})"
                );
                hits += (id != 0) as usize;
            }
        }
        hits
    }

    /// The render tests each piece only where its box projects: every pixel equals a
    /// cast against all pieces.
    #[test]
    fn culled_render_equals_full_ray_casts() {
        let cfg = PushGraspSimConfig::default();
        let scene = Scenario::Random {
            count: 10,
            novel: false,
        }
        .build(&cfg, 5);
        let cam = Camera::from_config(&cfg);
        let frame = cam.render(&scene, 0.0, &mut ChaCha8Rng::seed_from_u64(0));
        let hits = assert_equals_full_casts(&cam, &scene, &frame);
        assert!(hits > 1000, "{hits} block pixels");
    }

    /// A frame rendered on one thread (a one-thread pool: rows in order on the caller)
    /// equals the frame rendered on a pool of three, colour, depth and ids, the kept
    /// background included.
    #[test]
    fn one_thread_and_a_pool_render_the_same_frame() {
        let cfg = PushGraspSimConfig::default();
        let scene = Scenario::Random {
            count: 10,
            novel: false,
        }
        .build(&cfg, 8);
        let render_on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("a thread pool");
            // A fresh camera each time, so each pool builds its own background.
            let cam = Camera::from_config(&cfg);
            pool.install(|| cam.render(&scene, 0.0, &mut ChaCha8Rng::seed_from_u64(0)))
        };
        let (one, three) = (render_on(1), render_on(3));
        assert!(one.ids.iter().any(|&id| id != 0), "blocks in view");
        assert_eq!(one.colour, three.colour);
        assert_eq!(one.depth, three.depth);
        assert_eq!(one.ids, three.ids);
    }

    /// The background kept from the first frame stays right when the blocks move, and is
    /// rebuilt when a fixed body moves (the table, here) or the camera does.
    #[test]
    fn kept_background_follows_moving_blocks_and_fixed_bodies() {
        let cfg = PushGraspSimConfig::default();
        let mut scene = Scenario::Random {
            count: 10,
            novel: false,
        }
        .build(&cfg, 7);
        let mut cam = Camera::from_config(&cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let first = cam.render(&scene, 0.0, &mut rng);
        assert_equals_full_casts(&cam, &scene, &first);
        // Blocks slide 3 cm: the fixed hits are reused, the blocks cast again.
        let blocks: Vec<_> = scene.objects.iter().map(|o| o.body).collect();
        for b in &blocks {
            let body = &mut scene.world.bodies[*b];
            let mut p = *body.position();
            p.translation.x += 0.03;
            body.set_position(p, true);
        }
        scene.update_queries();
        let moved = cam.render(&scene, 0.0, &mut rng);
        assert_ne!(moved.depth, first.depth);
        assert_equals_full_casts(&cam, &scene, &moved);
        // The table (a fixed body) drops 1 cm: the background is rebuilt.
        let table = scene
            .world
            .bodies
            .iter()
            .find(|(_, b)| b.is_fixed())
            .map(|(h, _)| h)
            .expect("a fixed body");
        let mut p = *scene.world.bodies[table].position();
        p.translation.z -= 0.01;
        scene.world.bodies[table].set_position(p, true);
        scene.update_queries();
        let lowered = cam.render(&scene, 0.0, &mut rng);
        assert_equals_full_casts(&cam, &scene, &lowered);
        // A camera 2 cm higher.
        cam.pose.translation.z += 0.02;
        let higher = cam.render(&scene, 0.0, &mut rng);
        assert_equals_full_casts(&cam, &scene, &higher);
    }

    #[test]
    fn light_is_the_unit_vector_of_its_direction() {
        use crate::sim::appearance::DEFAULT_LIGHT as LIGHT_UNIT;
        let d = Vector::new(0.3, 0.2, 1.0).normalize();
        assert!((LIGHT_UNIT - d).length() < 1e-6, "{LIGHT_UNIT:?} vs {d:?}");
        // A face turned to the light keeps its colour; one turned away keeps the ambient share.
        assert_eq!(shade([200, 100, 0], LIGHT_UNIT), [200, 100, 0]);
        assert_eq!(shade([200, 100, 0], -LIGHT_UNIT), [70, 35, 0]);
    }

    #[test]
    fn projection_inverts_the_pixel_ray() {
        let cam = Camera::from_config(&PushGraspSimConfig::default());
        let p = cam.ray(100.5, 300.25).point_at(0.7);
        let (u, v) = cam.project(p).expect("in front");
        assert!(
            (u - 100.5).abs() < 1e-3 && (v - 300.25).abs() < 1e-3,
            "{u} {v}"
        );
        assert!(
            cam.project(cam.pose.translation - cam.pose.rotation * Vector::Z)
                .is_none()
        );
    }
}
