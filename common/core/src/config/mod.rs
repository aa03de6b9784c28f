//! One typed configuration for every role, loaded from TOML and overridable by flags.
//!
//! Every field has a default ([`Config::default`]); the documented template that
//! `armada config` prints is [`DEFAULT_CONFIG_TOML`], and a test keeps the two
//! identical. Unknown keys are refused by serde (`deny_unknown_fields`), bad values
//! by [`Config::validate`], each error naming the key.

mod action_mask;
mod eval;
mod learning;
mod pick_place;

pub use action_mask::{
    ActionMaskParams, BlockedGrasps, FaceCheck, FingerCheck, PalmCheck, PartGrasps, PushChain,
    PushContact, PushEdge, SteepContact,
};
pub use eval::{EvalConfig, PushGraspEvalConfig};
pub use learning::{
    ActorConfig, BatchNormMode, DqnConfig, EpsilonSchedule, Exploration, LearnerConfig, NetConfig,
    NetPreset, PushGraspActorConfig, PushGraspNetConfig, Toggle, TrainConfig,
};
pub use pick_place::{
    ExtractorKind, ObjectAppearance, ObjectSource, PickPlaceMode, PickPlaceSimConfig, SacConfig,
    SacNetConfig,
};

use crate::task::Task;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The documented default configuration, printed by `armada config`.
pub const DEFAULT_CONFIG_TOML: &str = include_str!("default_config.toml");

/// Errors from loading, overriding or validating a configuration.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("invalid config {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("unknown config key `{0}` (run `armada config` to list every key)")]
    UnknownKey(String),
    #[error("bad override `{0}`: expected KEY=VALUE, e.g. replay.push-grasp.capacity=5000")]
    BadOverride(String),
    #[error("invalid value for `{key}`: {reason}")]
    Invalid { key: String, reason: String },
}

/// The whole configuration: one section per concern.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub run: RunConfig,
    pub bus: BusConfig,
    pub metrics: MetricsConfig,
    pub replay: ReplayConfig,
    pub adder: AdderConfig,
    pub sim: SimConfig,
    pub net: NetConfig,
    pub learner: LearnerConfig,
    pub actor: ActorConfig,
    pub train: TrainConfig,
    pub eval: EvalConfig,
}

/// Simulation settings, one table per task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    #[serde(rename = "push-grasp")]
    pub push_grasp: PushGraspSimConfig,
    #[serde(rename = "pick-place")]
    pub pick_place: PickPlaceSimConfig,
}

/// The push-grasp scene. Values marked REFERENCE come from `docs/reference.md`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PushGraspSimConfig {
    /// Workspace limits in metres, world = robot frame (docs/reference.md §1, simulation).
    pub workspace_x: [f64; 2],
    pub workspace_y: [f64; 2],
    pub workspace_z: [f64; 2],
    /// Heightmap cell size in metres (docs/reference.md §1: 0.002 → 224 × 224).
    pub heightmap_resolution: f64,
    /// Pinhole intrinsics (docs/reference.md §2).
    pub camera_width: u32,
    pub camera_height: u32,
    pub camera_fx: f64,
    pub camera_fy: f64,
    pub camera_cx: f64,
    pub camera_cy: f64,
    /// Camera position and the point it looks at (docs/reference.md §2: behind the workspace on
    /// the −x side, 0.5 m up, pitched 45° down to meet the table at x ≈ −0.5).
    pub camera_eye: [f64; 3],
    pub camera_target: [f64; 3],
    /// Positions of further cameras with the same intrinsics, each looking at
    /// `camera_target` and rendered only at the pixels that can see a cell the cameras
    /// before it left unseen; their points join the max-height projection, so a cell
    /// that one camera cannot see (the shadow behind a block) is measured by another.
    /// Not in docs/reference.md, which uses one camera; seed 001 locates objects with
    /// two. Empty: the reference's single camera.
    pub extra_camera_eyes: Vec<[f64; 3]>,
    /// Standard deviation of Gaussian depth noise, metres (0: none).
    pub depth_noise_std: f64,
    /// Objects dropped per scene (docs/reference.md §3: `--num_obj` 10).
    pub num_objects: usize,
    /// Share of training scenes that start from a generated structured arrangement (a
    /// row, grid, tight cluster or pairs of touching blocks, the rest of the blocks
    /// dropped at random around it) instead of a random drop. Not in
    /// docs/reference.md, which trains on random drops only. Training actors only.
    pub structured_scene_fraction: f64,
    /// Share of those structured scenes that hold the group alone, with no blocks
    /// dropped around it: the scene starts packed, no block can be grasped, and the
    /// pushes that make room are what the episode is about. With dropped blocks around
    /// it the group is reached only after they are cleared, if a drop has not broken
    /// it up. Not in docs/reference.md; 0: every structured group has drops around it.
    pub structured_alone_fraction: f64,
    /// Share of those structured groups turned to one of the jaw's angles (a multiple of
    /// 360°/`num_rotations`, within ±2°) instead of a uniform turn, so that the jaw
    /// meets packed faces exactly square or exactly across their corners, as it does
    /// on arrangements laid out square to the workspace. Not in docs/reference.md;
    /// 0: every turn uniform.
    pub structured_aligned_fraction: f64,
    /// Share of those structured groups whose cuboids (tile, slab, cube, long block)
    /// all rest on another face, turned 90° about their x or their y axis (one of the
    /// two per group, at random): long blocks lying, tiles flat, slabs on an edge or an
    /// end, packed against each other as the upright ones are. Random drops do leave
    /// blocks lying, but never packed. Not in docs/reference.md; 0 (the default: three
    /// seeds trained with 0.5 cleared the test arrangements with the same number of
    /// actions as the defaults' seeds, and completed fewer of them;
    /// docs/results/push-grasp.md): every block rests as its mesh does.
    pub structured_turned_faces_fraction: f64,
    /// Share of a training scene's randomly dropped blocks that are generated compounds
    /// of two to four cuboids (bars, L, T and U shapes, crosses; `armada_envs`'
    /// `sim::generated`) instead of the reference meshes. Not in docs/reference.md,
    /// which trains on its eight meshes only. Training actors only; 0 turns it off.
    pub generated_shape_fraction: f64,
    /// Drop height and the margin kept from the workspace edges (docs/reference.md §3: 0.15, 0.1).
    pub drop_height: f64,
    pub drop_margin: f64,
    /// Block density, kg/m³ (wooden toy blocks).
    pub object_density: f64,
    /// Friction coefficient of blocks, table and fingers.
    pub friction: f64,
    /// Angular damping of blocks (stands in for rolling resistance).
    pub angular_damping: f64,
    /// Natural frequency of contact constraints, Hz (rapier's default is 30).
    pub contact_stiffness_hz: f64,
    /// Physics time step, seconds.
    pub physics_dt: f64,
    /// Settling runs until every block is at rest (speeds below these), at most this many steps.
    pub settle_max_steps: usize,
    pub settle_linear_speed: f64,
    pub settle_angular_speed: f64,
    /// Flange-to-fingertip distance of the gripper, metres.
    pub tcp_offset: f64,
    /// Gripper stroke, metres (seed 000: RG2, 0–85 mm).
    pub gripper_max_opening: f64,
    /// Grip force limit of each finger motor, newtons (seed 000: RG2, 20–235 N).
    pub gripper_force: f64,
    /// Finger closing speed (both fingers together), m/s.
    pub gripper_speed: f64,
    /// Fingertip speed of arm motions near the blocks (descents, pushes, lifts), m/s.
    pub arm_speed: f64,
    /// Fingertip speed of free-space moves (to above a target, and back home), m/s
    /// (UR5: 1 m/s tool speed is within its limits).
    pub transit_speed: f64,
    /// Largest change of any joint in one physics step, radians (UR5: 3.14 rad/s is
    /// 0.013 per 1/240-s step). A motion whose inverse kinematics would jump further
    /// (to another arm configuration, at a joint limit) stops as unreachable: the
    /// kinematic links would otherwise cross the table in one step and throw blocks.
    pub arm_max_joint_step: f64,
    /// Push length and approach height, metres (docs/reference.md §4: 0.10, 0.1).
    pub push_length: f64,
    pub push_approach_height: f64,
    /// Half-width in cells of the window whose maximum sets the push height
    /// (docs/reference.md §4: round(0.01 / 0.002) = 5).
    pub push_window_half_cells: usize,
    /// Fingertip clearance above that maximum, metres.
    pub push_clearance: f64,
    /// Grasp depth below the surface and minimum fingertip height, metres
    /// (docs/reference.md §4: surface − 0.04, at least z_min + 0.02 — that 0.02 is the height of
    /// V-REP's gripper target frame; ours is the fingertip, so it goes lower).
    pub grasp_depth: f64,
    pub grasp_min_height: f64,
    /// Grasp approach and lift height above the target, metres (docs/reference.md §4: 0.15).
    pub grasp_approach_height: f64,
    /// Rotations of the action space: index k means θ = k·360°/n (docs/reference.md §1: 16).
    pub num_rotations: u32,
    /// Change detection (docs/reference.md §5): cells whose height changed by more than
    /// `change_min_m` (and at most `change_max_m`) count; a change is more than
    /// `change_min_cells` of them.
    pub change_min_m: f64,
    pub change_max_m: f64,
    pub change_min_cells: usize,
    /// Rewards (docs/reference.md §5): grasp success, push that changed the scene.
    pub grasp_reward: f64,
    pub push_reward: f64,
    /// Subtracted from an action's reward for each block it moved out of the workspace
    /// (not in REFERENCE, whose push reward pays for any change, this one included; a
    /// block pushed off can no longer be grasped, so the run cannot complete).
    pub left_workspace_penalty: f64,
    /// Reset (docs/reference.md §10): fewer than `reset_min_cells` cells above `reset_height_m`
    /// (training; 10 in testing), or more than `reset_no_change` actions without change.
    pub reset_height_m: f64,
    pub reset_min_cells: usize,
    pub reset_no_change: u32,
    /// Restrict actions to plausible pixels (not in REFERENCE, whose argmax is over every
    /// pixel): grasps on cells higher than `mask_grasp_min_height`, pushes within
    /// `mask_push_radius` of such a cell. Used by the actor's argmax and the learner's
    /// max Q(s′) alike (`armada_nets::action_mask`).
    pub action_mask: bool,
    pub mask_grasp_min_height: f64,
    /// Grasp pixels lie at least this far inside an object (m; 0: on it anywhere).
    pub mask_grasp_inset: f64,
    pub mask_push_radius: f64,
    /// Grasps also need room for both open fingers: no cell under a finger's footprint
    /// (`mask_finger_size` = thickness along the jaw axis, width across it: the
    /// actor's gripper fingers) higher than `mask_finger_clearance` above the
    /// fingertip's target. Not in REFERENCE; its heuristic uses a similar test.
    pub mask_finger_check: bool,
    pub mask_finger_size: [f64; 2],
    /// The footprint grows by this on every side (m).
    pub mask_finger_margin: f64,
    pub mask_finger_clearance: f64,
    /// With the finger check, no cell under the palm (`mask_palm_size`: along the jaw
    /// axis, across it; the actor's gripper) may reach its underside, the fingertip's
    /// target plus `mask_finger_length` (m; 0: off; not in REFERENCE). Without it a
    /// grasp beside a standing long block (10 cm) stops with the palm on that block, and
    /// the trained network repeated such a grasp to the end of a random-clutter run.
    pub mask_palm_size: [f64; 2],
    pub mask_finger_length: f64,
    /// With the finger check, each closing finger must meet a face: where the surface
    /// first rises 1 mm above the fingertips, it stands `mask_contact_min_face` above
    /// them, or climbs `mask_contact_min_rise` more within `mask_contact_run` (m; 0: off; not in
    /// REFERENCE). The defaults ask for a slope of 5/4 = 1/`friction` (51°): two level
    /// fingers squeezing flatter faces press the block down out of the jaw as it lifts.
    /// The trained network repeated a grasp along a novel wedge, one finger on its ramp,
    /// twenty times, and grasps across a prism's 46° faces, each dropped. The run is a
    /// distance along the closing line and the rule reads the 3×3 median of the heights:
    /// counted in line samples (√2 apart on an oblique line) and on raw heights (1 mm of
    /// evaluation depth noise), a turned prism's faces passed, and every grasp across
    /// the held-out packed prisms was dropped.
    pub mask_contact_min_rise: f64,
    pub mask_contact_run: f64,
    /// With the steep-contact check, how far above the fingertips the cell where a
    /// finger first touches must stand to count as a face from the fingertips up
    /// (m; not in REFERENCE); a lower step must climb like a slope. A novel wedge
    /// raised 11 mm on another block at its low end showed a 6 mm step and then its
    /// ramp: the fingers closed under the raised end and dropped it, eleven times.
    pub mask_contact_min_face: f64,
    /// With the steep-contact check, where a finger first touches, the surface's normal
    /// (the heightmap's gradient) must lie within this angle of the direction the
    /// finger closes in (degrees; 0: off; not in REFERENCE). Past the friction cone
    /// (atan 0.8 = 39°) a finger slides along the face it meets: a wedge grasped across
    /// one corner, one finger on its side face and the other on its back, was dropped
    /// during the lift 25 times in 30 novel runs.
    pub mask_contact_max_angle_deg: f64,
    /// When the finger check leaves no grasp: `"push"` (the policy pushes until a push
    /// makes room; its explored actions are pushes and the learner's max Q(s′) is over
    /// pushes) or `"objects"` (grasps anywhere on an object; the network decides). Not
    /// in REFERENCE: without it the trained network kept grasping between packed
    /// blocks, where a finger lands on the neighbour, instead of pushing them apart.
    pub mask_blocked_grasps: BlockedGrasps,
    /// A push must end (`push_length` along its direction) at least this far inside the
    /// workspace (m; 0: off), so that the block it moves is not pushed out. Not in
    /// REFERENCE: the trained network's failed runs ended with blocks pushed out. A
    /// pushed 5 cm block's centre comes to rest about 5 cm past the finger's end (half
    /// its size plus 2–3 cm of sliding at `arm_speed`; test
    /// `a_pushed_block_stays_inside_the_push_edge_margin`), so the margin covers that
    /// and the block's own half size.
    pub mask_push_edge_margin: f64,
    /// With `mask_push_edge_margin`, a push must also leave room between its end and the
    /// workspace edge for every object it drives: the objects on its path and those
    /// touching them ahead, packed in front of the fingertip (not in REFERENCE). Without
    /// it the trained network pushed rows of arches and slabs out over the edge.
    pub mask_push_edge_chain: bool,
    /// A push must run into an object at least this much higher than its fingertip (m;
    /// 0: off; not in REFERENCE). The fingertip moves at the highest cell within
    /// `push_window_half_cells` of the push pixel plus `push_clearance`, so a push that
    /// starts on an object, or within the window of one, rides over it. The trained
    /// network's failed novel-object runs ended repeating such a push, which changes
    /// nothing, at a ring it started on. Along its path a push meets what lies within
    /// the window's half-width of its line, at every angle (a square window's reach
    /// across an oblique line is up to √2 wider; 55% of the tested pushes at 45° had
    /// changed nothing, against 19% along the axes).
    pub mask_push_min_contact: f64,
    /// With `mask_push_min_contact`: half-side of the closed fingers' square footprint
    /// (metres; 0: the window alone; not in REFERENCE). The fingertip descends at the
    /// push pixel turned by θ, guarded: where a corner of that turned square, which
    /// reaches √2 times its half-side at 45°, lands on a block beside the window, the
    /// fingertip stops on the block and the push rides over it. The start height is the
    /// higher of the window's and the turned footprint's. 0.0115: the 2 cm square of the
    /// two closed fingers plus the 1.5 mm touch distance of the guard. Pushes at 22.5° and
    /// 67.5° had started 1–1.6 cm from packed long blocks and changed nothing, three
    /// times in a row (docs/results/push-grasp.md).
    pub mask_push_footprint: f64,
    /// With `mask_push_min_contact`: how far either side of a push's centre line the
    /// object it meets may lie (metres; not in REFERENCE; default 0.01, the fingers'
    /// whole half-width). The closed fingers reach 1 cm each side
    /// (`push_window_half_cells`); an object met only by their outer 4 mm is grazed, and
    /// a push that runs beside a face, parallel to it, slides along it and moves
    /// nothing. At 0.006 the mask forbids 79 of the 98 logged arrangement pushes of one
    /// trained seed that changed nothing, and 21 of the 718 that changed the scene; but
    /// two seeds trained with it completed 28 and 29 of 30 random-clutter runs, against
    /// 30 for each of three without it, so the default stays at the whole half-width
    /// (docs/results/push-grasp.md).
    pub mask_push_contact_half_width: f64,
    /// When no grasp on an object has room for the fingers, allow grasps at pixels off
    /// the objects whose closing span meets an object on both sides of the pixel and
    /// whose fingers (without the margin) land free: a ring, cup or cross grasped
    /// across its hole. Not in REFERENCE; off by default: isolated rings, cups and
    /// crosses make the scene push-only without it, but with it the learned policy and
    /// the masked random grasp also grasp far more often in packed arrangements and
    /// fail (docs/results/push-grasp.md: arrangements' raw grasp success 65.9% → 37.0%).
    pub mask_enclosing_grasps: bool,
    /// When no grasp on an object has room for the fingers with `mask_finger_margin`
    /// and `mask_grasp_inset`, allow those that have room with the smaller
    /// `mask_part_grasp_margin` and `mask_part_grasp_inset` (the scripted oracle's
    /// 3 mm margin) before the scene turns push-only: a grasp of one part of an
    /// object, a ring's bar with one finger in its hole, a cup's wall, a cross's arm.
    /// Not in REFERENCE. Without it isolated rings and cups always, and crosses mostly,
    /// leave a push-only scene, which no push changes (test
    /// `masked_grasps_of_isolated_novel_shapes`). With the face check on, these grasps
    /// lie within `mask_part_grasp_max_angle_deg` of a face normal: at 22.5° the fingers
    /// fit beside a packed group's corner with the smaller margin, and close on its
    /// edges (the hard arrangements' raw grasp success 96.7% → 54.2% at 30°,
    /// docs/results/push-grasp.md).
    pub mask_part_grasps: bool,
    pub mask_part_grasp_margin: f64,
    pub mask_part_grasp_inset: f64,
    pub mask_part_grasp_max_angle_deg: f64,
    /// With the part grasps, cells more than this above the grasp pixel's surface keep
    /// the full `mask_finger_margin` from the finger footprints (m; 0: off, the default;
    /// not in REFERENCE). The small margin fits a finger beside the grasped part's own
    /// walls (a ring's bar, a cup's wall); beside a taller neighbour the descending
    /// finger met its top edge: a novel L grasped across an arm, beside a raised wedge
    /// 21 mm higher, stopped its descent on the wedge eleven times in a row. At 0.01 the
    /// three default seeds' novel-object grasp success rose from 88.3% to 90.7% with the
    /// same 79 of 90 runs completed, random clutter and the arrangements unchanged, and
    /// the masked random grasp's fell from 89.4% to 83.4%: off by default
    /// (docs/results/push-grasp.md, "Part grasps beside a taller neighbour").
    pub mask_part_grasp_taller_step: f64,
    /// Grasps square to the block faces (not in REFERENCE): where the block edges within
    /// `mask_face_window` (m, a square around the grasp point) agree on one orientation
    /// modulo 90° (coherence at least `mask_face_min_coherence`, 0–1), a grasp whose jaw
    /// axis is more than `mask_face_max_angle_deg` from the nearest face normal is
    /// masked. Closed at 45° to a block's faces the fingers meet its vertical edges, and
    /// the grasp holds only when the block can turn square to the jaws, which a touching
    /// neighbour prevents. 0: off. At 30° the trained checkpoints' raw grasp success on
    /// the hard arrangements rose from 64–72% to 96–97% (docs/results/push-grasp.md,
    /// "The face check").
    pub mask_face_max_angle_deg: f64,
    pub mask_face_min_coherence: f64,
    pub mask_face_window: f64,
}

impl Default for PushGraspSimConfig {
    fn default() -> Self {
        Self {
            workspace_x: [-0.724, -0.276],
            workspace_y: [-0.224, 0.224],
            workspace_z: [-0.0001, 0.4],
            heightmap_resolution: 0.002,
            camera_width: 640,
            camera_height: 480,
            camera_fx: 618.62,
            camera_fy: 618.62,
            camera_cx: 320.0,
            camera_cy: 240.0,
            camera_eye: [-1.0, 0.0, 0.5],
            camera_target: [-0.5, 0.0, 0.0],
            extra_camera_eyes: vec![[-0.4, 0.0, 0.8]],
            depth_noise_std: 0.0,
            num_objects: 10,
            structured_scene_fraction: 0.5,
            structured_alone_fraction: 0.5,
            structured_aligned_fraction: 0.0,
            structured_turned_faces_fraction: 0.0,
            generated_shape_fraction: 0.0,
            drop_height: 0.15,
            drop_margin: 0.1,
            object_density: 700.0,
            friction: 0.8,
            angular_damping: 1.0,
            contact_stiffness_hz: 120.0,
            physics_dt: 1.0 / 240.0,
            settle_max_steps: 4000,
            settle_linear_speed: 0.002,
            settle_angular_speed: 0.02,
            tcp_offset: 0.2,
            gripper_max_opening: 0.085,
            gripper_force: 40.0,
            gripper_speed: 0.1,
            arm_speed: 0.5,
            transit_speed: 1.0,
            arm_max_joint_step: 0.2,
            push_length: 0.10,
            push_approach_height: 0.10,
            push_window_half_cells: 5,
            push_clearance: 0.004,
            grasp_depth: 0.04,
            grasp_min_height: 0.005,
            grasp_approach_height: 0.15,
            num_rotations: 16,
            change_min_m: 0.01,
            change_max_m: 0.3,
            change_min_cells: 300,
            grasp_reward: 1.0,
            push_reward: 0.5,
            left_workspace_penalty: 0.5,
            reset_height_m: 0.02,
            reset_min_cells: 300,
            reset_no_change: 10,
            action_mask: true,
            mask_grasp_min_height: 0.01,
            mask_grasp_inset: 0.008,
            mask_push_radius: 0.05,
            mask_finger_check: true,
            mask_finger_size: [0.01, 0.02],
            mask_finger_margin: 0.008,
            mask_finger_clearance: 0.01,
            mask_palm_size: [0.115, 0.04],
            mask_finger_length: 0.05,
            mask_contact_min_rise: 0.005,
            mask_contact_run: 0.004,
            mask_contact_min_face: 0.01,
            mask_contact_max_angle_deg: 45.0,
            mask_blocked_grasps: BlockedGrasps::Push,
            mask_push_edge_margin: 0.10,
            mask_push_edge_chain: true,
            mask_push_min_contact: 0.01,
            mask_push_footprint: 0.0115,
            mask_push_contact_half_width: 0.01,
            mask_enclosing_grasps: false,
            mask_part_grasps: true,
            mask_part_grasp_margin: 0.003,
            mask_part_grasp_inset: 0.002,
            mask_part_grasp_max_angle_deg: 12.0,
            mask_part_grasp_taller_step: 0.0,
            mask_face_max_angle_deg: 30.0,
            mask_face_min_coherence: 0.5,
            mask_face_window: 0.06,
        }
    }
}

impl PushGraspSimConfig {
    /// Heightmap (rows, cols): rows index y, columns x (docs/reference.md §2: 224 × 224).
    pub fn heightmap_shape(&self) -> (usize, usize) {
        let res = self.heightmap_resolution;
        (
            ((self.workspace_y[1] - self.workspace_y[0]) / res).round() as usize,
            ((self.workspace_x[1] - self.workspace_x[0]) / res).round() as usize,
        )
    }

    /// The action mask in heightmap units, None when `action_mask` is off.
    pub fn action_mask_params(&self) -> Option<ActionMaskParams> {
        self.action_mask.then(|| ActionMaskParams {
            grasp_min_height_m: self.mask_grasp_min_height as f32,
            grasp_inset_cells: (self.mask_grasp_inset / self.heightmap_resolution).round() as usize,
            push_radius_cells: (self.mask_push_radius / self.heightmap_resolution).round() as usize,
            rotations: self.num_rotations as usize,
            fingers: self.mask_finger_check.then(|| {
                let res = self.heightmap_resolution;
                let (inner, m) = (self.gripper_max_opening / 2.0, self.mask_finger_margin);
                FingerCheck {
                    along_cells: [
                        ((inner - m).max(0.0) / res) as f32,
                        ((inner + self.mask_finger_size[0] + m) / res) as f32,
                    ],
                    half_width_cells: ((self.mask_finger_size[1] / 2.0 + m) / res) as f32,
                    depth_m: self.grasp_depth as f32,
                    min_tip_m: self.grasp_min_height as f32,
                    clearance_m: self.mask_finger_clearance as f32,
                    margin_cells: (m / res) as f32,
                    palm: (self.mask_palm_size[0] > 0.0 && self.mask_palm_size[1] > 0.0).then(
                        || PalmCheck {
                            half_cells: [
                                (self.mask_palm_size[0] / 2.0 / res) as f32,
                                (self.mask_palm_size[1] / 2.0 / res) as f32,
                            ],
                            finger_length_m: self.mask_finger_length as f32,
                        },
                    ),
                    steep_contact: (self.mask_contact_min_rise > 0.0).then(|| SteepContact {
                        run_cells: (self.mask_contact_run / res) as f32,
                        // One millimetre: the depth noise of the evaluation captures.
                        touch_m: 0.001,
                        rise_m: self.mask_contact_min_rise as f32,
                        face_m: self.mask_contact_min_face as f32,
                        max_normal_angle_rad: (self.mask_contact_max_angle_deg > 0.0)
                            .then(|| self.mask_contact_max_angle_deg.to_radians() as f32),
                    }),
                }
            }),
            blocked: self.mask_blocked_grasps,
            enclosing: self.mask_enclosing_grasps,
            part_grasps: self.mask_part_grasps.then(|| PartGrasps {
                margin_cells: (self.mask_part_grasp_margin / self.heightmap_resolution) as f32,
                inset_cells: (self.mask_part_grasp_inset / self.heightmap_resolution).round()
                    as usize,
                max_angle_rad: self.mask_part_grasp_max_angle_deg.to_radians() as f32,
                taller_step_m: (self.mask_part_grasp_taller_step > 0.0)
                    .then_some(self.mask_part_grasp_taller_step as f32),
            }),
            faces: (self.mask_face_max_angle_deg > 0.0).then(|| FaceCheck {
                max_angle_rad: self.mask_face_max_angle_deg.to_radians() as f32,
                min_coherence: self.mask_face_min_coherence as f32,
                window_cells: (self.mask_face_window / self.heightmap_resolution).round() as usize,
                // A step of half the grasp mask's object height (`mask_grasp_min_height`).
                edge_step_m: (self.mask_grasp_min_height / 2.0) as f32,
            }),
            push_edge: (self.mask_push_edge_margin > 0.0).then(|| PushEdge {
                length_cells: (self.push_length / self.heightmap_resolution) as f32,
                margin_cells: (self.mask_push_edge_margin / self.heightmap_resolution) as f32,
                chain: self.mask_push_edge_chain.then_some(PushChain {
                    window_half_cells: self.push_window_half_cells,
                    min_height_m: self.mask_grasp_min_height as f32,
                }),
            }),
            push_contact: (self.mask_push_min_contact > 0.0).then(|| PushContact {
                window_half_cells: self.push_window_half_cells,
                clearance_m: self.push_clearance as f32,
                length_cells: (self.push_length / self.heightmap_resolution) as f32,
                rise_m: self.mask_push_min_contact as f32,
                footprint_half_cells: (self.mask_push_footprint / self.heightmap_resolution) as f32,
                reach_half_cells: ((self.mask_push_contact_half_width / self.heightmap_resolution)
                    .round() as usize)
                    .max(1),
            }),
        })
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let bad = |k: &str, r: &str| ConfigError::Invalid {
            key: format!("sim.push-grasp.{k}"),
            reason: r.into(),
        };
        for (k, r) in [
            ("workspace_x", self.workspace_x),
            ("workspace_y", self.workspace_y),
            ("workspace_z", self.workspace_z),
        ] {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1]) {
                return Err(bad(k, "must be [min, max] with min < max"));
            }
        }
        if !(self.heightmap_resolution > 0.0 && self.heightmap_resolution < 0.1) {
            return Err(bad("heightmap_resolution", "must be in (0, 0.1) m"));
        }
        if self.camera_width == 0
            || self.camera_height == 0
            || self.camera_width > 8192
            || self.camera_height > 8192
        {
            return Err(bad("camera_width", "image sides must be in 1..=8192"));
        }
        if !(self.camera_fx > 0.0 && self.camera_fy > 0.0) {
            return Err(bad("camera_fx", "focal lengths must be > 0"));
        }
        if self.camera_eye == self.camera_target {
            return Err(bad("camera_target", "must differ from camera_eye"));
        }
        if self.extra_camera_eyes.len() > 4 {
            return Err(bad("extra_camera_eyes", "at most 4 further cameras"));
        }
        for eye in &self.extra_camera_eyes {
            if !eye.iter().all(|x| x.is_finite()) || *eye == self.camera_target {
                return Err(bad(
                    "extra_camera_eyes",
                    "each eye must be finite and differ from camera_target",
                ));
            }
        }
        if !(self.depth_noise_std >= 0.0 && self.depth_noise_std < 0.1) {
            return Err(bad("depth_noise_std", "must be in [0, 0.1) m"));
        }
        if !(self.mask_grasp_min_height >= 0.0 && self.mask_grasp_min_height < 0.3) {
            return Err(bad("mask_grasp_min_height", "must be in [0, 0.3) m"));
        }
        if !(self.mask_push_radius >= 0.0 && self.mask_push_radius <= 0.5) {
            return Err(bad("mask_push_radius", "must be in [0, 0.5] m"));
        }
        if !(self.mask_grasp_inset >= 0.0 && self.mask_grasp_inset <= 0.05) {
            return Err(bad("mask_grasp_inset", "must be in [0, 0.05] m"));
        }
        if !self
            .mask_finger_size
            .iter()
            .all(|v| (0.0..=0.1).contains(v))
        {
            return Err(bad("mask_finger_size", "must be in [0, 0.1] m each"));
        }
        if !(self.mask_finger_margin >= 0.0 && self.mask_finger_margin <= 0.05) {
            return Err(bad("mask_finger_margin", "must be in [0, 0.05] m"));
        }
        if !(self.mask_part_grasp_margin >= 0.0 && self.mask_part_grasp_margin <= 0.05) {
            return Err(bad("mask_part_grasp_margin", "must be in [0, 0.05] m"));
        }
        if !(self.mask_part_grasp_inset >= 0.0 && self.mask_part_grasp_inset <= 0.05) {
            return Err(bad("mask_part_grasp_inset", "must be in [0, 0.05] m"));
        }
        if !(self.mask_part_grasp_max_angle_deg >= 0.0
            && self.mask_part_grasp_max_angle_deg <= 90.0)
        {
            return Err(bad(
                "mask_part_grasp_max_angle_deg",
                "must be in [0, 90] degrees",
            ));
        }
        if !(self.mask_part_grasp_taller_step >= 0.0 && self.mask_part_grasp_taller_step <= 0.3) {
            return Err(bad("mask_part_grasp_taller_step", "must be in [0, 0.3] m"));
        }
        if !(self.mask_push_edge_margin >= 0.0 && self.mask_push_edge_margin <= 0.2) {
            return Err(bad("mask_push_edge_margin", "must be in [0, 0.2] m"));
        }
        if !(self.mask_push_footprint >= 0.0 && self.mask_push_footprint <= 0.05) {
            return Err(bad("mask_push_footprint", "must be in [0, 0.05] m"));
        }
        if !(self.mask_push_contact_half_width > 0.0 && self.mask_push_contact_half_width <= 0.05) {
            return Err(bad(
                "mask_push_contact_half_width",
                "must be in (0, 0.05] m",
            ));
        }
        if !(self.mask_push_min_contact >= 0.0 && self.mask_push_min_contact <= 0.2) {
            return Err(bad("mask_push_min_contact", "must be in [0, 0.2] m"));
        }
        if !self.mask_palm_size.iter().all(|v| (0.0..=0.5).contains(v)) {
            return Err(bad("mask_palm_size", "sides must be in [0, 0.5] m"));
        }
        if !(self.mask_finger_length > 0.0 && self.mask_finger_length <= 0.3) {
            return Err(bad("mask_finger_length", "must be in (0, 0.3] m"));
        }
        let run_ok = self.mask_contact_run > 0.0 && self.mask_contact_run <= 0.05;
        if !((0.0..=0.1).contains(&self.mask_contact_min_rise) && run_ok) {
            return Err(bad(
                "mask_contact_min_rise",
                "rise must be in [0, 0.1] m and mask_contact_run in (0, 0.05] m",
            ));
        }
        if !(0.0..=90.0).contains(&self.mask_contact_max_angle_deg) {
            return Err(bad(
                "mask_contact_max_angle_deg",
                "must be in [0, 90] degrees",
            ));
        }
        if !(0.0..=0.1).contains(&self.mask_contact_min_face) {
            return Err(bad("mask_contact_min_face", "must be in [0, 0.1] m"));
        }
        if !(self.mask_finger_clearance >= 0.0 && self.mask_finger_clearance <= 0.3) {
            return Err(bad("mask_finger_clearance", "must be in [0, 0.3] m"));
        }
        if !(self.mask_face_max_angle_deg >= 0.0 && self.mask_face_max_angle_deg <= 45.0) {
            return Err(bad(
                "mask_face_max_angle_deg",
                "must be in [0, 45] degrees (0: off)",
            ));
        }
        if !(self.mask_face_min_coherence >= 0.0 && self.mask_face_min_coherence <= 1.0) {
            return Err(bad("mask_face_min_coherence", "must be in [0, 1]"));
        }
        if !(self.mask_face_window >= 0.004 && self.mask_face_window <= 0.2) {
            return Err(bad("mask_face_window", "must be in [0.004, 0.2] m"));
        }
        if self.num_rotations == 0
            || self.num_rotations > 64
            || !self.num_rotations.is_multiple_of(2)
        {
            return Err(bad("num_rotations", "must be even and in 2..=64"));
        }
        if self.num_objects > 100 {
            return Err(bad("num_objects", "at most 100"));
        }
        if !(0.0..=1.0).contains(&self.structured_scene_fraction) {
            return Err(bad("structured_scene_fraction", "must be in [0, 1]"));
        }
        if !(0.0..=1.0).contains(&self.structured_alone_fraction) {
            return Err(bad("structured_alone_fraction", "must be in [0, 1]"));
        }
        if !(0.0..=1.0).contains(&self.structured_aligned_fraction) {
            return Err(bad("structured_aligned_fraction", "must be in [0, 1]"));
        }
        if !(0.0..=1.0).contains(&self.structured_turned_faces_fraction) {
            return Err(bad("structured_turned_faces_fraction", "must be in [0, 1]"));
        }
        if !(0.0..=1.0).contains(&self.generated_shape_fraction) {
            return Err(bad("generated_shape_fraction", "must be in [0, 1]"));
        }
        if !(self.physics_dt > 0.0 && self.physics_dt <= 0.05) {
            return Err(bad("physics_dt", "must be in (0, 0.05] s"));
        }
        if !(self.friction >= 0.0 && self.object_density > 0.0) {
            return Err(bad("friction", "friction ≥ 0 and density > 0"));
        }
        if !(self.arm_speed > 0.0 && self.transit_speed > 0.0 && self.gripper_speed > 0.0) {
            return Err(bad(
                "arm_speed",
                "arm, transit and gripper speeds must be > 0",
            ));
        }
        Ok(())
    }
}

/// Identity of a training run and where its files go.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Run id: every Zenoh key lives under `armada/<id>/`, so two runs never mix.
    pub id: String,
    /// Folder that holds `<id>/` (config, logs, checkpoints, replay data).
    pub dir: PathBuf,
    /// Master seed; each actor derives its own from it.
    pub seed: u64,
    /// Threads each candle operation may use, set once at process start (the
    /// environment variable `RAYON_NUM_THREADS`, when set, wins). 1 by default: on
    /// this project's 2-core machine every network unit measured faster on one thread
    /// than on two (README, "Compute settings"), and in `train` the actor and the learner
    /// each run on their own core. 0: one per core (candle's default).
    pub compute_threads: usize,
    /// Threads the fused network ops (NatureCNN's convolutions) split each batch over,
    /// meeting once per op (`nets::op_threads`); 0: one per core. 1 by default, for the
    /// same reason as `compute_threads`; 2 uses the second core in `bench` and in a
    /// learner process of its own.
    pub op_threads: usize,
    /// Flush subnormal floats to zero in every thread (`denormals`): in long SAC runs
    /// they made the learner's update 1.7× slower.
    pub flush_denormals: bool,
    /// Let the allocator keep freed memory for reuse instead of returning it to the
    /// system at once (glibc only; `armada`'s `process::keep_freed_memory`).
    pub keep_freed_memory: bool,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            id: "default".into(),
            dir: PathBuf::from("runs"),
            seed: 1,
            compute_threads: 1,
            op_threads: 1,
            flush_denormals: true,
            keep_freed_memory: true,
        }
    }
}

/// How a process joins the Zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BusMode {
    /// No network endpoints, scouting off: all roles in one process share one session.
    InProcess,
    /// Zenoh peer: connects to and accepts other peers directly.
    Peer,
    /// Zenoh client: talks only to the router or peer it connects to.
    Client,
    /// Zenoh router: routes for clients (a replay can serve as the router).
    Router,
}

/// Zenoh session settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BusConfig {
    pub mode: BusMode,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447`.
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Multicast scouting (peer discovery on a LAN). Off: endpoints are explicit.
    pub multicast_scouting: bool,
    /// Published messages larger than this are split into chunks and reassembled.
    pub chunk_bytes: usize,
    /// Largest message (after reassembly) a receiver accepts; bigger ones are rejected.
    pub max_message_bytes: usize,
    /// Incomplete chunked messages are dropped after this many seconds.
    pub chunk_timeout_s: f64,
    /// Bytes of incomplete chunked messages one subscription holds at most; pieces
    /// beyond it are refused (`reason="over_budget"`). At least `max_message_bytes`.
    pub reassembly_budget_bytes: usize,
    /// Raw Zenoh settings, `key = "JSON5 value"`, applied last (as `--zenoh KEY=JSON5`).
    pub zenoh: BTreeMap<String, String>,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            mode: BusMode::Peer,
            connect: vec![],
            listen: vec![],
            multicast_scouting: false,
            chunk_bytes: 4 << 20,
            max_message_bytes: 512 << 20,
            chunk_timeout_s: 30.0,
            reassembly_budget_bytes: (512 << 20) + (8 << 20),
            zenoh: BTreeMap::new(),
        }
    }
}

/// Prometheus endpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetricsConfig {
    /// Address of `/metrics`; port 0 picks a free port (logged at start); "" disables.
    pub addr: String,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            addr: "127.0.0.1:0".into(),
        }
    }
}

/// When the replay log is forced to disk before transitions are acknowledged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FsyncPolicy {
    /// fsync after every group of inserts, before acknowledging them (survives power loss).
    Always,
    /// Write to the OS, acknowledge, fsync every `fsync_interval_ms` (survives a process crash).
    Interval,
    /// Never fsync explicitly (the OS decides; survives a process crash only).
    Never,
}

/// How a table picks items.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SamplerKind {
    /// Proportional prioritisation, P(i) = p_i^α / Σ p^α (Schaul et al. 2016).
    Prioritized,
    /// Every stored item equally likely; IS weights are 1.
    Uniform,
}

/// One replay table. Each task has its own defaults; a file may set any subset of keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableConfig {
    /// Items held; the oldest is evicted (FIFO) beyond this.
    pub capacity: usize,
    pub sampler: SamplerKind,
    /// α: priority exponent of the prioritised sampler.
    pub priority_exponent: f64,
    /// β at the start; annealed linearly to 1 over `importance_anneal_samples` sampled items.
    pub importance_exponent: f64,
    pub importance_anneal_samples: u64,
    /// Sampling waits until the table holds this many items.
    pub min_size_to_sample: usize,
    /// Target sampled items per inserted item (Reverb's SampleToInsertRatio).
    pub samples_per_insert: f64,
    /// Allowed deviation from the target, in sampled items; sampling beyond it waits.
    pub error_buffer: f64,
    /// Added to |TD error| so no item's priority is exactly zero.
    pub priority_epsilon: f64,
}

impl TableConfig {
    /// Push-grasp: docs/reference.md §9 replays by surprise; we use proportional PER over |TD|.
    /// The reference takes one replayed update per real transition (§7 "Schedule"),
    /// hence two sampled items per insert.
    pub fn push_grasp_default() -> Self {
        Self {
            capacity: 20_000,
            sampler: SamplerKind::Prioritized,
            priority_exponent: 0.6,
            importance_exponent: 0.4,
            importance_anneal_samples: 10_000,
            min_size_to_sample: 4,
            samples_per_insert: 1.0,
            error_buffer: 200.0,
            priority_epsilon: 1e-3,
        }
    }

    /// Pick-place: stable-baselines3 SAC's uniform buffer and one gradient step per
    /// environment step, with batch 64 (SB3: 256), i.e. 64 sampled items per insert.
    pub fn pick_place_default() -> Self {
        Self {
            capacity: 100_000,
            sampler: SamplerKind::Uniform,
            priority_exponent: 0.6,
            importance_exponent: 0.4,
            importance_anneal_samples: 1_000_000,
            min_size_to_sample: 64,
            samples_per_insert: 64.0,
            error_buffer: 64.0 * 1000.0,
            priority_epsilon: 1e-6,
        }
    }

    fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, reason: &str| ConfigError::Invalid {
            key: format!("{prefix}.{field}"),
            reason: reason.into(),
        };
        if self.capacity == 0 || self.capacity > u32::MAX as usize {
            return Err(bad("capacity", "must be in 1..=4294967295"));
        }
        if !(self.priority_exponent.is_finite() && self.priority_exponent >= 0.0) {
            return Err(bad("priority_exponent", "must be a finite number ≥ 0"));
        }
        if !(0.0..=1.0).contains(&self.importance_exponent) {
            return Err(bad("importance_exponent", "must be in [0, 1]"));
        }
        if self.min_size_to_sample == 0 || self.min_size_to_sample > self.capacity {
            return Err(bad("min_size_to_sample", "must be in 1..=capacity"));
        }
        if !(self.samples_per_insert.is_finite() && self.samples_per_insert > 0.0) {
            return Err(bad("samples_per_insert", "must be a finite number > 0"));
        }
        if !(self.error_buffer.is_finite() && self.error_buffer >= 1.0) {
            return Err(bad(
                "error_buffer",
                "must be ≥ 1 (a smaller buffer deadlocks sampling)",
            ));
        }
        if !(self.priority_epsilon.is_finite() && self.priority_epsilon > 0.0) {
            return Err(bad("priority_epsilon", "must be a finite number > 0"));
        }
        Ok(())
    }
}

/// Replay service settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayConfig {
    /// Folder of segment logs and snapshots; "" means `<run.dir>/<run.id>/replay`.
    pub data_dir: PathBuf,
    pub fsync: FsyncPolicy,
    /// With `fsync = "interval"`: milliseconds between forced syncs.
    pub fsync_interval_ms: u64,
    /// Group commit: inserts are written and acknowledged together at most this many
    /// microseconds after the first of a group arrived.
    pub commit_interval_us: u64,
    /// A new log segment starts once the current one reaches this size.
    pub segment_bytes: u64,
    /// Seconds between snapshots of priorities and rate-limiter state.
    pub snapshot_interval_s: f64,
    /// A sample request waits at most this long for the rate limiter before a "retry" reply.
    pub sample_timeout_ms: u64,
    /// Open episodes remembered per table (their last observation, for shared observations).
    pub max_open_episodes: usize,
    /// Senders whose sequence numbers a table remembers; beyond this the one idle the
    /// longest is forgotten (its items stay; were it to return, its next transition
    /// starts it afresh), so forged sender ids cannot grow the map without bound.
    pub max_senders: usize,
    #[serde(
        rename = "push-grasp",
        default = "TableConfig::push_grasp_default",
        deserialize_with = "de_push_grasp_table"
    )]
    pub push_grasp: TableConfig,
    #[serde(
        rename = "pick-place",
        default = "TableConfig::pick_place_default",
        deserialize_with = "de_pick_place_table"
    )]
    pub pick_place: TableConfig,
}

/// A table section as written in a file: any subset of keys, laid over a task's defaults.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PartialTable {
    capacity: Option<usize>,
    sampler: Option<SamplerKind>,
    priority_exponent: Option<f64>,
    importance_exponent: Option<f64>,
    importance_anneal_samples: Option<u64>,
    min_size_to_sample: Option<usize>,
    samples_per_insert: Option<f64>,
    error_buffer: Option<f64>,
    priority_epsilon: Option<f64>,
}

impl PartialTable {
    fn over(self, d: TableConfig) -> TableConfig {
        TableConfig {
            capacity: self.capacity.unwrap_or(d.capacity),
            sampler: self.sampler.unwrap_or(d.sampler),
            priority_exponent: self.priority_exponent.unwrap_or(d.priority_exponent),
            importance_exponent: self.importance_exponent.unwrap_or(d.importance_exponent),
            importance_anneal_samples: self
                .importance_anneal_samples
                .unwrap_or(d.importance_anneal_samples),
            min_size_to_sample: self.min_size_to_sample.unwrap_or(d.min_size_to_sample),
            samples_per_insert: self.samples_per_insert.unwrap_or(d.samples_per_insert),
            error_buffer: self.error_buffer.unwrap_or(d.error_buffer),
            priority_epsilon: self.priority_epsilon.unwrap_or(d.priority_epsilon),
        }
    }
}

fn de_push_grasp_table<'de, D: serde::Deserializer<'de>>(d: D) -> Result<TableConfig, D::Error> {
    Ok(PartialTable::deserialize(d)?.over(TableConfig::push_grasp_default()))
}

fn de_pick_place_table<'de, D: serde::Deserializer<'de>>(d: D) -> Result<TableConfig, D::Error> {
    Ok(PartialTable::deserialize(d)?.over(TableConfig::pick_place_default()))
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            data_dir: PathBuf::new(),
            fsync: FsyncPolicy::Interval,
            fsync_interval_ms: 200,
            commit_interval_us: 1_000,
            segment_bytes: 256 << 20,
            snapshot_interval_s: 30.0,
            sample_timeout_ms: 2_000,
            max_open_episodes: 4_096,
            max_senders: 1_024,
            push_grasp: TableConfig::push_grasp_default(),
            pick_place: TableConfig::pick_place_default(),
        }
    }
}

impl ReplayConfig {
    /// The table configuration of a task.
    pub fn table(&self, task: Task) -> &TableConfig {
        match task {
            Task::PushGrasp => &self.push_grasp,
            Task::PickPlace => &self.pick_place,
        }
    }
}

/// Actor-side sender of transitions (sequence numbers, outbox, resend).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdderConfig {
    /// Unacknowledged transitions kept for resending; a full outbox makes the actor wait.
    pub outbox_capacity: usize,
    /// Unacknowledged transitions older than this are sent again.
    pub resend_after_ms: u64,
}

impl Default for AdderConfig {
    fn default() -> Self {
        Self {
            outbox_capacity: 4_096,
            resend_after_ms: 2_000,
        }
    }
}

impl Config {
    /// Loads a TOML file (missing keys take their defaults).
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.into(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Loads an optional file, then applies `KEY=VALUE` overrides (dotted keys, TOML values;
    /// a value that is not valid TOML is taken as a string).
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Self, ConfigError> {
        let base = match path {
            Some(p) => Self::from_file(p)?,
            None => Self::default(),
        };
        if overrides.is_empty() {
            return Ok(base);
        }
        base.with_overrides(overrides)
    }

    /// Returns a copy with `KEY=VALUE` overrides applied and validated.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Self, ConfigError> {
        let mut tree = toml::Table::try_from(self).map_err(|e| ConfigError::Parse {
            origin: "current configuration".into(),
            message: e.to_string(),
        })?;
        let reference = toml::Table::try_from(Config::default()).expect("defaults serialise");
        for item in overrides {
            let (key, raw) = item
                .split_once('=')
                .ok_or_else(|| ConfigError::BadOverride(item.clone()))?;
            let key = key.trim();
            if key.is_empty() {
                return Err(ConfigError::BadOverride(item.clone()));
            }
            let value = parse_value(raw.trim());
            set_path(&mut tree, &reference, key, value)?;
        }
        let cfg: Config = tree
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse {
                origin: "overrides".into(),
                message: e.to_string(),
            })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks values that serde's types cannot express.
    pub fn validate(&self) -> Result<(), ConfigError> {
        crate::keys::validate_run_id(&self.run.id).map_err(|reason| ConfigError::Invalid {
            key: "run.id".into(),
            reason,
        })?;
        if self.bus.chunk_bytes < 1024 {
            return Err(ConfigError::Invalid {
                key: "bus.chunk_bytes".into(),
                reason: "must be ≥ 1024".into(),
            });
        }
        if self.bus.max_message_bytes < self.bus.chunk_bytes {
            return Err(ConfigError::Invalid {
                key: "bus.max_message_bytes".into(),
                reason: "must be ≥ bus.chunk_bytes".into(),
            });
        }
        if self.bus.reassembly_budget_bytes < self.bus.max_message_bytes {
            return Err(ConfigError::Invalid {
                key: "bus.reassembly_budget_bytes".into(),
                reason: "must be ≥ bus.max_message_bytes (a smaller budget refuses the largest messages)".into(),
            });
        }
        if !(self.bus.chunk_timeout_s.is_finite() && self.bus.chunk_timeout_s > 0.0) {
            return Err(ConfigError::Invalid {
                key: "bus.chunk_timeout_s".into(),
                reason: "must be > 0".into(),
            });
        }
        if self.bus.mode == BusMode::InProcess
            && (!self.bus.connect.is_empty() || !self.bus.listen.is_empty())
        {
            return Err(ConfigError::Invalid {
                key: "bus.mode".into(),
                reason: "`in-process` takes no connect or listen endpoints".into(),
            });
        }
        if !self.metrics.addr.is_empty()
            && self.metrics.addr.parse::<std::net::SocketAddr>().is_err()
        {
            return Err(ConfigError::Invalid {
                key: "metrics.addr".into(),
                reason: format!(
                    "`{}` is not HOST:PORT (e.g. 127.0.0.1:9464)",
                    self.metrics.addr
                ),
            });
        }
        if self.replay.segment_bytes < 4096 {
            return Err(ConfigError::Invalid {
                key: "replay.segment_bytes".into(),
                reason: "must be ≥ 4096".into(),
            });
        }
        if !(self.replay.snapshot_interval_s.is_finite() && self.replay.snapshot_interval_s > 0.0) {
            return Err(ConfigError::Invalid {
                key: "replay.snapshot_interval_s".into(),
                reason: "must be > 0".into(),
            });
        }
        if self.replay.max_senders == 0 {
            return Err(ConfigError::Invalid {
                key: "replay.max_senders".into(),
                reason: "must be ≥ 1".into(),
            });
        }
        if self.replay.max_open_episodes == 0 {
            return Err(ConfigError::Invalid {
                key: "replay.max_open_episodes".into(),
                reason: "must be ≥ 1".into(),
            });
        }
        self.sim.push_grasp.validate()?;
        self.sim.pick_place.validate()?;
        self.eval.validate()?;
        learning::validate(&self.net, &self.learner, &self.actor, &self.train)?;
        self.replay.push_grasp.validate("replay.push-grasp")?;
        self.replay.pick_place.validate("replay.pick-place")?;
        if self.adder.outbox_capacity == 0 {
            return Err(ConfigError::Invalid {
                key: "adder.outbox_capacity".into(),
                reason: "must be ≥ 1".into(),
            });
        }
        Ok(())
    }

    /// Defaults for a peer of run `run_id` that connects to `127.0.0.1:<port>`, without a
    /// metrics endpoint (benchmarks and tests that drive another process).
    pub fn loopback_peer(run_id: &str, port: u16) -> Self {
        let mut cfg = Config::default();
        cfg.run.id = run_id.into();
        cfg.bus.mode = BusMode::Peer;
        cfg.bus.connect = vec![format!("tcp/127.0.0.1:{port}")];
        cfg.metrics.addr.clear();
        cfg
    }

    /// The run folder, `<run.dir>/<run.id>`.
    pub fn run_path(&self) -> PathBuf {
        self.run.dir.join(&self.run.id)
    }

    /// The replay data folder (explicit, or inside the run folder).
    pub fn replay_data_dir(&self) -> PathBuf {
        if self.replay.data_dir.as_os_str().is_empty() {
            self.run_path().join("replay")
        } else {
            self.replay.data_dir.clone()
        }
    }

    /// Folder of the learner's checkpoints.
    pub fn checkpoint_dir(&self) -> PathBuf {
        if self.learner.checkpoint_dir.as_os_str().is_empty() {
            self.run_path().join("checkpoints")
        } else {
            self.learner.checkpoint_dir.clone()
        }
    }

    /// The effective configuration as TOML (written to each run folder).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises to TOML")
    }
}

fn parse_value(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match doc.parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(raw.into())),
        Err(_) => toml::Value::String(raw.into()),
    }
}

fn set_path(
    tree: &mut toml::Table,
    reference: &toml::Table,
    key: &str,
    value: toml::Value,
) -> Result<(), ConfigError> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, parents) = parts.split_last().expect("split yields one part");
    let mut node = tree;
    let mut refnode = Some(reference);
    for p in parents {
        let next_ref = refnode.and_then(|r| r.get(*p)).and_then(|v| v.as_table());
        if next_ref.is_none() {
            return Err(ConfigError::UnknownKey(key.into()));
        }
        refnode = next_ref;
        node = node
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| ConfigError::UnknownKey(key.into()))?;
    }
    // Free-form maps (bus.zenoh) accept any key; everything else must exist.
    let free_form = parents == ["bus", "zenoh"];
    let known = refnode.map(|r| r.contains_key(*last)).unwrap_or(false);
    if !known && !free_form {
        return Err(ConfigError::UnknownKey(key.into()));
    }
    let value = if free_form {
        // Zenoh values stay JSON5 text.
        match value {
            toml::Value::String(s) => toml::Value::String(s),
            other => toml::Value::String(other.to_string()),
        }
    } else {
        value
    };
    node.insert(last.to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn documented_template_equals_defaults() {
        let parsed = Config::from_toml_str(DEFAULT_CONFIG_TOML, "template").unwrap();
        assert_eq!(parsed, Config::default());
    }

    /// The default push contact band is the push window's half-width, and the option
    /// turns into cells as documented.
    #[test]
    fn push_contact_band_in_cells() {
        let sim = PushGraspSimConfig::default();
        let band = |sim: &PushGraspSimConfig| {
            sim.action_mask_params()
                .and_then(|p| p.push_contact)
                .map(|c| (c.window_half_cells, c.reach_half_cells))
        };
        assert_eq!(band(&sim), Some((5, 5)));
        let narrow = PushGraspSimConfig {
            mask_push_contact_half_width: 0.006,
            ..sim.clone()
        };
        assert_eq!(band(&narrow), Some((5, 3)));
        let bad = PushGraspSimConfig {
            mask_push_contact_half_width: 0.0,
            ..sim
        };
        assert!(bad.validate().is_err());
    }

    fn leaf_keys(prefix: &str, t: &toml::Table, out: &mut Vec<String>) {
        for (k, v) in t {
            let path = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(inner) if path != "bus.zenoh" => leaf_keys(&path, inner, out),
                _ => out.push(path),
            }
        }
    }

    /// Every field of the default configuration appears in the template with a comment
    /// line right above it.
    #[test]
    fn every_field_is_documented() {
        let defaults = toml::Table::try_from(Config::default()).unwrap();
        let mut keys = vec![];
        leaf_keys("", &defaults, &mut keys);
        let mut section = String::new();
        let mut documented = vec![];
        let mut prev = "";
        for line in DEFAULT_CONFIG_TOML.lines() {
            let l = line.trim();
            if l.starts_with('[') {
                section = l.trim_matches(|c| c == '[' || c == ']').to_string();
            } else if let Some((k, _)) = l.split_once('=')
                && !l.starts_with('#')
            {
                assert!(prev.starts_with('#'), "key `{}` has no comment", k.trim());
                documented.push(format!("{section}.{}", k.trim()));
            }
            if !l.is_empty() {
                prev = l;
            }
        }
        // bus.zenoh is an empty map by default; the template shows it as a table.
        documented.push("bus.zenoh".into());
        keys.sort();
        documented.sort();
        documented.dedup();
        assert_eq!(keys, documented);
    }

    #[test]
    fn unknown_key_is_refused_with_its_name() {
        let err = Config::from_toml_str("[replay]\ncapacityy = 3\n", "t").unwrap_err();
        assert!(err.to_string().contains("capacityy"), "{err}");
        let err = Config::default()
            .with_overrides(&["replay.push-grasp.capacityy=3".into()])
            .unwrap_err();
        assert!(
            err.to_string().contains("replay.push-grasp.capacityy"),
            "{err}"
        );
    }

    #[test]
    fn bad_value_is_refused_with_its_key() {
        let err = Config::default()
            .with_overrides(&["replay.push-grasp.importance_exponent=1.5".into()])
            .unwrap_err();
        assert!(
            err.to_string()
                .contains("replay.push-grasp.importance_exponent"),
            "{err}"
        );
        let err = Config::from_toml_str("[run]\nseed = \"x\"\n", "t").unwrap_err();
        assert!(err.to_string().contains("seed"), "{err}");
        let err = Config::default()
            .with_overrides(&["run.id=a/b".into()])
            .unwrap_err();
        assert!(err.to_string().contains("run.id"), "{err}");
    }

    #[test]
    fn sac_and_bus_settings_that_cannot_work_are_refused_with_their_keys() {
        for (set, key) in [
            (
                "learner.pick-place.batch_size=0",
                "learner.pick-place.batch_size",
            ),
            (
                "learner.pick-place.batch_size=100000",
                "learner.pick-place.batch_size",
            ),
            ("learner.pick-place.tau=0", "learner.pick-place.tau"),
            (
                "learner.pick-place.updates_per_step=nan",
                "learner.pick-place.updates_per_step",
            ),
            (
                "learner.pick-place.reward_scale=0",
                "learner.pick-place.reward_scale",
            ),
            (
                "bus.reassembly_budget_bytes=1024",
                "bus.reassembly_budget_bytes",
            ),
            ("replay.max_senders=0", "replay.max_senders"),
            ("train.max_minutes=-1", "train.max_minutes"),
            ("train.max_minutes=inf", "train.max_minutes"),
        ] {
            let err = Config::default()
                .with_overrides(&[set.to_string()])
                .unwrap_err();
            assert!(err.to_string().contains(key), "{set}: {err}");
        }
    }

    #[test]
    fn a_partial_table_keeps_its_task_defaults() {
        let cfg = Config::from_toml_str("[replay.pick-place]\ncapacity = 900\n", "t").unwrap();
        assert_eq!(cfg.replay.pick_place.capacity, 900);
        assert_eq!(cfg.replay.pick_place.sampler, SamplerKind::Uniform);
        assert_eq!(cfg.replay.push_grasp, TableConfig::push_grasp_default());
    }

    #[test]
    fn overrides_apply() {
        let cfg = Config::default()
            .with_overrides(&[
                "replay.pick-place.capacity=777".into(),
                "replay.pick-place.sampler=prioritized".into(),
                "bus.connect=[\"tcp/127.0.0.1:7447\"]".into(),
                "bus.zenoh.transport/link/tx/lease=5000".into(),
            ])
            .unwrap();
        assert_eq!(cfg.replay.pick_place.capacity, 777);
        assert_eq!(cfg.replay.pick_place.sampler, SamplerKind::Prioritized);
        assert_eq!(cfg.bus.connect, vec!["tcp/127.0.0.1:7447".to_string()]);
        assert_eq!(cfg.bus.zenoh["transport/link/tx/lease"], "5000");
    }

    #[test]
    fn effective_config_round_trips() {
        let cfg = Config::default()
            .with_overrides(&["run.seed=9".into()])
            .unwrap();
        let back = Config::from_toml_str(&cfg.to_toml(), "round trip").unwrap();
        assert_eq!(back, cfg);
    }
}
