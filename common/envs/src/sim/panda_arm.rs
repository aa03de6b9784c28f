//! The Panda and its parallel gripper as bodies in a scene, commanded in Cartesian
//! steps at the control rate.
//!
//! Each control step the commanded hand pose moves by the action's position and
//! rotation change; damped-least-squares IK turns it into joint targets; the joints
//! move towards them at most at the Panda's joint speed limits for every physics step
//! in between. Each link is a capsule between consecutive DH frame origins, moved with
//! `set_next_kinematic_position`, so the arm sweeps the scene. The hand is the shared
//! [`Gripper`]: it holds objects only by finger friction.

use super::gripper::{Gripper, GripperParams, to_pose};
use super::scene::Scene;
use crate::robot::panda::{DlsSettings, PANDA_READY, Panda, PandaJoints};
use nalgebra::{Isometry3, Rotation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

/// Capsule radius of the upper links and of the wrist links, metres.
const UPPER_RADIUS: f32 = 0.06;
const WRIST_RADIUS: f32 = 0.045;
/// Largest tilt of the hand away from pointing straight down, radians.
const MAX_TILT: f64 = 0.6;

/// Kinematic settings of the rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PandaRigParams {
    pub tcp_offset: f64,
    pub physics_dt: f64,
    pub substeps: usize,
    pub ik: DlsSettings,
    pub ik_iterations: usize,
    /// Box the commanded hand position is kept in (min, max corners), metres.
    pub reach_min: [f64; 3],
    pub reach_max: [f64; 3],
}

/// The robot in a scene.
pub struct PandaRig {
    pub panda: Panda,
    /// Current joints and their targets.
    pub q: PandaJoints,
    pub q_target: PandaJoints,
    /// Joint speeds over the last control step, rad/s.
    pub qd: PandaJoints,
    /// The commanded hand pose.
    pub command: Isometry3<f64>,
    pub params: PandaRigParams,
    tool: Isometry3<f64>,
    /// (link body, frame index: 0 = base, i = DH frame i).
    links: Vec<(RigidBodyHandle, usize)>,
    pub gripper: Gripper,
}

impl PandaRig {
    /// Builds the arm at the ready pose, gripper open.
    pub fn new(scene: &mut Scene, params: PandaRigParams, gripper: GripperParams) -> Self {
        let panda = Panda::default();
        let tool = Isometry3::translation(0.0, 0.0, params.tcp_offset);
        let q = PANDA_READY;
        let mut links = vec![];
        // The segment from frame i's origin to frame i+1's lies fixed in frame i:
        // origin_{i+1} = (a_i, 0, 0) + Rx(α_i)·(0, 0, d_{i+1}).
        let base_to_1 = Vector3::new(0.0, 0.0, panda.d[0]);
        for i in 0..8 {
            let p = if i == 0 {
                base_to_1
            } else {
                Vector3::new(panda.a[i], 0.0, 0.0)
                    + Rotation3::from_axis_angle(&Vector3::x_axis(), panda.alpha[i])
                        * Vector3::new(0.0, 0.0, panda.d[i])
            };
            if p.norm() < 1e-6 {
                continue;
            }
            let r = if i <= 3 { UPPER_RADIUS } else { WRIST_RADIUS };
            let (body, _) = scene.world.insert(
                RigidBodyBuilder::kinematic_position_based(),
                ColliderBuilder::capsule_from_endpoints(
                    Vector::ZERO,
                    Vector::new(p.x as f32, p.y as f32, p.z as f32),
                    r,
                )
                .friction(gripper.friction),
            );
            links.push((body, i));
        }
        let tcp = panda.fk(&q) * tool;
        let gripper = Gripper::new(scene, gripper, &tcp);
        let rig = Self {
            panda,
            q,
            q_target: q,
            qd: [0.0; 7],
            command: tcp,
            params,
            tool,
            links,
            gripper,
        };
        rig.place(scene, true);
        rig
    }

    /// The hand (fingertip centre) frame.
    pub fn tcp(&self) -> Isometry3<f64> {
        self.panda.fk(&self.q) * self.tool
    }

    fn place(&self, scene: &mut Scene, now: bool) {
        let frames = self.panda.frames(&self.q);
        for &(h, i) in &self.links {
            let f = if i == 0 {
                Isometry3::identity()
            } else {
                frames[i - 1]
            };
            let p = to_pose(&f);
            let b = &mut scene.world.bodies[h];
            if now {
                b.set_position(p, true);
            } else {
                b.set_next_kinematic_position(p);
            }
        }
        let tcp = frames[7] * self.tool;
        self.gripper.place(scene, &tcp, now);
        if !now {
            scene.wake_objects();
        }
    }

    /// Sets the commanded hand pose to the hand's position moved by `dp` (world,
    /// metres) and the commanded rotation turned by `dr` (world rotation vector,
    /// radians), keeps it inside the reach box and near pointing down, and solves IK
    /// for the joint targets. (Moving from where the hand is, not from the last
    /// command, keeps a lagging arm from overshooting.)
    pub fn command_delta(&mut self, dp: Vector3<f64>, dr: Vector3<f64>) {
        let mut t = self.tcp().translation.vector + dp;
        for k in 0..3 {
            t[k] = t[k].clamp(self.params.reach_min[k], self.params.reach_max[k]);
        }
        let rot = UnitQuaternion::from_scaled_axis(dr) * self.command.rotation;
        let down = Vector3::new(0.0, 0.0, -1.0);
        let tilt = (rot * Vector3::z()).angle(&down);
        let rot = if tilt <= MAX_TILT {
            rot
        } else {
            self.command.rotation
        };
        let target = Isometry3::from_parts(t.into(), rot);
        let mut q = self.q_target;
        for _ in 0..self.params.ik_iterations {
            self.panda
                .dls_step(&mut q, &target, &self.tool, &self.params.ik);
        }
        self.q_target = q;
        // The command follows what the arm can reach, so it never winds up far away.
        let reached = self.panda.fk(&q) * self.tool;
        if (reached.translation.vector - t).norm() > 0.05 {
            self.command = reached;
        } else {
            self.command = target;
        }
    }

    /// Runs one control step of physics: joints move towards their targets within the
    /// speed limits; the fingers are driven at `finger_speed` (m/s, positive closes).
    pub fn run_control_step(&mut self, scene: &mut Scene, finger_speed: f32) {
        let dt = self.params.physics_dt;
        let start = self.q;
        self.gripper.drive_at(scene, finger_speed);
        for _ in 0..self.params.substeps {
            for i in 0..7 {
                let max = self.panda.max_speed[i] * dt;
                self.q[i] += (self.q_target[i] - self.q[i]).clamp(-max, max);
            }
            self.place(scene, false);
            scene.world.step();
        }
        let t = dt * self.params.substeps as f64;
        for (i, s) in start.iter().enumerate() {
            self.qd[i] = (self.q[i] - s) / t;
        }
    }
}
