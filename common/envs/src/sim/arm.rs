//! The UR5 and its parallel-jaw gripper as kinematic bodies in a scene.
//!
//! Every physics step the arm's joints come from inverse kinematics of the fingertip
//! target; each link is a capsule attached to its DH frame and moved with
//! `set_next_kinematic_position`, as is the palm, so the arm sweeps the scene and
//! pushes whatever it meets. The hand is the shared [`Gripper`]: force-limited fingers
//! that hold objects only by friction.

use super::gripper::{Gripper, GripperParams, to_pose};
use super::scene::Scene;
use crate::robot::ur5::{Joints, Ur5};
use armada_core::config::PushGraspSimConfig;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

/// Capsule radii of the upper arm and forearm, and of the wrist links.
const ARM_RADIUS: f32 = 0.04;
const WRIST_RADIUS: f32 = 0.035;
/// Finger motions run at least this many steps before a stall ends them.
const MIN_FINGER_STEPS: usize = 30;
/// Opening change per step below which the fingers count as stalled, metres.
const STALL: f32 = 2e-5;
/// Opening within this of the stroke counts as fully open, metres.
const OPEN_TOLERANCE: f32 = 5e-4;
/// Contact distance below which a finger counts as touching, metres.
const TOUCH: f32 = 1.5e-3;
/// Fastest hand rotation, rad/s.
const MAX_TURN: f64 = 3.0;
/// A home configuration to start IK from: elbow up, wrist down.
const HOME_SEED: Joints = [0.0, -1.9, 1.9, -1.57, -1.57, 0.0];

/// The largest change of any joint between two configurations, radians.
fn max_change(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Why a motion stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    Reached,
    /// A guarded move touched something.
    Blocked,
    /// The target left the arm's reach (or joint limits).
    Unreachable,
}

/// How a closing motion ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closing {
    /// Opening when the fingers stopped.
    pub opening: f32,
    /// Both fingers touched an object before closing fully.
    pub contact: bool,
}

/// The robot in a scene.
pub struct ArmRig {
    pub ur5: Ur5,
    pub q: Joints,
    tcp_offset: f64,
    arm_step: f64,
    transit_step: f64,
    /// `arm_max_joint_step`.
    max_joint_step: f64,
    physics_dt: f64,
    /// (link body, DH frame index 0..6).
    links: Vec<(RigidBodyHandle, usize)>,
    pub gripper: Gripper,
}

/// The hand orientation for a jaw/push angle θ in the table plane.
pub fn hand_rotation(theta: f64) -> UnitQuaternion<f64> {
    let x = Vector3::new(theta.cos(), theta.sin(), 0.0);
    let z = Vector3::new(0.0, 0.0, -1.0);
    let y = z.cross(&x);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

impl ArmRig {
    /// Builds the arm and gripper (open) with the fingertip at `home`, pointing down.
    pub fn new(scene: &mut Scene, cfg: &PushGraspSimConfig, home: Vector3<f64>) -> Option<Self> {
        let ur5 = Ur5::default();
        let tcp = Isometry3::from_parts(Translation3::from(home), hand_rotation(0.0));
        let flange = tcp * Isometry3::translation(0.0, 0.0, -cfg.tcp_offset);
        let q = ur5.ik(&flange, &HOME_SEED).ok()?;
        let dt = cfg.physics_dt;
        let kin = || RigidBodyBuilder::kinematic_position_based();
        let mut links = vec![];
        // Segment between frames i and i+1, attached to frame i+1 (its endpoints are then
        // constant in that frame: origin_i = Rx(−α)·(−a, 0, −d) of joint i+1).
        for i in 1..6 {
            let (a, d, al) = (ur5.a[i], ur5.d[i], ur5.alpha[i]);
            let p = Rotation3::from_axis_angle(&Vector3::x_axis(), -al) * Vector3::new(-a, 0.0, -d);
            if p.norm() < 1e-6 {
                continue;
            }
            let r = if i <= 2 { ARM_RADIUS } else { WRIST_RADIUS };
            let (body, _) = scene.world.insert(
                kin(),
                ColliderBuilder::capsule_from_endpoints(
                    Vector::ZERO,
                    Vector::new(p.x as f32, p.y as f32, p.z as f32),
                    r,
                )
                .friction(cfg.friction as f32),
            );
            links.push((body, i));
        }
        let gripper = Gripper::new(
            scene,
            GripperParams {
                max_opening: cfg.gripper_max_opening as f32,
                force: cfg.gripper_force as f32,
                speed: cfg.gripper_speed as f32,
                friction: cfg.friction as f32,
                touch_distance: TOUCH,
            },
            &tcp,
        );
        let rig = Self {
            ur5,
            q,
            tcp_offset: cfg.tcp_offset,
            arm_step: cfg.arm_speed * dt,
            transit_step: cfg.transit_speed * dt,
            max_joint_step: cfg.arm_max_joint_step,
            physics_dt: dt,
            links,
            gripper,
        };
        rig.place(scene, true);
        Some(rig)
    }

    /// Winds every joint back into [−π, π] (the same pose: whole turns only), so that
    /// the next motions start far from the ±2π limits. Without it the wrist wound up over
    /// a run's rotations until a motion's IK had to leave the configuration at a limit.
    pub fn unwind(&mut self) {
        for q in &mut self.q {
            *q -= std::f64::consts::TAU * (*q / std::f64::consts::TAU).round();
        }
    }

    /// The fingertip (hand) frame in the world.
    pub fn tcp(&self) -> Isometry3<f64> {
        self.ur5.fk(&self.q) * Isometry3::translation(0.0, 0.0, self.tcp_offset)
    }

    /// Moves every body to the current joints and opening (teleporting when `now`).
    fn place(&self, scene: &mut Scene, now: bool) {
        let frames = self.ur5.frames(&self.q);
        let tcp = frames[5] * Isometry3::translation(0.0, 0.0, self.tcp_offset);
        let mut set = |h: RigidBodyHandle, iso: &Isometry3<f64>| {
            let p = to_pose(iso);
            let b = &mut scene.world.bodies[h];
            if now {
                b.set_position(p, true);
            } else {
                b.set_next_kinematic_position(p);
            }
        };
        for &(h, i) in &self.links {
            set(h, &frames[i]);
        }

        self.gripper.place(scene, &tcp, now);
        // Blocks are left asleep: rapier wakes a sleeping block when a moving kinematic
        // link or a finger reaches it (the push tests and the oracle show it), and
        // waking all ten every step cost a tenth of the action time. (With contact
        // recycling on, a sleeping block's stale contacts had made this necessary.)
    }

    /// The block both fingers touch, if any.
    pub fn pinched(&self, scene: &Scene) -> Option<u32> {
        self.gripper.pinched(scene)
    }

    /// Moves the fingertip in a straight line (and the hand rotation by slerp) to
    /// `target` at `arm_speed`; with `guarded`, stops as soon as the hand touches a block.
    pub fn move_to(&mut self, scene: &mut Scene, target: &Isometry3<f64>, guarded: bool) -> Stop {
        self.move_at(scene, target, guarded, self.arm_step)
    }

    /// A free-space move to `target` at `transit_speed` (unguarded).
    pub fn transit_to(&mut self, scene: &mut Scene, target: &Isometry3<f64>) -> Stop {
        self.move_at(scene, target, false, self.transit_step)
    }

    fn move_at(
        &mut self,
        scene: &mut Scene,
        target: &Isometry3<f64>,
        guarded: bool,
        step: f64,
    ) -> Stop {
        let start = self.tcp();
        let dist = (target.translation.vector - start.translation.vector).norm();
        let angle = start.rotation.angle_to(&target.rotation);
        // Fingertip at `step` per physics step; the hand turns at most MAX_TURN rad/s.
        let steps = (dist / step)
            .max(angle / (MAX_TURN * self.physics_dt))
            .ceil()
            .max(1.0) as usize;
        for k in 1..=steps {
            let t = k as f64 / steps as f64;
            let pos = start.translation.vector.lerp(&target.translation.vector, t);
            let rot = start.rotation.slerp(&target.rotation, t);
            let tcp = Isometry3::from_parts(Translation3::from(pos), rot);
            let flange = tcp * Isometry3::translation(0.0, 0.0, -self.tcp_offset);
            match self.ur5.ik(&flange, &self.q) {
                Ok(q) if max_change(&q, &self.q) <= self.max_joint_step => self.q = q,
                // Another arm configuration: the links would cross the scene in one step.
                Ok(_) | Err(_) => return Stop::Unreachable,
            }
            self.place(scene, false);
            scene.world.step();
            if guarded && self.gripper.hand_touches(scene) {
                return Stop::Blocked;
            }
        }
        Stop::Reached
    }

    /// The distance between the fingers' inner faces.
    pub fn opening(&self, scene: &Scene) -> f32 {
        self.gripper.opening(scene)
    }

    /// Steps (holding the arm still) until the fingers stop moving or `max_steps`.
    fn run_fingers(&mut self, scene: &mut Scene, max_steps: usize) {
        let mut last = self.opening(scene);
        let mut still = 0;
        for i in 0..max_steps {
            self.place(scene, false);
            scene.world.step();
            let now = self.opening(scene);
            if (now - last).abs() < STALL {
                still += 1;
                // Stalled (on a block, or at a limit) for a while, once the motors had
                // time to get going.
                if still >= 10 && i >= MIN_FINGER_STEPS {
                    break;
                }
            } else {
                still = 0;
            }
            last = now;
        }
    }

    fn finger_steps(&self) -> usize {
        // Time for a full stroke at the finger speed, plus margin.
        let p = &self.gripper.params;
        (3.0 * p.max_opening as f64 / (p.speed as f64 * self.physics_dt)) as usize + 20
    }

    /// Opens the gripper fully (at once when it already is).
    pub fn open(&mut self, scene: &mut Scene) {
        self.gripper.drive(scene, false);
        if self.opening(scene) >= self.gripper.params.max_opening - OPEN_TOLERANCE {
            return;
        }
        let n = self.finger_steps();
        self.run_fingers(scene, n);
    }

    /// Closes with the bounded force `gripper_force` until the fingers stall on a block
    /// or close fully; the motors keep squeezing afterwards (while the arm moves).
    pub fn close(&mut self, scene: &mut Scene) -> Closing {
        self.gripper.drive(scene, true);
        let n = self.finger_steps();
        self.run_fingers(scene, n);
        Closing {
            opening: self.opening(scene),
            contact: self.pinched(scene).is_some(),
        }
    }

    /// Closes the gripper (pushes use closed fingers); at once when it already is.
    pub fn close_fully_now(&mut self, scene: &mut Scene) {
        self.gripper.drive(scene, true);
        if !self.fully_closed(scene) {
            self.close(scene);
        }
    }

    /// The block held between the fingers: touched by both and clear of the table.
    pub fn held(&self, scene: &Scene) -> Option<u32> {
        self.gripper.held_above(scene, 0.01)
    }

    /// The finger bodies.
    pub fn finger_handles(&self) -> [RigidBodyHandle; 2] {
        self.gripper.finger_handles()
    }

    /// Whether the fingers are fully closed (nothing between them).
    pub fn fully_closed(&self, scene: &Scene) -> bool {
        self.gripper.fully_closed(scene)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::push_grasp::primitives::HOME;

    fn rig() -> (Scene, ArmRig) {
        let cfg = PushGraspSimConfig::default();
        let mut scene = Scene::new(&cfg);
        let rig = ArmRig::new(&mut scene, &cfg, Vector3::from(HOME)).expect("home in reach");
        (scene, rig)
    }

    #[test]
    fn unwinding_keeps_the_pose_and_centres_the_joints() {
        let (_scene, mut rig) = rig();
        let before = rig.tcp();
        rig.q[5] -= std::f64::consts::TAU;
        rig.q[0] += std::f64::consts::TAU;
        rig.unwind();
        assert!(rig.q.iter().all(|q| q.abs() <= std::f64::consts::PI + 1e-9));
        let after = rig.tcp();
        assert!((after.translation.vector - before.translation.vector).norm() < 1e-9);
        assert!(after.rotation.angle_to(&before.rotation) < 1e-9);
    }

    /// A motion whose IK would move a joint further than `arm_max_joint_step` in one
    /// step stops as unreachable instead of moving the links across the scene.
    #[test]
    fn a_joint_jump_stops_the_motion() {
        let (mut scene, mut rig) = rig();
        let mut target = rig.tcp();
        target.translation.vector.z -= 0.05;
        let q0 = rig.q;
        rig.max_joint_step = 1e-6;
        assert_eq!(rig.move_to(&mut scene, &target, false), Stop::Unreachable);
        assert_eq!(rig.q, q0, "the arm did not move");
        rig.max_joint_step = PushGraspSimConfig::default().arm_max_joint_step;
        assert_eq!(rig.move_to(&mut scene, &target, false), Stop::Reached);
    }
}
