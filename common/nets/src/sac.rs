//! The SAC networks of the pick-place task (seed 001): a combined feature extractor (a
//! CNN over the 64×64 RGB image and an MLP over the 26-d state, concatenated), a
//! tanh-squashed Gaussian actor, and twin Q critics. The actor and the critics own
//! separate extractors (stable-baselines3's SAC default).

use super::dense::{Dense, WeightLayout, dense, fused};
use super::im2col::im2col_nhwc;
use super::relu::relu;
use super::seeded_init::seeded_builder;
use super::strided_conv::StridedConv;
use armada_core::config::SacNetConfig;
use candle_core::{D, DType, Device, Result, Tensor};
use candle_nn::{Conv2dConfig, VarBuilder, VarMap};
use serde::{Deserialize, Serialize};

pub use armada_core::config::ExtractorKind;

/// Shapes of the SAC networks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SacSpec {
    pub extractor: ExtractorKind,
    pub image_size: usize,
    pub state_dim: usize,
    pub action_dim: usize,
    /// Image and state feature widths after their linear layers.
    pub image_features: usize,
    pub state_features: usize,
    /// Hidden layers of the actor and of each critic (SB3: [256, 256]).
    pub hidden: Vec<usize>,
}

impl SacSpec {
    /// The compact default for 2 CPU cores.
    /// The networks `cfg` describes, for images of `image_size` (the 26-d state and the
    /// 7-D action of seed 001).
    pub fn from_config(cfg: &SacNetConfig, image_size: u32) -> Self {
        Self {
            extractor: cfg.extractor,
            image_size: image_size as usize,
            state_dim: 26,
            action_dim: 7,
            image_features: cfg.image_features,
            state_features: cfg.state_features,
            hidden: cfg.hidden.clone(),
        }
    }

    pub fn compact() -> Self {
        Self {
            extractor: ExtractorKind::Compact,
            image_size: 64,
            state_dim: 26,
            action_dim: 7,
            image_features: 64,
            state_features: 64,
            hidden: vec![256, 256],
        }
    }

    /// NatureCNN image features (256, as SB3's CombinedExtractor) for comparison.
    pub fn nature_cnn() -> Self {
        Self {
            extractor: ExtractorKind::NatureCnn,
            image_features: 256,
            ..Self::compact()
        }
    }
}

/// Log-std limits of the actor (SB3).
const LOG_STD_MIN: f64 = -20.0;
const LOG_STD_MAX: f64 = 2.0;
/// Added inside log(1 − tanh²) for stability (SB3).
const SQUASH_EPS: f64 = 1e-6;

/// A convolution whose kernel equals its stride (non-overlapping patches), written as
/// reshape + permute + one matmul: `w` is (k·k·C_in, C_out) in (ky, kx, c) order.
#[derive(Clone)]
pub struct PatchConv {
    k: usize,
    w: Tensor,
    b: Tensor,
}

impl PatchConv {
    pub fn new(cin: usize, cout: usize, k: usize, vb: VarBuilder) -> Result<Self> {
        let fan_in = cin * k * k;
        let bound = 1.0 / (fan_in as f64).sqrt();
        let w = vb.get_with_hints(
            (fan_in, cout),
            "weight",
            candle_nn::Init::Uniform {
                lo: -bound,
                up: bound,
            },
        )?;
        let b = vb.get_with_hints(
            cout,
            "bias",
            candle_nn::Init::Uniform {
                lo: -bound,
                up: bound,
            },
        )?;
        Ok(Self { k, w, b })
    }

    /// relu(forward(x)), with the ReLU fused into the matmul on the CPU.
    pub fn forward_relu(&self, x: &Tensor) -> Result<Tensor> {
        let (n, h, w, c) = x.dims4()?;
        let (k, ho, wo) = (self.k, h / self.k, w / self.k);
        let p = if k == 1 {
            x.reshape((n * h * w, c))?
        } else if x.device().is_cpu() {
            im2col_nhwc(x, k, k)?
        } else {
            return relu(&self.forward(x)?);
        };
        if !fused(&p) {
            return relu(&self.forward(x)?);
        }
        dense(&p, &self.w, &self.b, WeightLayout::InOut, true)?.reshape((n, ho, wo, self.w.dim(1)?))
    }

    /// (B, H, W, C) → (B, H/k, W/k, C_out), channels last.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (n, h, w, _) = x.dims4()?;
        let (k, ho, wo) = (self.k, h / self.k, w / self.k);
        let p = if x.device().is_cpu() {
            im2col_nhwc(x, k, k)?
        } else {
            let c = x.dim(3)?;
            x.narrow(1, 0, ho * k)?
                .narrow(2, 0, wo * k)?
                .reshape((n, ho, k, wo, k, c))?
                .permute((0, 1, 3, 2, 4, 5))?
                .contiguous()?
                .reshape((n * ho * wo, k * k * c))?
        };
        let y = p.matmul(&self.w)?.broadcast_add(&self.b)?;
        y.reshape((n, ho, wo, self.w.dim(1)?))
    }
}

/// The combined extractor.
pub struct Extractor {
    pool: bool,
    patches: Vec<PatchConv>,
    convs: Vec<StridedConv>,
    image: Dense,
    state: Dense,
    pub out_dim: usize,
}

fn conv_out(n: usize, k: usize, s: usize) -> usize {
    (n - k) / s + 1
}

impl Extractor {
    pub fn new(spec: &SacSpec, vb: VarBuilder) -> Result<Self> {
        let cfg = |stride| Conv2dConfig {
            stride,
            ..Default::default()
        };
        let mut side = spec.image_size;
        let (mut channels, mut patches, mut convs) = (3, vec![], vec![]);
        let pool = spec.extractor == ExtractorKind::Compact;
        match spec.extractor {
            ExtractorKind::Compact => {
                side /= 2;
                for (i, (cin, cout, k)) in [(3, 16, 4), (16, 32, 2)].into_iter().enumerate() {
                    patches.push(PatchConv::new(cin, cout, k, vb.pp(format!("patch.{i}")))?);
                    side /= k;
                    channels = cout;
                }
            }
            ExtractorKind::NatureCnn => {
                for (i, (cin, cout, k, s)) in [(3, 32, 8, 4), (32, 64, 4, 2), (64, 64, 3, 1)]
                    .into_iter()
                    .enumerate()
                {
                    let conv = candle_nn::conv2d(cin, cout, k, cfg(s), vb.pp(format!("cnn.{i}")))?;
                    convs.push(StridedConv::new(&conv, s)?);
                    side = conv_out(side, k, s);
                    channels = cout;
                }
            }
        }
        let flat = channels * side * side;
        Ok(Self {
            pool,
            patches,
            convs,
            image: Dense::new(flat, spec.image_features, vb.pp("image"))?,
            state: Dense::new(spec.state_dim, spec.state_features, vb.pp("state"))?,
            out_dim: spec.image_features + spec.state_features,
        })
    }

    /// Features of a batch of prepared images (see [`prepare_images`]) and states
    /// (B, 26).
    pub fn forward(&self, images: &Tensor, states: &Tensor) -> Result<Tensor> {
        let x = if self.pool {
            // Images arrive pooled and cut into the first layer's patches:
            // (B, H', W', k·k·3); the first layer is one matmul (a 1×1 patch).
            let mut x = PatchConv {
                k: 1,
                ..self.patches[0].clone()
            }
            .forward_relu(images)?;
            for p in &self.patches[1..] {
                x = p.forward_relu(&x)?;
            }
            x
        } else {
            // Channels last through the convolutions; flattened in (C, H, W) order as
            // a candle/PyTorch NatureCNN would.
            let mut x = images.clone();
            for c in &self.convs {
                x = c.forward_relu(&x)?;
            }
            x.permute((0, 3, 1, 2))?
        };
        let x = x.flatten_from(1)?;
        let img = self.image.forward_relu(&x)?;
        let st = self.state.forward_relu(states)?;
        Tensor::cat(&[img, st], 1)
    }
}

/// Linear layers with ReLU between (none after the last).
pub struct Mlp {
    layers: Vec<Dense>,
}

impl Mlp {
    pub fn new(dims: &[usize], vb: VarBuilder) -> Result<Self> {
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, w)| Dense::new(w[0], w[1], vb.pp(i.to_string())))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { layers })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_with(x, false)
    }

    /// `frozen`: the weights enter as constants, so a backward pass through this MLP
    /// computes the input's gradient only (no weight gradients to compute and drop).
    pub fn forward_with(&self, x: &Tensor, frozen: bool) -> Result<Tensor> {
        self.run(x, frozen, false)
    }

    /// With a ReLU after the last layer too.
    pub fn forward_relu(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, false, true)
    }

    fn run(&self, x: &Tensor, frozen: bool, relu_last: bool) -> Result<Tensor> {
        let mut x = x.clone();
        for (i, l) in self.layers.iter().enumerate() {
            let relu = relu_last || i + 1 < self.layers.len();
            x = l.forward_with(&x, relu, frozen)?;
        }
        Ok(x)
    }
}

/// Turns RGB bytes (B, H, W, 3) into the first layer's input, in one pass over the
/// bytes (candle's dtype conversion and strided reductions cost more than the whole
/// compact network): for `Compact`, 0–1 values 2×2-average-pooled and cut into 4×4
/// patches, (B, H/8, W/8, 48) in (ky, kx, c) order; for `NatureCnn`, 0–1 values
/// (B, H, W, 3), channels last ([`StridedConv`]).
pub fn prepare_images(spec: &SacSpec, bytes: &[u8], n: usize, device: &Device) -> Result<Tensor> {
    let s = spec.image_size;
    if bytes.len() != n * s * s * 3 {
        return Err(candle_core::Error::Msg(format!(
            "{} image bytes for {n} images of {s}×{s}×3",
            bytes.len()
        )));
    }
    match spec.extractor {
        ExtractorKind::Compact => {
            // pooled pixel (py, px) = mean of the 2×2 block; patch (gy, gx) holds pooled
            // pixels (4gy + ky, 4gx + kx).
            let (ps, k) = (s / 2, 4);
            let g = ps / k;
            let mut out = vec![0f32; n * g * g * k * k * 3];
            for b in 0..n {
                let img = &bytes[b * s * s * 3..(b + 1) * s * s * 3];
                for py in 0..g * k {
                    for px in 0..g * k {
                        let (gy, ky, gx, kx) = (py / k, py % k, px / k, px % k);
                        let base = (((b * g + gy) * g + gx) * k * k + ky * k + kx) * 3;
                        for c in 0..3 {
                            let at = |y: usize, x: usize| img[(y * s + x) * 3 + c] as f32;
                            let (y, x) = (2 * py, 2 * px);
                            out[base + c] =
                                (at(y, x) + at(y, x + 1) + at(y + 1, x) + at(y + 1, x + 1))
                                    * (0.25 / 255.0);
                        }
                    }
                }
            }
            Tensor::from_vec(out, (n, g, g, k * k * 3), device)
        }
        ExtractorKind::NatureCnn => {
            let out = bytes.iter().map(|&v| v as f32 / 255.0).collect::<Vec<_>>();
            Tensor::from_vec(out, (n, s, s, 3), device)
        }
    }
}

/// The tanh-squashed Gaussian policy.
pub struct Actor {
    pub extractor: Extractor,
    body: Mlp,
    mu: Dense,
    log_std: Dense,
}

/// `log π(a)` of `a = tanh(μ + σ·ε)`: the Gaussian log-density of `u = μ + σ·ε` minus
/// `Σ log(1 − tanh(u)² + 1e-6)`, summed over action dimensions → (B,).
pub fn squashed_log_prob(log_std: &Tensor, eps: &Tensor, u: &Tensor) -> Result<Tensor> {
    let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let gauss = ((eps.sqr()? * -0.5)? - log_std)?.affine(1.0, -half_log_2pi)?;
    let squash = (u.tanh()?.sqr()?.affine(-1.0, 1.0 + SQUASH_EPS))?.log()?;
    (gauss - squash)?.sum(D::Minus1)
}

impl Actor {
    pub fn new(spec: &SacSpec, vb: VarBuilder) -> Result<Self> {
        let extractor = Extractor::new(spec, vb.pp("extractor"))?;
        let mut dims = vec![extractor.out_dim];
        dims.extend(&spec.hidden);
        let last = *dims.last().unwrap_or(&extractor.out_dim);
        // μ and log σ read the last hidden layer (after its ReLU, applied in `gaussian`).
        let body = Mlp::new(&dims, vb.pp("body"))?;
        Ok(Self {
            extractor,
            body,
            mu: Dense::new(last, spec.action_dim, vb.pp("mu"))?,
            log_std: Dense::new(last, spec.action_dim, vb.pp("log_std"))?,
        })
    }

    /// Mean and clamped log standard deviation of the pre-squash Gaussian.
    pub fn gaussian(&self, images: &Tensor, states: &Tensor) -> Result<(Tensor, Tensor)> {
        let f = self.extractor.forward(images, states)?;
        let h = self.body.forward_relu(&f)?;
        let mu = self.mu.forward(&h)?;
        let log_std = self.log_std.forward(&h)?.clamp(LOG_STD_MIN, LOG_STD_MAX)?;
        Ok((mu, log_std))
    }

    /// A reparameterised sample with noise `eps` (B, A): the squashed action and its
    /// log-probability (B,).
    pub fn sample(
        &self,
        images: &Tensor,
        states: &Tensor,
        eps: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let (a, logp, _) = self.sample_and_mean(images, states, eps)?;
        Ok((a, logp))
    }

    /// [`Actor::sample`] and the deterministic action tanh(μ) of the same forward pass.
    pub fn sample_and_mean(
        &self,
        images: &Tensor,
        states: &Tensor,
        eps: &Tensor,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let (mu, log_std) = self.gaussian(images, states)?;
        let u = (&mu + (log_std.exp()? * eps)?)?;
        let logp = squashed_log_prob(&log_std, eps, &u)?;
        Ok((u.tanh()?, logp, mu.tanh()?))
    }

    /// The deterministic action tanh(μ) (evaluation).
    pub fn mean_action(&self, images: &Tensor, states: &Tensor) -> Result<Tensor> {
        self.gaussian(images, states)?.0.tanh()
    }
}

/// Twin Q networks over the critic's own extractor.
pub struct Critic {
    pub extractor: Extractor,
    q1: Mlp,
    q2: Mlp,
}

impl Critic {
    pub fn new(spec: &SacSpec, vb: VarBuilder) -> Result<Self> {
        let extractor = Extractor::new(spec, vb.pp("extractor"))?;
        let mut dims = vec![extractor.out_dim + spec.action_dim];
        dims.extend(&spec.hidden);
        dims.push(1);
        Ok(Self {
            q1: Mlp::new(&dims, vb.pp("q1"))?,
            q2: Mlp::new(&dims, vb.pp("q2"))?,
            extractor,
        })
    }

    /// Q1 and Q2 of (observation, action), each (B,).
    pub fn q(
        &self,
        images: &Tensor,
        states: &Tensor,
        actions: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let f = self.extractor.forward(images, states)?;
        let x = Tensor::cat(&[f, actions.clone()], 1)?;
        Ok((
            self.q1.forward(&x)?.squeeze(1)?,
            self.q2.forward(&x)?.squeeze(1)?,
        ))
    }

    /// Q1 and Q2 with the critic's weights as constants: gradients reach `actions`
    /// only (the actor's loss, the target critics).
    pub fn q_frozen(
        &self,
        images: &Tensor,
        states: &Tensor,
        actions: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let f = self.extractor.forward(images, states)?.detach();
        let x = Tensor::cat(&[f, actions.clone()], 1)?;
        Ok((
            self.q1.forward_with(&x, true)?.squeeze(1)?,
            self.q2.forward_with(&x, true)?.squeeze(1)?,
        ))
    }
}

/// The variables of a parameter store, sorted by name.
pub fn named_vars(m: &VarMap) -> Vec<(String, candle_core::Var)> {
    let data = m.data().lock().unwrap_or_else(|p| p.into_inner());
    let mut v: Vec<_> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// A CPU copy of every tensor of a parameter store (weight broadcast, checkpoints).
pub fn snapshot(m: &VarMap) -> Result<std::collections::BTreeMap<String, Tensor>> {
    named_vars(m)
        .into_iter()
        .map(|(k, v)| Ok((k, v.as_tensor().to_device(&Device::Cpu)?.copy()?)))
        .collect()
}

/// A policy alone (what an actor needs): the actor network and its parameters.
pub struct SacPolicy {
    pub spec: SacSpec,
    pub actor: Actor,
    pub vars: VarMap,
    device: Device,
}

impl SacPolicy {
    /// A freshly initialised policy; the same `seed` gives the same weights as the
    /// actor of [`SacNets::new`].
    pub fn new(spec: &SacSpec, seed: u64, device: &Device) -> Result<Self> {
        let vars = VarMap::new();
        let actor = Actor::new(
            spec,
            seeded_builder(&vars, seed, DType::F32, device).pp("actor"),
        )?;
        Ok(Self {
            spec: spec.clone(),
            actor,
            vars,
            device: device.clone(),
        })
    }

    /// An action for one observation: `eps` standard-normal noise, or `None` for the
    /// mean action.
    pub fn act(&self, image: &[u8], state: &[f32], eps: Option<&[f32]>) -> Result<Vec<f32>> {
        let img = prepare_images(&self.spec, image, 1, &self.device)?;
        let st = Tensor::from_slice(state, (1, state.len()), &self.device)?;
        let a = match eps {
            None => self.actor.mean_action(&img, &st)?,
            Some(e) => {
                let e = Tensor::from_slice(e, (1, e.len()), &self.device)?;
                self.actor.sample(&img, &st, &e)?.0
            }
        };
        a.squeeze(0)?.to_vec1::<f32>()
    }
}

/// All SAC networks with their parameter stores (for optimisers, weight broadcast and
/// checkpoints): the actor, the critic and its Polyak-averaged target.
pub struct SacNets {
    pub spec: SacSpec,
    pub actor: Actor,
    pub actor_vars: VarMap,
    pub critic: Critic,
    pub critic_vars: VarMap,
    pub target: Critic,
    pub target_vars: VarMap,
}

impl SacNets {
    /// Fresh networks (PyTorch-like default initialisation, drawn from `seed`); the
    /// target starts as a copy of the critic.
    pub fn new(spec: &SacSpec, seed: u64, device: &Device) -> Result<Self> {
        let actor_vars = VarMap::new();
        let critic_vars = VarMap::new();
        let target_vars = VarMap::new();
        let vb = |m: &VarMap| seeded_builder(m, seed, DType::F32, device);
        let actor = Actor::new(spec, vb(&actor_vars).pp("actor"))?;
        let critic = Critic::new(spec, vb(&critic_vars).pp("critic"))?;
        let target = Critic::new(spec, vb(&target_vars).pp("critic"))?;
        let nets = Self {
            spec: spec.clone(),
            actor,
            actor_vars,
            critic,
            critic_vars,
            target,
            target_vars,
        };
        nets.polyak(1.0)?;
        Ok(nets)
    }

    /// target ← τ·critic + (1 − τ)·target.
    pub fn polyak(&self, tau: f64) -> Result<()> {
        let src = self
            .critic_vars
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("poisoned critic vars".into()))?;
        let dst = self
            .target_vars
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("poisoned target vars".into()))?;
        for (name, t) in dst.iter() {
            let s = src
                .get(name)
                .ok_or_else(|| candle_core::Error::Msg(format!("target has {name}, critic not")))?;
            if super::inplace::supported(t) {
                super::inplace::scale_add(t, s, 1.0 - tau, tau)?;
                continue;
            }
            let v = ((s.as_tensor() * tau)? + (t.as_tensor() * (1.0 - tau))?)?;
            t.set(&v.detach())?;
        }
        Ok(())
    }

    /// Number of actor parameters.
    pub fn actor_parameters(&self) -> usize {
        self.actor_vars
            .all_vars()
            .iter()
            .map(|v| v.elem_count())
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squashed_log_prob_matches_a_hand_computation() {
        let d = Device::Cpu;
        let mu = [0.3f64, -1.2];
        let log_std = [-0.5f64, 0.4];
        let eps = [0.7f64, -0.2];
        let u: Vec<f64> = (0..2).map(|i| mu[i] + log_std[i].exp() * eps[i]).collect();
        let mut want = 0.0;
        for i in 0..2 {
            let gauss =
                -0.5 * eps[i] * eps[i] - log_std[i] - 0.5 * (2.0 * std::f64::consts::PI).ln();
            want += gauss - (1.0 - u[i].tanh().powi(2) + 1e-6).ln();
        }
        let t = |v: &[f64]| {
            let f: Vec<f32> = v.iter().map(|x| *x as f32).collect();
            Tensor::from_vec(f, (1, v.len()), &d).unwrap()
        };
        let got = squashed_log_prob(&t(&log_std), &t(&eps), &t(&u))
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()[0];
        assert!((got as f64 - want).abs() < 1e-5, "{got} vs {want}");
    }

    /// The im2col patches equal the reshape/permute form of non-overlapping k×k blocks
    /// (the layer's weight row order), forward and backward.
    #[test]
    fn patch_conv_patches_are_the_blocks() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let p = PatchConv::new(5, 3, 2, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        let x =
            candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 6, 7, 5), &dev).unwrap())
                .unwrap();
        let blocks = x
            .as_tensor()
            .narrow(2, 0, 6)
            .unwrap()
            .reshape((2, 3, 2, 3, 2, 5))
            .unwrap()
            .permute((0, 1, 3, 2, 4, 5))
            .unwrap()
            .reshape((18, 20))
            .unwrap();
        let want = blocks
            .matmul(&p.w)
            .unwrap()
            .broadcast_add(&p.b)
            .unwrap()
            .reshape((2, 3, 3, 3))
            .unwrap();
        let got = p.forward(x.as_tensor()).unwrap();
        let diff = crate::im2col::max_abs_diff;
        assert!(diff(&want, &got) < 1e-5);
        let gw = want.sqr().unwrap().sum_all().unwrap().backward().unwrap();
        let gg = got.sqr().unwrap().sum_all().unwrap().backward().unwrap();
        for t in [x.as_tensor(), &p.w] {
            assert!(diff(gw.get(t).unwrap(), gg.get(t).unwrap()) < 1e-4);
        }
    }

    #[test]
    fn shapes_and_target_copy() {
        let d = Device::Cpu;
        for spec in [SacSpec::compact(), SacSpec::nature_cnn()] {
            let nets = SacNets::new(&spec, 0, &d).unwrap();
            let img = prepare_images(&spec, &[7u8; 3 * 64 * 64 * 3], 3, &d).unwrap();
            let st = Tensor::zeros((3, 26), DType::F32, &d).unwrap();
            let eps = Tensor::zeros((3, 7), DType::F32, &d).unwrap();
            let (a, logp) = nets.actor.sample(&img, &st, &eps).unwrap();
            assert_eq!(a.dims(), &[3, 7]);
            assert_eq!(logp.dims(), &[3]);
            let (q1, _) = nets.critic.q(&img, &st, &a).unwrap();
            let (t1, _) = nets.target.q(&img, &st, &a).unwrap();
            assert_eq!(q1.to_vec1::<f32>().unwrap(), t1.to_vec1::<f32>().unwrap());
        }
    }

    #[test]
    fn an_actor_policy_starts_from_the_learners_actor_weights() {
        let d = Device::Cpu;
        let spec = SacSpec::compact();
        let flat = |m: &VarMap| {
            snapshot(m)
                .unwrap()
                .into_iter()
                .map(|(k, t)| (k, t.flatten_all().unwrap().to_vec1::<f32>().unwrap()))
                .collect::<Vec<_>>()
        };
        let learner = flat(&SacNets::new(&spec, 4, &d).unwrap().actor_vars);
        assert_eq!(learner, flat(&SacPolicy::new(&spec, 4, &d).unwrap().vars));
        assert_ne!(learner, flat(&SacPolicy::new(&spec, 5, &d).unwrap().vars));
    }
}

#[cfg(test)]
mod prepare_tests {
    use super::*;

    #[test]
    fn prepared_compact_images_are_pooled_patches() {
        let spec = SacSpec::compact();
        let s = 64;
        let bytes: Vec<u8> = (0..s * s * 3).map(|i| (i * 7 % 251) as u8).collect();
        let t = prepare_images(&spec, &bytes, 1, &Device::Cpu).unwrap();
        assert_eq!(t.dims(), &[1, 8, 8, 48]);
        let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // Patch (gy, gx) = (1, 2), kernel (ky, kx) = (3, 1), channel 2 is pooled pixel
        // (7, 9) = mean of source pixels (14..16, 18..20).
        let px = |y: usize, x: usize| bytes[(y * s + x) * 3 + 2] as f32 / 255.0;
        let want = (px(14, 18) + px(14, 19) + px(15, 18) + px(15, 19)) / 4.0;
        let got = v[((8 + 2) * 16 + 3 * 4 + 1) * 3 + 2];
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        assert!(prepare_images(&spec, &bytes[1..], 1, &Device::Cpu).is_err());
    }
}
