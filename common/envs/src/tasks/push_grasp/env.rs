//! The push-grasp environment the actor and evaluation share: `reset(seed)`,
//! `observe()`, `step(action) -> Outcome`, executed physically.

use super::change::scene_changed;
use super::primitives::{HOME, cell_point, grasp, push};
use super::scenario::Scenario;
use crate::sim::arm::ArmRig;
use crate::sim::{BlockShape, Camera, Heightmap, Scene};
use armada_core::config::PushGraspSimConfig;
use armada_core::wire::Primitive;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum EnvError {
    #[error("the arm cannot reach its home pose {HOME:?}")]
    HomeUnreachable,
    #[error("action outside the {rows}×{cols}×{rotations} action space: {what}")]
    BadAction {
        rows: usize,
        cols: usize,
        rotations: u32,
        what: String,
    },
}

/// One executed action.
#[derive(Debug, Clone, PartialEq)]
pub struct PgAction {
    pub primitive: Primitive,
    /// Rotation index k: θ = k·360°/num_rotations.
    pub rotation: u32,
    pub row: usize,
    pub col: usize,
}

/// What one action did.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub reward: f32,
    pub grasp_success: bool,
    /// docs/reference.md §5 change (or a successful grasp).
    pub change: bool,
    /// Blocks left in the workspace.
    pub objects_left: usize,
    /// The block removed by a successful grasp.
    pub removed: Option<u32>,
    /// Blocks that left the workspace during this action (pushed off), removed.
    pub left_workspace: Vec<u32>,
    /// The simulation became unstable and the scene was rebuilt.
    pub restarted: bool,
    /// docs/reference.md §10: the workspace is (nearly) empty or too many actions changed nothing.
    pub needs_reset: bool,
    /// How the primitive went, for logs ("grasped", "closed on nothing", "pushed", …).
    pub note: &'static str,
    /// The block under the action's pixel before it ran (`None`: the table), for logs
    /// that tally outcomes by shape.
    pub target: Option<BlockShape>,
}

impl Outcome {
    /// The run ended with no block left: a terminal step.
    pub fn terminal(&self) -> bool {
        self.needs_reset && self.objects_left == 0
    }

    /// The run was cut with blocks left (too many actions without change): a
    /// truncated step, whose future still counts.
    pub fn truncated(&self) -> bool {
        self.needs_reset && self.objects_left > 0
    }
}

/// Height above the highest block top that the rendered region still covers, metres.
const REGION_MARGIN_M: f64 = 0.01;

/// The environment.
pub struct PushGraspEnv {
    pub cfg: PushGraspSimConfig,
    scenario: Scenario,
    seed: u64,
    scene: Scene,
    rig: ArmRig,
    /// The reference's camera first, then `extra_camera_eyes`.
    cameras: Vec<Camera>,
    rng: ChaCha8Rng,
    heightmap: Heightmap,
    /// Consecutive no-change outcomes per primitive [push, grasp] (docs/reference.md §10).
    pub no_change: [u32; 2],
    /// Simulator restarts since construction.
    pub restarts: u32,
}

impl PushGraspEnv {
    pub fn new(cfg: &PushGraspSimConfig, scenario: Scenario, seed: u64) -> Result<Self, EnvError> {
        let (scene, rig) = Self::build(cfg, &scenario, seed)?;
        let cameras = Camera::all_from_config(cfg);
        let mut env = Self {
            cfg: cfg.clone(),
            scenario,
            seed,
            heightmap: Heightmap::top_down(&scene, cfg),
            scene,
            rig,
            cameras,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xca3e_5eed),
            no_change: [0, 0],
            restarts: 0,
        };
        env.capture();
        Ok(env)
    }

    fn build(
        cfg: &PushGraspSimConfig,
        scenario: &Scenario,
        seed: u64,
    ) -> Result<(Scene, ArmRig), EnvError> {
        let mut scene = scenario.build(cfg, seed);
        let rig = ArmRig::new(&mut scene, cfg, nalgebra::Vector3::from(HOME))
            .ok_or(EnvError::HomeUnreachable)?;
        scene.update_queries();
        Ok((scene, rig))
    }

    fn capture(&mut self) {
        // Only pixels that see the workspace up to the highest block top reach the
        // heightmap (the arm is home, outside it): render just those.
        let c = &self.cfg;
        let top = self.scene.top_height().max(0.0) + REGION_MARGIN_M;
        let v =
            |x: f64, y: f64, z: f64| rapier3d::prelude::Vector::new(x as f32, y as f32, z as f32);
        let (lo, hi) = (
            v(c.workspace_x[0], c.workspace_y[0], c.workspace_z[0]),
            v(
                c.workspace_x[1],
                c.workspace_y[1],
                top.min(c.workspace_z[1]),
            ),
        );
        let noise = c.depth_noise_std as f32;
        let first = &self.cameras[0];
        let frame = first.render_region(&self.scene, noise, &mut self.rng, first.region_of(lo, hi));
        let mut hm = Heightmap::from_camera(&frame, first, &self.cfg);
        // Each further camera renders only the pixels that can see a cell no camera
        // before it saw (from the table up to the highest block top).
        let half = (c.heightmap_resolution / 2.0) as f32;
        for camera in &self.cameras[1..] {
            let unseen = hm.unseen_cell_centres(c);
            if unseen.is_empty() {
                break;
            }
            let wanted = camera.pixels_seeing(&unseen, half, [c.workspace_z[0] as f32, hi.z]);
            let region = camera.region_of(lo, hi);
            let frame =
                camera.render_pixels(&self.scene, noise, &mut self.rng, region, Some(&wanted));
            hm.fuse(&Heightmap::from_camera(&frame, camera, &self.cfg));
        }
        self.heightmap = hm;
    }

    /// Rebuilds the scene from the scenario with a new seed.
    pub fn reset(&mut self, seed: u64) -> Result<(), EnvError> {
        self.seed = seed;
        let (scene, rig) = Self::build(&self.cfg, &self.scenario, seed)?;
        self.scene = scene;
        self.rig = rig;
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0xca3e_5eed);
        self.no_change = [0, 0];
        self.capture();
        Ok(())
    }

    /// The current colour and depth heightmaps.
    pub fn observe(&self) -> &Heightmap {
        &self.heightmap
    }

    /// The physics scene (ground truth for oracles and tests).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Executes one primitive and returns its outcome.
    pub fn step(&mut self, a: &PgAction) -> Result<Outcome, EnvError> {
        let (rows, cols) = (self.heightmap.rows, self.heightmap.cols);
        if a.row >= rows || a.col >= cols || a.rotation >= self.cfg.num_rotations {
            return Err(EnvError::BadAction {
                rows,
                cols,
                rotations: self.cfg.num_rotations,
                what: format!("{a:?}"),
            });
        }
        let theta = a.rotation as f64 * std::f64::consts::TAU / self.cfg.num_rotations as f64;
        let target = self.shape_at(a.row, a.col);
        let before = self.heightmap.height.clone();
        let left_before = self.scene.left.len();
        let primitive = match a.primitive {
            Primitive::Push => push,
            Primitive::Grasp => grasp,
        };
        let result = primitive(
            &mut self.rig,
            &mut self.scene,
            &self.heightmap,
            &self.cfg,
            a.row,
            a.col,
            theta,
        );
        self.scene.settle();
        let mut restarted = false;
        if self.scene.unstable() {
            // docs/reference.md §10: restart the simulation and re-add the objects.
            tracing::warn!("simulator unstable; rebuilding the scene");
            self.restarts += 1;
            let seed = self.seed;
            self.reset(seed)?;
            restarted = true;
        } else {
            let gone = self.scene.remove_outside_workspace();
            self.scene.left.extend(gone);
            self.capture();
        }
        let left_workspace = self.scene.left[left_before.min(self.scene.left.len())..].to_vec();
        let change = result.success || scene_changed(&before, &self.heightmap.height, &self.cfg);
        let k = match a.primitive {
            Primitive::Push => 0,
            Primitive::Grasp => 1,
        };
        if change {
            self.no_change[k] = 0;
        } else {
            self.no_change[k] += 1;
        }
        let reward: f64 = match a.primitive {
            Primitive::Grasp if result.success => self.cfg.grasp_reward,
            Primitive::Push if change => self.cfg.push_reward,
            _ => 0.0,
        } - self.cfg.left_workspace_penalty * left_workspace.len() as f64;
        let reward = reward as f32;
        let needs_reset = self.heightmap.cells_above(self.cfg.reset_height_m as f32)
            < self.cfg.reset_min_cells
            || self.no_change[0] + self.no_change[1] > self.cfg.reset_no_change;
        Ok(Outcome {
            reward,
            grasp_success: result.success,
            change,
            objects_left: self.scene.objects.len(),
            removed: result.removed,
            left_workspace,
            restarted,
            needs_reset,
            note: result.note,
            target,
        })
    }

    /// The block seen at heightmap cell (row, col): the first one a vertical ray from
    /// above the workspace meets there (`None`: the table, or the cell is out of range).
    pub fn shape_at(&self, row: usize, col: usize) -> Option<BlockShape> {
        use rapier3d::prelude::{Ray, Vector};
        if row >= self.heightmap.rows || col >= self.heightmap.cols {
            return None;
        }
        let p = cell_point(&self.heightmap, &self.cfg, row, col);
        let top = self.cfg.workspace_z[1] as f32 + 0.1;
        let ray = Ray::new(Vector::new(p.x as f32, p.y as f32, top), -Vector::Z);
        let (collider, _) = self.scene.query_pipeline().cast_ray(&ray, 10.0, true)?;
        let id = self.scene.object_of(collider)?;
        Some(self.scene.object(id)?.shape)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::shapes::{BlockShape, PALETTE};
    use crate::tasks::push_grasp::scenario::PlacedObject;
    use armada_nets::ActionMask;

    /// An environment with one block of `shape` at (x, y) on the table, turned by
    /// `turn` (rad).
    fn one_block(
        cfg: &PushGraspSimConfig,
        shape: BlockShape,
        x: f64,
        y: f64,
        turn: f64,
        seed: u64,
    ) -> PushGraspEnv {
        let scenario = Scenario::Fixed {
            name: "one block".into(),
            objects: vec![PlacedObject {
                shape,
                colour: PALETTE[0],
                position: [x, y, 0.0],
                euler: [0.0; 3],
                world_turn: turn,
                lower_to_table: true,
            }],
        };
        PushGraspEnv::new(cfg, scenario, seed).unwrap()
    }

    /// The action mask's finger check and the simulated gripper agree on the jaw axis:
    /// on a 10 × 5 cm slab lying along x, jaws closing along x (rotation 0) would land
    /// on the slab itself and are masked out; jaws closing along y (rotation 4 of 16)
    /// land on the table, are allowed, and the grasp succeeds.
    #[test]
    fn the_finger_check_matches_the_gripper() {
        let cfg = PushGraspSimConfig::default();
        let finger = crate::sim::gripper::FINGER;
        assert_eq!(
            cfg.mask_finger_size.map(|v| v as f32),
            [finger[0], finger[1]],
            "the mask's footprint is the simulated finger"
        );
        let mut env = one_block(&cfg, BlockShape::Slab, -0.5, 0.0, 0.0, 1);
        let h = env.observe();
        let (rows, cols) = (h.rows, h.cols);
        let mask = ActionMask::new(&h.height, rows, cols, &cfg.action_mask_params().unwrap());
        let (row, col) = (rows / 2, cols / 2);
        assert!(
            h.height[row * cols + col] > 0.02,
            "the slab is at the centre"
        );
        assert!(!mask.allows(true, 0, row, col) && !mask.allows(true, 8, row, col));
        assert!(mask.allows(true, 4, row, col) && mask.allows(true, 12, row, col));
        let out = env
            .step(&PgAction {
                primitive: Primitive::Grasp,
                rotation: 4,
                row,
                col,
            })
            .unwrap();
        assert!(out.grasp_success, "{}", out.note);
    }

    /// The environment renders only the pixels that can see the workspace up to the
    /// highest block, and with the second camera only those that can see a cell the
    /// first did not: its heightmap equals the one from full frames, and the second
    /// camera measures almost every cell the first could not see.
    #[test]
    fn region_render_gives_the_full_frame_heightmap() {
        let cfg = PushGraspSimConfig::default();
        let scenario = Scenario::Random {
            count: 10,
            novel: false,
        };
        let env = PushGraspEnv::new(&cfg, scenario, 2).expect("env");
        assert_eq!(env.cameras.len(), 2, "the defaults fuse two cameras");
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let first = Heightmap::from_camera(
            &env.cameras[0].render(&env.scene, 0.0, &mut rng),
            &env.cameras[0],
            &cfg,
        );
        let (cam, half) = (&env.cameras[1], (cfg.heightmap_resolution / 2.0) as f32);
        let top = (env.scene.top_height().max(0.0) + REGION_MARGIN_M) as f32;
        let wanted = cam.pixels_seeing(
            &first.unseen_cell_centres(&cfg),
            half,
            [cfg.workspace_z[0] as f32, top],
        );
        let whole = [0, cam.width, 0, cam.height];
        let mut hm = first.clone();
        hm.fuse(&Heightmap::from_camera(
            &cam.render_pixels(&env.scene, 0.0, &mut rng, whole, Some(&wanted)),
            cam,
            &cfg,
        ));
        // Bit patterns: empty cells are NaN.
        let bits = |h: &Heightmap| h.height.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert!(bits(&hm) == bits(env.observe()), "heights differ");
        assert!(hm.colour == env.observe().colour, "colours differ");
        let unseen = |h: &Heightmap| h.height.iter().filter(|v| v.is_nan()).count();
        assert!(
            unseen(&hm) * 10 < unseen(&first),
            "unseen cells: {} of the first camera's {}",
            unseen(&hm),
            unseen(&first)
        );
        // The second camera rendered a small share of its pixels.
        assert!(wanted.iter().filter(|&&w| w).count() * 3 < wanted.len());
    }

    /// A push moves the block ahead of the finger past the push's end: half its size
    /// plus what it slides (5 cm for a cube, 7.5 cm for an arch pushed lengthwise). The
    /// push edge margin must cover that, or a push that ends inside the margin still
    /// puts the block's centre over the workspace's edge (and out of the scene).
    #[test]
    fn a_pushed_block_stays_inside_the_push_edge_margin() {
        let cfg = PushGraspSimConfig::default();
        // Half sizes along x and y on the table.
        for (shape, half) in [
            (BlockShape::Cube, [0.025, 0.025]),
            (BlockShape::Arch, [0.05, 0.025]),
            (BlockShape::Cylinder, [0.0224, 0.0224]),
        ] {
            for rotation in [0u32, 2, 4] {
                let mut env = one_block(&cfg, shape, -0.5, 0.0, 0.0, 1);
                let h = env.observe();
                let th = rotation as f64 * std::f64::consts::TAU / cfg.num_rotations as f64;
                // Start 3 cm behind the block (its centre is the map's centre).
                let along = half[0] * th.cos().abs() + half[1] * th.sin().abs();
                let back = (along + 0.03) / h.resolution;
                let row = (h.rows as f64 / 2.0 - back * th.sin()).round() as usize;
                let col = (h.cols as f64 / 2.0 - back * th.cos()).round() as usize;
                let start = super::super::primitives::cell_point(h, &cfg, row, col);
                let dir = nalgebra::Vector3::new(th.cos(), th.sin(), 0.0);
                let end = start + cfg.push_length * dir;
                let out = env
                    .step(&PgAction {
                        primitive: Primitive::Push,
                        rotation,
                        row,
                        col,
                    })
                    .unwrap();
                assert!(out.change, "{shape:?} at rotation {rotation}: {}", out.note);
                let o = &env.scene.objects[0];
                let p = env.scene.world.bodies[o.body].translation();
                // How far the block's centre came to rest past the push's end.
                let past = (nalgebra::Vector3::new(p.x as f64, p.y as f64, 0.0) - end).dot(&dir);
                assert!(
                    past > 0.0 && past < cfg.mask_push_edge_margin,
                    "{shape:?} at rotation {rotation}: centre {past:.3} m past the push's end"
                );
            }
        }
    }

    /// Isolated blocks of each novel and two training shapes at random poses: with the
    /// part grasps (`mask_part_grasps`, the default) the action mask leaves a grasp with
    /// room for the fingers on (almost) every one (push-only in at most 2 of 20; with
    /// neither part nor enclosing grasps, isolated rings and cups always are), and a
    /// grasp drawn from the mask succeeds this often. The enclosing grasps
    /// (`mask_enclosing_grasps`, off) are printed beside them: since the face check
    /// they leave 6 of 20 isolated rings push-only. The figures for the notes: `cargo
    /// test -p armada-envs --release masked_grasps_of_isolated_novel_shapes -- --ignored
    /// --nocapture`.
    #[test]
    #[ignore]
    fn masked_grasps_of_isolated_novel_shapes() {
        for (parts, enclosing) in [(true, false), (false, true)] {
            let cfg = PushGraspSimConfig {
                mask_part_grasps: parts,
                mask_enclosing_grasps: enclosing,
                ..Default::default()
            };
            eprintln!("part grasps: {parts}, enclosing grasps: {enclosing}");
            let params = cfg.action_mask_params().unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let trials = 20;
            for shape in BlockShape::NOVEL
                .into_iter()
                .chain([BlockShape::Cube, BlockShape::Arch])
            {
                let (push_only, ok) =
                    masked_grasps_of_one_shape(&cfg, &params, shape, trials, &mut rng);
                eprintln!("{shape:?}: push-only {push_only}/{trials}, masked grasps {ok}/{trials}");
                // Without either, most isolated rings, cups and crosses are.
                assert!(
                    !parts || push_only <= 2,
                    "{shape:?}: {push_only}/{trials} push-only scenes"
                );
            }
        }
    }

    /// `trials` blocks of `shape`, one at a time, each dropped at a random pose near the
    /// workspace's centre and grasped once where the action mask draws a grasp: (scenes
    /// where the mask allowed pushes only, grasps that held).
    fn masked_grasps_of_one_shape(
        cfg: &PushGraspSimConfig,
        params: &armada_nets::ActionMaskParams,
        shape: BlockShape,
        trials: u64,
        rng: &mut ChaCha8Rng,
    ) -> (u32, u32) {
        use rand::Rng;
        let (mut push_only, mut held) = (0, 0);
        for t in 0..trials {
            let (x, y) = (
                rng.random_range(-0.55..-0.45),
                rng.random_range(-0.05..0.05),
            );
            let turn = rng.random_range(0.0..std::f64::consts::TAU);
            let mut env = one_block(cfg, shape, x, y, turn, t);
            let h = env.observe();
            let mask = ActionMask::new(&h.height, h.rows, h.cols, params);
            push_only += mask.push_only() as u32;
            let (k, row, col) = mask.sample(true, rng).expect("a grasp");
            let a = PgAction {
                primitive: Primitive::Grasp,
                rotation: k as u32,
                row,
                col,
            };
            held += env.step(&a).unwrap().grasp_success as u32;
        }
        (push_only, held)
    }

    /// The step log's `target`: the block under a cell, none off it.
    #[test]
    fn shape_at_names_the_block_under_a_cell() {
        let cfg = PushGraspSimConfig::default();
        let env = one_block(&cfg, BlockShape::Cylinder, -0.5, 0.05, 0.0, 1);
        let cell = |x: f64, y: f64| {
            (
                ((y - cfg.workspace_y[0]) / cfg.heightmap_resolution) as usize,
                ((x - cfg.workspace_x[0]) / cfg.heightmap_resolution) as usize,
            )
        };
        let (r, c) = cell(-0.5, 0.05);
        assert_eq!(env.shape_at(r, c), Some(BlockShape::Cylinder));
        let (r, c) = cell(-0.5, -0.1);
        assert_eq!(env.shape_at(r, c), None);
        assert_eq!(env.shape_at(10_000, 0), None);
    }

    /// One isolated block of every training and novel shape at 40 random poses each: how
    /// often a grasp drawn at random from the action mask succeeds, without and with the
    /// evaluation's 1 mm depth noise. The figures for the notes on the mask's rules:
    /// `cargo test -p armada-envs --release masked_grasps_of_every_isolated_shape --
    /// --ignored --nocapture`.
    #[test]
    #[ignore]
    fn masked_grasps_of_every_isolated_shape() {
        let trials = 40;
        for noise in [0.0, 0.001] {
            let cfg = PushGraspSimConfig {
                depth_noise_std: noise,
                ..Default::default()
            };
            let params = cfg.action_mask_params().unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            let (mut all_ok, mut all) = (0, 0);
            for shape in BlockShape::TRAINING.into_iter().chain(BlockShape::NOVEL) {
                let (push_only, ok) =
                    masked_grasps_of_one_shape(&cfg, &params, shape, trials, &mut rng);
                eprintln!(
                    "noise {noise}: {shape:?}: masked grasps {ok}/{trials}, push-only {push_only}"
                );
                (all_ok, all) = (all_ok + ok, all + trials);
            }
            eprintln!("noise {noise}: all shapes: masked grasps {all_ok}/{all}");
        }
    }

    fn run(seed: u64) -> (Vec<Outcome>, Heightmap) {
        let cfg = PushGraspSimConfig::default();
        let mut env = PushGraspEnv::new(
            &cfg,
            Scenario::Random {
                count: 4,
                novel: false,
            },
            seed,
        )
        .unwrap();
        let mut outs = vec![];
        for (i, prim) in [Primitive::Push, Primitive::Grasp].into_iter().enumerate() {
            // Aim at the highest cell of the current heightmap.
            let (row, col) = env.observe().highest_cell();
            let a = PgAction {
                primitive: prim,
                rotation: (i * 4) as u32,
                row,
                col,
            };
            outs.push(env.step(&a).unwrap());
        }
        (outs, env.observe().clone())
    }

    /// Same seed and actions: the same outcomes and bit-identical heightmaps.
    #[test]
    fn deterministic_by_seed() {
        let (a, ha) = run(17);
        let (b, hb) = run(17);
        assert_eq!(a, b);
        assert_eq!(ha.colour, hb.colour);
        assert!(
            ha.height
                .iter()
                .zip(&hb.height)
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
    }

    #[test]
    fn bad_actions_are_errors() {
        let cfg = PushGraspSimConfig::default();
        let mut env = PushGraspEnv::new(
            &cfg,
            Scenario::Random {
                count: 1,
                novel: false,
            },
            1,
        )
        .unwrap();
        let e = env.step(&PgAction {
            primitive: Primitive::Push,
            rotation: 16,
            row: 0,
            col: 0,
        });
        assert!(matches!(e, Err(EnvError::BadAction { .. })));
    }

    /// An environment with one cube at (x, 0) on the table, and `primitive` at the
    /// heightmap cell of (x_action, 0), rotation 0.
    fn one_cube(cfg: &PushGraspSimConfig, x: f64, primitive: Primitive, x_action: f64) -> Outcome {
        let objects = vec![super::super::scenario::PlacedObject {
            shape: crate::sim::BlockShape::Cube,
            colour: [200, 50, 50],
            position: [x, 0.0, 0.0],
            euler: [0.0, 0.0, 0.0],
            world_turn: 0.0,
            lower_to_table: true,
        }];
        let scenario = Scenario::Fixed {
            name: "one".into(),
            objects,
        };
        let mut env = PushGraspEnv::new(cfg, scenario, 3).unwrap();
        let col = ((x_action - cfg.workspace_x[0]) / cfg.heightmap_resolution) as usize;
        let row = ((0.0 - cfg.workspace_y[0]) / cfg.heightmap_resolution) as usize;
        env.step(&PgAction {
            primitive,
            rotation: 0,
            row,
            col,
        })
        .unwrap()
    }

    #[test]
    fn grasping_the_highest_block_of_an_isolated_cube_clears_the_scene() {
        let cfg = PushGraspSimConfig::default();
        let out = one_cube(&cfg, -0.5, Primitive::Grasp, -0.5);
        assert!(out.grasp_success, "{out:?}");
        assert_eq!(out.reward, 1.0);
        assert_eq!(out.objects_left, 0);
        assert!(out.change);
        assert!(out.needs_reset, "an empty workspace asks for a reset");
    }

    /// A push that sends a block off the workspace's edge pays the push reward less the
    /// per-block penalty; the block is gone from the scene and listed as having left.
    #[test]
    fn pushing_a_block_off_the_workspace_is_penalised() {
        let cfg = PushGraspSimConfig::default();
        // The block 3 cm inside the edge; start 7 cm behind it and push 10 cm along +x.
        let edge = cfg.workspace_x[1];
        let out = one_cube(&cfg, edge - 0.03, Primitive::Push, edge - 0.10);
        assert_eq!(out.left_workspace.len(), 1, "{out:?}");
        assert_eq!(out.objects_left, 0);
        assert!(out.change);
        let expected = cfg.push_reward - cfg.left_workspace_penalty;
        assert!((out.reward as f64 - expected).abs() < 1e-6, "{out:?}");
    }

    /// Grasps of a cube at its centre, jaw at 0°, 22.5°, 45° and 67.5° to its faces,
    /// alone, with a neighbour touching one face and in a 2 × 2 grid, each laid turned
    /// by 0°, 2°, 5° and 10°: prints which hold (`cargo test -p armada-envs --release
    /// diagonal_grasps_of_packed_cubes -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn diagonal_grasps_of_packed_cubes() {
        let cfg = PushGraspSimConfig::default();
        let cell = |x: f32, y: f32| {
            (
                ((y as f64 - cfg.workspace_y[0]) / cfg.heightmap_resolution).round() as usize,
                ((x as f64 - cfg.workspace_x[0]) / cfg.heightmap_resolution).round() as usize,
            )
        };
        let layouts = [
            ("alone", vec![(-0.5, 0.0)]),
            ("a neighbour", vec![(-0.5, 0.0), (-0.5, 0.0502)]),
            (
                "2 x 2",
                vec![
                    (-0.5, 0.0),
                    (-0.5, 0.0502),
                    (-0.4498, 0.0),
                    (-0.4498, 0.0502),
                ],
            ),
        ];
        for (name, at) in layouts {
            for turn_deg in [0.0f64, 2.0, 5.0, 10.0] {
                let held: Vec<bool> = (0..4u32)
                    .map(|k| {
                        let objects = at
                            .iter()
                            .map(|&(x, y)| PlacedObject {
                                shape: BlockShape::Cube,
                                colour: PALETTE[0],
                                position: [x, y, 0.0],
                                euler: [0.0; 3],
                                world_turn: turn_deg.to_radians(),
                                lower_to_table: true,
                            })
                            .collect();
                        let scenario = Scenario::Fixed {
                            name: name.into(),
                            objects,
                        };
                        let mut env = PushGraspEnv::new(&cfg, scenario, 1).unwrap();
                        let first = env.scene().objects[0].id;
                        let p = env.scene().pose(first).unwrap().translation;
                        let (row, col) = cell(p.x, p.y);
                        let a = PgAction {
                            primitive: Primitive::Grasp,
                            rotation: k,
                            row,
                            col,
                        };
                        env.step(&a).unwrap().grasp_success
                    })
                    .collect();
                eprintln!("{name}, turned {turn_deg}°: held at 0/22.5/45/67.5° {held:?}");
            }
        }
    }

    /// The physics lets a ring be grasped by one bar, one finger in its hole: jaws
    /// centred on the bar's outer edge (4 cm from the ring's centre) closing across it
    /// lift the ring, from either side.
    #[test]
    fn a_ring_grasped_by_one_bar_holds() {
        let cfg = PushGraspSimConfig::default();
        for k in [0u32, 8] {
            let mut env = one_block(&cfg, BlockShape::Ring, -0.5, 0.0, 0.0, 1);
            let col = ((-0.46 - cfg.workspace_x[0]) / cfg.heightmap_resolution) as usize;
            let row = ((0.0 - cfg.workspace_y[0]) / cfg.heightmap_resolution) as usize;
            let a = PgAction {
                primitive: Primitive::Grasp,
                rotation: k,
                row,
                col,
            };
            let out = env.step(&a).unwrap();
            assert!(out.grasp_success, "rotation {k}: {}", out.note);
        }
    }
}
