//! UR5 kinematics: standard Denavit–Hartenberg forward kinematics and the closed-form
//! inverse (up to eight solutions), in f64.
//!
//! DH table (seed 000, Appendix A; the standard published UR5 values):
//!
//! | i | d (m) | a (m) | α |
//! |---|---|---|---|
//! | 1 | 0.089159 | 0 | π/2 |
//! | 2 | 0 | −0.425 | 0 |
//! | 3 | 0 | −0.39225 | 0 |
//! | 4 | 0.10915 | 0 | π/2 |
//! | 5 | 0.09465 | 0 | −π/2 |
//! | 6 | 0.0823 | 0 | 0 |
//!
//! `T_i = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)`; FK gives the flange pose in the base
//! frame. Inverse: θ1 from the wrist-centre offset, then — because joints 2–4 are
//! parallel — the flange rotation in frame 1 is `Rz(θ2+θ3+θ4) · Ry(−θ5) · Rz(θ6)`, a
//! ZYZ decomposition that gives θ5, θ6 and θ2+θ3+θ4; θ2, θ3 come from the planar 2R
//! position problem.

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use thiserror::Error;

/// Joint values, radians.
pub type Joints = [f64; 6];

/// UR5 DH parameters and joint limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Ur5 {
    pub d: [f64; 6],
    pub a: [f64; 6],
    pub alpha: [f64; 6],
    /// Joint limits (the UR5's ±360° on every joint).
    pub lower: Joints,
    pub upper: Joints,
}

impl Default for Ur5 {
    fn default() -> Self {
        Self {
            d: [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823],
            a: [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0],
            alpha: [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0],
            lower: [-TAU; 6],
            upper: [TAU; 6],
        }
    }
}

#[derive(Debug, Error, PartialEq)]
pub enum IkError {
    #[error("pose out of reach: {0}")]
    Unreachable(String),
    #[error("no inverse-kinematics solution within the joint limits")]
    OutsideLimits,
    #[error("pose is not finite")]
    NotFinite,
}

/// Tolerance for accepting a numerically borderline solution (acos/asin arguments).
const EDGE: f64 = 1e-9;

fn dh(theta: f64, d: f64, a: f64, alpha: f64) -> Matrix4<f64> {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    Matrix4::new(
        ct,
        -st * ca,
        st * sa,
        a * ct,
        st,
        ct * ca,
        -ct * sa,
        a * st,
        0.0,
        sa,
        ca,
        d,
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

fn to_iso(m: &Matrix4<f64>) -> Isometry3<f64> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
    let rot = Rotation3::from_matrix_unchecked(r);
    Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

fn wrap(a: f64) -> f64 {
    let mut x = (a + PI).rem_euclid(TAU) - PI;
    if x <= -PI {
        x += TAU;
    }
    x
}

fn clamp_unit(x: f64) -> Option<f64> {
    if x.abs() <= 1.0 {
        Some(x)
    } else if x.abs() <= 1.0 + EDGE {
        Some(x.signum())
    } else {
        None
    }
}

impl Ur5 {
    fn link(&self, i: usize, theta: f64) -> Matrix4<f64> {
        dh(theta, self.d[i], self.a[i], self.alpha[i])
    }

    /// Poses of frames 1..=6 in the base frame (frame 6 is the flange).
    pub fn frames(&self, q: &Joints) -> [Isometry3<f64>; 6] {
        let mut t = Matrix4::identity();
        let mut out = [Isometry3::identity(); 6];
        for i in 0..6 {
            t *= self.link(i, q[i]);
            out[i] = to_iso(&t);
        }
        out
    }

    /// Flange pose in the base frame.
    pub fn fk(&self, q: &Joints) -> Isometry3<f64> {
        self.frames(q)[5]
    }

    /// Every solution (up to 8), each angle wrapped to (−π, π].
    pub fn ik_all(&self, pose: &Isometry3<f64>, q6_hint: f64) -> Result<Vec<Joints>, IkError> {
        let m = pose.to_homogeneous();
        if m.iter().any(|v| !v.is_finite()) {
            return Err(IkError::NotFinite);
        }
        let (d4, d6) = (self.d[3], self.d[5]);
        let (a2, a3) = (self.a[1], self.a[2]);
        let z6 = Vector3::new(m[(0, 2)], m[(1, 2)], m[(2, 2)]);
        let p = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
        let p05 = p - d6 * z6;
        let r = p05.x.hypot(p05.y);
        let s = clamp_unit(d4 / r).ok_or_else(|| {
            IkError::Unreachable(format!(
                "wrist centre {r:.4} m from the base axis, closer than the shoulder offset {d4} m"
            ))
        })?;
        let psi = p05.y.atan2(p05.x);
        let mut out = vec![];
        let mut why = String::from("no planar solution");
        for theta1 in [psi + s.asin(), psi + PI - s.asin()] {
            let t01 = self.link(0, theta1);
            let t01_inv = t01.try_inverse().expect("rigid transform");
            let m16 = t01_inv * m;
            // R16 = Rz(θ234) · Ry(−θ5) · Rz(θ6).
            let c5 = match clamp_unit(m16[(2, 2)]) {
                Some(c) => c,
                None => continue,
            };
            for sign5 in [1.0, -1.0] {
                let theta5 = sign5 * c5.acos();
                let sb = -theta5.sin(); // sin β with β = −θ5
                let (theta6, theta234) = if sb.abs() > 1e-10 {
                    (
                        (m16[(2, 1)] / sb).atan2(-m16[(2, 0)] / sb),
                        (m16[(1, 2)] / sb).atan2(m16[(0, 2)] / sb),
                    )
                } else if c5 > 0.0 {
                    // β = 0: only θ234 + θ6 is determined; keep θ6 as hinted.
                    let sum = m16[(1, 0)].atan2(m16[(0, 0)]);
                    (q6_hint, sum - q6_hint)
                } else {
                    // β = π: only θ234 − θ6 is determined.
                    let diff = (-m16[(1, 0)]).atan2(-m16[(0, 0)]);
                    (q6_hint, diff + q6_hint)
                };
                // Frame 4 origin in frame 1 from T14 = T16 · (T45 T56)^-1.
                let t46 = self.link(4, theta5) * self.link(5, theta6);
                let t14 = m16 * t46.try_inverse().expect("rigid transform");
                let (x, y) = (t14[(0, 3)], t14[(1, 3)]);
                let c3 = (x * x + y * y - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
                let Some(c3) = clamp_unit(c3) else {
                    why = format!(
                        "elbow cannot reach {:.4} m (reach {:.4}–{:.4} m)",
                        x.hypot(y),
                        (a2 - a3).abs(),
                        (a2 + a3).abs()
                    );
                    continue;
                };
                for sign3 in [1.0, -1.0] {
                    let theta3 = sign3 * c3.acos();
                    let theta2 = y.atan2(x) - (a3 * theta3.sin()).atan2(a2 + a3 * theta3.cos());
                    let theta4 = theta234 - theta2 - theta3;
                    let q = [theta1, theta2, theta3, theta4, theta5, theta6].map(wrap);
                    if !out.iter().any(|o: &Joints| {
                        o.iter()
                            .zip(q.iter())
                            .all(|(a, b)| wrap(a - b).abs() < 1e-9)
                    }) {
                        out.push(q);
                    }
                }
            }
        }
        if out.is_empty() {
            return Err(IkError::Unreachable(why));
        }
        Ok(out)
    }

    /// The solution nearest `current` (each joint moved by whole turns within its limits
    /// to the value closest to the current one), or an error if none fits the limits.
    pub fn ik(&self, pose: &Isometry3<f64>, current: &Joints) -> Result<Joints, IkError> {
        let mut best: Option<(f64, Joints)> = None;
        for sol in self.ik_all(pose, current[5])? {
            let mut q = [0.0; 6];
            let mut ok = true;
            for j in 0..6 {
                // Candidates sol ± k·2π inside the limits; take the nearest to current.
                let base = sol[j] + TAU * ((current[j] - sol[j]) / TAU).round();
                let cand = [base, base - TAU, base + TAU]
                    .into_iter()
                    .filter(|v| *v >= self.lower[j] - EDGE && *v <= self.upper[j] + EDGE)
                    .min_by(|a, b| (a - current[j]).abs().total_cmp(&(b - current[j]).abs()));
                match cand {
                    Some(v) => q[j] = v,
                    None => ok = false,
                }
            }
            if !ok {
                continue;
            }
            let cost: f64 = q.iter().zip(current).map(|(a, b)| (a - b).powi(2)).sum();
            if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                best = Some((cost, q));
            }
        }
        best.map(|(_, q)| q).ok_or(IkError::OutsideLimits)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        let dp = (a.translation.vector - b.translation.vector).norm();
        let dr = a.rotation.angle_to(&b.rotation);
        (dp, dr)
    }

    #[test]
    fn home_pose_by_hand() {
        // All joints at zero: the arm lies along −x, flange at
        // x = a2 + a3 = −0.81725, y = −(d4 + d6) = −0.19145, z = d1 − d5 = −0.005491.
        let t = Ur5::default().fk(&[0.0; 6]);
        let p = t.translation.vector;
        assert!((p.x + 0.81725).abs() < 1e-12, "{p}");
        assert!((p.y + 0.19145).abs() < 1e-12, "{p}");
        assert!((p.z - (0.089159 - 0.09465)).abs() < 1e-12, "{p}");
    }

    #[test]
    fn fk_of_ik_is_the_pose_for_1000_random_poses() {
        let ur5 = Ur5::default();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for n in 0..1000 {
            let q: Joints = std::array::from_fn(|_| rng.random_range(-PI..PI));
            let target = ur5.fk(&q);
            let sols = ur5.ik_all(&target, 0.0).unwrap();
            assert!(!sols.is_empty());
            for s in &sols {
                let (dp, dr) = pose_error(&ur5.fk(s), &target);
                assert!(
                    dp < 1e-6 && dr < 1e-6,
                    "pose {n}: {dp} m, {dr} rad for {s:?}"
                );
            }
            // The generating joints are among the solutions.
            assert!(
                sols.iter()
                    .any(|s| s.iter().zip(&q).all(|(a, b)| wrap(a - b).abs() < 1e-6)),
                "pose {n}: {q:?} not in {sols:?}"
            );
            // Nearest to the generating joints returns them.
            let near = ur5.ik(&target, &q).unwrap();
            for (a, b) in near.iter().zip(&q) {
                assert!((a - b).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn unreachable_poses_are_errors_not_nans() {
        let ur5 = Ur5::default();
        let far = Isometry3::translation(2.0, 0.0, 0.3);
        assert!(matches!(
            ur5.ik_all(&far, 0.0),
            Err(IkError::Unreachable(_))
        ));
        let axis = Isometry3::translation(0.0, 0.0, 0.5);
        assert!(matches!(
            ur5.ik_all(&axis, 0.0),
            Err(IkError::Unreachable(_))
        ));
        let nan = Isometry3::translation(f64::NAN, 0.0, 0.3);
        assert_eq!(ur5.ik_all(&nan, 0.0), Err(IkError::NotFinite));
    }

    #[test]
    fn limits_are_respected() {
        let mut ur5 = Ur5::default();
        let q = [0.3, -1.2, 1.4, -1.7, -1.57, 0.2];
        let target = ur5.fk(&q);
        ur5.lower = [-0.1; 6];
        ur5.upper = [0.1; 6];
        assert_eq!(ur5.ik(&target, &[0.0; 6]), Err(IkError::OutsideLimits));
    }
}
