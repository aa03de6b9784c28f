//! Soft actor-critic for the pick-place task, one update top to bottom (the order of
//! stable-baselines3's `SAC.train`):
//!
//! 1. sample a ~ π(·|s) with log-probability; temperature loss
//!    `−log α · (log π(a|s) + H_target)` (automatic entropy tuning);
//! 2. critic target `y = r + γ (1 − done) (min(Q'₁, Q'₂)(s′, a′) − α log π(a′|s′))`
//!    with a′ ~ π(·|s′) and the Polyak-averaged target critics; critic loss
//!    `½ (MSE(Q₁, y) + MSE(Q₂, y))`;
//! 3. actor loss `α log π(a|s) − min(Q₁, Q₂)(s, a)` through the updated critics, held
//!    constant (only the actor's parameters get gradients); with `parallel_update`,
//!    through the critics before step 2, so that 2 and 3 run at once on two threads;
//! 4. target ← τ·critic + (1 − τ)·target.

use crate::algorithm::{Algorithm, Batcher, Tensors, Update};
use crate::error::LearnerError;
use armada_core::config::SacConfig;
use armada_nets::NetworkId;
use armada_nets::adam::{Adam, AdamParams};
use armada_nets::checkpoint::{self, SacLayout};
use armada_nets::sac::{SacNets, SacSpec, named_vars, prepare_images, snapshot};
use candle_core::{D, DType, Device, Result, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

pub use crate::sac_batch::SacBatch;

/// What one update measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SacStats {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub alpha: f64,
    pub alpha_loss: f64,
    /// −mean log π(a|s): the policy's entropy estimate.
    pub entropy: f64,
    pub q_mean: f64,
}

/// The critic target of step 2 (all inputs (B,)).
pub fn critic_target(
    rewards: &Tensor,
    dones: &Tensor,
    target_q1: &Tensor,
    target_q2: &Tensor,
    next_log_prob: &Tensor,
    alpha: f64,
    discount: f64,
) -> Result<Tensor> {
    let soft = (target_q1.minimum(target_q2)? - (next_log_prob * alpha)?)?;
    let not_done = dones.affine(-1.0, 1.0)?;
    rewards + ((not_done * soft)? * discount)?
}

/// The Q-filtered behaviour-cloning loss (Nair et al. 2018) over a batch's
/// demonstration steps: the mean over the demonstration steps whose action the
/// critic values above the policy's (`q_demo > q_pi`, both (B,)) of
/// ‖mean_action − action‖² (rows (B, A)); 0 when there are none.
pub fn bc_loss(
    mean_action: &Tensor,
    actions: &Tensor,
    demos: &Tensor,
    q_demo: &Tensor,
    q_pi: &Tensor,
) -> Result<Tensor> {
    let better = q_demo.gt(q_pi)?.to_dtype(demos.dtype())?;
    let mask = (demos * better)?;
    let err = (mean_action - actions)?.sqr()?.sum(D::Minus1)?;
    let count = scalar(&demos.sum_all()?)?.max(1.0);
    (err * mask)?.sum_all()? / count
}

/// What the critic's pass of an update computed.
struct CriticPass {
    grads: candle_core::backprop::GradStore,
    loss: f64,
    q_mean: f64,
}

/// π's reparameterised sample on a batch's observations, with its graph.
struct PolicySample {
    a: Tensor,
    logp: Tensor,
    mean: Tensor,
}

/// What the actor's pass of an update computed.
struct ActorPass {
    grads: candle_core::backprop::GradStore,
    alpha_grads: candle_core::backprop::GradStore,
    actor_loss: f64,
    alpha_loss: f64,
    entropy: f64,
}

/// The learner's SAC state: networks, optimisers, temperature.
pub struct Sac {
    pub nets: SacNets,
    pub cfg: SacConfig,
    actor_opt: Adam,
    critic_opt: Adam,
    log_alpha: Var,
    alpha_opt: Adam,
    rng: ChaCha8Rng,
    device: Device,
    pub updates: u64,
}

fn named(m: &candle_nn::VarMap) -> Vec<(String, Var)> {
    let data = m.data().lock().map(|d| {
        let mut v: Vec<(String, Var)> = d.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    });
    data.unwrap_or_default()
}

/// Standard normal noise (B, A) from a seeded generator (Box–Muller), so that runs
/// repeat.
pub fn normal_noise(
    rng: &mut impl Rng,
    rows: usize,
    cols: usize,
    device: &Device,
) -> Result<Tensor> {
    let n = rows * cols;
    let mut v = Vec::with_capacity(n);
    while v.len() < n {
        let (a, b) = armada_core::sampling::standard_normal_pair(rng);
        v.push(a);
        v.push(b);
    }
    v.truncate(n);
    Tensor::from_vec(v, (rows, cols), device)
}

fn scalar(t: &Tensor) -> Result<f64> {
    t.to_dtype(DType::F64)?.to_scalar::<f64>()
}

impl Sac {
    pub fn new(spec: &SacSpec, cfg: &SacConfig, seed: u64, device: &Device) -> Result<Self> {
        let nets = SacNets::new(spec, seed, device)?;
        let adam = AdamParams::with_lr(cfg.learning_rate);
        let log_alpha = Var::new(&[cfg.initial_alpha.max(1e-8).ln() as f32], device)?;
        Ok(Self {
            actor_opt: Adam::new(named(&nets.actor_vars), adam),
            critic_opt: Adam::new(named(&nets.critic_vars), adam),
            alpha_opt: Adam::new(vec![("log_alpha".into(), log_alpha.clone())], adam),
            log_alpha,
            nets,
            cfg: cfg.clone(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            device: device.clone(),
            updates: 0,
        })
    }

    /// The current temperature α.
    pub fn alpha(&self) -> Result<f64> {
        scalar(&self.log_alpha.as_tensor().exp()?.sum_all()?)
    }

    /// The temperature as named tensors (checkpoints).
    pub fn temperature(&self) -> Result<std::collections::BTreeMap<String, Tensor>> {
        let mut m = std::collections::BTreeMap::new();
        m.insert(
            "log_alpha".to_string(),
            self.log_alpha.as_tensor().to_device(&Device::Cpu)?.copy()?,
        );
        Ok(m)
    }

    /// Restores the temperature saved by [`Sac::temperature`].
    pub fn restore_temperature(
        &mut self,
        t: &std::collections::BTreeMap<String, Tensor>,
    ) -> std::result::Result<(), String> {
        let v = t
            .get("log_alpha")
            .ok_or("checkpoint lacks temperature/log_alpha")?;
        let v = v.to_device(&self.device).map_err(|e| e.to_string())?;
        if v.dims() != self.log_alpha.dims() {
            return Err(format!("temperature/log_alpha has shape {:?}", v.dims()));
        }
        self.log_alpha.set(&v).map_err(|e| e.to_string())
    }

    /// The three optimizers' moments as named tensors (`actor/…`, `critic/…`,
    /// `alpha/…`), for checkpoints.
    pub fn optimizer_state(&self) -> Result<std::collections::BTreeMap<String, Tensor>> {
        let mut out = std::collections::BTreeMap::new();
        for (prefix, opt) in [
            (SacLayout::ACTOR, &self.actor_opt),
            (SacLayout::CRITIC, &self.critic_opt),
            (SacLayout::ALPHA, &self.alpha_opt),
        ] {
            checkpoint::insert_part(&mut out, prefix, opt.state()?);
        }
        Ok(out)
    }

    /// Restores [`Sac::optimizer_state`]; on error the optimizers it did not reach are
    /// unchanged and the message names the tensor.
    pub fn restore_optimizers(
        &mut self,
        state: &std::collections::BTreeMap<String, Tensor>,
    ) -> std::result::Result<(), String> {
        for (prefix, opt) in [
            (SacLayout::ACTOR, &mut self.actor_opt),
            (SacLayout::CRITIC, &mut self.critic_opt),
            (SacLayout::ALPHA, &mut self.alpha_opt),
        ] {
            opt.load_state(&checkpoint::part(state, prefix))
                .map_err(|e| format!("{prefix}: {e}"))?;
        }
        Ok(())
    }

    /// Critic loss on a batch with the current networks (no update).
    pub fn critic_loss(&mut self, b: &SacBatch) -> Result<f64> {
        let eps_next = self.noise(b)?;
        let alpha = self.alpha()?;
        let y = self.target(b, &eps_next, alpha)?;
        let (q1, q2) = self.nets.critic.q(&b.images, &b.states, &b.actions)?;
        let loss = ((q1 - &y)?.sqr()?.mean_all()? + (q2 - &y)?.sqr()?.mean_all()?)? * 0.5;
        scalar(&loss?)
    }

    /// Standard normal noise shaped like the batch's actions.
    fn noise(&mut self, b: &SacBatch) -> Result<Tensor> {
        let (n, a_dim) = b.actions.dims2()?;
        normal_noise(&mut self.rng, n, a_dim, &self.device)
    }

    /// Step 2's critic target, with a′ = π(s′) drawn with noise `eps_next`.
    fn target(&self, b: &SacBatch, eps_next: &Tensor, alpha: f64) -> Result<Tensor> {
        let (next_a, next_logp) =
            self.nets
                .actor
                .sample(&b.next_images, &b.next_states, eps_next)?;
        let (t1, t2) = self
            .nets
            .target
            .q_frozen(&b.next_images, &b.next_states, &next_a)?;
        Ok(critic_target(
            &b.rewards,
            &b.dones,
            &t1,
            &t2,
            &next_logp,
            alpha,
            self.cfg.discount,
        )?
        .detach())
    }

    /// Step 2: the critic loss against the target `y` and its gradients.
    fn critic_pass(&self, b: &SacBatch, y: &Tensor) -> Result<CriticPass> {
        let (q1, q2) = self.nets.critic.q(&b.images, &b.states, &b.actions)?;
        let loss = (((&q1 - y)?.sqr()?.mean_all()? + (&q2 - y)?.sqr()?.mean_all()?)? * 0.5)?;
        Ok(CriticPass {
            grads: loss.backward()?,
            loss: scalar(&loss)?,
            q_mean: scalar(&q1.mean_all()?)?,
        })
    }

    /// Step 1's forward pass: a ~ π(·|s) with noise `eps`, log π(a|s) and tanh μ(s).
    fn policy_sample(&self, b: &SacBatch, eps: &Tensor) -> Result<PolicySample> {
        let (a, logp, mean) = self.nets.actor.sample_and_mean(&b.images, &b.states, eps)?;
        Ok(PolicySample { a, logp, mean })
    }

    /// Steps 1 and 3 from the policy's sample: the temperature loss and the actor loss
    /// through the critic as it is now (held constant), and their gradients.
    fn actor_pass(&self, b: &SacBatch, pi: PolicySample, alpha: f64) -> Result<ActorPass> {
        let PolicySample {
            a: a_pi,
            logp,
            mean: mean_pi,
        } = pi;
        let alpha_loss = (self
            .log_alpha
            .as_tensor()
            .broadcast_mul(&(logp.detach() + self.cfg.target_entropy)?)?
            .mean_all()?
            * -1.0)?;
        let critic = &self.nets.critic;
        let (p1, p2) = critic.q_frozen(&b.images, &b.states, &a_pi)?;
        let q_pi = p1.minimum(&p2)?;
        let mut actor_loss = ((&logp * alpha)? - &q_pi)?.mean_all()?;
        if self.cfg.bc_weight > 0.0 {
            let q_pi = q_pi.detach();
            let q_demo = if self.cfg.bc_q_filter {
                let (d1, d2) = critic.q_frozen(&b.images, &b.states, &b.actions)?;
                d1.minimum(&d2)?
            } else {
                // Every demonstration step passes (Q(s, a_π) + 1 > Q(s, a_π)).
                q_pi.affine(1.0, 1.0)?
            };
            let bc = bc_loss(&mean_pi, &b.actions, &b.demos, &q_demo, &q_pi)?;
            let q_scale = scalar(&q_pi.abs()?.mean_all()?)?.max(1e-3);
            actor_loss = (actor_loss + (bc * (self.cfg.bc_weight * q_scale))?)?;
        }
        Ok(ActorPass {
            grads: actor_loss.backward()?,
            alpha_grads: alpha_loss.backward()?,
            actor_loss: scalar(&actor_loss)?,
            alpha_loss: scalar(&alpha_loss)?,
            entropy: -scalar(&logp.mean_all()?)?,
        })
    }

    /// Runs `side` on a second thread while `main` runs on this one; both results.
    fn beside<A: Send, B>(
        &self,
        side: impl FnOnce() -> Result<A> + Send,
        main: impl FnOnce() -> B,
    ) -> Result<(A, B)> {
        std::thread::scope(|s| {
            let side = s.spawn(side);
            let b = main();
            let a = side.join().unwrap_or_else(|_| {
                Err(candle_core::Error::Msg("an update thread panicked".into()))
            });
            Ok((a?, b))
        })
    }

    /// One SAC update (steps 1–4 above). With `parallel_update` the critic's and the
    /// actor's passes run at once on two threads, the actor's through the critic as
    /// it was before this update (softlearning's simultaneous updates); otherwise the
    /// actor's pass follows the critic's step (stable-baselines3's order).
    pub fn update(&mut self, b: &SacBatch) -> Result<SacStats> {
        let eps = self.noise(b)?;
        let eps_next = self.noise(b)?;
        let alpha = self.alpha()?;
        let (critic, actor) = if self.cfg.parallel_update {
            let this = &*self;
            let (actor, critic) = self.beside(
                || this.actor_pass(b, this.policy_sample(b, &eps)?, alpha),
                || {
                    this.target(b, &eps_next, alpha)
                        .and_then(|y| this.critic_pass(b, &y))
                },
            )?;
            let critic = critic?;
            self.critic_opt.step(&critic.grads)?;
            (critic, actor)
        } else {
            let y = self.target(b, &eps_next, alpha)?;
            let critic = self.critic_pass(b, &y)?;
            self.critic_opt.step(&critic.grads)?;
            (
                critic,
                self.actor_pass(b, self.policy_sample(b, &eps)?, alpha)?,
            )
        };
        self.actor_opt.step(&actor.grads)?;
        self.alpha_opt.step(&actor.alpha_grads)?;
        // 4. Targets.
        self.nets.polyak(self.cfg.tau)?;
        self.updates += 1;
        Ok(SacStats {
            critic_loss: critic.loss,
            actor_loss: actor.actor_loss,
            alpha,
            alpha_loss: actor.alpha_loss,
            entropy: actor.entropy,
            q_mean: critic.q_mean,
        })
    }

    /// An action for one observation: sampled (exploration) or the mean (evaluation).
    pub fn act(&mut self, image: &[u8], state: &[f32], deterministic: bool) -> Result<Vec<f32>> {
        let img = prepare_images(&self.nets.spec, image, 1, &self.device)?;
        let st = Tensor::from_slice(state, (1, state.len()), &self.device)?;
        let a = if deterministic {
            self.nets.actor.mean_action(&img, &st)?
        } else {
            let eps = normal_noise(&mut self.rng, 1, self.nets.spec.action_dim, &self.device)?;
            self.nets.actor.sample(&img, &st, &eps)?.0
        };
        a.squeeze(0)?.to_vec1::<f32>()
    }
}

/// The driver's view of SAC: batches are tensors made one ahead on the prefetch
/// thread; the actor's weights are broadcast; checkpoints hold the actor, critics,
/// target critics and temperature under `actor/`, `critic/`, `target/`,
/// `temperature/` and the three optimizers' moments.
impl Algorithm for Sac {
    type Batch = SacBatch;

    fn network(&self) -> NetworkId {
        NetworkId::PickPlace(self.nets.spec.extractor)
    }

    fn batch_size(&self) -> u32 {
        self.cfg.batch_size as u32
    }

    fn prefetch(&self) -> bool {
        true
    }

    fn batcher(&self) -> Batcher<SacBatch> {
        let (spec, device) = (self.nets.spec.clone(), self.device.clone());
        let scale = self.cfg.reward_scale as f32;
        Arc::new(move |items: &[armada_core::wire::SampledItem]| {
            crate::sac_batch::to_batch(items, &spec, scale, &device)
        })
    }

    fn update(&mut self, batch: &SacBatch) -> std::result::Result<Update, LearnerError> {
        let st = Sac::update(self, batch)?;
        let mut log = serde_json::Map::new();
        log.insert("critic_loss".into(), st.critic_loss.into());
        log.insert("actor_loss".into(), st.actor_loss.into());
        log.insert("alpha".into(), st.alpha.into());
        log.insert("entropy".into(), st.entropy.into());
        log.insert("mean_q".into(), st.q_mean.into());
        Ok(Update {
            loss: st.critic_loss,
            mean_q: st.q_mean,
            td_errors: None,
            log,
        })
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn policy_weights(&self) -> std::result::Result<Tensors, LearnerError> {
        Ok(snapshot(&self.nets.actor_vars)?)
    }

    fn state(&self) -> std::result::Result<(Tensors, Tensors), LearnerError> {
        let mut model = Tensors::new();
        for (prefix, m) in [
            (SacLayout::ACTOR, &self.nets.actor_vars),
            (SacLayout::CRITIC, &self.nets.critic_vars),
            (SacLayout::TARGET, &self.nets.target_vars),
        ] {
            checkpoint::insert_part(&mut model, prefix, snapshot(m)?);
        }
        checkpoint::insert_part(&mut model, SacLayout::TEMPERATURE, self.temperature()?);
        Ok((model, self.optimizer_state()?))
    }

    fn restore(
        &mut self,
        model: &Tensors,
        optimizer: Tensors,
        updates: u64,
        origin: &str,
    ) -> std::result::Result<(), LearnerError> {
        let pick = |prefix: &str| -> Tensors { checkpoint::part(model, prefix) };
        checkpoint::assign(
            &named_vars(&self.nets.actor_vars),
            &pick(SacLayout::ACTOR),
            origin,
        )?;
        checkpoint::assign(
            &named_vars(&self.nets.critic_vars),
            &pick(SacLayout::CRITIC),
            origin,
        )?;
        checkpoint::assign(
            &named_vars(&self.nets.target_vars),
            &pick(SacLayout::TARGET),
            origin,
        )?;
        self.restore_temperature(&pick(SacLayout::TEMPERATURE))
            .map_err(|e| LearnerError::Io(format!("{origin}: {e}")))?;
        if optimizer.is_empty() {
            // Checkpoints written before Adam's moments were stored hold none.
            tracing::warn!("{origin} holds no optimizer state; Adam's moments restart");
        } else {
            self.restore_optimizers(&optimizer)
                .map_err(|e| LearnerError::Io(format!("{origin}: optimizer {e}")))?;
        }
        self.updates = updates;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(n: usize, d: &Device, seed: u64) -> SacBatch {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let img: Vec<u8> = (0..n * 64 * 64 * 3).map(|_| rng.random()).collect();
        let f = |rng: &mut ChaCha8Rng, k: usize| -> Vec<f32> {
            (0..k).map(|_| rng.random_range(-1.0..1.0)).collect()
        };
        let spec = SacSpec::compact();
        SacBatch {
            images: prepare_images(&spec, &img, n, d).unwrap(),
            states: Tensor::from_vec(f(&mut rng, n * 26), (n, 26), d).unwrap(),
            actions: Tensor::from_vec(f(&mut rng, n * 7), (n, 7), d).unwrap(),
            rewards: Tensor::from_vec(f(&mut rng, n), n, d).unwrap(),
            next_images: prepare_images(&spec, &img, n, d).unwrap(),
            next_states: Tensor::from_vec(f(&mut rng, n * 26), (n, 26), d).unwrap(),
            dones: Tensor::from_vec(
                (0..n)
                    .map(|i| (i % 5 == 0) as u8 as f32)
                    .collect::<Vec<_>>(),
                n,
                d,
            )
            .unwrap(),
            demos: Tensor::from_vec(
                (0..n)
                    .map(|i| (i % 3 == 0) as u8 as f32)
                    .collect::<Vec<_>>(),
                n,
                d,
            )
            .unwrap(),
        }
    }

    #[test]
    fn critic_target_matches_a_hand_computation() {
        let d = Device::Cpu;
        let t = |v: &[f32]| Tensor::new(v, &d).unwrap();
        let y = critic_target(
            &t(&[1.0, -0.5]),
            &t(&[0.0, 1.0]),
            &t(&[2.0, 3.0]),
            &t(&[1.5, 4.0]),
            &t(&[-0.3, 0.2]),
            0.2,
            0.99,
        )
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
        // y₀ = 1 + 0.99·(min(2, 1.5) − 0.2·(−0.3)) = 1 + 0.99·1.56; y₁ = −0.5 (done).
        assert!((y[0] - (1.0 + 0.99 * 1.56)).abs() < 1e-5, "{y:?}");
        assert!((y[1] + 0.5).abs() < 1e-6, "{y:?}");
    }

    #[test]
    fn bc_loss_counts_the_filtered_demonstration_steps() {
        let d = Device::Cpu;
        let t = |v: &[f32]| Tensor::new(v, &d).unwrap();
        let m = |v: &[[f32; 2]; 3]| Tensor::new(v, &d).unwrap();
        let loss = bc_loss(
            &m(&[[0.0, 0.0], [0.5, 0.5], [1.0, -1.0]]),
            &m(&[[1.0, 0.0], [0.5, 0.0], [0.0, 0.0]]),
            // Steps 0 and 1 are demonstrations, step 2 is not.
            &t(&[1.0, 1.0, 0.0]),
            // The critic prefers the demonstration at step 0 only.
            &t(&[3.0, 1.0, 9.0]),
            &t(&[2.0, 2.0, 0.0]),
        )
        .unwrap();
        // Step 0's squared error 1, divided by the 2 demonstration steps.
        assert!((scalar(&loss).unwrap() - 0.5).abs() < 1e-6);
    }

    #[test]
    fn behaviour_cloning_pulls_the_mean_action_to_the_demonstrations() {
        let d = Device::Cpu;
        let cfg = SacConfig {
            bc_weight: 10.0,
            ..SacConfig::default()
        };
        let mut sac = Sac::new(&SacSpec::compact(), &cfg, 5, &d).unwrap();
        let b = batch(32, &d, 2);
        let gap = |sac: &Sac| {
            let mean = sac.nets.actor.mean_action(&b.images, &b.states).unwrap();
            let err = (mean - &b.actions)
                .unwrap()
                .sqr()
                .unwrap()
                .sum(D::Minus1)
                .unwrap();
            scalar(&(err * &b.demos).unwrap().sum_all().unwrap()).unwrap()
        };
        let before = gap(&sac);
        for _ in 0..60 {
            sac.update(&b).unwrap();
        }
        assert!(gap(&sac) < 0.5 * before, "{before} → {}", gap(&sac));
    }

    #[test]
    fn the_parallel_update_differs_only_in_the_critic_the_actor_sees() {
        let d = Device::Cpu;
        let b = batch(16, &d, 4);
        // Both start from the same (seeded) weights.
        let run = |parallel_update| {
            let cfg = SacConfig {
                parallel_update,
                ..SacConfig::default()
            };
            let mut sac = Sac::new(&SacSpec::compact(), &cfg, 9, &d).unwrap();
            let first = sac.update(&b).unwrap();
            let second = sac.update(&b).unwrap();
            (first, second)
        };
        let (seq1, seq2) = run(false);
        let (par1, par2) = run(true);
        // The critic's pass is the same computation in both orders.
        assert_eq!(seq1.critic_loss, par1.critic_loss);
        assert_eq!(seq1.q_mean, par1.q_mean);
        // The actor's loss reads the stepped critic in one and the old one in the other.
        assert_ne!(seq1.actor_loss, par1.actor_loss);
        assert_ne!(seq2.critic_loss, par2.critic_loss);
    }

    #[test]
    fn the_same_seed_gives_the_same_updates() {
        let d = Device::Cpu;
        let b = batch(16, &d, 4);
        let run = |seed| {
            let mut sac = Sac::new(&SacSpec::compact(), &SacConfig::default(), seed, &d).unwrap();
            let stats = [sac.update(&b).unwrap(), sac.update(&b).unwrap()];
            let weights = armada_nets::sac::snapshot(&sac.nets.actor_vars).unwrap();
            (stats, armada_nets::checkpoint::to_bytes(&weights).unwrap())
        };
        let (a, wa) = run(11);
        let (b2, wb) = run(11);
        let (c, _) = run(12);
        for (x, y) in a.iter().zip(&b2) {
            assert_eq!(x.critic_loss, y.critic_loss);
            assert_eq!(x.actor_loss, y.actor_loss);
        }
        assert_eq!(wa, wb, "same seed, same actor weights after two updates");
        assert_ne!(a[0].critic_loss, c[0].critic_loss);
    }

    #[test]
    fn repeated_parallel_updates_lower_the_critic_loss() {
        let d = Device::Cpu;
        let cfg = SacConfig {
            parallel_update: true,
            ..SacConfig::default()
        };
        let mut sac = Sac::new(&SacSpec::compact(), &cfg, 3, &d).unwrap();
        let b = batch(32, &d, 1);
        let before = sac.critic_loss(&b).unwrap();
        for _ in 0..60 {
            sac.update(&b).unwrap();
        }
        let after = sac.critic_loss(&b).unwrap();
        assert!(after < 0.5 * before, "critic loss {before} → {after}");
    }

    #[test]
    fn repeated_updates_lower_the_critic_loss_on_a_fixed_batch() {
        let d = Device::Cpu;
        let cfg = SacConfig::default();
        let mut sac = Sac::new(&SacSpec::compact(), &cfg, 3, &d).unwrap();
        let b = batch(32, &d, 1);
        let before = sac.critic_loss(&b).unwrap();
        let mut last = SacStats::default();
        for _ in 0..60 {
            last = sac.update(&b).unwrap();
        }
        let after = sac.critic_loss(&b).unwrap();
        assert!(after < 0.5 * before, "critic loss {before} → {after}");
        assert!(last.alpha < cfg.initial_alpha, "α adapts: {}", last.alpha);
        let a = sac.act(&vec![0u8; 64 * 64 * 3], &[0.0; 26], false).unwrap();
        assert_eq!(a.len(), 7);
        assert!(a.iter().all(|v| v.abs() <= 1.0));
    }
}
