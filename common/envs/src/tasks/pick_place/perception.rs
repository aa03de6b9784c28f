//! Object positions from two calibrated cameras: detections in each view (from the
//! segmentation mask, or without ground truth from a colour-and-depth blob detector
//! or a learned detector's points), matching across views by the epipolar constraint
//! plus colour (blobs) or the distance between the views' depth-derived top faces
//! (learned points) and an optimal assignment, and DLT triangulation.
//!
//! What is triangulated is the centre of each object's top face: its image point is
//! the centroid of the blob pixels whose depth puts them within `TOP_BAND` of the
//! blob's highest point (for a flat top that centroid is the projection of the face
//! centre up to second-order perspective terms). The object centre is then half the
//! object's height below it, the height measured from the tray floor.

use super::calibration::{
    CalibratedCamera, calibrate, epipolar_distance, fundamental, target_points, triangulate,
};
use crate::sim::camera::{Camera, RgbdFrame};
use crate::sim::scene::{Scene, SceneParams};
use armada_core::config::PickPlaceSimConfig;
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Height band below a blob's top that counts as its top face, metres.
const TOP_BAND: f64 = 0.004;
/// Smallest blob, pixels.
const MIN_BLOB: usize = 8;
/// Chroma (max − min channel) above which a pixel is an object's, 0–255.
const MIN_CHROMA: i32 = 30;
/// Neighbouring pixels join a blob when their chromaticities differ by less than this.
const SAME_COLOUR: f64 = 0.06;
/// Matches farther than this from the epipolar line are rejected, pixels.
const MAX_EPIPOLAR_PX: f64 = 4.0;
/// Weight of colour distance (0–441) against epipolar distance (pixels) in matching.
const COLOUR_WEIGHT: f64 = 0.05;

/// Weight of the distance between the two views' back-projected top faces
/// (millimetres) against epipolar distance (pixels) in matching learned detections.
const GEOMETRY_WEIGHT: f64 = 0.2;
/// Learned detections whose top faces lie farther apart than this are not matched,
/// metres.
const MAX_FACE_DISTANCE: f64 = 0.03;

/// How image points are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Detector {
    /// The renderer's object ids (seed 001's PyBullet segmentation mask).
    Mask,
    /// Colour and depth only: no simulator ground truth.
    #[default]
    Blob,
    /// A learned model's image points ([`PointDetector`], set in
    /// [`StereoRig::learned`]); the top face is grown from each point over depth.
    Learned,
}

/// One object found in an image by a learned model: its top-face centre, box and
/// score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImagePoint {
    pub point: Vector2<f64>,
    /// `[u0, v0, u1, v1]`, pixels.
    pub bbox: [f64; 4],
    pub score: f64,
}

/// A learned object detector for one camera frame. The actor supplies it (this crate
/// builds no network code).
pub trait PointDetector: Send + Sync {
    fn points(&self, frame: &RgbdFrame) -> Vec<ImagePoint>;
}

/// An object as perception (or ground truth) sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectEstimate {
    pub centre: Vector3<f64>,
    pub half_height: f64,
    /// Jaw axis yaw for a grasp across flat faces (radians, modulo π).
    pub jaw_yaw: f64,
    pub colour: [u8; 3],
}

impl ObjectEstimate {
    /// The simulator's view of object `id`.
    pub fn ground_truth(scene: &Scene, id: u32) -> Option<Self> {
        let o = scene.object(id)?;
        let pose = scene.pose(id)?;
        let aabb = o.shape.shape().compute_aabb(&pose);
        let t = pose.translation;
        let x = pose.rotation * rapier3d::prelude::Vector::X;
        Some(Self {
            centre: Vector3::new(t.x as f64, t.y as f64, t.z as f64),
            half_height: ((aabb.maxs.z - aabb.mins.z) / 2.0) as f64,
            jaw_yaw: (x.y as f64).atan2(x.x as f64),
            colour: o.colour,
        })
    }
}

/// One detection in one view.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Image point of the top-face centre.
    pub point: Vector2<f64>,
    pub colour: [u8; 3],
    pub pixels: usize,
    /// Back-projected top-face points (world), for the jaw yaw.
    pub top_points: Vec<Vector3<f64>>,
}

/// A match across the two views and its triangulated top-face centre.
#[derive(Debug, Clone, PartialEq)]
pub struct Match {
    pub left: usize,
    pub right: usize,
    pub epipolar_px: f64,
    pub top: Vector3<f64>,
}

/// Everything one perception pass saw (for pictures and error reports).
#[derive(Debug, Clone)]
pub struct PerceptionFrame {
    pub frames: [RgbdFrame; 2],
    pub detections: [Vec<Detection>; 2],
    pub matches: Vec<Match>,
    pub estimates: Vec<ObjectEstimate>,
}

/// The two cameras, their calibration and the detector.
pub struct StereoRig {
    pub cameras: [Camera; 2],
    pub calibration: [Option<CalibratedCamera>; 2],
    pub detector: Detector,
    /// The model of [`Detector::Learned`].
    pub learned: Option<std::sync::Arc<dyn PointDetector>>,
    pub depth_noise_std: f32,
    /// Height of the surface objects stand on (tray floor), metres.
    pub floor: f64,
    fundamental: Option<Matrix3<f64>>,
}

/// A detection whose top face is `face` (pixel index, world point): its image point
/// is the face's centroid unless `point` is given, its colour the face's mean.
fn face_detection(
    frame: &RgbdFrame,
    face: Vec<(usize, Vector3<f64>)>,
    point: Option<Vector2<f64>>,
    pixels: usize,
) -> Detection {
    let w = frame.width as usize;
    let n = face.len().max(1) as f64;
    let mut centroid = Vector2::zeros();
    let mut colour = [0f64; 3];
    for (i, _) in &face {
        centroid += Vector2::new((i % w) as f64, (i / w) as f64);
        for (k, c) in colour.iter_mut().enumerate() {
            *c += frame.colour[i * 3 + k] as f64;
        }
    }
    Detection {
        point: point.unwrap_or(centroid / n),
        colour: colour.map(|v| (v / n).round() as u8),
        pixels,
        top_points: face.into_iter().map(|(_, x)| x).collect(),
    }
}

fn chroma(c: &[u8]) -> (i32, [f64; 2]) {
    let (r, g, b) = (c[0] as i32, c[1] as i32, c[2] as i32);
    let s = (r + g + b).max(1) as f64;
    (
        r.max(g).max(b) - r.min(g).min(b),
        [r as f64 / s, g as f64 / s],
    )
}

/// Back-projection of a calibrated camera's pixels, its matrices inverted once per
/// frame rather than once per pixel.
struct BackProjection {
    k_inv: Matrix3<f64>,
    r_t: Matrix3<f64>,
    t: Vector3<f64>,
}

impl BackProjection {
    /// None when the calibrated intrinsics are singular.
    fn new(c: &CalibratedCamera) -> Option<Self> {
        Some(Self {
            k_inv: c.k.try_inverse()?,
            r_t: c.r.transpose(),
            t: c.t,
        })
    }

    /// The world point of pixel (u, v) at z-depth `d`.
    fn point(&self, u: f64, v: f64, d: f64) -> Vector3<f64> {
        let ray = self.k_inv * Vector3::new(u, v, 1.0);
        let cam = ray * (d / ray.z);
        self.r_t * (cam - self.t)
    }
}

/// Jaw yaw from top-face points: across the shorter side of an elongated face (second
/// moments), else across the faces of a square one (fourth-order moment).
pub fn jaw_yaw(points: &[Vector3<f64>]) -> f64 {
    if points.len() < 3 {
        return 0.0;
    }
    let n = points.len() as f64;
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    let (mut re4, mut im4) = (0.0, 0.0);
    for p in points {
        let (x, y) = (p.x - c.x, p.y - c.y);
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
        let z2 = (x * x - y * y, 2.0 * x * y);
        let z4 = (z2.0 * z2.0 - z2.1 * z2.1, 2.0 * z2.0 * z2.1);
        re4 += z4.0;
        im4 += z4.1;
    }
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
    let (l1, l2) = (tr / 2.0 + disc, tr / 2.0 - disc);
    if l1 > 1.3 * l2.max(1e-12) {
        // Major axis angle; the jaw closes across it.
        let major = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        major + std::f64::consts::FRAC_PI_2
    } else {
        // arg(Σ z⁴)/4 points at a corner; faces are 45° away.
        im4.atan2(re4) / 4.0 - std::f64::consts::FRAC_PI_4
    }
}

impl StereoRig {
    /// Calibrates both cameras against the marker target over the trays.
    pub fn calibrated(c: &PickPlaceSimConfig, cameras: [Camera; 2]) -> Self {
        let params = SceneParams::from(c);
        let centre = [
            (c.source_tray[0] + c.destination_tray[0]) / 2.0,
            (c.source_tray[1] + c.destination_tray[1]) / 2.0,
        ];
        let half = [
            c.tray_inner[0] / 2.0,
            (c.source_tray[1] - c.destination_tray[1]).abs() / 2.0 + c.tray_inner[1] / 2.0,
        ];
        let targets = target_points(centre, half);
        let calibration = [
            calibrate(&cameras[0], params.clone(), &targets),
            calibrate(&cameras[1], params, &targets),
        ];
        let fundamental = match &calibration {
            [Some(a), Some(b)] => fundamental(&a.p, &b.p),
            _ => None,
        };
        Self {
            cameras,
            calibration,
            detector: Detector::Blob,
            learned: None,
            depth_noise_std: c.depth_noise_std as f32,
            floor: c.tray_floor,
            fundamental,
        }
    }

    /// Detections in one rendered view.
    pub fn detect(&self, view: usize, frame: &RgbdFrame) -> Vec<Detection> {
        let Some(cal) = &self.calibration[view] else {
            return vec![];
        };
        if self.detector == Detector::Learned {
            let Some(model) = &self.learned else {
                tracing::warn!(
                    "object_source = \"detector\" without a loaded detector: no detections"
                );
                return vec![];
            };
            return self.detections_at(view, frame, &model.points(frame));
        }
        let Some(project) = BackProjection::new(cal) else {
            return vec![];
        };
        let (w, h) = (frame.width as usize, frame.height as usize);
        let mut label = vec![usize::MAX; w * h];
        let mut blobs: Vec<Vec<usize>> = vec![];
        let fg = |i: usize| match self.detector {
            Detector::Mask => frame.ids[i] != 0,
            // (Learned detections returned above.)
            Detector::Blob | Detector::Learned => {
                chroma(&frame.colour[i * 3..i * 3 + 3]).0 > MIN_CHROMA
            }
        };
        let same = |a: usize, b: usize| match self.detector {
            Detector::Mask => frame.ids[a] == frame.ids[b],
            Detector::Blob | Detector::Learned => {
                let (_, ca) = chroma(&frame.colour[a * 3..a * 3 + 3]);
                let (_, cb) = chroma(&frame.colour[b * 3..b * 3 + 3]);
                (ca[0] - cb[0]).hypot(ca[1] - cb[1]) < SAME_COLOUR
            }
        };
        for start in 0..w * h {
            if label[start] != usize::MAX || !fg(start) {
                continue;
            }
            let id = blobs.len();
            let mut stack = vec![start];
            let mut pixels = vec![];
            label[start] = id;
            while let Some(i) = stack.pop() {
                pixels.push(i);
                let (u, v) = (i % w, i / w);
                let mut visit = |j: usize| {
                    if label[j] == usize::MAX && fg(j) && same(i, j) {
                        label[j] = id;
                        stack.push(j);
                    }
                };
                if u > 0 {
                    visit(i - 1);
                }
                if u + 1 < w {
                    visit(i + 1);
                }
                if v > 0 {
                    visit(i - w);
                }
                if v + 1 < h {
                    visit(i + w);
                }
            }
            blobs.push(pixels);
        }
        blobs
            .into_iter()
            .filter(|p| p.len() >= MIN_BLOB)
            .filter_map(|pixels| {
                let pts: Vec<(usize, Vector3<f64>)> = pixels
                    .iter()
                    .filter(|&&i| frame.depth[i] > 0.0)
                    .map(|&i| {
                        let d = frame.depth[i] as f64;
                        (i, project.point((i % w) as f64, (i / w) as f64, d))
                    })
                    .collect();
                let top = pts.iter().map(|(_, x)| x.z).fold(f64::MIN, f64::max);
                let face: Vec<(usize, Vector3<f64>)> = pts
                    .into_iter()
                    .filter(|(_, x)| x.z >= top - TOP_BAND)
                    .collect();
                if face.len() < 3 {
                    return None;
                }
                Some(face_detection(frame, face, None, pixels.len()))
            })
            .collect()
    }

    /// Detections in one view at a learned model's `points`, each with its top face:
    /// the pixels of its box connected to its point whose back-projected heights lie
    /// within `TOP_BAND` of the point's. The image point is that face's centroid (as
    /// for blobs), or the model's point when fewer than `MIN_BLOB` pixels are found.
    pub fn detections_at(
        &self,
        view: usize,
        frame: &RgbdFrame,
        points: &[ImagePoint],
    ) -> Vec<Detection> {
        let Some(cal) = &self.calibration[view] else {
            return vec![];
        };
        let (w, h) = (frame.width as usize, frame.height as usize);
        let Some(project) = BackProjection::new(cal) else {
            return vec![];
        };
        let lift = |i: usize| -> Option<Vector3<f64>> {
            let d = frame.depth[i];
            (d > 0.0).then(|| project.point((i % w) as f64, (i / w) as f64, d as f64))
        };
        points
            .iter()
            .filter_map(|p| {
                let clamp_u = |x: f64| (x.max(0.0) as usize).min(w - 1);
                let clamp_v = |x: f64| (x.max(0.0) as usize).min(h - 1);
                let (u0, v0) = (clamp_u(p.bbox[0] - 2.0), clamp_v(p.bbox[1] - 2.0));
                let (u1, v1) = (clamp_u(p.bbox[2] + 2.0), clamp_v(p.bbox[3] + 2.0));
                let (pu, pv) = (clamp_u(p.point.x), clamp_v(p.point.y));
                // The seed: the nearest pixel with depth within 3 pixels of the point.
                let seed = (0..=3i64).find_map(|r| {
                    (-r..=r)
                        .flat_map(|dv| (-r..=r).map(move |du| (du, dv)))
                        .filter_map(|(du, dv)| {
                            let (u, v) = (pu as i64 + du, pv as i64 + dv);
                            (u >= 0 && v >= 0 && (u as usize) < w && (v as usize) < h)
                                .then_some(v as usize * w + u as usize)
                        })
                        .find(|&i| frame.depth[i] > 0.0)
                })?;
                let top = lift(seed)?.z;
                let inside = |i: usize| {
                    let (u, v) = (i % w, i / w);
                    (u0..=u1).contains(&u) && (v0..=v1).contains(&v)
                };
                // Pixels already queued, over the box (the seed may lie just outside it).
                let (bu0, bv0) = (u0.min(seed % w), v0.min(seed / w));
                let (bu1, bv1) = (u1.max(seed % w), v1.max(seed / w));
                let bw = bu1 + 1 - bu0;
                let mut seen = vec![false; bw * (bv1 + 1 - bv0)];
                let mut queue = |i: usize| {
                    let k = (i / w - bv0) * bw + (i % w - bu0);
                    !std::mem::replace(&mut seen[k], true)
                };
                queue(seed);
                let mut stack = vec![seed];
                let mut face: Vec<(usize, Vector3<f64>)> = vec![];
                while let Some(i) = stack.pop() {
                    let Some(x) = lift(i) else { continue };
                    if (x.z - top).abs() > TOP_BAND {
                        continue;
                    }
                    face.push((i, x));
                    let (u, v) = (i % w, i / w);
                    let near = [
                        (u > 0).then(|| i - 1),
                        (u + 1 < w).then_some(i + 1),
                        (v > 0).then(|| i - w),
                        (v + 1 < h).then_some(i + w),
                    ];
                    for j in near.into_iter().flatten() {
                        if inside(j) && queue(j) {
                            stack.push(j);
                        }
                    }
                }
                let point = (face.len() < MIN_BLOB).then_some(p.point);
                let pixels = face.len();
                Some(face_detection(frame, face, point, pixels))
            })
            .collect()
    }

    /// Optimal one-to-one matching of the two views' detections (exhaustive over
    /// assignments: at most a handful of objects), pairs beyond the epipolar limit
    /// rejected.
    pub fn match_views(&self, a: &[Detection], b: &[Detection]) -> Vec<Match> {
        let (Some(f), [Some(c1), Some(c2)]) = (&self.fundamental, &self.calibration) else {
            return vec![];
        };
        // Colour for blobs (their colour is what found them); for learned detections,
        // where colour identifies nothing, the distance between the top faces each
        // camera's depth puts in the world.
        let learned = self.detector == Detector::Learned;
        let face = |d: &Detection| -> Option<Vector3<f64>> {
            (!d.top_points.is_empty()).then(|| {
                d.top_points.iter().fold(Vector3::zeros(), |s, x| s + x) / d.top_points.len() as f64
            })
        };
        // Once per detection: the assignment search below calls `cost` many times.
        let (faces_a, faces_b): (Vec<_>, Vec<_>) = if learned {
            (a.iter().map(face).collect(), b.iter().map(face).collect())
        } else {
            (vec![], vec![])
        };
        let cost = |i: usize, j: usize| -> Option<f64> {
            let e = epipolar_distance(f, &a[i].point, &b[j].point);
            if e > MAX_EPIPOLAR_PX {
                return None;
            }
            if learned {
                let gap = (faces_a[i]? - faces_b[j]?).norm();
                return (gap <= MAX_FACE_DISTANCE).then_some(e + GEOMETRY_WEIGHT * gap * 1e3);
            }
            Some(e + COLOUR_WEIGHT * crate::sim::shapes::colour_distance(a[i].colour, b[j].colour))
        };
        // Best assignment of a's detections to distinct b's (or to none), maximising
        // the number of pairs, then minimising the cost.
        fn search(
            i: usize,
            n: usize,
            used: &mut Vec<bool>,
            cost: &dyn Fn(usize, usize) -> Option<f64>,
            cur: &mut Vec<(usize, usize)>,
            cur_cost: f64,
            best: &mut (usize, f64, Vec<(usize, usize)>),
        ) {
            if i == n {
                if cur.len() > best.0 || (cur.len() == best.0 && cur_cost < best.1) {
                    *best = (cur.len(), cur_cost, cur.clone());
                }
                return;
            }
            search(i + 1, n, used, cost, cur, cur_cost, best);
            for j in 0..used.len() {
                if used[j] {
                    continue;
                }
                if let Some(c) = cost(i, j) {
                    used[j] = true;
                    cur.push((i, j));
                    search(i + 1, n, used, cost, cur, cur_cost + c, best);
                    cur.pop();
                    used[j] = false;
                }
            }
        }
        let mut best = (0, f64::MAX, vec![]);
        if a.len() <= 7 && b.len() <= 7 {
            search(
                0,
                a.len(),
                &mut vec![false; b.len()],
                &cost,
                &mut vec![],
                0.0,
                &mut best,
            );
        }
        best.2
            .into_iter()
            .filter_map(|(i, j)| {
                let top = triangulate(&c1.p, &a[i].point, &c2.p, &b[j].point)?;
                Some(Match {
                    left: i,
                    right: j,
                    epipolar_px: epipolar_distance(f, &a[i].point, &b[j].point),
                    top,
                })
            })
            .collect()
    }

    /// Renders both views and returns every stage of perception.
    pub fn perceive(&self, scene: &Scene, rng: &mut impl Rng) -> PerceptionFrame {
        let frames = [
            self.cameras[0].render(scene, self.depth_noise_std, rng),
            self.cameras[1].render(scene, self.depth_noise_std, rng),
        ];
        let detections = [self.detect(0, &frames[0]), self.detect(1, &frames[1])];
        let matches = self.match_views(&detections[0], &detections[1]);
        let estimates = matches
            .iter()
            .map(|m| {
                let half = ((m.top.z - self.floor) / 2.0).max(0.0);
                let mut pts = detections[0][m.left].top_points.clone();
                pts.extend_from_slice(&detections[1][m.right].top_points);
                let (ca, cb) = (detections[0][m.left].colour, detections[1][m.right].colour);
                ObjectEstimate {
                    centre: m.top - Vector3::new(0.0, 0.0, half),
                    half_height: half,
                    jaw_yaw: jaw_yaw(&pts),
                    colour: std::array::from_fn(|k| ((ca[k] as u16 + cb[k] as u16) / 2) as u8),
                }
            })
            .collect();
        PerceptionFrame {
            frames,
            detections,
            matches,
            estimates,
        }
    }

    /// The objects both cameras see.
    pub fn locate(&self, scene: &Scene, rng: &mut impl Rng) -> Vec<ObjectEstimate> {
        self.perceive(scene, rng).estimates
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::pick_place::env::stereo_cameras;
    use crate::tasks::pick_place::layout::build_scene;
    use rand::SeedableRng;

    #[test]
    fn jaw_yaw_goes_across_faces() {
        let square = |yaw: f64, sx: f64, sy: f64| -> Vec<Vector3<f64>> {
            let mut pts = vec![];
            for i in 0..21 {
                for j in 0..21 {
                    let (x, y) = (sx * (i as f64 / 10.0 - 1.0), sy * (j as f64 / 10.0 - 1.0));
                    let (s, c) = yaw.sin_cos();
                    pts.push(Vector3::new(c * x - s * y, s * x + c * y, 0.05));
                }
            }
            pts
        };
        let wrap =
            |a: f64, period: f64| (a.rem_euclid(period) + period / 2.0) % period - period / 2.0;
        // A square: across either face pair (period π/2).
        let e = jaw_yaw(&square(0.3, 0.02, 0.02));
        assert!(
            wrap(e - 0.3, std::f64::consts::FRAC_PI_2).abs() < 0.02,
            "{e}"
        );
        // An elongated face: across the short side (local x here), period π.
        let e = jaw_yaw(&square(0.3, 0.02, 0.03));
        assert!(wrap(e - 0.3, std::f64::consts::PI).abs() < 0.02, "{e}");
    }

    #[test]
    fn stereo_blob_detection_locates_objects_within_3_mm() {
        let c = PickPlaceSimConfig {
            num_objects: 5,
            ..Default::default()
        };
        let rig = StereoRig::calibrated(&c, stereo_cameras(&c));
        let mut errors = vec![];
        for seed in 0..3 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let scene = build_scene(&c, &mut rng);
            let found = rig.locate(&scene, &mut rng);
            assert_eq!(found.len(), scene.objects.len(), "seed {seed}");
            for o in &scene.objects {
                let t = ObjectEstimate::ground_truth(&scene, o.id).unwrap();
                let e = found
                    .iter()
                    .map(|e| (e.centre - t.centre).norm())
                    .fold(f64::MAX, f64::min);
                errors.push(e);
            }
        }
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        assert!(median < 0.003, "median error {median} m over {errors:?}");
    }
}
