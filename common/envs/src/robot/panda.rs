//! Franka Emika Panda kinematics: modified (Craig) Denavit–Hartenberg forward
//! kinematics, the geometric Jacobian and damped-least-squares inverse kinematics, in
//! f64.
//!
//! DH table (Franka's published values; row i holds `a_{i−1}`, `d_i`, `α_{i−1}`):
//!
//! | i | a (m) | d (m) | α |
//! |---|---|---|---|
//! | 1 | 0 | 0.333 | 0 |
//! | 2 | 0 | 0 | −π/2 |
//! | 3 | 0 | 0.316 | π/2 |
//! | 4 | 0.0825 | 0 | π/2 |
//! | 5 | −0.0825 | 0.384 | −π/2 |
//! | 6 | 0 | 0 | π/2 |
//! | 7 | 0.088 | 0 | π/2 |
//! | flange | 0 | 0.107 | 0 |
//!
//! `T_i = Rx(α_{i−1}) · Tx(a_{i−1}) · Rz(θ_i) · Tz(d_i)`; joint i turns about the z axis
//! of frame i.

use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use std::f64::consts::FRAC_PI_2;
use thiserror::Error;

/// Joint values, radians.
pub type PandaJoints = [f64; 7];

/// Panda DH parameters, joint limits and joint speed limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Panda {
    pub a: [f64; 8],
    pub d: [f64; 8],
    pub alpha: [f64; 8],
    pub lower: PandaJoints,
    pub upper: PandaJoints,
    /// Joint speed limits, rad/s (Franka's datasheet).
    pub max_speed: PandaJoints,
}

impl Default for Panda {
    fn default() -> Self {
        Self {
            a: [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088, 0.0],
            d: [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0, 0.107],
            alpha: [
                0.0, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, 0.0,
            ],
            lower: [
                -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
            ],
            upper: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
            max_speed: [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61],
        }
    }
}

/// The ready pose: hand pointing down in front of the robot.
pub const PANDA_READY: PandaJoints = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

#[derive(Debug, Error, PartialEq)]
pub enum PandaIkError {
    #[error(
        "inverse kinematics did not converge: {position_error:.4} m, {angle_error:.4} rad left"
    )]
    NotConverged {
        position_error: f64,
        angle_error: f64,
    },
    #[error("pose is not finite")]
    NotFinite,
}

/// Settings of the damped-least-squares solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DlsSettings {
    /// Damping λ of `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e`.
    pub damping: f64,
    /// Largest joint change per iteration, radians.
    pub max_step: f64,
    pub max_iterations: usize,
    /// Converged below these errors (metres, radians).
    pub position_tolerance: f64,
    pub angle_tolerance: f64,
    /// Null-space pull towards `rest` per iteration (0: none). The Panda has one
    /// redundant joint; without a posture the elbow drifts over a long episode until
    /// the arm folds into a configuration from which the hand cannot reach on.
    pub posture_gain: f64,
    pub rest: PandaJoints,
}

impl Default for DlsSettings {
    fn default() -> Self {
        Self {
            damping: 0.05,
            max_step: 0.2,
            max_iterations: 200,
            position_tolerance: 1e-6,
            angle_tolerance: 1e-6,
            posture_gain: 0.0,
            rest: PANDA_READY,
        }
    }
}

fn mdh(alpha: f64, a: f64, theta: f64, d: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha),
    ) * Isometry3::translation(a, 0.0, 0.0)
        * Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
        )
        * Isometry3::translation(0.0, 0.0, d)
}

/// The 6-D pose error `target ⊖ current`: position difference and rotation vector.
pub fn pose_error(target: &Isometry3<f64>, current: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

impl Panda {
    /// Frames 1..7 and the flange (8 frames) in the base frame.
    pub fn frames(&self, q: &PandaJoints) -> [Isometry3<f64>; 8] {
        let mut out = [Isometry3::identity(); 8];
        let mut t = Isometry3::identity();
        for i in 0..8 {
            let theta = if i < 7 { q[i] } else { 0.0 };
            t *= mdh(self.alpha[i], self.a[i], theta, self.d[i]);
            out[i] = t;
        }
        out
    }

    /// The flange pose.
    pub fn fk(&self, q: &PandaJoints) -> Isometry3<f64> {
        self.frames(q)[7]
    }

    /// The geometric Jacobian (rows: linear, angular) of the point `tool` (in the flange
    /// frame).
    pub fn jacobian(&self, q: &PandaJoints, tool: &Isometry3<f64>) -> nalgebra::Matrix6xX<f64> {
        let f = self.frames(q);
        let end = (f[7] * tool).translation.vector;
        let mut j = nalgebra::Matrix6xX::zeros(7);
        for (i, frame) in f.iter().take(7).enumerate() {
            let z = frame.rotation * Vector3::z();
            let p = frame.translation.vector;
            let v = z.cross(&(end - p));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        j
    }

    pub fn within_limits(&self, q: &PandaJoints) -> bool {
        q.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .all(|(v, (lo, hi))| *v >= *lo && *v <= *hi)
    }

    fn clamp(&self, q: &mut PandaJoints) {
        for (i, v) in q.iter_mut().enumerate() {
            *v = v.clamp(self.lower[i], self.upper[i]);
        }
    }

    /// One damped-least-squares iteration towards `target` (the pose of `tool` in the
    /// world), clamped to the joint limits; returns the error before the step.
    pub fn dls_step(
        &self,
        q: &mut PandaJoints,
        target: &Isometry3<f64>,
        tool: &Isometry3<f64>,
        s: &DlsSettings,
    ) -> Vector6<f64> {
        let e = pose_error(target, &(self.fk(q) * tool));
        let j = self.jacobian(q, tool);
        let jjt: Matrix6<f64> = &j * j.transpose() + Matrix6::identity() * s.damping.powi(2);
        let Some(inv) = jjt.try_inverse() else {
            return e;
        };
        let pinv = j.transpose() * inv;
        let mut dq = &pinv * e;
        if s.posture_gain > 0.0 {
            // (I − J⁺J) k (q_rest − q) with the damped J⁺: moves mostly what the hand
            // pose does not depend on (the damping leaks a few millimetres, which the
            // next control step corrects; a sharp projector measured worse in the
            // five-object expert, 88 against 94 of 100).
            let rest = nalgebra::SVector::<f64, 7>::from_fn(|i, _| s.rest[i] - q[i]);
            let null = nalgebra::SMatrix::<f64, 7, 7>::identity() - &pinv * &j;
            dq += null * rest * s.posture_gain;
        }
        let scale = (s.max_step / dq.amax().max(1e-12)).min(1.0);
        for i in 0..7 {
            q[i] += scale * dq[i];
        }
        self.clamp(q);
        e
    }

    /// Solves for joints placing `tool` at `target`, starting from `seed`, inside the
    /// joint limits.
    pub fn ik(
        &self,
        target: &Isometry3<f64>,
        tool: &Isometry3<f64>,
        seed: &PandaJoints,
        s: &DlsSettings,
    ) -> Result<PandaJoints, PandaIkError> {
        let t = target.translation.vector;
        if !t.iter().all(|v| v.is_finite()) || !target.rotation.coords.iter().all(|v| v.is_finite())
        {
            return Err(PandaIkError::NotFinite);
        }
        let mut q = *seed;
        self.clamp(&mut q);
        let mut e = Vector6::zeros();
        for _ in 0..s.max_iterations {
            e = self.dls_step(&mut q, target, tool, s);
            if e.fixed_rows::<3>(0).norm() < s.position_tolerance
                && e.fixed_rows::<3>(3).norm() < s.angle_tolerance
            {
                return Ok(q);
            }
        }
        let e_now = pose_error(target, &(self.fk(&q) * tool));
        if e_now.fixed_rows::<3>(0).norm() < s.position_tolerance
            && e_now.fixed_rows::<3>(3).norm() < s.angle_tolerance
        {
            return Ok(q);
        }
        let _ = e;
        Err(PandaIkError::NotConverged {
            position_error: e_now.fixed_rows::<3>(0).norm(),
            angle_error: e_now.fixed_rows::<3>(3).norm(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn ready_pose_points_the_flange_down_in_front_of_the_robot() {
        let p = Panda::default();
        let f = p.fk(&PANDA_READY);
        // Franka's documented ready pose: flange at about (0.307, 0, 0.59), z down.
        let t = f.translation.vector;
        assert!(
            (t.x - 0.3069).abs() < 2e-3 && t.y.abs() < 1e-6 && (t.z - 0.5903).abs() < 2e-3,
            "{t}"
        );
        let z = f.rotation * Vector3::z();
        assert!((z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-6, "{z}");
        assert!(p.within_limits(&PANDA_READY));
    }

    #[test]
    fn posture_term_moves_the_elbow_not_the_hand() {
        // A folded arm (the configuration a long five-object episode drifted into) with
        // the hand already at its target: the null-space pull alone brings the joints
        // towards the ready pose while the hand stays where it is.
        let p = Panda::default();
        let tool = Isometry3::translation(0.0, 0.0, 0.1);
        let folded = [2.34, -0.48, -2.47, -2.05, -0.43, 2.39, 0.58];
        let target = p.fk(&folded) * tool;
        let s = DlsSettings {
            posture_gain: 0.1,
            max_step: 0.05,
            ..DlsSettings::default()
        };
        let dist = |q: &PandaJoints| {
            q.iter()
                .zip(&PANDA_READY)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let mut q = folded;
        for _ in 0..50 {
            p.dls_step(&mut q, &target, &tool, &s);
        }
        let e = pose_error(&target, &(p.fk(&q) * tool));
        assert!(e.fixed_rows::<3>(0).norm() < 5e-3, "hand moved {e}");
        assert!(
            dist(&q) < dist(&folded) - 0.05,
            "{} -> {}",
            dist(&folded),
            dist(&q)
        );
        // Without the term nothing moves.
        let mut q0 = folded;
        p.dls_step(&mut q0, &target, &tool, &DlsSettings::default());
        assert!(dist(&q0) > dist(&folded) - 1e-9);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let p = Panda::default();
        let tool = Isometry3::translation(0.0, 0.0, 0.1);
        let q = [0.1, -0.5, 0.2, -2.0, 0.3, 1.8, 0.4];
        let j = p.jacobian(&q, &tool);
        let h = 1e-7;
        for i in 0..7 {
            let mut qp = q;
            qp[i] += h;
            let d = pose_error(&(p.fk(&qp) * tool), &(p.fk(&q) * tool)) / h;
            for r in 0..6 {
                assert!(
                    (d[r] - j[(r, i)]).abs() < 1e-5,
                    "J[{r},{i}] {} vs {}",
                    j[(r, i)],
                    d[r]
                );
            }
        }
    }

    #[test]
    fn dls_ik_reaches_random_reachable_poses_within_the_limits() {
        let p = Panda::default();
        let tool = Isometry3::translation(0.0, 0.0, 0.1);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let s = DlsSettings::default();
        let mut solved = 0;
        let n = 300;
        for _ in 0..n {
            // A reachable target: FK of random joints near the ready pose; IK starts from
            // the ready pose itself.
            let mut q = PANDA_READY;
            for (i, v) in q.iter_mut().enumerate() {
                *v = (*v + rng.random_range(-0.5..0.5)).clamp(p.lower[i], p.upper[i]);
            }
            let target = p.fk(&q) * tool;
            if let Ok(sol) = p.ik(&target, &tool, &PANDA_READY, &s) {
                let e = pose_error(&target, &(p.fk(&sol) * tool));
                assert!(e.fixed_rows::<3>(0).norm() < 1e-6 && e.fixed_rows::<3>(3).norm() < 1e-6);
                assert!(p.within_limits(&sol));
                solved += 1;
            }
        }
        assert!(solved as f64 >= 0.95 * n as f64, "{solved}/{n} solved");
    }

    #[test]
    fn unreachable_pose_is_an_error_not_a_nan() {
        let p = Panda::default();
        let tool = Isometry3::identity();
        let far = Isometry3::translation(3.0, 0.0, 0.5);
        let e = p
            .ik(&far, &tool, &PANDA_READY, &DlsSettings::default())
            .unwrap_err();
        assert!(matches!(e, PandaIkError::NotConverged { .. }));
        let nan = Isometry3::translation(f64::NAN, 0.0, 0.5);
        assert_eq!(
            p.ik(&nan, &tool, &PANDA_READY, &DlsSettings::default()),
            Err(PandaIkError::NotFinite)
        );
    }
}
