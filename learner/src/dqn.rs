//! Deep Q-learning of the push and grasp networks (docs/reference.md §5, §7), one update read
//! top to bottom in [`Dqn::update`]:
//!
//! 1. expand each sampled transition's heightmaps;
//! 2. target y = r + γ · max(max Q_push(s′), max Q_grasp(s′)) over the pixels the action
//!    mask allows in s′ (pushes only where it is push-only), recomputed now with the
//!    current (or target) weights — the reference stored stale labels; with double DQN
//!    the current weights pick the action and the target network values it; the future term
//!    is dropped for terminal steps and, as the reference, for steps that neither
//!    changed the scene nor grasped. A push's r is its workspace-exit penalty, plus the
//!    room reward when it made room for a grasp (or the reference's push reward);
//! 3. Q(s, a) at the executed pixel and rotation, with gradients; grasps also at the
//!    symmetric rotation k + n/2 (docs/reference.md §7);
//!    optionally also at augmented copies of s (mirrored and shifted, [`Augment`]) with
//!    the same label y;
//! 4. loss = Σ IS-weight · Huber(Q − y); backward; SGD with momentum and weight decay;
//! 5. new priorities |Q(s, a) − y| for the replay.

use crate::algorithm::{Algorithm, Batcher, Update};
pub use crate::error::DqnError;
use crate::error::LearnerError;
use armada_core::config::{DqnConfig, PushGraspNetConfig};
use armada_core::wire::{Action, Observation, Primitive, SampledItem, valid_depth};
use armada_nets::augment::Augment;
use armada_nets::checkpoint::{self, CheckpointError};
use armada_nets::push_grasp::{PixelQuery, PreparedInput};
use armada_nets::sgd::{Sgd, SgdParams};
use armada_nets::{ActionMask, ActionMaskParams, NetworkId, PushGraspNet};
use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Seed of the augmentation draws, mixed with the update count (deterministic).
const AUGMENT_SEED: u64 = 0xa11c_e5ed;

pub use crate::algorithm::Tensors;

/// What one update measured.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateReport {
    /// Mean weighted Huber loss per transition.
    pub loss: f32,
    /// |Q(s, a) − y| per sampled item, in order (items that could not be used: None).
    pub td_errors: Vec<Option<f32>>,
    pub mean_q: f32,
    pub mean_target: f32,
}

/// The learner state of the push-grasp task.
pub struct Dqn {
    pub net: PushGraspNet,
    network: NetworkId,
    target: Option<PushGraspNet>,
    opt: Sgd,
    cfg: DqnConfig,
    mask: Option<ActionMaskParams>,
    pub updates: u64,
}

/// An augmented copy of a transition's scene and its executed (rotation, row, col).
type AugmentedView = (PreparedInput, (usize, usize, usize));

/// A sampled transition expanded for the network.
struct Expanded {
    obs: PreparedInput,
    next: PreparedInput,
    next_mask: Option<ActionMask>,
    /// The action mask of s was push-only (only computed for pushes with room rewards).
    push_only: bool,
    grasp: bool,
    rotation: usize,
    row: usize,
    col: usize,
    reward: f32,
    done: bool,
    change: bool,
    success: bool,
    weight: f32,
}

/// Colour and depth heightmaps, rows and columns; the depth with NaN where the camera
/// sees nothing (the action mask's input; the network reads those cells as 0).
fn heightmaps(o: &Observation) -> Result<(Vec<u8>, Vec<f32>, usize, usize), String> {
    match o {
        Observation::PushGrasp(h) => Ok((
            h.colour()?,
            h.seen_depth_m()?,
            h.height as usize,
            h.width as usize,
        )),
        Observation::PickPlace(_) => Err("a pick-place observation in the push-grasp table".into()),
    }
}

impl Dqn {
    /// `mask`: the action mask of the acting policy (`sim.push-grasp.action_mask`);
    /// `heightmap`: its (rows, cols); `seed`: the initial weights' seed.
    pub fn new(
        net_cfg: &PushGraspNetConfig,
        cfg: &DqnConfig,
        mask: Option<ActionMaskParams>,
        heightmap: (usize, usize),
        rotations: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Self, DqnError> {
        let spec = armada_nets::push_grasp::PushGraspNetSpec::from_config(net_cfg, rotations);
        let (rows, cols) = heightmap;
        let net = PushGraspNet::new(&spec, rows, cols, seed, device)?;
        let target = if cfg.target_network {
            let t = PushGraspNet::new(&spec, rows, cols, seed, device)?;
            checkpoint::assign(&t.variables(), &net.snapshot()?, "initial weights")?;
            Some(t)
        } else {
            None
        };
        let opt = Sgd::new(
            net.parameters(),
            SgdParams {
                lr: cfg.learning_rate,
                momentum: cfg.momentum,
                weight_decay: cfg.weight_decay,
            },
        );
        Ok(Self {
            net,
            network: NetworkId::PushGrasp(net_cfg.preset),
            target,
            opt,
            cfg: cfg.clone(),
            mask,
            updates: 0,
        })
    }

    fn expand(&self, it: &SampledItem) -> Result<Expanded, String> {
        let t = &it.transition;
        let (c, d, rows, cols) = heightmaps(&t.obs)?;
        let (nc, nd, nr, ncols) = heightmaps(&t.next_obs)?;
        let tables = self.net.tables();
        if (rows, cols) != (tables.rows, tables.cols) || (nr, ncols) != (rows, cols) {
            return Err(format!(
                "heightmap {rows}×{cols}, the network expects {}×{}",
                tables.rows, tables.cols
            ));
        }
        let Action::PushGrasp {
            primitive,
            rotation,
            row,
            col,
        } = t.action
        else {
            return Err("a pick-place action in the push-grasp table".into());
        };
        let (rotation, row, col) = (rotation as usize, row as usize, col as usize);
        if rotation >= tables.rotations || row >= rows || col >= cols {
            return Err(format!(
                "action ({rotation}, {row}, {col}) outside the action space"
            ));
        }
        let grasp = primitive == Primitive::Grasp;
        let push_only = !grasp
            && self.cfg.room_reward > 0.0
            && self
                .mask
                .is_some_and(|p| ActionMask::new(&d, rows, cols, &p).push_only());
        Ok(Expanded {
            obs: self.net.prepare(&c, &valid_depth(&d)),
            next: self.net.prepare(&nc, &valid_depth(&nd)),
            next_mask: self.mask.map(|p| ActionMask::new(&nd, rows, cols, &p)),
            push_only,
            grasp,
            rotation,
            row,
            col,
            reward: t.reward,
            done: t.done,
            change: t.change,
            success: t.success,
            weight: it.weight,
        })
    }

    /// The label y of one transition (docs/reference.md §5).
    fn target(&self, e: &Expanded) -> Result<f32, DqnError> {
        // Without push rewards a push keeps only its penalties (objects pushed out of
        // the workspace); its value is what it leads to, γ·max Q(s′).
        let reward = if e.grasp || self.cfg.push_rewards {
            e.reward
        } else {
            e.reward.min(0.0)
        };
        // A push that made room for a grasp (and pushed nothing out) earns the room reward.
        let made_room =
            e.push_only && e.reward >= 0.0 && e.next_mask.as_ref().is_some_and(|m| !m.push_only());
        let reward = if made_room && !self.cfg.push_rewards {
            // More for each further block it frees, up to the cap.
            let regions = e.next_mask.as_ref().map_or(1, |m| m.grasp_regions());
            let extra = regions.clamp(1, self.cfg.room_reward_max_regions as usize) - 1;
            reward + self.cfg.room_reward + self.cfg.room_reward_per_region * extra as f32
        } else {
            reward
        };
        let failed_grasp = e.grasp && !e.success;
        let bootstrap = !e.done
            && (!self.cfg.future_only_on_change || e.change || e.success)
            && (!failed_grasp || self.cfg.failed_grasp_future);
        if !bootstrap {
            return Ok(reward);
        }
        let mask = e.next_mask.as_ref();
        let future = match &self.target {
            // Double DQN: the current weights choose, the target network values.
            Some(t) if self.cfg.double_dqn => t
                .q_maps(&e.next)?
                .value_of_choice(&self.net.q_maps(&e.next)?, mask),
            Some(t) => t.q_maps(&e.next)?.best_value(mask),
            None => self.net.q_maps(&e.next)?.best_value(mask),
        };
        Ok(reward + (self.cfg.discount as f32) * future)
    }

    /// One update on a sampled batch.
    pub fn update(&mut self, items: &[SampledItem]) -> Result<UpdateReport, DqnError> {
        // 1. Expand; a transition that cannot be used is skipped (and logged), not fatal.
        let mut used = vec![];
        let mut batch = vec![];
        for (i, it) in items.iter().enumerate() {
            match self.expand(it) {
                Ok(e) => {
                    used.push(i);
                    batch.push(e);
                }
                Err(why) => tracing::warn!(key = it.key, "skipping a sampled transition: {why}"),
            }
        }
        let mut td_errors = vec![None; items.len()];
        if batch.is_empty() {
            return Ok(UpdateReport {
                loss: 0.0,
                td_errors,
                mean_q: 0.0,
                mean_target: 0.0,
            });
        }
        // 2. Targets with the current weights.
        let targets = batch
            .iter()
            .map(|e| self.target(e))
            .collect::<Result<Vec<_>, _>>()?;
        // 3. Q at the executed pixels (and the symmetric grasp rotation), and at the
        //    mapped pixels of the augmented copies, all with the transition's label.
        let tables = self.net.tables();
        let (n_rot, rows, cols) = (tables.rotations, tables.rows, tables.cols);
        let mut rng = ChaCha8Rng::seed_from_u64(AUGMENT_SEED ^ self.updates);
        let copies: Vec<Vec<AugmentedView>> = batch
            .iter()
            .map(|e| {
                (0..self.cfg.augment_copies)
                    .filter_map(|_| {
                        let m = self.cfg.augment_max_shift as i64;
                        let a = Augment {
                            mirror: self.cfg.augment_mirror && rng.random::<bool>(),
                            dr: rng.random_range(-m..=m),
                            dc: rng.random_range(-m..=m),
                        };
                        let act = a.action(n_rot, rows, cols, (e.rotation, e.row, e.col))?;
                        Some((self.net.augmented(&e.obs, &a), act))
                    })
                    .collect()
            })
            .collect();
        let mut queries = vec![];
        let mut labels = vec![];
        let mut weights = vec![];
        // Index of each transition's first query: Q(s, a) itself.
        let mut first = vec![];
        for ((e, &y), extra) in batch.iter().zip(&targets).zip(&copies) {
            first.push(queries.len());
            let views = std::iter::once((&e.obs, (e.rotation, e.row, e.col)))
                .chain(extra.iter().map(|(input, act)| (input, *act)));
            for (input, (k, row, col)) in views {
                let mut rots = vec![k];
                if e.grasp && self.cfg.grasp_symmetry {
                    rots.push((k + n_rot / 2) % n_rot);
                }
                for k in rots {
                    queries.push(PixelQuery {
                        input,
                        grasp: e.grasp,
                        rotation: k,
                        row,
                        col,
                    });
                    labels.push(y);
                    weights.push(e.weight);
                }
            }
        }
        let q = self.net.q_at(&queries)?;
        let dev = q.device().clone();
        let y = Tensor::new(labels.as_slice(), &dev)?;
        let w = Tensor::new(weights.as_slice(), &dev)?;
        // 4. Weighted Huber loss (SmoothL1 with δ), summed, then one SGD step.
        let per = huber(&(&q - &y)?, self.cfg.huber_delta)?;
        let loss = (per * &w)?.sum_all()?;
        let grads = self.net.backward(&loss)?;
        self.opt.step(&grads)?;
        self.updates += 1;
        if let Some(t) = &self.target
            && self
                .updates
                .is_multiple_of(self.cfg.target_update_every.max(1))
        {
            checkpoint::assign(&t.variables(), &self.net.snapshot()?, "target copy")?;
        }
        // 5. Priorities: |Q(s, a) − y| at the executed rotation.
        let qv = q.to_vec1::<f32>()?;
        for (b, &j) in first.iter().enumerate() {
            td_errors[used[b]] = Some((qv[j] - targets[b]).abs());
        }
        Ok(UpdateReport {
            loss: loss.to_scalar::<f32>()? / batch.len() as f32,
            td_errors,
            mean_q: qv.iter().sum::<f32>() / qv.len() as f32,
            mean_target: targets.iter().sum::<f32>() / targets.len() as f32,
        })
    }

    /// Model and optimizer tensors for a checkpoint.
    pub fn state(&self) -> Result<(Tensors, Tensors), DqnError> {
        let opt = self
            .opt
            .state()
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.to_device(&Device::Cpu)?.copy()?)))
            .collect::<Result<_, candle_core::Error>>()?;
        Ok((self.net.snapshot()?, opt))
    }

    /// Restores weights and optimizer state (checked by name and shape).
    pub fn restore(
        &mut self,
        model: &BTreeMap<String, Tensor>,
        optimizer: BTreeMap<String, Tensor>,
        origin: &str,
    ) -> Result<(), DqnError> {
        checkpoint::assign(&self.net.variables(), model, origin)?;
        if let Some(t) = &self.target {
            checkpoint::assign(&t.variables(), model, origin)?;
        }
        let dev = self
            .net
            .variables()
            .first()
            .map(|(_, v)| v.device().clone())
            .unwrap_or(Device::Cpu);
        let optimizer = optimizer
            .into_iter()
            .map(|(k, v)| Ok((k, v.to_device(&dev)?)))
            .collect::<Result<_, candle_core::Error>>()?;
        self.opt
            .load_state(optimizer)
            .map_err(|reason| CheckpointError::Meta {
                origin: origin.into(),
                reason,
            })?;
        Ok(())
    }
}

/// The driver's view of DQN: sampled items are the batch (each is expanded in
/// [`Dqn::update`]), sampled just before each update, with priorities sent back.
impl Algorithm for Dqn {
    type Batch = Vec<SampledItem>;

    fn network(&self) -> NetworkId {
        self.network
    }

    fn batch_size(&self) -> u32 {
        self.cfg.batch_size
    }

    fn prefetch(&self) -> bool {
        false
    }

    fn batcher(&self) -> Batcher<Self::Batch> {
        Arc::new(|items: &[SampledItem]| Ok(items.to_vec()))
    }

    fn update(&mut self, batch: &Self::Batch) -> Result<Update, LearnerError> {
        let r = Dqn::update(self, batch)?;
        let mut log = serde_json::Map::new();
        log.insert("loss".into(), r.loss.into());
        log.insert("mean_q".into(), r.mean_q.into());
        log.insert("mean_target".into(), r.mean_target.into());
        Ok(Update {
            loss: r.loss as f64,
            mean_q: r.mean_q as f64,
            td_errors: Some(r.td_errors),
            log,
        })
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn policy_weights(&self) -> Result<Tensors, LearnerError> {
        Ok(self.net.snapshot().map_err(DqnError::from)?)
    }

    fn state(&self) -> Result<(Tensors, Tensors), LearnerError> {
        Ok(Dqn::state(self)?)
    }

    fn restore(
        &mut self,
        model: &Tensors,
        optimizer: Tensors,
        updates: u64,
        origin: &str,
    ) -> Result<(), LearnerError> {
        Dqn::restore(self, model, optimizer, origin)?;
        self.updates = updates;
        Ok(())
    }
}

/// Element-wise Huber loss: ½x² for |x| ≤ δ, δ(|x| − ½δ) beyond (PyTorch SmoothL1 with
/// beta = δ multiplies the quadratic part by 1/δ; at δ = 1 both agree).
pub fn huber(x: &Tensor, delta: f64) -> candle_core::Result<Tensor> {
    let a = x.abs()?;
    let quad = (x.sqr()? * 0.5)?;
    let lin = ((&a - 0.5 * delta)? * delta)?;
    a.le(delta)?.where_cond(&quad, &lin)
}

#[cfg(test)]
mod tests {
    use super::*;
    use armada_core::config::NetPreset;
    use armada_core::wire::{HeightmapObs, StoredTransition};
    use std::sync::Arc;

    fn obs(rows: usize, cols: usize, block: Option<(usize, usize)>) -> Arc<Observation> {
        let mut colour = vec![30u8; rows * cols * 3];
        let mut depth = vec![0.0f32; rows * cols];
        if let Some((r0, c0)) = block {
            for r in r0..r0 + 6 {
                for c in c0..c0 + 6 {
                    depth[r * cols + c] = 0.04;
                    colour[(r * cols + c) * 3 + 1] = 220;
                }
            }
        }
        Arc::new(Observation::PushGrasp(HeightmapObs::pack(
            rows as u16,
            cols as u16,
            &colour,
            &depth,
            true,
        )))
    }

    fn item(key: u64, grasp: bool, reward: f32, done: bool) -> SampledItem {
        SampledItem {
            key,
            probability: 0.5,
            weight: 1.0,
            behaviour_version: 0,
            transition: StoredTransition {
                obs: obs(32, 32, Some((10, 12))),
                action: Action::PushGrasp {
                    primitive: if grasp {
                        Primitive::Grasp
                    } else {
                        Primitive::Push
                    },
                    rotation: 1,
                    row: 12,
                    col: 14,
                },
                reward,
                next_obs: obs(32, 32, None),
                done,
                truncated: false,
                change: true,
                success: grasp && reward > 0.0,
            },
        }
    }

    fn tiny() -> Dqn {
        let net = PushGraspNetConfig {
            preset: NetPreset::Tiny,
            ..Default::default()
        };
        let cfg = DqnConfig {
            learning_rate: 0.01,
            ..Default::default()
        };
        let mask = ActionMaskParams {
            grasp_min_height_m: 0.01,
            grasp_inset_cells: 0,
            push_radius_cells: 3,
            rotations: 8,
            fingers: None,
            blocked: armada_core::config::BlockedGrasps::Objects,
            push_edge: None,
            push_contact: None,
            enclosing: true,
            part_grasps: None,
            faces: None,
        };
        Dqn::new(&net, &cfg, Some(mask), (32, 32), 8, 0, &Device::Cpu).unwrap()
    }

    #[test]
    fn huber_matches_smooth_l1() {
        let x = Tensor::new(&[-3.0f32, -0.5, 0.0, 0.25, 2.0], &Device::Cpu).unwrap();
        let h = huber(&x, 1.0).unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(h, vec![2.5, 0.125, 0.0, 0.03125, 1.5]);
    }

    /// 30 more updates on `batch` after `first` at least halve its loss; the last report.
    fn halves_the_loss(dqn: &mut Dqn, batch: &[SampledItem], first: &UpdateReport) -> UpdateReport {
        let mut last = first.clone();
        for _ in 0..30 {
            last = dqn.update(batch).unwrap();
        }
        assert!(
            last.loss < first.loss * 0.5,
            "{} → {}",
            first.loss,
            last.loss
        );
        last
    }

    /// Repeated updates on one fixed batch lower its loss.
    #[test]
    fn updates_lower_the_loss_on_a_fixed_batch() {
        let mut dqn = tiny();
        dqn.cfg.augment_copies = 0;
        let batch = vec![item(1, true, 1.0, true), item(2, false, 0.0, true)];
        let first = dqn.update(&batch).unwrap();
        let last = halves_the_loss(&mut dqn, &batch, &first);
        assert!(last.td_errors.iter().all(|t| t.is_some()));
        assert_eq!(dqn.updates, 31);
    }

    /// Two learners built from the same seed make the same update.
    #[test]
    fn the_same_seed_gives_the_same_update() {
        let batch = vec![item(1, true, 1.0, true), item(2, false, 0.0, true)];
        let (a, b) = (
            tiny().update(&batch).unwrap(),
            tiny().update(&batch).unwrap(),
        );
        assert_eq!(a.loss, b.loss);
        assert_eq!(a.td_errors, b.td_errors);
    }

    /// γ·max Q(s′) of an expanded transition with the learner's current weights (γ = 0.5).
    fn discounted_future(dqn: &Dqn, e: &Expanded) -> f32 {
        0.5 * dqn
            .net
            .q_maps(&e.next)
            .unwrap()
            .best_value(e.next_mask.as_ref())
    }

    /// Terminal targets are the reward; bootstrapped ones add γ·max Q(s′). A push's
    /// reward counts with the reference's push rewards only; a push penalty always.
    #[test]
    fn targets_follow_reference_formula() {
        let mut dqn = tiny();
        let e = dqn.expand(&item(1, true, 1.0, true)).unwrap();
        assert_eq!(dqn.target(&e).unwrap(), 1.0);
        let e = dqn.expand(&item(2, false, 0.5, false)).unwrap();
        let future = discounted_future(&dqn, &e);
        dqn.cfg.push_rewards = true;
        assert!((dqn.target(&e).unwrap() - (0.5 + future)).abs() < 1e-5);
        dqn.cfg.push_rewards = false;
        assert!((dqn.target(&e).unwrap() - future).abs() < 1e-5);
        let e = dqn.expand(&item(3, false, -0.5, false)).unwrap();
        let future = discounted_future(&dqn, &e);
        assert!((dqn.target(&e).unwrap() - (-0.5 + future)).abs() < 1e-5);
    }

    /// A failed grasp that moved blocks bootstraps like any changing step, unless
    /// `failed_grasp_future` is off: then its label is its reward alone.
    #[test]
    fn a_failed_grasp_keeps_its_future_term_only_when_asked() {
        let mut dqn = tiny();
        let e = dqn.expand(&item(4, true, 0.0, false)).unwrap();
        assert!(e.change && !e.success);
        let future = discounted_future(&dqn, &e);
        assert!(future.abs() > 1e-6, "the test needs a non-zero future term");
        assert!((dqn.target(&e).unwrap() - future).abs() < 1e-5);
        dqn.cfg.failed_grasp_future = false;
        assert_eq!(dqn.target(&e).unwrap(), 0.0);
        // A successful grasp still bootstraps.
        let e = dqn.expand(&item(5, true, 1.0, false)).unwrap();
        let future = discounted_future(&dqn, &e);
        assert!((dqn.target(&e).unwrap() - (1.0 + future)).abs() < 1e-5);
    }

    /// With a target network the future term is the target's max; with double DQN it
    /// is the target's value at the current weights' best allowed action.
    #[test]
    fn double_dqn_values_the_current_weights_choice_with_the_target_network() {
        let net_cfg = PushGraspNetConfig {
            preset: NetPreset::Tiny,
            ..Default::default()
        };
        let cfg = DqnConfig {
            learning_rate: 0.05,
            target_network: true,
            target_update_every: 1_000,
            ..Default::default()
        };
        let mask = tiny().mask;
        let mut dqn = Dqn::new(&net_cfg, &cfg, mask, (32, 32), 8, 0, &Device::Cpu).unwrap();
        // Train the current weights away from the target copy.
        let batch = vec![item(1, true, 1.0, true), item(2, false, 0.0, true)];
        for _ in 0..5 {
            dqn.update(&batch).unwrap();
        }
        let e = dqn.expand(&item(3, false, 0.0, false)).unwrap();
        let m = e.next_mask.as_ref();
        let online = dqn.net.q_maps(&e.next).unwrap();
        let target = dqn.target.as_ref().unwrap().q_maps(&e.next).unwrap();
        assert_ne!(online.best_value(m), target.best_value(m));
        let y = dqn.target(&e).unwrap();
        assert!((y - 0.5 * target.best_value(m)).abs() < 1e-5, "{y}");
        dqn.cfg.double_dqn = true;
        let y = dqn.target(&e).unwrap();
        let chosen = target.value_of_choice(&online, m);
        assert!((y - 0.5 * chosen).abs() < 1e-5, "{y} vs {chosen}");
        // The target's value at the chosen action is at most the target's own max.
        assert!(chosen <= target.best_value(m) + 1e-6);
    }

    /// A push from packed blocks (push-only mask) to a scene where a grasp has room
    /// earns the room reward, and more for each further block with room; one that
    /// leaves the scene packed, or pushed something out, does not.
    #[test]
    fn pushes_that_make_room_for_a_grasp_earn_the_room_reward() {
        use armada_core::config::{BlockedGrasps, FingerCheck};
        let mut dqn = tiny();
        // Grasps 2 cells inside an object: none at the map's corners, where a diagonal
        // grasp's fingers would both land off the map.
        dqn.mask = Some(ActionMaskParams {
            grasp_min_height_m: 0.01,
            grasp_inset_cells: 2,
            push_radius_cells: 3,
            rotations: 8,
            fingers: Some(FingerCheck {
                along_cells: [4.0, 6.0],
                half_width_cells: 1.5,
                depth_m: 0.04,
                min_tip_m: 0.005,
                clearance_m: 0.01,
                margin_cells: 0.0,
                palm: None,
                steep_contact: None,
            }),
            blocked: BlockedGrasps::Push,
            push_edge: None,
            push_contact: None,
            enclosing: true,
            part_grasps: None,
            faces: None,
        });
        let packed = Arc::new(Observation::PushGrasp(HeightmapObs::pack(
            32,
            32,
            &vec![100u8; 32 * 32 * 3],
            &vec![0.04f32; 32 * 32],
            true,
        )));
        let future = |dqn: &Dqn, e: &Expanded| {
            0.5 * dqn
                .net
                .q_maps(&e.next)
                .unwrap()
                .best_value(e.next_mask.as_ref())
        };
        let mut it = item(1, false, 0.0, false);
        it.transition.obs = packed.clone();
        it.transition.next_obs = obs(32, 32, Some((10, 12)));
        let e = dqn.expand(&it).unwrap();
        let next = e.next_mask.as_ref().unwrap();
        assert!(
            e.push_only && !next.push_only(),
            "before push-only {}, after {} ({} grasps)",
            e.push_only,
            next.push_only(),
            next.grasp_cells()
        );
        let y = dqn.target(&e).unwrap();
        assert!((y - (0.5 + future(&dqn, &e))).abs() < 1e-5, "{y}");
        // A push that frees two blocks earns one region's more.
        let mut depth = vec![0.0f32; 32 * 32];
        for (r0, c0) in [(5, 5), (20, 20)] {
            for r in r0..r0 + 6 {
                depth[r * 32 + c0..r * 32 + c0 + 6].fill(0.04);
            }
        }
        let mut two = item(4, false, 0.0, false);
        two.transition.obs = packed.clone();
        two.transition.next_obs = Arc::new(Observation::PushGrasp(HeightmapObs::pack(
            32,
            32,
            &vec![30u8; 32 * 32 * 3],
            &depth,
            true,
        )));
        let e = dqn.expand(&two).unwrap();
        assert_eq!(e.next_mask.as_ref().unwrap().grasp_regions(), 2);
        let y = dqn.target(&e).unwrap();
        assert!((y - (0.75 + future(&dqn, &e))).abs() < 1e-5, "{y}");
        // Still packed after the push: no room reward.
        it.transition.next_obs = packed;
        let e = dqn.expand(&it).unwrap();
        assert!(e.next_mask.as_ref().unwrap().push_only());
        assert!((dqn.target(&e).unwrap() - future(&dqn, &e)).abs() < 1e-5);
        // Made room but pushed an object out: the penalty only.
        let mut out = item(2, false, -0.5, false);
        out.transition.obs = it.transition.obs.clone();
        out.transition.next_obs = obs(32, 32, Some((10, 12)));
        let e = dqn.expand(&out).unwrap();
        assert!((dqn.target(&e).unwrap() - (-0.5 + future(&dqn, &e))).abs() < 1e-5);
        // Off: no room reward.
        dqn.cfg.room_reward = 0.0;
        let mut it = item(3, false, 0.0, false);
        it.transition.obs = out.transition.obs.clone();
        it.transition.next_obs = obs(32, 32, Some((10, 12)));
        let e = dqn.expand(&it).unwrap();
        assert!((dqn.target(&e).unwrap() - future(&dqn, &e)).abs() < 1e-5);
    }

    /// With augmented copies an update still lowers the loss on a fixed batch, and the
    /// priorities are those of the executed actions: the same as without copies on the
    /// first update (same weights, same targets).
    #[test]
    fn augmented_copies_train_and_keep_the_priorities_of_the_executed_action() {
        let batch = vec![item(1, true, 1.0, true), item(2, false, 0.0, true)];
        let mut reference = tiny();
        let mut dqn = tiny();
        let same = reference.net.snapshot().unwrap();
        checkpoint::assign(&dqn.net.variables(), &same, "copy").unwrap();
        reference.cfg.augment_copies = 0;
        let plain = reference.update(&batch).unwrap();
        dqn.cfg.augment_copies = 3;
        let first = dqn.update(&batch).unwrap();
        for (a, b) in plain.td_errors.iter().zip(&first.td_errors) {
            assert!((a.unwrap() - b.unwrap()).abs() < 1e-5, "{a:?} vs {b:?}");
        }
        halves_the_loss(&mut dqn, &batch, &first);
    }

    #[test]
    fn unusable_items_are_skipped_not_fatal() {
        let mut dqn = tiny();
        let mut bad = item(1, true, 1.0, true);
        bad.transition.obs = obs(16, 16, None);
        let r = dqn.update(&[bad, item(2, true, 0.0, true)]).unwrap();
        assert_eq!(r.td_errors[0], None);
        assert!(r.td_errors[1].is_some());
    }
}
