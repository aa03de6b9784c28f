//! The parallel-jaw gripper both tasks use: a kinematic palm that follows the hand
//! frame and two dynamic fingers on prismatic joints of the palm, driven by
//! force-limited velocity motors. The grip force is bounded and objects are held only by
//! the fingers' friction — nothing is ever attached by a joint or teleported into the
//! hand.
//!
//! Hand frame (at the fingertip centre): z points down the approach direction, x is the
//! jaw axis (fingers close along ±x), y = z × x.

use super::scene::{FINGER_GROUP, Scene, TABLE_GROUP};
use nalgebra::Isometry3;
use rapier3d::prelude::*;

/// Finger thickness (along the jaw axis), width and length, metres.
pub const FINGER: [f32; 3] = [0.01, 0.02, 0.05];
/// Palm size (x, y, z), metres.
pub const PALM: [f32; 3] = [0.115, 0.04, 0.02];
/// Finger density, kg/m³ (aluminium-like).
const FINGER_DENSITY: f32 = 2700.0;
/// Velocity gain of the finger motors (N per m/s of speed error, before the force cap).
const MOTOR_GAIN: f32 = 400.0;

/// Stroke, force and speed of a gripper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperParams {
    /// Largest opening between the inner faces, metres.
    pub max_opening: f32,
    /// Force limit of each finger motor, newtons.
    pub force: f32,
    /// Closing speed of both fingers together, m/s.
    pub speed: f32,
    pub friction: f32,
    /// Gap below which a finger counts as touching a block, metres.
    pub touch_distance: f32,
}

/// A gripper in a scene.
pub struct Gripper {
    pub params: GripperParams,
    palm: RigidBodyHandle,
    fingers: [RigidBodyHandle; 2],
    finger_joints: [ImpulseJointHandle; 2],
    finger_colliders: [ColliderHandle; 2],
    palm_collider: ColliderHandle,
}

pub(crate) fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation;
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

impl Gripper {
    /// Builds the gripper, open, with its hand frame at `tcp`.
    pub fn new(scene: &mut Scene, params: GripperParams, tcp: &Isometry3<f64>) -> Self {
        let kin = RigidBodyBuilder::kinematic_position_based();
        let (palm, palm_collider) = scene.world.insert(
            kin,
            ColliderBuilder::cuboid(PALM[0] / 2.0, PALM[1] / 2.0, PALM[2] / 2.0)
                .friction(params.friction),
        );
        let pz = -(FINGER[2] + PALM[2] / 2.0);
        let fz = -(FINGER[2] / 2.0);
        let mut fingers = [palm; 2];
        let mut finger_colliders = [palm_collider; 2];
        let mut finger_joints = vec![];
        for k in 0..2 {
            let side = if k == 0 { 1.0 } else { -1.0 };
            let (b, c) = scene.world.insert(
                RigidBodyBuilder::dynamic()
                    .gravity_scale(0.0)
                    .ccd_enabled(true)
                    .can_sleep(false),
                ColliderBuilder::cuboid(FINGER[0] / 2.0, FINGER[1] / 2.0, FINGER[2] / 2.0)
                    .collision_groups(InteractionGroups::new(
                        FINGER_GROUP,
                        Group::ALL.difference(TABLE_GROUP),
                        InteractionTestMode::And,
                    ))
                    .density(FINGER_DENSITY)
                    .friction(params.friction),
            );
            // Finger k slides along the palm's x axis; its joint coordinate is the
            // finger centre's x in the palm frame.
            let lo = FINGER[0] / 2.0;
            let hi = params.max_opening / 2.0 + FINGER[0] / 2.0;
            let limits = if k == 0 { [lo, hi] } else { [-hi, -lo] };
            let joint = PrismaticJointBuilder::new(Vector::X)
                .local_anchor1(Vector::new(0.0, 0.0, fz - pz))
                .local_anchor2(Vector::ZERO)
                .limits(limits)
                .motor_model(MotorModel::ForceBased)
                .motor_velocity(side * params.speed / 2.0, MOTOR_GAIN)
                .motor_max_force(params.force)
                .contacts_enabled(false);
            let jh = scene.world.impulse_joints.insert(palm, b, joint, true);
            fingers[k] = b;
            finger_colliders[k] = c;
            finger_joints.push(jh);
        }
        let g = Self {
            params,
            palm,
            fingers,
            finger_joints: [finger_joints[0], finger_joints[1]],
            finger_colliders,
            palm_collider,
        };
        g.place(scene, tcp, true);
        g
    }

    /// Moves the palm to the hand frame `tcp` (next kinematic position, or at once when
    /// `now`, which also puts the fingers open).
    pub fn place(&self, scene: &mut Scene, tcp: &Isometry3<f64>, now: bool) {
        let pz = -(FINGER[2] + PALM[2] / 2.0) as f64;
        let p = to_pose(&(tcp * Isometry3::translation(0.0, 0.0, pz)));
        let b = &mut scene.world.bodies[self.palm];
        if now {
            b.set_position(p, true);
            // Fingers start open; afterwards the joints carry them.
            let half = (self.params.max_opening / 2.0 + FINGER[0] / 2.0) as f64;
            let fz = -(FINGER[2] / 2.0) as f64;
            for (k, side) in [(0, 1.0), (1, -1.0)] {
                let p = to_pose(&(tcp * Isometry3::translation(side * half, 0.0, fz)));
                let f = &mut scene.world.bodies[self.fingers[k]];
                f.set_position(p, true);
                f.set_linvel(Vector::ZERO, true);
                f.set_angvel(Vector::ZERO, true);
            }
        } else {
            b.set_next_kinematic_position(p);
        }
    }

    /// The block a collider of the hand touches now: one whose shape lies within
    /// `touch_distance` of the collider's (rapier's contact manifolds also hold
    /// predicted contacts centimetres away, and are not refreshed for resting pairs).
    fn touches(&self, scene: &Scene, collider: ColliderHandle) -> Option<u32> {
        let col = &scene.world.colliders[collider];
        let cuboid = col.shape().as_cuboid()?;
        let grown = Cuboid::new(cuboid.half_extents + Vector::splat(self.params.touch_distance));
        let q = scene.query_pipeline();
        // The grown box only proposes candidates: parry's intersection test of a cuboid
        // against a convex hull can report an overlap with the hull millimetres away (a
        // finger 7 mm beside a wedge's top edge, `touch_distance` 1.5 mm), which stopped
        // guarded descents above their target. The shapes' distance decides.
        q.intersect_shape(*col.position(), &grown)
            .filter_map(|(h, _)| scene.object_of(h).map(|id| (h, id)))
            .find(|&(h, _)| self.within_touch(scene, col, h))
            .map(|(_, id)| id)
            .or_else(|| {
                // A solver contact within the touch distance counts too: a block
                // wedged at an angle can press on a finger edge the grown box misses.
                scene
                    .world
                    .contact_pairs_with(collider)
                    .filter(|p| {
                        // Solver contacts include speculative ones centimetres away:
                        // only those within the touch distance count.
                        p.manifolds().iter().any(|m| {
                            m.data
                                .solver_contacts
                                .iter()
                                .any(|c| c.dist <= self.params.touch_distance)
                        })
                    })
                    .map(|p| {
                        if p.collider1 == collider {
                            p.collider2
                        } else {
                            p.collider1
                        }
                    })
                    // Here too the shapes' distance decides (blocks only: the table,
                    // the palm and the other finger are no touch).
                    .filter_map(|other| scene.object_of(other).map(|id| (other, id)))
                    .find(|&(other, _)| self.within_touch(scene, col, other))
                    .map(|(_, id)| id)
            })
    }

    /// Whether collider `other` lies within the touch distance of the hand collider
    /// `col` (or overlaps it).
    fn within_touch(&self, scene: &Scene, col: &Collider, other: ColliderHandle) -> bool {
        let o = &scene.world.colliders[other];
        rapier3d::parry::query::distance(col.position(), col.shape(), o.position(), o.shape())
            .is_ok_and(|d| d.distance <= self.params.touch_distance)
    }

    /// The block each finger touches.
    pub fn finger_contacts(&self, scene: &Scene) -> [Option<u32>; 2] {
        [
            self.touches(scene, self.finger_colliders[0]),
            self.touches(scene, self.finger_colliders[1]),
        ]
    }

    /// The block both fingers touch, if any.
    pub fn pinched(&self, scene: &Scene) -> Option<u32> {
        let a = self.touches(scene, self.finger_colliders[0])?;
        let b = self.touches(scene, self.finger_colliders[1])?;
        (a == b).then_some(a)
    }

    /// Whether a finger or the palm touches a block.
    pub fn hand_touches(&self, scene: &Scene) -> bool {
        self.finger_colliders
            .iter()
            .chain(std::iter::once(&self.palm_collider))
            .any(|c| self.touches(scene, *c).is_some())
    }

    /// The distance between the fingers' inner faces.
    pub fn opening(&self, scene: &Scene) -> f32 {
        let a = scene.world.bodies[self.fingers[0]].translation();
        let b = scene.world.bodies[self.fingers[1]].translation();
        ((a - b).length() - FINGER[0]).max(0.0)
    }

    /// Each finger's distance from the hand centre along the jaw axis (inner face).
    pub fn finger_openings(&self, scene: &Scene) -> [f32; 2] {
        let palm = scene.world.bodies[self.palm].position();
        self.fingers.map(|f| {
            let p = scene.world.bodies[f].translation();
            (palm.inverse_transform_point(p).x.abs() - FINGER[0] / 2.0).max(0.0)
        })
    }

    /// Drives both finger motors at `speed` (m/s, both fingers together; positive
    /// closes), with the force cap.
    pub fn drive_at(&self, scene: &mut Scene, speed: f32) {
        for (k, side) in [(0usize, 1.0f32), (1, -1.0)] {
            let v = -side * speed / 2.0;
            if let Some(j) = scene
                .world
                .impulse_joints
                .get_mut(self.finger_joints[k], true)
            {
                j.data
                    .set_motor_velocity(JointAxis::LinX, v, MOTOR_GAIN)
                    .set_motor_max_force(JointAxis::LinX, self.params.force);
            }
        }
    }

    /// Drives both finger motors: `closing` towards each other, else apart.
    pub fn drive(&self, scene: &mut Scene, closing: bool) {
        let s = self.params.speed;
        self.drive_at(scene, if closing { s } else { -s });
    }

    /// The block held between the fingers: touched by both and clear of `floor`.
    pub fn held_above(&self, scene: &Scene, floor: f32) -> Option<u32> {
        let id = self.pinched(scene)?;
        let pose = scene.pose(id)?;
        let lowest = scene.object(id)?.shape.shape().compute_aabb(&pose).mins.z;
        (lowest > floor).then_some(id)
    }

    /// The finger bodies.
    pub fn finger_handles(&self) -> [RigidBodyHandle; 2] {
        self.fingers
    }

    /// Whether the fingers are fully closed (nothing between them).
    pub fn fully_closed(&self, scene: &Scene) -> bool {
        self.opening(scene) <= 1e-3
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::shapes::BlockShape;
    use armada_core::config::PushGraspSimConfig;
    use nalgebra::{Translation3, UnitQuaternion};

    /// An open gripper pointing down with its fingertips at `tip`, and the min corner of
    /// finger 0's bounding box.
    fn gripper_at(scene: &mut Scene, tip: [f64; 3]) -> (Gripper, Vector) {
        let tcp = Isometry3::from_parts(
            Translation3::new(tip[0], tip[1], tip[2]),
            UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::PI),
        );
        let params = GripperParams {
            max_opening: 0.085,
            force: 40.0,
            speed: 0.1,
            friction: 0.8,
            touch_distance: 1.5e-3,
        };
        let g = Gripper::new(scene, params, &tcp);
        scene.update_queries();
        let corner = scene.world.colliders[g.finger_colliders[0]]
            .compute_aabb()
            .mins;
        (g, corner)
    }

    /// A fixed block whose shape is the convex hull of `points` (world frame).
    fn fixed_hull(scene: &mut Scene, points: &[Vector]) -> u32 {
        let centre = points.iter().copied().fold(Vector::ZERO, |a, b| a + b) / points.len() as f32;
        let local: Vec<Vector> = points.iter().map(|p| *p - centre).collect();
        let id = scene.add_object(BlockShape::Wedge, [0, 0, 0], Pose::from_translation(centre));
        let body = scene
            .object(id)
            .map(|o| o.body)
            .expect("the block just added");
        scene.world.bodies[body].set_body_type(RigidBodyType::Fixed, true);
        let ch = scene.world.bodies[body].colliders()[0];
        let hull = SharedShape::convex_hull(&local).expect("a hull of six points");
        scene.world.colliders[ch].set_shape(hull);
        scene.update_queries();
        id
    }

    /// A wedge standing on its end whose top edge passes 9 mm from a finger's bottom
    /// corner (the pose from a logged novel-object test run): parry's intersection test
    /// of the finger's box grown by the 1.5 mm touch distance reports an overlap, which
    /// stopped a push's guarded descent 24 mm above its target. The finger does not touch
    /// it; a cube 1 mm under the finger does.
    #[test]
    fn a_finger_touches_only_what_lies_within_the_touch_distance() {
        let mut scene = Scene::new(&PushGraspSimConfig::default());
        let (g, corner) = gripper_at(&mut scene, [-0.5, 0.0, 0.2]);
        // The logged finger's box started at (-0.496, -0.132, 0.0843).
        let shift = corner - Vector::new(-0.496, -0.132, 0.0843);
        let wedge: Vec<Vector> = [
            [-0.46107, -0.101355, -0.000118],
            [-0.486179, -0.144593, -0.000104],
            [-0.461017, -0.10136, 0.079882],
            [-0.486127, -0.144598, 0.079896],
            [-0.42648, -0.121443, -0.000142],
            [-0.451589, -0.16468, -0.000128],
        ]
        .iter()
        .map(|p| Vector::new(p[0], p[1], p[2]) + shift)
        .collect();
        let id = fixed_hull(&mut scene, &wedge);
        let finger = &scene.world.colliders[g.finger_colliders[0]];
        let wedge_collider =
            scene.world.bodies[scene.object(id).map(|o| o.body).unwrap()].colliders()[0];
        let gap = rapier3d::parry::query::distance(
            finger.position(),
            finger.shape(),
            scene.world.colliders[wedge_collider].position(),
            scene.world.colliders[wedge_collider].shape(),
        )
        .map(|d| d.distance)
        .unwrap_or(0.0);
        assert!((gap - 0.009).abs() < 0.001, "the wedge lies {gap} m away");
        assert_eq!(g.finger_contacts(&scene)[0], None);

        // A 4 cm cube whose top lies 1 mm under the finger.
        let under = corner + Vector::new(0.005, 0.01, -0.001 - 0.02);
        let cube = scene.add_object(BlockShape::Cube40, [0, 0, 0], Pose::from_translation(under));
        let body = scene.object(cube).map(|o| o.body).unwrap();
        scene.world.bodies[body].set_body_type(RigidBodyType::Fixed, true);
        scene.update_queries();
        assert_eq!(g.finger_contacts(&scene)[0], Some(cube));
    }
}
