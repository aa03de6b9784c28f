//! The rapier scene both tasks build on: table, blocks, dropping and settling,
//! workspace bookkeeping and instability checks.

use super::appearance::{EpisodeLook, Look, Stripes};
use super::shapes::{BlockShape, PALETTE};
use armada_core::config::PushGraspSimConfig;
use rand::Rng;
use rapier3d::prelude::*;

/// A block in the scene. `id` ≥ 1 (0 means "no object" in id images).
#[derive(Debug, Clone)]
pub struct Object {
    pub id: u32,
    pub shape: BlockShape,
    pub colour: [u8; 3],
    /// Stripes over the colour (`sim::appearance`); none by default.
    pub stripes: Option<Stripes>,
    pub body: RigidBodyHandle,
}

/// Collider user data of the table (objects use their id).
const TABLE_TAG: u128 = u128::MAX;
/// Collision group of the table; fingers (`FINGER_GROUP`) never interact with it, so a
/// fingertip skimming the table cannot brake the fingers through predicted contacts.
pub const TABLE_GROUP: Group = Group::GROUP_1;
pub const FINGER_GROUP: Group = Group::GROUP_2;

/// The physics and bookkeeping parameters of a scene (each task's config provides them).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneParams {
    pub physics_dt: f64,
    /// Natural frequency of contact constraints, Hz.
    pub contact_stiffness_hz: f64,
    pub friction: f64,
    pub object_density: f64,
    pub angular_damping: f64,
    pub settle_max_steps: usize,
    pub settle_linear_speed: f64,
    pub settle_angular_speed: f64,
    /// Region (x, y) a block must stay in; blocks whose centre leaves it are removed.
    pub bounds_x: [f64; 2],
    pub bounds_y: [f64; 2],
    /// Drop height and margin from the bounds for [`Scene::drop_objects`].
    pub drop_height: f64,
    pub drop_margin: f64,
    /// Centre and half size (x, y) of the table top at z = 0.
    pub table_centre: [f64; 2],
    pub table_half: [f64; 2],
}

impl From<&PushGraspSimConfig> for SceneParams {
    fn from(c: &PushGraspSimConfig) -> Self {
        Self {
            physics_dt: c.physics_dt,
            contact_stiffness_hz: c.contact_stiffness_hz,
            friction: c.friction,
            object_density: c.object_density,
            angular_damping: c.angular_damping,
            settle_max_steps: c.settle_max_steps,
            settle_linear_speed: c.settle_linear_speed,
            settle_angular_speed: c.settle_angular_speed,
            bounds_x: c.workspace_x,
            bounds_y: c.workspace_y,
            drop_height: c.drop_height,
            drop_margin: c.drop_margin,
            // A 1.2 × 1.2 m table centred under the workspace.
            table_centre: [
                (c.workspace_x[0] + c.workspace_x[1]) / 2.0,
                (c.workspace_y[0] + c.workspace_y[1]) / 2.0,
            ],
            table_half: [0.6, 0.6],
        }
    }
}

/// A physics world with a table at z = 0 and blocks on it.
pub struct Scene {
    pub world: PhysicsWorld,
    pub objects: Vec<Object>,
    pub cfg: SceneParams,
    /// Blocks removed because they left the workspace, in order.
    pub left: Vec<u32>,
    /// Backdrop colour and light of renders.
    pub look: Look,
    next_id: u32,
}

impl Scene {
    /// Gives the objects and the backdrop the look [`super::appearance::draw`] chose.
    pub fn paint(&mut self, l: EpisodeLook) {
        for (o, (colour, stripes)) in self.objects.iter_mut().zip(l.objects) {
            o.colour = colour;
            o.stripes = stripes;
        }
        if let Some(look) = l.look {
            self.look = look;
        }
    }

    /// An empty table.
    pub fn new(params: impl Into<SceneParams>) -> Self {
        let cfg = &params.into();
        let mut world = PhysicsWorld::new();
        world.integration_parameters.dt = cfg.physics_dt as f32;
        // Stiffer contacts than rapier's 30 Hz default: light blocks squeezed by the
        // fingers would otherwise sink centimetres into them.
        world
            .integration_parameters
            .contact_softness
            .natural_frequency = cfg.contact_stiffness_hz as f32;
        // Contact recycling (rapier 0.36, on by default) keeps a pair's contact points
        // until the pair's relative pose drifts by 5 cm (0.05 × length_unit): far too
        // coarse for 5-cm blocks. Its stale speculative contacts stopped closing fingers
        // a centimetre short of a block and left grasps "closing on nothing".
        world.integration_parameters.contact_recycling = false;
        // z is up in the robot frame (rapier's default gravity points along −y).
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        // The table, top face at z = 0.
        let [cx, cy] = cfg.table_centre.map(|v| v as f32);
        let [hx, hy] = cfg.table_half.map(|v| v as f32);
        world.insert(
            RigidBodyBuilder::fixed().translation(Vector::new(cx, cy, -0.05)),
            ColliderBuilder::cuboid(hx, hy, 0.05)
                .friction(cfg.friction as f32)
                .collision_groups(InteractionGroups::new(
                    TABLE_GROUP,
                    Group::ALL.difference(FINGER_GROUP),
                    InteractionTestMode::And,
                ))
                .user_data(TABLE_TAG),
        );
        Self {
            world,
            objects: vec![],
            cfg: cfg.clone(),
            left: vec![],
            look: Look::default(),
            next_id: 1,
        }
    }

    /// Adds a dynamic block at `pose`; returns its id.
    pub fn add_object(&mut self, shape: BlockShape, colour: [u8; 3], pose: Pose) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        let (body, _) = self.world.insert(
            RigidBodyBuilder::dynamic()
                .pose(pose)
                .ccd_enabled(true)
                // Stands in for rolling resistance, which rapier does not model: without
                // it a cylinder on its side rolls across the whole table.
                .angular_damping(self.cfg.angular_damping as f32),
            ColliderBuilder::new(shape.shape())
                .density(self.cfg.object_density as f32)
                .friction(self.cfg.friction as f32)
                .user_data(id as u128),
        );
        self.objects.push(Object {
            id,
            shape,
            colour,
            stripes: None,
            body,
        });
        id
    }

    /// Drops `shapes` one at a time as docs/reference.md §3 (x, y uniform inside the drop margin,
    /// z = drop height, three uniform Euler angles), each settled before the next.
    pub fn drop_objects(&mut self, shapes: &[BlockShape], rng: &mut impl Rng) {
        let c = &self.cfg;
        let (x0, x1) = (c.bounds_x[0] + c.drop_margin, c.bounds_x[1] - c.drop_margin);
        let (y0, y1) = (c.bounds_y[0] + c.drop_margin, c.bounds_y[1] - c.drop_margin);
        let z = c.drop_height as f32;
        for (i, &shape) in shapes.iter().enumerate() {
            let x = rng.random_range(x0..x1) as f32;
            let y = rng.random_range(y0..y1) as f32;
            let e: [f32; 3] = std::array::from_fn(|_| rng.random_range(0.0..std::f32::consts::TAU));
            let rot = Rotation::from_rotation_x(e[0])
                * Rotation::from_rotation_y(e[1])
                * Rotation::from_rotation_z(e[2]);
            self.add_object(
                shape,
                PALETTE[i % PALETTE.len()],
                Pose::from_parts(Vector::new(x, y, z), rot),
            );
            self.settle();
        }
    }

    /// Steps until every block is at rest (or asleep); false if `settle_max_steps` passed
    /// or the simulation went unstable ([`Scene::unstable`]). Blocks that leave the
    /// workspace meanwhile are removed (see [`Scene::left`]).
    pub fn settle(&mut self) -> bool {
        for i in 0..self.cfg.settle_max_steps {
            self.world.step();
            if i % 30 == 29 {
                if self.unstable() {
                    return false;
                }
                let gone = self.remove_outside_workspace();
                self.left.extend(gone);
            }
            if self.at_rest() {
                return true;
            }
        }
        false
    }

    /// Every block asleep or slower than the settle thresholds.
    pub fn at_rest(&self) -> bool {
        let (lin, ang) = (
            self.cfg.settle_linear_speed as f32,
            self.cfg.settle_angular_speed as f32,
        );
        self.objects.iter().all(|o| {
            let b = &self.world.bodies[o.body];
            b.is_sleeping() || (b.linvel().length() < lin && b.angvel().length() < ang)
        })
    }

    /// A query pipeline over the current scene (ray casts for cameras and primitives).
    pub fn query_pipeline(&self) -> QueryPipeline<'_> {
        self.world.broad_phase.as_query_pipeline(
            self.world.narrow_phase.query_dispatcher(),
            &self.world.bodies,
            &self.world.colliders,
            QueryFilter::default(),
        )
    }

    /// Brings the query structures (the broad-phase tree behind ray casts) up to date
    /// after bodies were added or moved by hand: one physics step. (Running the separate
    /// collision pipeline on a physics world corrupts its island bookkeeping.)
    pub fn update_queries(&mut self) {
        self.world.step();
    }

    /// The highest point of any block, metres (0 with no blocks).
    pub fn top_height(&self) -> f64 {
        self.objects
            .iter()
            .filter_map(|o| {
                let pose = self.pose(o.id)?;
                Some(o.shape.shape().compute_aabb(&pose).maxs.z as f64)
            })
            .fold(0.0, f64::max)
    }

    /// Wakes every block.
    pub fn wake_objects(&mut self) {
        for o in &self.objects {
            self.world.bodies[o.body].wake_up(true);
        }
    }

    /// The object a collider belongs to (`None` for the table or the robot).
    pub fn object_of(&self, collider: ColliderHandle) -> Option<u32> {
        let tag = self.world.colliders.get(collider)?.user_data;
        (tag != TABLE_TAG && tag != 0).then_some(tag as u32)
    }

    pub fn object(&self, id: u32) -> Option<&Object> {
        self.objects.iter().find(|o| o.id == id)
    }

    /// The pose of a block.
    pub fn pose(&self, id: u32) -> Option<Pose> {
        self.object(id)
            .map(|o| *self.world.bodies[o.body].position())
    }

    /// Removes a block from the world.
    pub fn remove(&mut self, id: u32) -> bool {
        let Some(i) = self.objects.iter().position(|o| o.id == id) else {
            return false;
        };
        let o = self.objects.remove(i);
        self.world.remove_body_with_colliders(o.body, true);
        true
    }

    /// Whether a point lies inside the workspace in x and y.
    pub fn in_workspace(&self, p: Vector) -> bool {
        let c = &self.cfg;
        (c.bounds_x[0] as f32..=c.bounds_x[1] as f32).contains(&p.x)
            && (c.bounds_y[0] as f32..=c.bounds_y[1] as f32).contains(&p.y)
    }

    /// Removes blocks whose centre left the workspace (pushed off, fallen); returns them.
    pub fn remove_outside_workspace(&mut self) -> Vec<u32> {
        let out: Vec<u32> = self
            .objects
            .iter()
            .filter(|o| {
                let b = &self.world.bodies[o.body];
                let p = b.translation();
                !exploded(b) && (!self.in_workspace(p) || p.z < -0.05)
            })
            .map(|o| o.id)
            .collect();
        for id in &out {
            if let Some(o) = self.objects.iter().find(|o| o.id == *id) {
                let b = &self.world.bodies[o.body];
                let (p, v) = (b.translation(), b.linvel());
                tracing::debug!(
                    id,
                    x = p.x,
                    y = p.y,
                    z = p.z,
                    speed = v.length(),
                    "block left the workspace"
                );
            }
            self.remove(*id);
        }
        out
    }

    /// Simulator instability: a non-finite pose, a body flying (> 5 m/s) or far away.
    pub fn unstable(&self) -> bool {
        self.objects.iter().any(|o| {
            let b = &self.world.bodies[o.body];
            let p = b.translation();
            exploded(b)
                || b.linvel().length() > 5.0
                || p.z < -1.0
                || p.z > 2.0
                || p.x.abs() > 3.0
                || p.y.abs() > 3.0
        })
    }
}

/// A block the solver threw: a non-finite pose or faster than 10 m/s (a block pushed off
/// the table falls for a second before it is that fast). [`Scene::remove_outside_workspace`]
/// leaves such blocks in place, so that [`Scene::unstable`] sees them.
fn exploded(b: &RigidBody) -> bool {
    !b.position().is_finite() || !b.translation().is_finite() || b.linvel().length() > 10.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn dropped_blocks_settle_on_the_table_inside_the_workspace() {
        let cfg = PushGraspSimConfig::default();
        let mut s = Scene::new(&cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        s.drop_objects(&BlockShape::TRAINING, &mut rng);
        assert!(s.at_rest());
        assert!(!s.unstable());
        assert!(s.remove_outside_workspace().is_empty());
        assert!(s.left.len() <= 2, "{:?} left the workspace", s.left);
        assert_eq!(s.objects.len() + s.left.len(), 8);
        for o in &s.objects {
            let p = s.world.bodies[o.body].translation();
            assert!(p.z > 0.0 && p.z < 0.12, "{:?} at {p:?}", o.shape);
            assert!(s.in_workspace(p));
        }
    }

    /// A block the solver throws is an instability for the env to restart from, not a
    /// block that quietly left the workspace (that hid 17–20% of greedy test runs'
    /// failures as vanished blocks); a block pushed off the edge still just leaves.
    #[test]
    fn a_thrown_block_is_an_instability_and_a_pushed_one_leaves() {
        let cfg = PushGraspSimConfig::default();
        let mut s = Scene::new(&cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        s.drop_objects(&BlockShape::TRAINING[..2], &mut rng);
        let [a, b] = [s.objects[0].body, s.objects[1].body];
        // One block slides off the workspace's edge, slowly.
        let edge = Vector::new(s.cfg.bounds_x[0] as f32 - 0.05, 0.0, 0.03);
        s.world.bodies[a].set_translation(edge, true);
        s.world.bodies[a].set_linvel(Vector::new(-0.2, 0.0, 0.0), true);
        assert!(!s.unstable());
        assert_eq!(s.remove_outside_workspace().len(), 1);
        // The other is thrown, as a crushed block is.
        s.world.bodies[b].set_translation(edge, true);
        s.world.bodies[b].set_linvel(Vector::new(-30.0, 0.0, -10.0), true);
        assert!(s.remove_outside_workspace().is_empty());
        assert!(s.unstable());
        assert!(!s.settle(), "settling stops at the instability");
        assert_eq!(s.objects.len(), 1);
    }
}
