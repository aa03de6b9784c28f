//! Configuration of the pick-place scene (seed `001_*.txt`): robot, trays, objects,
//! control rates, cameras, stages and rewards.

use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Which image CNN the extractor uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExtractorKind {
    /// 2× average pooling, then non-overlapping ("patch") convolutions 3→16 (4×4/4)
    /// and 16→32 (2×2/2): each is a reshape and one matmul, fast forward and backward
    /// in candle on 2 cores.
    Compact,
    /// The Nature-DQN CNN (32 8×8/4, 64 4×4/2, 64 3×3/1), as stable-baselines3.
    NatureCnn,
}

/// Who controls which stages (seed 001 §IV-B).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PickPlaceMode {
    /// The policy controls stages 0–1 (approach, descent); a scripted controller
    /// grasps, lifts (and carries), as the seed's HybridRLEnv.
    Hybrid,
    /// The policy controls everything.
    Pure,
}

/// How objects look in renders of the pick-place scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectAppearance {
    /// Each object its own colour of the 10-colour palette (what the colour blob
    /// detector of `object_source = "stereo"` relies on).
    #[default]
    Distinct,
    /// One random colour for every object of an episode.
    SameColour,
    /// A random colour per object (two may be alike).
    Random,
    /// Random colours with stripes of a second random colour.
    Textured,
    /// One of same-colour, random and textured, drawn per episode.
    Mixed,
}

/// Where the state vector's object position comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectSource {
    /// Two calibrated cameras, blob detection, epipolar matching, triangulation.
    Stereo,
    /// The same cameras with the learned detector of `armada detector train`
    /// (`detector_weights`): no colour needed.
    Detector,
    /// The simulator's object pose.
    GroundTruth,
}

/// The pick-place scene. Seed 001 gives the task, the 64×64 image, the 26-d state, the
/// 7-D action and the +100/+500 rewards; the rest are our choices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PickPlaceSimConfig {
    /// Who controls the stages.
    pub mode: PickPlaceMode,
    /// Objects per episode, 1–5 (1: lift and hold; more: carry to the destination tray).
    pub num_objects: usize,
    /// Physics step, seconds (issue 5: 240 Hz).
    pub physics_dt: f64,
    /// Control rate of policy actions, Hz (issue 5: 20 Hz).
    pub control_hz: f64,
    /// Friction coefficient of objects and trays.
    pub friction: f64,
    /// Friction coefficient of the finger pads (rubber-like; rapier averages the two
    /// coefficients of a contact, so pads of 2 on objects of 1 grip with 1.5).
    pub finger_friction: f64,
    /// Object density, kg/m³.
    pub object_density: f64,
    /// Angular damping of objects (stands in for rolling resistance).
    pub angular_damping: f64,
    /// Natural frequency of contact constraints, Hz.
    pub contact_stiffness_hz: f64,
    /// Settling after placing objects: at most this many steps, until slower than these.
    pub settle_max_steps: usize,
    pub settle_linear_speed: f64,
    pub settle_angular_speed: f64,
    /// Tray centres (x, y) in the robot frame, metres.
    pub source_tray: [f64; 2],
    pub destination_tray: [f64; 2],
    /// Inner size (x, y) of a tray, its floor thickness, wall height and thickness.
    pub tray_inner: [f64; 2],
    pub tray_floor: f64,
    pub tray_wall_height: f64,
    pub tray_wall_thickness: f64,
    /// Flange-to-fingertip distance, metres.
    pub tcp_offset: f64,
    /// Gripper stroke (issue 5: 0–80 mm), force limit per finger (the Franka Hand's
    /// continuous grasping force: 70 N) and closing speed.
    pub gripper_max_opening: f64,
    pub gripper_force: f64,
    pub gripper_speed: f64,
    /// Gap below which a finger counts as touching an object, metres.
    pub touch_distance: f64,
    /// End-effector motion per control step at |action| = 1: metres, radians.
    pub action_position_scale: f64,
    pub action_rotation_scale: f64,
    /// Damped-least-squares damping and iterations per control step.
    pub ik_damping: f64,
    /// Null-space pull of the redundant joint towards the ready pose, per IK iteration
    /// (keeps the elbow from drifting into a folded arm over long episodes; 0: none).
    pub ik_posture_gain: f64,
    pub ik_iterations: usize,
    /// Policy image side (seed 001: 64), from a fixed camera looking at `image_target`.
    pub image_size: u32,
    pub image_fov_deg: f64,
    pub image_eye: [f64; 3],
    pub image_target: [f64; 3],
    /// The two stereo cameras: resolution, horizontal field of view, eyes and target.
    pub stereo_width: u32,
    pub stereo_height: u32,
    pub stereo_fov_deg: f64,
    pub stereo_eyes: [[f64; 3]; 2],
    pub stereo_target: [f64; 3],
    /// Depth noise of the stereo cameras, metres (standard deviation).
    pub depth_noise_std: f64,
    /// How objects look (not in seed 001, whose objects have distinct colours):
    /// distinct | same-colour | random | textured | mixed.
    pub appearance: ObjectAppearance,
    /// With an appearance other than distinct, also draw the backdrop (table, trays,
    /// robot: grey 60–140, tinted up to ±12 per channel) and the light (within 25° of
    /// the default direction, ambient 0.25–0.45) per episode.
    pub randomise_backdrop: bool,
    /// Where the state's object position comes from, and how often (control steps)
    /// perception runs while no object is held.
    pub object_source: ObjectSource,
    pub perception_every: usize,
    /// With `object_source = "detector"`: the weights `armada detector train` wrote.
    pub detector_weights: String,
    /// Stage 0 → 1: hand within this horizontal distance of the object, and between
    /// these heights above its top face, metres (the seed: "hovers above the target";
    /// the scripted controller centres the hand before it descends).
    pub approach_radius: f64,
    pub approach_height: [f64; 2],
    /// Stage 3: object lifted this far above its start while both fingers hold it
    /// (seed 001: 5 cm).
    pub lift_height: f64,
    /// Single-object success: held at lift height for this many control steps.
    pub hold_steps: usize,
    /// Rewards: potential-based distance shaping per metre, reaching stage 1, grasp
    /// (seed 001: +100), success (+500), an object leaving the trays (penalty).
    pub shaping_per_m: f64,
    pub approach_reward: f64,
    pub grasp_reward: f64,
    pub success_reward: f64,
    pub out_of_tray_penalty: f64,
    /// Control steps before an episode is cut off, per object.
    pub max_steps_per_object: usize,
    /// Hybrid mode: policy steps per object before the episode is cut off.
    pub hybrid_policy_steps: usize,
}

impl Default for PickPlaceSimConfig {
    fn default() -> Self {
        Self {
            mode: PickPlaceMode::Hybrid,
            num_objects: 1,
            physics_dt: 1.0 / 240.0,
            control_hz: 20.0,
            friction: 1.0,
            finger_friction: 2.0,
            object_density: 600.0,
            angular_damping: 0.5,
            contact_stiffness_hz: 120.0,
            settle_max_steps: 1000,
            settle_linear_speed: 0.002,
            settle_angular_speed: 0.02,
            source_tray: [0.5, -0.2],
            destination_tray: [0.5, 0.2],
            tray_inner: [0.26, 0.26],
            tray_floor: 0.01,
            tray_wall_height: 0.03,
            tray_wall_thickness: 0.01,
            tcp_offset: 0.1034,
            gripper_max_opening: 0.08,
            gripper_force: 70.0,
            gripper_speed: 0.2,
            touch_distance: 0.003,
            action_position_scale: 0.03,
            action_rotation_scale: 0.2,
            ik_damping: 0.05,
            ik_posture_gain: 0.1,
            ik_iterations: 4,
            image_size: 64,
            image_fov_deg: 60.0,
            image_eye: [0.5, 0.0, 0.75],
            image_target: [0.5, 0.0, 0.0],
            stereo_width: 320,
            stereo_height: 240,
            stereo_fov_deg: 50.0,
            stereo_eyes: [[0.95, -0.35, 0.55], [0.95, 0.35, 0.55]],
            stereo_target: [0.5, 0.0, 0.0],
            depth_noise_std: 0.0,
            appearance: ObjectAppearance::Distinct,
            randomise_backdrop: true,
            object_source: ObjectSource::Stereo,
            perception_every: 10,
            detector_weights: "runs/detector/detector.safetensors".into(),
            approach_radius: 0.05,
            approach_height: [0.02, 0.15],
            lift_height: 0.05,
            hold_steps: 4,
            shaping_per_m: 100.0,
            approach_reward: 10.0,
            grasp_reward: 100.0,
            success_reward: 500.0,
            out_of_tray_penalty: 50.0,
            max_steps_per_object: 200,
            hybrid_policy_steps: 40,
        }
    }
}

impl PickPlaceSimConfig {
    /// Physics steps per control step.
    pub fn substeps(&self) -> usize {
        (1.0 / (self.control_hz * self.physics_dt)).round().max(1.0) as usize
    }

    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        let bad = |k: &str, r: &str| ConfigError::Invalid {
            key: format!("sim.pick-place.{k}"),
            reason: r.into(),
        };
        if !(1..=5).contains(&self.num_objects) {
            return Err(bad("num_objects", "must be in 1..=5"));
        }
        if !(self.physics_dt > 0.0 && self.physics_dt <= 0.05) {
            return Err(bad("physics_dt", "must be in (0, 0.05] s"));
        }
        if !(self.control_hz > 0.0 && self.control_hz * self.physics_dt <= 1.0) {
            return Err(bad(
                "control_hz",
                "must be > 0 and at most the physics rate",
            ));
        }
        if !(self.gripper_max_opening > 0.0 && self.gripper_max_opening <= 0.2) {
            return Err(bad("gripper_max_opening", "must be in (0, 0.2] m"));
        }
        if !(self.image_size >= 8 && self.image_size <= 512) {
            return Err(bad("image_size", "must be in 8..=512"));
        }
        if self.stereo_width < 16 || self.stereo_height < 16 || self.stereo_width > 4096 {
            return Err(bad("stereo_width", "stereo images must be 16..=4096 px"));
        }
        for (k, f) in [
            ("image_fov_deg", self.image_fov_deg),
            ("stereo_fov_deg", self.stereo_fov_deg),
        ] {
            if !(f > 1.0 && f < 170.0) {
                return Err(bad(k, "must be in (1, 170) degrees"));
            }
        }
        if self.stereo_eyes[0] == self.stereo_eyes[1] {
            return Err(bad("stereo_eyes", "the two cameras must be apart"));
        }
        if self.tray_inner.iter().any(|v| !(*v > 0.06 && *v < 1.0)) {
            return Err(bad("tray_inner", "sides must be in (0.06, 1) m"));
        }
        if self.perception_every == 0 || self.max_steps_per_object == 0 || self.ik_iterations == 0 {
            return Err(bad("perception_every", "counts must be ≥ 1"));
        }
        if !(self.friction >= 0.0 && self.finger_friction >= 0.0 && self.object_density > 0.0) {
            return Err(bad("friction", "friction ≥ 0 and density > 0"));
        }
        Ok(())
    }
}

/// The pick-place SAC networks (`[net.pick-place]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacNetConfig {
    /// Image CNN: "compact" (2 cores) or "nature-cnn" (stable-baselines3's NatureCNN).
    pub extractor: ExtractorKind,
    /// Widths of the image and state features after their linear layers.
    pub image_features: usize,
    pub state_features: usize,
    /// Hidden layers of the actor and of each critic (stable-baselines3: [256, 256]).
    pub hidden: Vec<usize>,
}

impl Default for SacNetConfig {
    fn default() -> Self {
        // `armada_nets::SacSpec::compact()`'s widths (a test there keeps them equal).
        Self {
            extractor: ExtractorKind::Compact,
            image_features: 64,
            state_features: 64,
            hidden: vec![256, 256],
        }
    }
}

/// Soft actor-critic (`[learner.pick-place]`); defaults are stable-baselines3's SAC so
/// that results compare.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Transitions per update (SB3: 256; 64 here: four times the updates per second
    /// on two cores, the measured recipe of `docs/results/pick-place.md`).
    pub batch_size: usize,
    /// γ (SB3: 0.99).
    pub discount: f64,
    /// Adam learning rate of actor, critics and temperature (SB3: 3e-4).
    pub learning_rate: f64,
    /// Polyak coefficient of the target critics (SB3: 0.005).
    pub tau: f64,
    /// Entropy target (SB3: −dim(action) = −7) and the initial temperature α (SB3: 1;
    /// 0.1 here: with α = 1 the entropy bonus outweighs the scaled shaping for thousands
    /// of updates).
    pub target_entropy: f64,
    pub initial_alpha: f64,
    /// Transitions stored before the first update (SB3: 100).
    pub learning_starts: usize,
    /// Gradient steps per environment step (SB3: 1).
    pub updates_per_step: f64,
    /// Actors wait when they run more than this many environment steps ahead of
    /// `updates_per_step` (keeps the ratio on a busy machine; 0: never wait, Ape-X).
    pub max_steps_ahead: u64,
    /// Rewards are multiplied by this before they enter the critic target (not in SB3:
    /// the seed's +500 success bonus makes Q values of hundreds; 0.1 brings them to
    /// tens).
    pub reward_scale: f64,
    /// Weight λ of behaviour cloning on demonstration samples in the actor loss:
    /// λ · mean|Q(s, a_π)| · (mean over the batch's demonstration samples of
    /// ‖tanh μ(s) − a_demo‖²). Scaling by mean|Q| (TD3+BC, Fujimoto & Gu 2021) keeps
    /// λ free of the reward scale: λ = 0.4 weighs them as TD3+BC's α = 2.5.
    /// 0: off (SB3).
    pub bc_weight: f64,
    /// Clone only the demonstration samples whose action the critic values above the
    /// policy's, Q(s, a_demo) > Q(s, a_π) (Nair et al. 2018's Q-filter).
    pub bc_q_filter: bool,
    /// Run the critic's and the actor's gradient passes of an update at once on two
    /// threads, the actor's through the critic before this update's step (the original
    /// SAC implementation's simultaneous updates; SB3 steps the critic first).
    pub parallel_update: bool,
}

impl SacConfig {
    /// Largest batch a SAC learner may ask for (the replay's sample bound is higher;
    /// this keeps a batch's images within a few hundred MB).
    pub const MAX_BATCH: usize = 4096;

    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        let bad = |k: &str, r: &str| ConfigError::Invalid {
            key: format!("learner.pick-place.{k}"),
            reason: r.into(),
        };
        if self.batch_size == 0 || self.batch_size > Self::MAX_BATCH {
            return Err(bad("batch_size", "must be in 1..=4096"));
        }
        if !(0.0..1.0).contains(&self.discount) {
            return Err(bad("discount", "must be in [0, 1)"));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(bad("learning_rate", "must be a finite number > 0"));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return Err(bad("tau", "must be in (0, 1]"));
        }
        if !(self.initial_alpha.is_finite() && self.initial_alpha > 0.0) {
            return Err(bad("initial_alpha", "must be a finite number > 0"));
        }
        if !self.target_entropy.is_finite() {
            return Err(bad("target_entropy", "must be a finite number"));
        }
        if !(self.updates_per_step.is_finite() && self.updates_per_step >= 0.0) {
            return Err(bad(
                "updates_per_step",
                "must be a finite number ≥ 0 (0: actors are not paced)",
            ));
        }
        if !(self.reward_scale.is_finite() && self.reward_scale > 0.0) {
            return Err(bad("reward_scale", "must be a finite number > 0"));
        }
        if !(self.bc_weight.is_finite() && self.bc_weight >= 0.0) {
            return Err(bad("bc_weight", "must be a finite number ≥ 0"));
        }
        Ok(())
    }
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            batch_size: 64,
            discount: 0.99,
            learning_rate: 3e-4,
            tau: 0.005,
            target_entropy: -7.0,
            initial_alpha: 0.1,
            learning_starts: 100,
            updates_per_step: 1.0,
            max_steps_ahead: 50,
            reward_scale: 0.1,
            bc_weight: 0.0,
            bc_q_filter: true,
            parallel_update: false,
        }
    }
}
