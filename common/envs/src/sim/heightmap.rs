//! Heightmaps: docs/reference.md §2's orthographic max-height projection of the camera's point
//! cloud, and a direct top-down ray-cast heightmap to check it against.

use super::camera::{Camera, RgbdFrame};
use super::scene::Scene;
use armada_core::config::PushGraspSimConfig;
use armada_core::wire::HeightmapObs;
use rapier3d::prelude::*;

/// Colour and height per cell; rows index y, columns index x, cell (0, 0) at
/// (x_min, y_min). Heights are metres above z_min; `NaN` where no point fell.
#[derive(Debug, Clone, PartialEq)]
pub struct Heightmap {
    pub rows: usize,
    pub cols: usize,
    pub resolution: f64,
    /// RGB, 3 bytes per cell; black where empty.
    pub colour: Vec<u8>,
    pub height: Vec<f32>,
}

impl Heightmap {
    fn empty(cfg: &PushGraspSimConfig) -> Self {
        let res = cfg.heightmap_resolution;
        let (rows, cols) = cfg.heightmap_shape();
        Self {
            rows,
            cols,
            resolution: res,
            colour: vec![0; rows * cols * 3],
            height: vec![f32::NAN; rows * cols],
        }
    }

    /// docs/reference.md §2: back-project every pixel, move it to the world, keep points inside
    /// the workspace (x, y) and below z_max, and let the highest point of each cell win
    /// (the reference sorts by z and writes in order; keeping the maximum is the same).
    /// Height = z − z_min clamped at 0; empty cells are NaN.
    pub fn from_camera(frame: &RgbdFrame, cam: &Camera, cfg: &PushGraspSimConfig) -> Self {
        let mut hm = Self::empty(cfg);
        let (x0, x1) = (cfg.workspace_x[0], cfg.workspace_x[1]);
        let (y0, y1) = (cfg.workspace_y[0], cfg.workspace_y[1]);
        let (z0, z1) = (cfg.workspace_z[0], cfg.workspace_z[1]);
        let res = cfg.heightmap_resolution;
        let mut best = vec![f64::NEG_INFINITY; hm.rows * hm.cols];
        let w = frame.width as usize;
        for (i, &d) in frame.depth.iter().enumerate() {
            if d <= 0.0 {
                continue;
            }
            let (u, v) = ((i % w) as f32, (i / w) as f32);
            let pc = Vector::new((u - cam.cx) * d / cam.fx, (v - cam.cy) * d / cam.fy, d);
            let p = cam.pose.transform_point(pc);
            let (x, y, z) = (p.x as f64, p.y as f64, p.z as f64);
            if !(x >= x0 && x < x1 && y >= y0 && y < y1 && z < z1) {
                continue;
            }
            let r = (((y - y0) / res) as usize).min(hm.rows - 1);
            let c = (((x - x0) / res) as usize).min(hm.cols - 1);
            let cell = r * hm.cols + c;
            if z > best[cell] {
                best[cell] = z;
                hm.colour[cell * 3..cell * 3 + 3].copy_from_slice(&frame.colour[i * 3..i * 3 + 3]);
            }
        }
        for (h, b) in hm.height.iter_mut().zip(&best) {
            if b.is_finite() {
                *h = (b - z0).max(0.0) as f32;
            }
        }
        hm
    }

    /// Joins another camera's heightmap of the same workspace: each cell keeps the higher
    /// of the two points (the max-height projection of both point clouds together), and
    /// a cell one camera could not see takes the other's.
    pub fn fuse(&mut self, other: &Heightmap) {
        debug_assert_eq!((self.rows, self.cols), (other.rows, other.cols));
        for (cell, (h, &o)) in self.height.iter_mut().zip(&other.height).enumerate() {
            if o.is_finite() && (h.is_nan() || *h < o) {
                *h = o;
                self.colour[cell * 3..cell * 3 + 3]
                    .copy_from_slice(&other.colour[cell * 3..cell * 3 + 3]);
            }
        }
    }

    /// The world (x, y) centres of the cells no point fell in.
    pub fn unseen_cell_centres(&self, cfg: &PushGraspSimConfig) -> Vec<(f32, f32)> {
        let centre = |i: usize, x0: f64| (x0 + (i as f64 + 0.5) * self.resolution) as f32;
        self.height
            .iter()
            .enumerate()
            .filter(|(_, h)| h.is_nan())
            .map(|(k, _)| {
                (
                    centre(k % self.cols, cfg.workspace_x[0]),
                    centre(k / self.cols, cfg.workspace_y[0]),
                )
            })
            .collect()
    }

    /// A heightmap by casting one ray straight down through each cell centre.
    pub fn top_down(scene: &Scene, cfg: &PushGraspSimConfig) -> Self {
        let mut hm = Self::empty(cfg);
        let q = scene.query_pipeline();
        let top = cfg.workspace_z[1] as f32 + 0.1;
        for r in 0..hm.rows {
            for c in 0..hm.cols {
                let x = cfg.workspace_x[0] + (c as f64 + 0.5) * hm.resolution;
                let y = cfg.workspace_y[0] + (r as f64 + 0.5) * hm.resolution;
                let ray = Ray::new(Vector::new(x as f32, y as f32, top), -Vector::Z);
                if let Some((handle, hit)) = q.cast_ray_and_get_normal(&ray, 10.0, true) {
                    let z = top - hit.time_of_impact;
                    let cell = r * hm.cols + c;
                    hm.height[cell] = ((z as f64 - cfg.workspace_z[0]).max(0.0)) as f32;
                    let base = scene
                        .object_of(handle)
                        .and_then(|i| scene.object(i))
                        .map_or(scene.look.backdrop, |o| o.colour);
                    hm.colour[cell * 3..cell * 3 + 3]
                        .copy_from_slice(&scene.look.shade(base, hit.normal));
                }
            }
        }
        hm
    }

    /// The "valid" heightmap of docs/reference.md §2: NaN replaced by 0.
    pub fn valid_heights(&self) -> Vec<f32> {
        armada_core::wire::valid_depth(&self.height)
    }

    /// The (row, col) of the highest cell.
    pub fn highest_cell(&self) -> (usize, usize) {
        let best = self
            .valid_heights()
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(k, _)| k);
        (best / self.cols, best % self.cols)
    }

    /// Cells higher than `threshold` metres (docs/reference.md §10's emptiness test uses 0.02).
    pub fn cells_above(&self, threshold: f32) -> usize {
        self.height.iter().filter(|h| **h > threshold).count()
    }

    /// The wire form (u8 colour, u16 depth in 0.1 mm, unseen cells marked).
    pub fn to_obs(&self, compress: bool) -> HeightmapObs {
        HeightmapObs::pack(
            self.rows as u16,
            self.cols as u16,
            &self.colour,
            &self.height,
            compress,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::shapes::BlockShape;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn scene(seed: u64) -> (Scene, PushGraspSimConfig) {
        let cfg = PushGraspSimConfig::default();
        let mut s = Scene::new(&cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let shapes: Vec<BlockShape> = (0..cfg.num_objects)
            .map(|i| BlockShape::TRAINING[i % 8])
            .collect();
        s.drop_objects(&shapes, &mut rng);
        s.update_queries();
        (s, cfg)
    }

    /// The camera-built heightmap agrees with a direct top-down ray cast within 4 mm on
    /// at least 90% of the cells the camera sees.
    #[test]
    fn camera_heightmap_matches_top_down() {
        let (s, cfg) = scene(11);
        let cam = Camera::from_config(&cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let frame = cam.render(&s, 0.0, &mut rng);
        let hm = Heightmap::from_camera(&frame, &cam, &cfg);
        let top = Heightmap::top_down(&s, &cfg);
        assert_eq!((hm.rows, hm.cols), (224, 224));
        let mut seen = 0;
        let mut agree = 0;
        for (a, b) in hm.height.iter().zip(&top.height) {
            if a.is_nan() {
                continue;
            }
            seen += 1;
            if !b.is_nan() && (a - b).abs() <= 0.004 {
                agree += 1;
            }
        }
        let frac = agree as f64 / seen as f64;
        assert!(seen > 224 * 224 / 2, "camera sees only {seen} cells");
        assert!(frac >= 0.90, "agreement {frac:.3} over {seen} cells");
        assert!(hm.cells_above(0.02) > 300, "the blocks show up");
    }

    /// The default second camera measures most of the cells in the first one's shadows,
    /// and the fused map still agrees with the top-down cast.
    #[test]
    fn a_second_camera_fills_the_first_ones_shadows() {
        let (s, cfg) = scene(11);
        let cams = Camera::all_from_config(&cfg);
        assert_eq!(cams.len(), 2);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut maps = cams
            .iter()
            .map(|c| Heightmap::from_camera(&c.render(&s, 0.0, &mut rng), c, &cfg));
        let first = maps.next().expect("first camera");
        let mut fused = first.clone();
        fused.fuse(&maps.next().expect("second camera"));
        let unseen = |h: &Heightmap| h.height.iter().filter(|v| v.is_nan()).count();
        assert!(unseen(&first) > 500, "the blocks cast shadows");
        assert!(
            unseen(&fused) * 10 < unseen(&first),
            "unseen cells {} fused, {} with one camera",
            unseen(&fused),
            unseen(&first)
        );
        // The fused map keeps the higher point of each cell.
        for (a, b) in first.height.iter().zip(&fused.height) {
            assert!(a.is_nan() || b >= a);
        }
        let top = Heightmap::top_down(&s, &cfg);
        let (mut seen, mut agree) = (0, 0);
        for (a, b) in fused.height.iter().zip(&top.height) {
            if !a.is_nan() {
                seen += 1;
                agree += usize::from(!b.is_nan() && (a - b).abs() <= 0.004);
            }
        }
        assert!(agree as f64 >= 0.9 * seen as f64, "{agree} of {seen} agree");
    }

    #[test]
    fn same_seed_same_heightmap_bit_for_bit() {
        let render = |seed| {
            let (s, cfg) = scene(seed);
            let cam = Camera::from_config(&cfg);
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let f = cam.render(&s, 0.001, &mut rng);
            Heightmap::from_camera(&f, &cam, &cfg)
        };
        let (a, b) = (render(4), render(4));
        assert_eq!(a.colour, b.colour);
        assert!(
            a.height
                .iter()
                .zip(&b.height)
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
        assert_ne!(
            render(5).height.iter().filter(|h| h.is_nan()).count(),
            usize::MAX
        );
    }
}
