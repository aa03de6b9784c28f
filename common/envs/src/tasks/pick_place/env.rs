//! The pick-place environment: `reset(seed)`, `step(action)` with staged rewards, and
//! the hybrid mode in which a scripted controller takes over at stage 1.
//!
//! Stages of the current target object (issue 5): 0 approach (until the hand hovers
//! above it), 1 descent and alignment, 2 grasp (both fingers touch it), 3 lift (its
//! lowest point ≥ `lift_height` above its start while both fingers hold it), 4 success
//! (single object: held lifted for `hold_steps`; several: every object released inside
//! the destination tray). Height gained without two-finger contact earns nothing, so
//! the seed's push-off-the-edge exploit scores neither grasp nor success.

use super::expert::{ExpertView, Phase, ScriptedController, wall_safe_yaw};
use super::layout::{Tray, build_scene, trays};
use super::perception::{Detector, ObjectEstimate, PointDetector, StereoRig};
use super::state::{ACTION_DIM, STATE_DIM, StateParts, pack};
use crate::robot::panda::DlsSettings;
use crate::sim::camera::{Camera, look_at};
use crate::sim::gripper::{FINGER, GripperParams};
use crate::sim::panda_arm::{PandaRig, PandaRigParams};
use crate::sim::scene::Scene;
use crate::sim::shapes::colour_distance;
use armada_core::config::{ObjectSource, PickPlaceMode, PickPlaceSimConfig};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

/// The hand within this horizontal distance of the object and below this height above
/// it hides the object from the stereo cameras (perception keeps its last estimate).
const OCCLUSION_RADIUS: f64 = 0.1;
const OCCLUSION_HEIGHT: f64 = 0.25;
/// How far beyond the trays the hand may be commanded, metres.
const REACH_MARGIN: f64 = 0.06;

/// One observation: the policy image and the state vector.
#[derive(Debug, Clone, PartialEq)]
pub struct PpObservation {
    /// `image_size × image_size` RGB, row-major (empty when image rendering is off).
    pub image: Vec<u8>,
    pub state: [f32; STATE_DIM],
}

/// What a step reports besides observation and reward.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInfo {
    /// Stage of the current object after the step, and the highest reached so far.
    pub stage: u8,
    pub max_stage: u8,
    pub success: bool,
    /// Objects grasped (both fingers) and delivered so far.
    pub grasps: usize,
    pub delivered: usize,
    /// Objects that left the trays.
    pub lost: usize,
    /// Highest lift of a held object above its start, metres.
    pub lift_height: f64,
    /// Control steps so far, and how many of them the scripted controller took.
    pub steps: usize,
    pub scripted_steps: usize,
    /// The simulation went unstable and the episode was cut.
    pub unstable: bool,
}

/// The result of one `step`.
#[derive(Debug, Clone, PartialEq)]
pub struct PpStep {
    pub observation: PpObservation,
    pub reward: f64,
    pub done: bool,
    pub info: StepInfo,
}

impl PpStep {
    /// The episode was cut by a step limit rather than ended by the task (success, an
    /// object lost, an unstable simulation): truncated, not terminal.
    pub fn truncated(&self) -> bool {
        self.done && !self.info.success && self.info.lost == 0 && !self.info.unstable
    }
}

/// Per-object bookkeeping.
#[derive(Debug, Clone, Copy)]
struct Target {
    id: u32,
    start_lowest: f64,
    stage: u8,
    grasp_rewarded: bool,
    approach_rewarded: bool,
    held_steps: usize,
}

/// The environment.
pub struct PickPlaceEnv {
    pub cfg: PickPlaceSimConfig,
    pub scene: Scene,
    pub rig: PandaRig,
    pub image_camera: Camera,
    pub stereo: StereoRig,
    /// Render the 64×64 policy image each step (off for state-only runs and benches).
    pub render_image: bool,
    trays: [Tray; 2],
    rng: ChaCha8Rng,
    target: Option<Target>,
    remaining: Vec<u32>,
    lost: Vec<u32>,
    estimate: Option<ObjectEstimate>,
    since_perception: usize,
    /// Hand position at the previous perception call (a held object moves with it).
    hand_at_estimate: Option<Vector3<f64>>,
    prev_distance: f64,
    info: StepInfo,
    expert: ScriptedController,
    /// Hand (TCP) position after every control step of the episode, when recording
    /// (evaluation's smoothness and time figures).
    hand_trace: Option<Vec<Vector3<f64>>>,
}

/// Fields of view → focal length in pixels.
pub fn focal_px(width: u32, fov_deg: f64) -> f32 {
    (width as f64 / 2.0 / (fov_deg.to_radians() / 2.0).tan()) as f32
}

fn v3(a: [f64; 3]) -> Vector {
    Vector::new(a[0] as f32, a[1] as f32, a[2] as f32)
}

/// The fixed camera of the policy image.
pub fn image_camera(c: &PickPlaceSimConfig) -> Camera {
    let f = focal_px(c.image_size, c.image_fov_deg);
    Camera {
        width: c.image_size,
        height: c.image_size,
        fx: f,
        fy: f,
        cx: c.image_size as f32 / 2.0,
        cy: c.image_size as f32 / 2.0,
        pose: look_at(v3(c.image_eye), v3(c.image_target)),
        background: Default::default(),
    }
}

/// The true stereo cameras (what calibration has to recover).
pub fn stereo_cameras(c: &PickPlaceSimConfig) -> [Camera; 2] {
    let f = focal_px(c.stereo_width, c.stereo_fov_deg);
    c.stereo_eyes.map(|eye| Camera {
        width: c.stereo_width,
        height: c.stereo_height,
        fx: f,
        fy: f,
        cx: c.stereo_width as f32 / 2.0,
        cy: c.stereo_height as f32 / 2.0,
        pose: look_at(v3(eye), v3(c.stereo_target)),
        background: Default::default(),
    })
}

/// Lowest point of an object, metres.
fn lowest(scene: &Scene, id: u32) -> Option<f64> {
    let o = scene.object(id)?;
    let pose = scene.pose(id)?;
    Some(o.shape.shape().compute_aabb(&pose).mins.z as f64)
}

impl PickPlaceEnv {
    /// The learned detector that `object_source = "detector"` uses (the actor loads
    /// it; without one that source finds nothing).
    pub fn set_point_detector(&mut self, model: std::sync::Arc<dyn PointDetector>) {
        self.stereo.learned = Some(model);
    }

    /// Builds the environment (calibrating the stereo cameras once) and resets it.
    pub fn new(cfg: &PickPlaceSimConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scene = build_scene(cfg, &mut rng);
        let mut scene = scene;
        let rig = Self::build_rig(cfg, &mut scene);
        let mut stereo = StereoRig::calibrated(cfg, stereo_cameras(cfg));
        if cfg.object_source == ObjectSource::Detector {
            // The model itself comes from the caller: `set_point_detector`.
            stereo.detector = Detector::Learned;
        }
        let mut env = Self {
            cfg: cfg.clone(),
            scene,
            rig,
            image_camera: image_camera(cfg),
            stereo,
            render_image: true,
            trays: trays(cfg),
            rng,
            target: None,
            remaining: vec![],
            lost: vec![],
            estimate: None,
            since_perception: 0,
            hand_at_estimate: None,
            prev_distance: 0.0,
            info: StepInfo::default(),
            expert: ScriptedController::new(),
            hand_trace: None,
        };
        env.start_episode();
        env
    }

    fn build_rig(c: &PickPlaceSimConfig, scene: &mut Scene) -> PandaRig {
        let [src, dst] = trays(c);
        let lo_x = src.centre[0].min(dst.centre[0]) - src.half[0];
        let hi_x = src.centre[0].max(dst.centre[0]) + src.half[0];
        let lo_y = src.centre[1].min(dst.centre[1]) - src.half[1];
        let hi_y = src.centre[1].max(dst.centre[1]) + src.half[1];
        PandaRig::new(
            scene,
            PandaRigParams {
                tcp_offset: c.tcp_offset,
                physics_dt: c.physics_dt,
                substeps: c.substeps(),
                ik: DlsSettings {
                    damping: c.ik_damping,
                    posture_gain: c.ik_posture_gain,
                    ..DlsSettings::default()
                },
                ik_iterations: c.ik_iterations,
                reach_min: [
                    lo_x - REACH_MARGIN,
                    lo_y - REACH_MARGIN,
                    src.floor_top + 0.002,
                ],
                reach_max: [hi_x + REACH_MARGIN, hi_y + REACH_MARGIN, 0.45],
            },
            GripperParams {
                max_opening: c.gripper_max_opening as f32,
                force: c.gripper_force as f32,
                speed: c.gripper_speed as f32,
                friction: c.finger_friction as f32,
                touch_distance: c.touch_distance as f32,
            },
        )
    }

    /// A new episode from `seed`: same seed and configuration, same episode.
    pub fn reset(&mut self, seed: u64) -> PpObservation {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.scene = build_scene(&self.cfg, &mut self.rng);
        self.rig = Self::build_rig(&self.cfg, &mut self.scene);
        self.start_episode();
        self.observe()
    }

    fn start_episode(&mut self) {
        self.info = StepInfo::default();
        if let Some(t) = self.hand_trace.as_mut() {
            t.clear();
        }
        self.lost.clear();
        self.remaining = self.scene.objects.iter().map(|o| o.id).collect();
        self.expert.restart();
        self.since_perception = usize::MAX;
        self.next_target();
        self.scene.update_queries();
    }

    /// Picks the next object: the remaining one nearest the hand.
    fn next_target(&mut self) {
        let hand = self.rig.tcp().translation.vector;
        let best = self
            .remaining
            .iter()
            .filter_map(|&id| {
                let p = self.scene.pose(id)?.translation;
                let d = (p.x as f64 - hand.x).hypot(p.y as f64 - hand.y);
                Some((id, d))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        self.target = best.and_then(|(id, _)| {
            Some(Target {
                id,
                start_lowest: lowest(&self.scene, id)?,
                stage: 0,
                grasp_rewarded: false,
                approach_rewarded: false,
                held_steps: 0,
            })
        });
        self.estimate = None;
        self.hand_at_estimate = None;
        self.since_perception = usize::MAX;
        self.expert.restart();
        self.prev_distance = self.goal_distance();
    }

    /// The current target's estimate: perception (re-run every `perception_every`
    /// control steps while nothing is held) or ground truth.
    fn perceive(&mut self) {
        let Some(t) = self.target else {
            self.estimate = None;
            return;
        };
        let held = self.rig.gripper.pinched(&self.scene) == Some(t.id);
        let hand = self.rig.tcp().translation.vector;
        let previous_hand = self.hand_at_estimate.replace(hand);
        if held {
            // The hand hides a held object: it moves with the hand.
            if let (Some(e), Some(h)) = (self.estimate.as_mut(), previous_hand) {
                e.centre += hand - h;
            }
            if self.estimate.is_some() {
                return;
            }
        }
        let stale = self.since_perception >= self.cfg.perception_every;
        // The hand above the object hides part of it from the cameras: keep the estimate
        // made while the view was clear.
        let near = self.estimate.is_some_and(|e| {
            (hand.xy() - e.centre.xy()).norm() < OCCLUSION_RADIUS
                && hand.z - e.centre.z < OCCLUSION_HEIGHT
        });
        if self.estimate.is_some() && (!stale || near) {
            self.since_perception = self.since_perception.saturating_add(1);
            return;
        }
        let truth = ObjectEstimate::ground_truth(&self.scene, t.id);
        self.estimate = match self.cfg.object_source {
            ObjectSource::GroundTruth => truth,
            ObjectSource::Stereo | ObjectSource::Detector => {
                let found = self.stereo.locate(&self.scene, &mut self.rng);
                // Follow the estimate nearest the previous one: the state tracks one
                // object. When starting, which object is the target is the
                // simulator's choice: the blob detector picks by the target's colour,
                // the learned one (colour identifies nothing) the estimate nearest
                // the target; its position is perception's either way.
                let colour = self.scene.object(t.id).map(|o| o.colour);
                let prev = self.estimate.map(|e| e.centre);
                let source = self.cfg.object_source;
                found
                    .into_iter()
                    .min_by(|a, b| {
                        let key = |e: &ObjectEstimate| match (prev, source, truth) {
                            (Some(p), _, _) => (e.centre - p).norm(),
                            (None, ObjectSource::Detector, Some(t)) => (e.centre - t.centre).norm(),
                            _ => colour.map_or(0.0, |c| colour_distance(c, e.colour)),
                        };
                        key(a).total_cmp(&key(b))
                    })
                    .or(self.estimate)
                    .or(truth)
            }
        };
        if let (Some(e), Some(t)) = (self.estimate, truth) {
            tracing::debug!(
                target_object = ?self.target.map(|t| t.id),
                shape = ?self.target.and_then(|t| self.scene.object(t.id)).map(|o| o.shape),
                error_mm = (e.centre - t.centre).norm() * 1e3,
                jaw_yaw = e.jaw_yaw,
                true_jaw_yaw = t.jaw_yaw,
                half_height = e.half_height,
                true_half_height = t.half_height,
                "perceived the target at {:?} (true {:?})",
                e.centre,
                t.centre
            );
        }
        self.since_perception = 0;
    }

    /// The observation now.
    pub fn observe(&mut self) -> PpObservation {
        self.perceive();
        let hand = self.rig.tcp().translation.vector;
        let object = self.estimate.map_or(hand, |e| e.centre);
        let state = pack(&StateParts {
            q: &self.rig.q,
            qd: &self.rig.qd,
            hand,
            object,
            fingers: self.rig.gripper.finger_openings(&self.scene),
            stage: self.target.map_or(4, |t| t.stage),
        });
        let image = if self.render_image {
            self.image_camera
                .render(&self.scene, 0.0, &mut self.rng)
                .colour
        } else {
            vec![]
        };
        PpObservation { image, state }
    }

    /// The current object estimate (perception or ground truth).
    pub fn estimate(&self) -> Option<ObjectEstimate> {
        self.estimate
    }

    /// The true id of the current target object.
    pub fn target_id(&self) -> Option<u32> {
        self.target.map(|t| t.id)
    }

    /// The shaping goal of the current stage: above the object, the object, or the
    /// lift (or destination) point.
    fn goal_point(&self) -> Option<Vector3<f64>> {
        let t = self.target?;
        let p = self.scene.pose(t.id)?.translation;
        let p = Vector3::new(p.x as f64, p.y as f64, p.z as f64);
        Some(match t.stage {
            0 => p + Vector3::new(0.0, 0.0, 0.08),
            1 => p,
            _ if self.cfg.num_objects > 1 => {
                let d = self.trays[1];
                Vector3::new(d.centre[0], d.centre[1], d.floor_top + 0.05)
            }
            _ => Vector3::new(p.x, p.y, t.start_lowest + self.cfg.lift_height + 0.05),
        })
    }

    fn goal_distance(&self) -> f64 {
        let hand = self.rig.tcp().translation.vector;
        self.goal_point().map_or(0.0, |g| (g - hand).norm())
    }

    /// Applies a 7-D action for one control step and updates stages and rewards.
    fn control_step(&mut self, a: &[f32; ACTION_DIM]) -> (f64, bool) {
        let c = &self.cfg;
        let a = a.map(|v| {
            if v.is_finite() {
                v.clamp(-1.0, 1.0)
            } else {
                0.0
            }
        });
        let dp = Vector3::new(a[0] as f64, a[1] as f64, a[2] as f64) * c.action_position_scale;
        let dr = Vector3::new(a[3] as f64, a[4] as f64, a[5] as f64) * c.action_rotation_scale;
        self.rig.command_delta(dp, dr);
        // Gripper: negative closes, positive opens, at full speed.
        let speed = if a[6] < 0.0 {
            c.gripper_speed as f32
        } else {
            -(c.gripper_speed as f32)
        };
        self.rig.run_control_step(&mut self.scene, speed);
        self.info.steps += 1;
        if let Some(t) = self.hand_trace.as_mut() {
            t.push(self.rig.tcp().translation.vector);
        }
        self.evaluate()
    }

    /// Stage transitions and rewards after a control step; returns (reward, done).
    fn evaluate(&mut self) -> (f64, bool) {
        let c = self.cfg.clone();
        let mut reward = 0.0;
        if self.scene.unstable() {
            self.info.unstable = true;
            return (reward, true);
        }
        // Objects that left the trays: penalised once, never picked.
        let trays = self.trays;
        let held = self.rig.gripper.pinched(&self.scene);
        let fallen: Vec<u32> = self
            .scene
            .objects
            .iter()
            .filter(|o| !self.lost.contains(&o.id) && held != Some(o.id))
            .filter(|o| {
                // Outside both trays and down below their floors: on the table.
                let p = self.scene.world.bodies[o.body].translation();
                let low = lowest(&self.scene, o.id).unwrap_or(0.0);
                !trays.iter().any(|t| t.contains_xy(p.x as f64, p.y as f64))
                    && low < trays[0].floor_top - 0.002
            })
            .map(|o| o.id)
            .collect();
        let gone: Vec<u32> = self
            .remaining
            .iter()
            .chain(self.target.iter().map(|t| &t.id))
            .copied()
            .filter(|id| self.scene.object(*id).is_none())
            .collect();
        for id in fallen.iter().chain(gone.iter()) {
            if !self.lost.contains(id) {
                tracing::debug!(
                    object = id,
                    target = ?self.target.map(|t| t.id),
                    stage = ?self.target.map(|t| t.stage),
                    hand = ?self.rig.tcp().translation.vector,
                    "an object left the trays"
                );
                self.lost.push(*id);
                reward -= c.out_of_tray_penalty;
            }
        }
        self.remaining.retain(|id| !self.lost.contains(id));
        self.info.lost = self.lost.len();
        let Some(mut t) = self.target else {
            return (reward, true);
        };
        if self.lost.contains(&t.id) {
            self.target = None;
            return (reward, true);
        }
        let hand = self.rig.tcp().translation.vector;
        let Some(pose) = self.scene.pose(t.id) else {
            return (reward, true);
        };
        let p = pose.translation;
        let low = lowest(&self.scene, t.id).unwrap_or(0.0);
        let top = {
            let o = self.scene.object(t.id).map(|o| o.shape);
            o.map_or(p.z as f64, |s| s.shape().compute_aabb(&pose).maxs.z as f64)
        };
        let pinched = self.rig.gripper.pinched(&self.scene) == Some(t.id);
        let horiz = (hand.x - p.x as f64).hypot(hand.y - p.y as f64);
        let above = hand.z - top;
        let old_stage = t.stage;
        if t.stage == 0
            && horiz < c.approach_radius
            && (c.approach_height[0]..=c.approach_height[1]).contains(&above)
        {
            t.stage = 1;
        }
        if pinched && t.stage < 2 {
            t.stage = 2;
        }
        let lifted = low - t.start_lowest;
        if pinched {
            self.info.lift_height = self.info.lift_height.max(lifted);
        }
        if pinched && lifted >= c.lift_height {
            t.stage = t.stage.max(3);
        }
        if !pinched && t.stage >= 2 && t.stage < 4 {
            // Grasp lost (or released): back to descent.
            t.stage = 1;
        }
        if t.stage == 1 && !t.approach_rewarded {
            t.approach_rewarded = true;
            reward += c.approach_reward;
        }
        if t.stage >= 2 && !t.grasp_rewarded {
            t.grasp_rewarded = true;
            self.info.grasps += 1;
            reward += c.grasp_reward;
        }
        let mut done = false;
        let mut delivered = false;
        if c.num_objects == 1 {
            t.held_steps = if t.stage >= 3 { t.held_steps + 1 } else { 0 };
            if t.held_steps >= c.hold_steps {
                t.stage = 4;
                done = true;
            }
        } else {
            let d = self.trays[1];
            let in_dest = d.contains_xy(p.x as f64, p.y as f64) && low < d.floor_top + 0.01;
            if in_dest && !pinched && t.grasp_rewarded {
                delivered = true;
            }
        }
        self.info.max_stage = self.info.max_stage.max(t.stage);
        self.target = Some(t);
        // Potential-based shaping towards the stage's goal (no reward for the jump
        // between goals when the stage changes).
        if t.stage == old_stage {
            let d = self.goal_distance();
            reward += c.shaping_per_m * (self.prev_distance - d);
            self.prev_distance = d;
        } else {
            self.prev_distance = self.goal_distance();
        }
        if delivered {
            self.info.delivered += 1;
            self.remaining.retain(|id| *id != t.id);
            if self.info.delivered == c.num_objects {
                if let Some(t) = self.target.as_mut() {
                    t.stage = 4;
                }
                self.info.max_stage = 4;
                done = true;
            } else {
                self.next_target();
                if self.target.is_none() {
                    done = true;
                }
            }
        }
        if done && self.target.is_some_and(|t| t.stage == 4) {
            self.info.success = true;
            reward += c.success_reward;
        }
        if self.info.steps >= c.max_steps_per_object * c.num_objects {
            done = true;
        }
        if self.remaining.is_empty() && self.target.is_none() {
            done = true;
        }
        (reward, done)
    }

    fn expert_view(&self) -> Option<ExpertView> {
        let mut target = self.estimate?;
        let reach = self.cfg.gripper_max_opening / 2.0 + FINGER[0] as f64;
        target.jaw_yaw = wall_safe_yaw(&target, &self.trays[0], reach);
        let d = self.trays[1];
        // Delivery slots spread over the destination tray, one per object.
        let (sx, sy) = (d.half[0] * 0.55, d.half[1] * 0.55);
        let slots = [(-sx, -sy), (sx, -sy), (-sx, sy), (sx, sy), (0.0, 0.0)];
        let (ox, oy) = slots[self.info.delivered % slots.len()];
        let place_at = (self.cfg.num_objects > 1)
            .then(|| Vector3::new(d.centre[0] + ox, d.centre[1] + oy, d.floor_top));
        Some(ExpertView {
            hand: self.rig.tcp(),
            target,
            pinched: self
                .target
                .is_some_and(|t| self.rig.gripper.pinched(&self.scene) == Some(t.id)),
            opening: self.rig.gripper.opening(&self.scene),
            place_at,
            floor: self.trays[0].floor_top + 0.004,
            position_scale: self.cfg.action_position_scale,
            rotation_scale: self.cfg.action_rotation_scale,
            wrist: self.rig.q[6],
            wrist_range: [self.rig.panda.lower[6], self.rig.panda.upper[6]],
        })
    }

    /// The scripted controller's next action (for the whole task: the expert, and the
    /// source of demonstrations).
    pub fn expert_action(&mut self) -> [f32; ACTION_DIM] {
        let held = self
            .target
            .is_some_and(|t| self.rig.gripper.pinched(&self.scene) == Some(t.id));
        if self.expert.phase == Phase::Done && !held {
            // A pick that did not hold the object (missed, slipped, or not released
            // where it counts): look again and start over.
            self.expert.restart();
            self.estimate = None;
            self.hand_at_estimate = None;
            self.since_perception = usize::MAX;
        }
        self.perceive();
        match self.expert_view() {
            Some(v) => self.expert.act(&v),
            None => [0.0; ACTION_DIM],
        }
    }

    fn stage(&self) -> u8 {
        self.target.map_or(4, |t| t.stage)
    }

    /// One environment step. In pure mode the action drives one control step. In hybrid
    /// mode it does too while the target is in stage 0; once stage 1 is reached the
    /// scripted controller runs descent, closing and lift (and the carry for several
    /// objects) inside this call, then hands back for the next object.
    pub fn step(&mut self, action: &[f32; ACTION_DIM]) -> PpStep {
        self.perceive();
        let (mut reward, mut done) = self.control_step(action);
        let hybrid = self.cfg.mode == PickPlaceMode::Hybrid;
        if hybrid
            && !done
            && self.stage() == 0
            && self.info.steps - self.info.scripted_steps
                >= self.cfg.hybrid_policy_steps * self.cfg.num_objects
        {
            done = true;
        }
        if hybrid && !done && self.stage() >= 1 {
            let target = self.target.map(|t| t.id);
            self.expert.restart();
            while !done && self.target.map(|t| t.id) == target {
                let a = self.expert_action();
                let (r, d) = self.control_step(&a);
                reward += r;
                done = d;
                self.info.scripted_steps += 1;
                if self.expert.phase == Phase::Done && !done {
                    // The script finished without success: hand back.
                    break;
                }
            }
        }
        self.info.stage = self.stage();
        let observation = self.observe();
        PpStep {
            observation,
            reward,
            done,
            info: self.info,
        }
    }

    /// One control step with `action`, whatever the mode; returns whether the episode
    /// ended.
    pub fn step_pure(&mut self, action: &[f32; ACTION_DIM]) -> bool {
        self.control_step(action).1
    }

    /// Runs the scripted controller for a whole episode; returns the last step.
    pub fn run_expert_episode(&mut self) -> PpStep {
        loop {
            let a = self.expert_action();
            let (reward, done) = self.control_step(&a);
            self.info.scripted_steps += 1;
            if done {
                self.info.stage = self.stage();
                let observation = self.observe();
                return PpStep {
                    observation,
                    reward,
                    done,
                    info: self.info,
                };
            }
        }
    }

    /// The scripted controller's phase.
    pub fn expert_phase(&self) -> Phase {
        self.expert.phase
    }

    /// Records the hand position after every control step from the next reset on
    /// (`false` stops and forgets).
    pub fn record_hand_trace(&mut self, on: bool) {
        self.hand_trace = on.then(Vec::new);
    }

    /// The hand positions recorded this episode (empty when not recording).
    pub fn hand_trace(&self) -> &[Vector3<f64>] {
        self.hand_trace.as_deref().unwrap_or(&[])
    }

    /// The info of the episode so far.
    pub fn info(&self) -> StepInfo {
        self.info
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(source: ObjectSource) -> PickPlaceSimConfig {
        PickPlaceSimConfig {
            object_source: source,
            ..Default::default()
        }
    }

    #[test]
    fn same_seed_same_episode() {
        let c = cfg(ObjectSource::Stereo);
        let run = |seed| {
            let mut env = PickPlaceEnv::new(&c, 0);
            env.render_image = false;
            let first = env.reset(seed);
            let mut states = vec![first.state];
            for k in 0..6 {
                let a = [0.5, -0.3, -0.4, 0.0, 0.0, 0.1 * k as f32, -1.0];
                states.push(env.step(&a).observation.state);
            }
            states
        };
        assert_eq!(run(4), run(4));
        assert_ne!(run(4), run(5));
    }

    #[test]
    fn observation_has_the_documented_layout() {
        let mut env = PickPlaceEnv::new(&cfg(ObjectSource::GroundTruth), 0);
        let obs = env.reset(2);
        assert_eq!(obs.image.len(), 64 * 64 * 3);
        let s = obs.state;
        let hand = env.rig.tcp().translation.vector;
        let truth = ObjectEstimate::ground_truth(&env.scene, env.target_id().unwrap()).unwrap();
        for k in 0..3 {
            assert!((s[14 + k] as f64 - hand[k]).abs() < 1e-5);
            assert!((s[17 + k] as f64 - truth.centre[k]).abs() < 1e-5);
            assert!((s[20 + k] - (s[17 + k] - s[14 + k])).abs() < 1e-5);
        }
        assert_eq!(s[25], 0.0, "stage 0 at the start");
        // The image shows the coloured object somewhere.
        let coloured = obs
            .image
            .chunks(3)
            .filter(|p| p.iter().max().unwrap() - p.iter().min().unwrap() > 40)
            .count();
        assert!(coloured > 5, "{coloured} coloured pixels");
    }

    #[test]
    fn scripted_expert_lifts_single_objects_by_friction() {
        let mut env = PickPlaceEnv::new(&cfg(ObjectSource::GroundTruth), 0);
        env.render_image = false;
        let mut ok = 0;
        for seed in 0..6 {
            env.reset(seed);
            let r = env.run_expert_episode();
            if r.info.success {
                assert_eq!(r.info.max_stage, 4);
                assert!(r.info.lift_height >= 0.05);
                ok += 1;
            }
        }
        assert!(ok >= 5, "{ok}/6 successes");
    }

    #[test]
    fn pushing_an_object_off_the_tray_scores_no_grasp_and_no_success() {
        // The seed's reward hack: push the object until it falls over the tray edge.
        // Low tray walls, as the seed's tray, so that the object can slide off; pure
        // mode (the exploit is the pure-RL policy's).
        let c = PickPlaceSimConfig {
            tray_wall_height: 0.004,
            mode: PickPlaceMode::Pure,
            ..cfg(ObjectSource::GroundTruth)
        };
        let mut env = PickPlaceEnv::new(&c, 0);
        env.render_image = false;
        env.reset(3);
        let id = env.target_id().unwrap();
        let start = ObjectEstimate::ground_truth(&env.scene, id).unwrap().centre;
        let mut total = 0.0;
        let mut last = None;
        // Fingers closed, hand beside the object on the tray-centre side, low; then push
        // towards −y (out over the near wall) and keep going.
        let src = env.trays[0];
        let behind = Vector3::new(start.x, start.y + 0.06, 0.03);
        for phase in 0..2 {
            for _ in 0..60 {
                let hand = env.rig.tcp().translation.vector;
                let goal = if phase == 0 {
                    Vector3::new(behind.x, behind.y, 0.15)
                } else {
                    Vector3::new(start.x, src.centre[1] - src.half[1] - 0.15, 0.03)
                };
                let goal = if phase == 0 && (hand.xy() - goal.xy()).norm() < 0.01 {
                    behind
                } else {
                    goal
                };
                let d = (goal - hand) / env.cfg.action_position_scale;
                let a = [d.x as f32, d.y as f32, d.z as f32, 0.0, 0.0, 0.0, -1.0]
                    .map(|v| v.clamp(-1.0, 1.0));
                let r = env.step(&a);
                total += r.reward;
                let done = r.done;
                last = Some(r);
                if done {
                    break;
                }
            }
        }
        let r = last.unwrap();
        assert!(r.info.lost >= 1, "the object was pushed off: {:?}", r.info);
        assert_eq!(r.info.grasps, 0);
        assert!(!r.info.success);
        assert!(r.info.max_stage < 2, "{:?}", r.info);
        assert!(total < env.cfg.grasp_reward, "total reward {total}");
    }
}
