//! Configuration of networks, learners, actors and the single-process `train` run.
//! Values marked REFERENCE come from `docs/reference.md`.

use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Which statistics the BatchNorm layers use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BatchNormMode {
    /// The reference: train mode always, per-image statistics, also when acting.
    AlwaysTrain,
    /// Per-image statistics in learner updates; running statistics when acting and for
    /// targets.
    EvalWhenActing,
}

/// Network settings, one table per task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct NetConfig {
    #[serde(rename = "push-grasp")]
    pub push_grasp: PushGraspNetConfig,
    #[serde(rename = "pick-place")]
    pub pick_place: super::pick_place::SacNetConfig,
}

/// Named push-grasp network configurations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NetPreset {
    /// docs/reference.md §6: four DenseNet-121 trunks, 2× input scale, 640 px padded input.
    Reference,
    /// Small DenseNet trunks at heightmap resolution: practical on 2 CPU cores.
    Compact,
    /// A very small network for tests and smoke runs.
    Tiny,
}

/// A yes/no choice whose default is the network preset's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Toggle {
    Preset,
    Yes,
    No,
}

impl Toggle {
    /// The choice, with `preset` standing for `Preset`.
    pub fn or_preset(self, preset: bool) -> bool {
        match self {
            Toggle::Preset => preset,
            Toggle::Yes => true,
            Toggle::No => false,
        }
    }
}

/// The push-grasp Q-networks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PushGraspNetConfig {
    pub preset: NetPreset,
    /// Nearest resampling of the heightmap before padding; 0 = the preset's
    /// (reference 2, compact 0.5).
    pub input_scale: f64,
    /// One colour and one depth trunk for both primitives: "preset" (reference no,
    /// compact yes), "yes" or "no".
    pub share_trunk: Toggle,
    /// Q maps at stride 2 (8 mm cells on the compact network's 4 mm pixels) from a
    /// top-down decoder over the trunks' stem, first-block and final features, instead
    /// of at the trunk's stride (32 mm): "preset" (reference no, compact yes), "yes" or
    /// "no". Not in docs/reference.md, whose 1 mm input gives 32 mm cells at stride 32
    /// upsampled 16× without such a decoder.
    pub fine_head: Toggle,
    /// With the fine head: the push head is fine too ("preset": compact yes, reference
    /// no), or "no": push Q maps from the coarse head at the trunk's stride (32 mm
    /// cells, the reference's push grid) while grasps keep the fine 8 mm cells, which
    /// halves the fine head's cost per decision (not in docs/reference.md).
    pub fine_push_head: Toggle,
    /// Grasp Q maps computed at the first half of the rotations only and reused for
    /// rotation k + n/2, the same parallel-jaw grasp turned half a turn (what
    /// `learner.push-grasp.grasp_symmetry` trains towards): "preset" (no for both
    /// presets), "yes" or "no". Not in docs/reference.md, which computes all 16.
    pub symmetric_grasp_maps: Toggle,
    /// always-train (docs/reference.md §6: BatchNorm never leaves train mode) |
    /// eval-when-acting (running statistics for acting and targets).
    pub batchnorm: BatchNormMode,
    /// Rotations per forward pass when computing all Q maps (0 = the preset's).
    pub inference_batch: usize,
}

impl Default for PushGraspNetConfig {
    fn default() -> Self {
        Self {
            preset: NetPreset::Compact,
            input_scale: 0.0,
            share_trunk: Toggle::Preset,
            fine_head: Toggle::Preset,
            fine_push_head: Toggle::Preset,
            symmetric_grasp_maps: Toggle::Preset,
            batchnorm: BatchNormMode::AlwaysTrain,
            inference_batch: 0,
        }
    }
}

impl PushGraspNetConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        if !(self.input_scale == 0.0 || (0.25..=4.0).contains(&self.input_scale)) {
            return Err(ConfigError::Invalid {
                key: "net.push-grasp.input_scale".into(),
                reason: "must be 0 (preset) or in [0.25, 4]".into(),
            });
        }
        Ok(())
    }
}

/// Learner settings, one table per task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnerConfig {
    #[serde(rename = "push-grasp")]
    pub push_grasp: DqnConfig,
    #[serde(rename = "pick-place")]
    pub pick_place: super::pick_place::SacConfig,
    /// Checkpoint folder; "" means <run.dir>/<run.id>/checkpoints.
    pub checkpoint_dir: std::path::PathBuf,
    /// Checkpoints kept (older ones are deleted).
    pub keep_checkpoints: usize,
    /// Seconds between checkpoints (also written on shutdown).
    pub checkpoint_interval_s: f64,
    /// Updates between weight broadcasts (and the version bump).
    pub broadcast_every: u64,
    /// Seconds a sample request may wait for data before the learner logs and retries.
    pub sample_patience_s: f64,
}

/// Deep Q-learning of the push and grasp networks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DqnConfig {
    /// Transitions per update.
    pub batch_size: u32,
    /// γ (docs/reference.md §5: `--future_reward_discount` 0.5).
    pub discount: f64,
    /// SGD (docs/reference.md §7: lr 1e-4, momentum 0.9, weight decay 2e-5). The default lr is
    /// 1e-3: the reference's 1e-4 fine-tunes ImageNet-pretrained trunks; the compact
    /// network starts from scratch and barely moved at 1e-4 (README, "Training").
    pub learning_rate: f64,
    pub momentum: f64,
    pub weight_decay: f64,
    /// Huber loss threshold (docs/reference.md §7: SmoothL1, δ = 1).
    pub huber_delta: f64,
    /// Train grasps at rotations k and k + n/2 (docs/reference.md §7).
    pub grasp_symmetry: bool,
    /// Add the push reward to push targets (docs/reference.md §5: `--push_rewards`).
    /// Off by default (not the reference's setting): with it a push that moves the last
    /// block is worth 0.5 + γ·Q(s′) ≈ 1, as much as the grasp that ends the run, and the
    /// greedy policy pushes isolated blocks around until they leave the workspace.
    /// Without it a push is worth γ·max Q(s′), what the grasp it enables is worth; the
    /// workspace-exit penalty applies either way.
    pub push_rewards: bool,
    /// Reward of a push that makes room for a grasp: the action mask of s is push-only
    /// (no grasp leaves room for the fingers) and that of s′ is not, and no object left
    /// the workspace. Not in REFERENCE (0.5 is its push reward's value; 0: off): it pays
    /// the pushes that grasps need and no others, where without it a push's label is
    /// only γ·max Q(s′) of a grasp network that may not have learned yet.
    pub room_reward: f32,
    /// Added to the room reward for each grasp region of s′ beyond the first, up to
    /// `room_reward_max_regions` regions (`armada_nets::ActionMask::grasp_regions`:
    /// the separate places a grasp has room, about one per graspable block). Not in
    /// REFERENCE (0: off): among the pushes that make room it pays those that free
    /// several blocks at once (the middle of three packed slabs pushed out frees all
    /// three; an outer one pushed away frees one and leaves two packed), the pushes
    /// that arrangements' action efficiency needs.
    pub room_reward_per_region: f32,
    /// Grasp regions beyond which a push earns no more (1: the room reward alone).
    pub room_reward_max_regions: u32,
    /// Drop the future term when a step neither changed the scene nor grasped
    /// (docs/reference.md §5).
    pub future_only_on_change: bool,
    /// Keep the future term for a failed grasp that moved blocks (docs/reference.md §5:
    /// every changing step bootstraps). `false` (not in REFERENCE) labels every failed
    /// grasp with its reward alone: its Q then tracks the chance that the grasp holds
    /// times what follows, and a grasp that only nudges blocks (a jaw closing on a
    /// cube's corners) is worth less than a push instead of as much.
    pub failed_grasp_future: bool,
    /// Compute max Q(s′) with a target network copied every `target_update_every`
    /// updates instead of the current weights (REFERENCE: no target network).
    pub target_network: bool,
    pub target_update_every: u64,
    /// Double DQN (van Hasselt et al. 2016; not in REFERENCE): with `target_network`,
    /// the future action is the current weights' best allowed action in s′ and its
    /// value the target network's, instead of the target network's own max (one more
    /// Q-map pass of s′ per transition).
    pub double_dqn: bool,
    /// Augmented copies of each sampled transition trained beside it, each mirrored
    /// (if `augment_mirror`, with probability ½) and shifted by up to
    /// `augment_max_shift` heightmap cells each way, with the same label (not in
    /// REFERENCE; `armada_nets::augment`). 0: off.
    pub augment_copies: u32,
    pub augment_mirror: bool,
    pub augment_max_shift: u32,
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self {
            batch_size: 2,
            discount: 0.5,
            learning_rate: 1e-3,
            momentum: 0.9,
            weight_decay: 2e-5,
            huber_delta: 1.0,
            grasp_symmetry: true,
            push_rewards: false,
            room_reward: 0.5,
            room_reward_per_region: 0.25,
            room_reward_max_regions: 3,
            future_only_on_change: true,
            failed_grasp_future: true,
            target_network: false,
            target_update_every: 100,
            double_dqn: false,
            augment_copies: 2,
            augment_mirror: true,
            augment_max_shift: 8,
        }
    }
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            push_grasp: DqnConfig::default(),
            pick_place: super::pick_place::SacConfig::default(),
            checkpoint_dir: std::path::PathBuf::new(),
            keep_checkpoints: 3,
            checkpoint_interval_s: 120.0,
            broadcast_every: 5,
            sample_patience_s: 30.0,
        }
    }
}

impl LearnerConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        let bad = |k: &str, r: &str| ConfigError::Invalid {
            key: format!("learner.{k}"),
            reason: r.into(),
        };
        let d = &self.push_grasp;
        if d.batch_size == 0 || d.batch_size > 256 {
            return Err(bad("push-grasp.batch_size", "must be in 1..=256"));
        }
        if !(0.0..1.0).contains(&d.discount) {
            return Err(bad("push-grasp.discount", "must be in [0, 1)"));
        }
        if d.double_dqn && !d.target_network {
            return Err(bad(
                "push-grasp.double_dqn",
                "needs learner.push-grasp.target_network = true",
            ));
        }
        if !(d.learning_rate > 0.0 && d.learning_rate.is_finite()) {
            return Err(bad("push-grasp.learning_rate", "must be > 0"));
        }
        if !(0.0..1.0).contains(&d.momentum) || d.weight_decay < 0.0 {
            return Err(bad(
                "push-grasp.momentum",
                "momentum in [0, 1), weight decay ≥ 0",
            ));
        }
        if !(0.0..=10.0).contains(&d.room_reward_per_region) {
            return Err(bad(
                "push-grasp.room_reward_per_region",
                "must be in [0, 10]",
            ));
        }
        if !(1..=64).contains(&d.room_reward_max_regions) {
            return Err(bad(
                "push-grasp.room_reward_max_regions",
                "must be in [1, 64]",
            ));
        }
        if !(0.0..=10.0).contains(&d.room_reward) {
            return Err(bad("push-grasp.room_reward", "must be in [0, 10]"));
        }
        if d.huber_delta <= 0.0 {
            return Err(bad("push-grasp.huber_delta", "must be > 0"));
        }
        if d.augment_copies > 16 || d.augment_max_shift > 64 {
            return Err(bad(
                "push-grasp.augment_copies",
                "at most 16 copies, shifts of at most 64 cells",
            ));
        }
        self.pick_place.validate()?;
        if self.broadcast_every == 0 {
            return Err(bad("broadcast_every", "must be ≥ 1"));
        }
        if self.checkpoint_interval_s.is_nan() || self.checkpoint_interval_s <= 0.0 {
            return Err(bad("checkpoint_interval_s", "must be > 0"));
        }
        Ok(())
    }
}

/// Actor settings, one table per task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct ActorConfig {
    #[serde(rename = "push-grasp")]
    pub push_grasp: PushGraspActorConfig,
}

/// How ε falls with the actor's action count t.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EpsilonSchedule {
    /// max(epsilon_start · epsilon_decay^t, epsilon_min): the reference's
    /// `--explore_rate_decay` (docs/reference.md §8).
    Exponential,
    /// From epsilon_start down to epsilon_min in a straight line over
    /// `epsilon_decay_actions`, then epsilon_min: a schedule that fits the run's length
    /// (not in the reference).
    Linear,
}

/// What an explored (ε) action is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Exploration {
    /// A random primitive at the argmax pixel and rotation of its Q map
    /// (docs/reference.md §8).
    Primitive,
    /// A random primitive at a pixel and rotation drawn uniformly among those the action
    /// mask allows (`sim.push-grasp.action_mask`): exploration with the priors, so the
    /// replay holds labelled grasps and pushes all over the objects instead of only
    /// where the network already looks (not in the reference).
    Masked,
}

/// ε-greedy acting over the Q maps (docs/reference.md §8).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PushGraspActorConfig {
    /// exponential (docs/reference.md §8) | linear (default: fits `train.max_actions`).
    pub epsilon_schedule: EpsilonSchedule,
    /// ε at the first action (docs/reference.md §8: 0.5).
    pub epsilon_start: f64,
    /// Per-action factor of the exponential schedule (docs/reference.md §8: 0.9998).
    pub epsilon_decay: f64,
    /// Actions over which the linear schedule reaches epsilon_min.
    pub epsilon_decay_actions: u64,
    /// Floor of ε (docs/reference.md §8: 0.1).
    pub epsilon_min: f64,
    /// primitive (docs/reference.md §8) | masked (default).
    pub explore: Exploration,
    /// Seconds a new actor waits for the learner's first weights before acting with
    /// its own initial ones.
    pub initial_weights_wait_s: f64,
    /// docs/reference.md §8 `--heuristic_bootstrap`: after `bootstrap_after` consecutive
    /// no-change outcomes of the chosen primitive (counters start there, so the first
    /// push and grasp are heuristic), act with the depth heuristic instead. Off in the
    /// reference by default; on here, because the compact network starts from scratch
    /// rather than from ImageNet features. Three seeds trained without it completed as
    /// many test runs as with it (seed 7 more, seeds 3 and 5 fewer) and trained more
    /// slowly (docs/results/push-grasp.md), so the default stays.
    pub heuristic_bootstrap: bool,
    pub bootstrap_after: u32,
    /// The actor waits while it runs more than this many actions ahead of the
    /// learner's updates (one update per `batch_size / samples_per_insert` actions of
    /// the replay table), so the update-to-data ratio holds on a busy machine
    /// (docs/reference.md §7: one update per action). 0: never wait (Ape-X).
    pub max_actions_ahead: u32,
    /// Prior actors (`train.prior_actors`, `armada actor --prior`): actions they may
    /// take, over all of them, per learner update beyond their warm-up (not in the
    /// reference). They act with the priors alone — every action drawn inside the
    /// action mask, the depth heuristic after repeated no-change outcomes, no network
    /// in the loop — at physics speed, so the replay holds labelled grasps and pushes
    /// all over the objects while the network's own actors stay on policy.
    pub prior_actions_per_update: f64,
    /// Prior actions, over all prior actors, before the first learner update is needed:
    /// the labelled data the learner starts from.
    pub prior_warmup_actions: u64,
}

impl Default for PushGraspActorConfig {
    fn default() -> Self {
        Self {
            epsilon_schedule: EpsilonSchedule::Linear,
            epsilon_start: 0.5,
            epsilon_decay: 0.9998,
            epsilon_decay_actions: 10000,
            epsilon_min: 0.05,
            explore: Exploration::Masked,
            initial_weights_wait_s: 10.0,
            heuristic_bootstrap: true,
            bootstrap_after: 2,
            max_actions_ahead: 10,
            prior_actions_per_update: 2.0,
            prior_warmup_actions: 1000,
        }
    }
}

impl PushGraspActorConfig {
    /// ε after `t` actions.
    pub fn epsilon(&self, t: u64) -> f64 {
        match self.epsilon_schedule {
            EpsilonSchedule::Exponential => {
                (self.epsilon_start * self.epsilon_decay.powf(t as f64)).max(self.epsilon_min)
            }
            EpsilonSchedule::Linear => {
                let f = (t as f64 / self.epsilon_decay_actions.max(1) as f64).min(1.0);
                (self.epsilon_start + f * (self.epsilon_min - self.epsilon_start))
                    .max(self.epsilon_min.min(self.epsilon_start))
            }
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let ok = |v: f64| (0.0..=1.0).contains(&v);
        if !(ok(self.epsilon_start) && ok(self.epsilon_decay) && ok(self.epsilon_min)) {
            return Err(ConfigError::Invalid {
                key: "actor.push-grasp.epsilon_start".into(),
                reason: "epsilon_start, epsilon_decay and epsilon_min must be in [0, 1]".into(),
            });
        }
        if !(self.prior_actions_per_update.is_finite() && self.prior_actions_per_update > 0.0) {
            return Err(ConfigError::Invalid {
                key: "actor.push-grasp.prior_actions_per_update".into(),
                reason: "must be a finite number > 0".into(),
            });
        }
        Ok(())
    }
}

/// The single-process run (`armada train`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Actor threads.
    pub actors: usize,
    /// Push-grasp: actor threads beside those that act with the priors alone, without
    /// the network (`actor.push-grasp.prior_actions_per_update`; not in the
    /// reference). Their actions count in `max_actions`; the progress line's grasp
    /// success and the learning curve are the network actors' alone. Default 1: with it
    /// three training seeds completed 91.8–98.2% of the hard arrangements against
    /// 82.7–92.7% for two seeds without, at about 6 actions/s instead of 3.6
    /// (docs/results/push-grasp.md, `pg-p1`, `pg-p3`, `pg-p4`).
    pub prior_actors: usize,
    /// Stop after this many actions over all actors (0: run until Ctrl-C). Default
    /// 20 000: about half of them the prior actor's, within an hour on 2 cores.
    pub max_actions: u64,
    /// Also stop after this many minutes of this session, whichever comes first, with a
    /// checkpoint that `--resume` continues from (0: no time limit). For machines slower
    /// than the one the defaults were measured on (`docs/results/push-grasp.md`).
    pub max_minutes: f64,
    /// Print a progress line every this many actions.
    pub progress_every: u64,
    /// Window of the grasp success rate (docs/reference.md §10 plots: 200).
    pub success_window: usize,
    /// Pick-place: stop after this many environment steps over all actors (0: until
    /// Ctrl-C), and scripted-expert demonstration episodes per actor first (the
    /// defaults are the measured hybrid recipe of `docs/results/pick-place.md`).
    pub max_env_steps: u64,
    pub demos: u64,
    /// Pick-place: after the first `demos`, one more demonstration after every this
    /// many policy episodes, so demonstrations stay in the replay as it grows (0:
    /// none).
    pub demo_every: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            actors: 1,
            prior_actors: 1,
            max_actions: 20_000,
            max_minutes: 0.0,
            progress_every: 10,
            success_window: 200,
            max_env_steps: 40_000,
            demos: 50,
            demo_every: 0,
        }
    }
}

pub(super) fn validate(
    net: &NetConfig,
    learner: &LearnerConfig,
    actor: &ActorConfig,
    train: &TrainConfig,
) -> Result<(), ConfigError> {
    net.push_grasp.validate()?;
    learner.validate()?;
    actor.push_grasp.validate()?;
    if train.actors == 0 || train.actors > 64 {
        return Err(ConfigError::Invalid {
            key: "train.actors".into(),
            reason: "must be in 1..=64".into(),
        });
    }
    if train.prior_actors > 64 {
        return Err(ConfigError::Invalid {
            key: "train.prior_actors".into(),
            reason: "must be in 0..=64".into(),
        });
    }
    if !(train.max_minutes.is_finite() && train.max_minutes >= 0.0) {
        return Err(ConfigError::Invalid {
            key: "train.max_minutes".into(),
            reason: "must be a finite number ≥ 0".into(),
        });
    }
    if train.success_window == 0 || train.progress_every == 0 {
        return Err(ConfigError::Invalid {
            key: "train.success_window".into(),
            reason: "success_window and progress_every must be ≥ 1".into(),
        });
    }
    Ok(())
}
