//! Camera calibration by the direct linear transform: a target of small marker balls
//! at known 3-D points is rendered, marker centres are found in the image, and the
//! 3×4 projection matrix is solved from the 2-D–3-D pairs (Hartley-normalised DLT),
//! then split into intrinsics K, rotation R and translation t by an RQ decomposition.

use crate::sim::camera::Camera;
use crate::sim::scene::{Scene, SceneParams};
use crate::sim::shapes::BlockShape;
use nalgebra::{DMatrix, Matrix3, Matrix3x4, Vector2, Vector3, Vector4};
use rand::SeedableRng;
use rapier3d::prelude::*;

/// A calibrated pinhole camera: `x ~ P X` with `P = K [R | t]` (world → image).
#[derive(Debug, Clone, PartialEq)]
pub struct CalibratedCamera {
    pub p: Matrix3x4<f64>,
    pub k: Matrix3<f64>,
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
    /// RMS reprojection error of the calibration points, pixels.
    pub rms_px: f64,
    /// Calibration points used.
    pub points: usize,
}

/// The marker positions of the calibration target: two layers of a 5 × 5 grid over
/// the trays (non-coplanar, as DLT needs).
pub fn target_points(centre: [f64; 2], half: [f64; 2]) -> Vec<Vector3<f64>> {
    let mut pts = vec![];
    for (layer, z) in [0.02, 0.14].into_iter().enumerate() {
        for i in 0..5 {
            for j in 0..5 {
                // Offset the upper layer so that markers do not hide each other.
                let o = layer as f64 * 0.5;
                let x = centre[0] - half[0] + 2.0 * half[0] * (i as f64 + o) / 5.0;
                let y = centre[1] - half[1] + 2.0 * half[1] * (j as f64 + o) / 5.0;
                pts.push(Vector3::new(x, y, z));
            }
        }
    }
    pts
}

/// Projects a world point (pixel coordinates; `None` behind the camera).
pub fn project(p: &Matrix3x4<f64>, x: &Vector3<f64>) -> Option<Vector2<f64>> {
    let h = p * Vector4::new(x.x, x.y, x.z, 1.0);
    (h.z > 1e-9).then(|| Vector2::new(h.x / h.z, h.y / h.z))
}

fn normaliser2(pts: &[Vector2<f64>]) -> Matrix3<f64> {
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let d = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    let s = std::f64::consts::SQRT_2 / d.max(1e-12);
    Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0)
}

fn normaliser3(pts: &[Vector3<f64>]) -> nalgebra::Matrix4<f64> {
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let d = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    let s = 3f64.sqrt() / d.max(1e-12);
    let mut m = nalgebra::Matrix4::identity() * s;
    m[(3, 3)] = 1.0;
    m[(0, 3)] = -s * c.x;
    m[(1, 3)] = -s * c.y;
    m[(2, 3)] = -s * c.z;
    m
}

/// The least-squares solution of `A x = 0`, |x| = 1: the right singular vector of the
/// smallest singular value.
fn null_vector(a: DMatrix<f64>) -> Option<Vec<f64>> {
    let svd = a.svd(false, true);
    let vt = svd.v_t?;
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    Some(vt.row(imin).iter().copied().collect())
}

/// DLT: the projection matrix from ≥ 6 pairs of world and image points.
pub fn dlt(world: &[Vector3<f64>], image: &[Vector2<f64>]) -> Option<Matrix3x4<f64>> {
    if world.len() < 6 || world.len() != image.len() {
        return None;
    }
    let t2 = normaliser2(image);
    let t3 = normaliser3(world);
    let mut a = DMatrix::<f64>::zeros(2 * world.len(), 12);
    for (i, (x, u)) in world.iter().zip(image).enumerate() {
        let xh = t3 * Vector4::new(x.x, x.y, x.z, 1.0);
        let uh = t2 * Vector3::new(u.x, u.y, 1.0);
        for k in 0..4 {
            a[(2 * i, k)] = xh[k];
            a[(2 * i, 8 + k)] = -uh.x * xh[k];
            a[(2 * i + 1, 4 + k)] = xh[k];
            a[(2 * i + 1, 8 + k)] = -uh.y * xh[k];
        }
    }
    let row = null_vector(a)?;
    let pn = Matrix3x4::from_row_slice(&row);
    let p = t2.try_inverse()? * pn * t3;
    // Sign: points in front of the camera have positive depth.
    let h = p * Vector4::new(world[0].x, world[0].y, world[0].z, 1.0);
    Some(if h.z < 0.0 { -p } else { p })
}

/// Splits `P = K [R | t]` (RQ decomposition of the left 3×3 block).
pub fn decompose(p: &Matrix3x4<f64>) -> Option<(Matrix3<f64>, Matrix3<f64>, Vector3<f64>)> {
    let m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into();
    // RQ via QR of the flipped transpose.
    let flip = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let qr = (flip * m).transpose().qr();
    let (q, r) = (qr.q(), qr.r());
    let mut k = flip * r.transpose() * flip;
    let mut rot = flip * q.transpose();
    // Positive focal lengths.
    for i in 0..3 {
        if k[(i, i)] < 0.0 {
            let mut d = Matrix3::identity();
            d[(i, i)] = -1.0;
            k *= d;
            rot = d * rot;
        }
    }
    let scale = k[(2, 2)];
    if scale.abs() < 1e-12 {
        return None;
    }
    let t = k.try_inverse()? * p.column(3);
    let k = k / scale;
    // det(R) = +1 (P is only known up to sign).
    let (rot, t) = if rot.determinant() < 0.0 {
        (-rot, -t)
    } else {
        (rot, t)
    };
    Some((k, rot, t / 1.0))
}

/// The centroid (u, v) of the pixels of each id in an id image.
pub fn centroids(
    ids: &[u32],
    width: u32,
) -> std::collections::BTreeMap<u32, (Vector2<f64>, usize)> {
    let mut acc: std::collections::BTreeMap<u32, (Vector2<f64>, usize)> = Default::default();
    for (i, &id) in ids.iter().enumerate() {
        if id == 0 {
            continue;
        }
        let (u, v) = ((i as u32 % width) as f64, (i as u32 / width) as f64);
        let e = acc.entry(id).or_insert((Vector2::zeros(), 0));
        e.0 += Vector2::new(u, v);
        e.1 += 1;
    }
    for e in acc.values_mut() {
        e.0 /= e.1 as f64;
    }
    acc
}

/// Calibrates a camera against the marker target: renders the target alone, finds the
/// marker centres, solves DLT. `None` when fewer than 6 markers are visible.
pub fn calibrate(
    camera: &Camera,
    params: SceneParams,
    targets: &[Vector3<f64>],
) -> Option<CalibratedCamera> {
    let mut scene = Scene::new(params);
    scene.world.gravity = Vector::ZERO;
    let mut ids = vec![];
    for x in targets {
        let id = scene.add_object(
            BlockShape::Marker,
            [250, 250, 250],
            Pose::translation(x.x as f32, x.y as f32, x.z as f32),
        );
        ids.push(id);
    }
    scene.update_queries();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let frame = camera.render(&scene, 0.0, &mut rng);
    let found = centroids(&frame.ids, frame.width);
    let (mut world, mut image) = (vec![], vec![]);
    for (x, id) in targets.iter().zip(&ids) {
        if let Some((c, n)) = found.get(id)
            && *n >= 3
        {
            world.push(*x);
            image.push(*c);
        }
    }
    let p = dlt(&world, &image)?;
    let (k, r, t) = decompose(&p)?;
    let se: f64 = world
        .iter()
        .zip(&image)
        .map(|(x, u)| project(&p, x).map_or(1e6, |v| (v - u).norm_squared()))
        .sum();
    Some(CalibratedCamera {
        p,
        k,
        r,
        t,
        rms_px: (se / world.len() as f64).sqrt(),
        points: world.len(),
    })
}

/// Linear (DLT) triangulation of one point seen by two cameras.
pub fn triangulate(
    p1: &Matrix3x4<f64>,
    x1: &Vector2<f64>,
    p2: &Matrix3x4<f64>,
    x2: &Vector2<f64>,
) -> Option<Vector3<f64>> {
    let mut a = nalgebra::Matrix4::<f64>::zeros();
    for (r, (p, x)) in [(p1, x1), (p2, x2)].into_iter().enumerate() {
        a.set_row(2 * r, &(x.x * p.row(2) - p.row(0)));
        a.set_row(2 * r + 1, &(x.y * p.row(2) - p.row(1)));
    }
    let h = null_vector(DMatrix::from_iterator(4, 4, a.iter().copied()))?;
    (h[3].abs() > 1e-12).then(|| Vector3::new(h[0] / h[3], h[1] / h[3], h[2] / h[3]))
}

/// The fundamental matrix of two projection matrices (`x2ᵀ F x1 = 0`).
pub fn fundamental(p1: &Matrix3x4<f64>, p2: &Matrix3x4<f64>) -> Option<Matrix3<f64>> {
    // Centre of camera 1: the null vector of P1.
    let m: Matrix3<f64> = p1.fixed_view::<3, 3>(0, 0).into();
    let c = -m.try_inverse()? * p1.column(3);
    let e2 = p2 * Vector4::new(c.x, c.y, c.z, 1.0);
    let ex = Matrix3::new(0.0, -e2.z, e2.y, e2.z, 0.0, -e2.x, -e2.y, e2.x, 0.0);
    let pinv = p1.transpose() * (p1 * p1.transpose()).try_inverse()?;
    Some(ex * p2 * pinv)
}

/// Symmetric epipolar distance of a pair of image points, pixels.
pub fn epipolar_distance(f: &Matrix3<f64>, x1: &Vector2<f64>, x2: &Vector2<f64>) -> f64 {
    let a = Vector3::new(x1.x, x1.y, 1.0);
    let b = Vector3::new(x2.x, x2.y, 1.0);
    let l2 = f * a;
    let l1 = f.transpose() * b;
    let e = b.dot(&l2).abs();
    0.5 * (e / l2.xy().norm().max(1e-12) + e / l1.xy().norm().max(1e-12))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::camera::look_at;

    fn camera() -> Camera {
        Camera {
            width: 320,
            height: 240,
            fx: 300.0,
            fy: 300.0,
            cx: 160.0,
            cy: 120.0,
            pose: look_at(Vector::new(0.95, -0.35, 0.55), Vector::new(0.5, 0.0, 0.0)),
            background: Default::default(),
        }
    }

    #[test]
    fn dlt_recovers_an_exact_projection() {
        let k = Matrix3::new(300.0, 0.0, 160.0, 0.0, 310.0, 120.0, 0.0, 0.0, 1.0);
        let r = *nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.1).matrix();
        let t = Vector3::new(0.1, -0.05, 1.2);
        let mut rt = Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        rt.set_column(3, &t);
        let p = k * rt;
        let world = target_points([0.0, 0.0], [0.2, 0.2]);
        let image: Vec<_> = world.iter().map(|x| project(&p, x).unwrap()).collect();
        let est = dlt(&world, &image).unwrap();
        let (k2, r2, t2) = decompose(&est).unwrap();
        assert!((k2 - k).norm() < 1e-6, "{k2}");
        assert!((r2 - r).norm() < 1e-9, "{r2}");
        assert!((t2 - t).norm() < 1e-9, "{t2}");
        let mut rt2 = rt;
        rt2.set_column(3, &(t + Vector3::new(-0.3, 0.0, 0.0)));
        let p2 = k * rt2;
        let x = Vector3::new(0.05, 0.1, 0.03);
        let q = triangulate(
            &est,
            &project(&p, &x).unwrap(),
            &p2,
            &project(&p2, &x).unwrap(),
        );
        assert!((q.unwrap() - x).norm() < 1e-9);
    }

    #[test]
    fn rendered_target_calibrates_to_subpixel_error_and_the_true_intrinsics() {
        let cam = camera();
        let params = SceneParams::from(&armada_core::config::PickPlaceSimConfig::default());
        let cal = calibrate(&cam, params, &target_points([0.5, 0.0], [0.2, 0.38])).unwrap();
        assert!(cal.points >= 40, "{} markers seen", cal.points);
        assert!(cal.rms_px < 0.5, "rms {}", cal.rms_px);
        assert!((cal.k[(0, 0)] - 300.0).abs() < 3.0, "{}", cal.k);
        assert!((cal.k[(0, 2)] - 160.0).abs() < 3.0, "{}", cal.k);
    }

    #[test]
    fn epipolar_distance_is_zero_for_a_true_pair_and_large_for_a_wrong_one() {
        let p1 = Matrix3x4::new(
            300.0, 0.0, 160.0, 0.0, 0.0, 300.0, 120.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        );
        let p2 = Matrix3x4::new(
            300.0, 0.0, 160.0, -60.0, 0.0, 300.0, 120.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        );
        let f = fundamental(&p1, &p2).unwrap();
        let x = Vector3::new(0.1, 0.05, 1.0);
        let (a, b) = (project(&p1, &x).unwrap(), project(&p2, &x).unwrap());
        assert!(epipolar_distance(&f, &a, &b) < 1e-6);
        assert!(epipolar_distance(&f, &a, &(b + Vector2::new(0.0, 10.0))) > 9.0);
    }
}
