//! DenseNet feature trunks (Huang et al.; torchvision's `densenet121().features` layout
//! and parameter names), configurable so that one type serves the exact `reference`
//! DenseNet-121 of docs/reference.md §6 and the `compact` network that trains on 2 CPU cores.

use super::dense_block::{self, LayerRefs};
use super::layers::{Conv, Norm, NormStats, avg_pool_2x2, max_pool_3x3_s2};
use super::side_grads::SideGrads;
use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

/// The shape of a DenseNet feature extractor.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DenseNetSpec {
    /// Layers per dense block (DenseNet-121: 6, 12, 24, 16).
    pub blocks: Vec<usize>,
    /// Channels each dense layer adds (DenseNet-121: 32).
    pub growth: usize,
    /// Bottleneck width as a multiple of `growth` (DenseNet-121: 4).
    pub bn_size: usize,
    /// Channels of the stem convolution (DenseNet-121: 64).
    pub init_features: usize,
    /// Kernel of the stride-2 stem convolution (DenseNet-121: 7).
    pub stem_kernel: usize,
}

impl DenseNetSpec {
    /// DenseNet-121 exactly (docs/reference.md §6: torchvision `densenet121().features`).
    pub fn densenet121() -> Self {
        Self {
            blocks: vec![6, 12, 24, 16],
            growth: 32,
            bn_size: 4,
            init_features: 64,
            stem_kernel: 7,
        }
    }

    /// A small DenseNet for 2 CPU cores: two short blocks, stride 8.
    pub fn compact() -> Self {
        Self {
            blocks: vec![2, 2],
            growth: 12,
            bn_size: 2,
            init_features: 16,
            stem_kernel: 3,
        }
    }

    /// Output stride: stem conv (2) · stem pool (2) · one 2× pool per transition.
    pub fn stride(&self) -> usize {
        4 << (self.blocks.len().saturating_sub(1))
    }

    /// Channels of the final feature map.
    pub fn out_channels(&self) -> usize {
        let mut c = self.init_features;
        for (i, &n) in self.blocks.iter().enumerate() {
            c += n * self.growth;
            if i + 1 < self.blocks.len() {
                c /= 2;
            }
        }
        c
    }

    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.blocks.is_empty() || self.blocks.contains(&0) {
            return Err("blocks must be a non-empty list of positive layer counts".into());
        }
        if self.growth == 0 || self.bn_size == 0 || self.init_features == 0 {
            return Err("growth, bn_size and init_features must be > 0".into());
        }
        if self.stem_kernel.is_multiple_of(2) {
            return Err("stem_kernel must be odd".into());
        }
        Ok(())
    }
}

struct DenseLayer {
    norm1: Norm,
    conv1: Conv,
    norm2: Norm,
    conv2: Conv,
}

struct Transition {
    norm: Norm,
    conv: Conv,
}

/// `features` of a DenseNet: stem, dense blocks with transitions, final BatchNorm (no
/// final ReLU, as torchvision's `.features`).
pub struct DenseNet {
    conv0: Conv,
    norm0: Norm,
    blocks: Vec<Vec<DenseLayer>>,
    transitions: Vec<Transition>,
    norm5: Norm,
    spec: DenseNetSpec,
    /// Run each dense block as one op ([`dense_block`]) where it applies.
    fused_blocks: bool,
    /// Threads of the fused blocks, instead of `run.op_threads`.
    block_threads: Option<usize>,
    /// The fused blocks' parameter gradients, until [`DenseNet::collect_grads`].
    side: SideGrads,
}

impl DenseNet {
    /// Builds the trunk under `vb` with torchvision's names (`conv0`, `denseblock1.
    /// denselayer1.norm1`, `transition1.conv`, `norm5`, ...).
    pub fn new(spec: &DenseNetSpec, vb: VarBuilder) -> Result<Self> {
        let k = spec.stem_kernel;
        let conv0 = Conv::new(3, spec.init_features, k, 2, k / 2, vb.pp("conv0"))?;
        let norm0 = Norm::new(spec.init_features, vb.pp("norm0"))?;
        let mut c = spec.init_features;
        let mut blocks = vec![];
        let mut transitions = vec![];
        for (b, &n) in spec.blocks.iter().enumerate() {
            let bvb = vb.pp(format!("denseblock{}", b + 1));
            let mut layers = vec![];
            for l in 0..n {
                let lvb = bvb.pp(format!("denselayer{}", l + 1));
                let inner = spec.bn_size * spec.growth;
                layers.push(DenseLayer {
                    norm1: Norm::new(c, lvb.pp("norm1"))?,
                    conv1: Conv::new(c, inner, 1, 1, 0, lvb.pp("conv1"))?,
                    norm2: Norm::new(inner, lvb.pp("norm2"))?,
                    conv2: Conv::new(inner, spec.growth, 3, 1, 1, lvb.pp("conv2"))?,
                });
                c += spec.growth;
            }
            blocks.push(layers);
            if b + 1 < spec.blocks.len() {
                let tvb = vb.pp(format!("transition{}", b + 1));
                transitions.push(Transition {
                    norm: Norm::new(c, tvb.pp("norm"))?,
                    conv: Conv::new(c, c / 2, 1, 1, 0, tvb.pp("conv"))?,
                });
                c /= 2;
            }
        }
        let norm5 = Norm::new(c, vb.pp("norm5"))?;
        Ok(Self {
            conv0,
            norm0,
            blocks,
            transitions,
            norm5,
            spec: spec.clone(),
            fused_blocks: true,
            block_threads: None,
            side: SideGrads::default(),
        })
    }

    pub fn spec(&self) -> &DenseNetSpec {
        &self.spec
    }

    /// Runs the dense blocks layer by layer through candle's ops instead of as one op
    /// each (the same function, slower; for comparisons).
    pub fn unfused(mut self) -> Self {
        self.fused_blocks = false;
        self
    }

    /// Runs the fused dense blocks on `threads` threads whatever their size, instead
    /// of `run.op_threads` for large feature maps and one thread for small ones.
    pub fn block_threads(mut self, threads: usize) -> Self {
        self.block_threads = Some(threads);
        self
    }

    /// Moves the dense blocks' parameter gradients from the last `backward()` into
    /// `grads`. Every backward pass through this trunk must be followed by this call,
    /// or the blocks' parameters get no gradient.
    pub fn collect_grads(&self, grads: &mut GradStore) -> Result<()> {
        self.side.move_into(grads)
    }

    /// (N, 3, H, W) → (N, C_out, H/stride, W/stride). A one-channel input stands for
    /// that plane copied into all three channels (the reference's depth input).
    pub fn forward(&self, x: &Tensor, stats: NormStats, update: bool) -> Result<Tensor> {
        let mut levels = self.forward_levels(x, stats, update)?;
        levels
            .pop()
            .ok_or_else(|| candle_core::Error::Msg("a trunk without levels".into()))
    }

    /// Channels of each of [`DenseNet::forward_levels`]' outputs.
    pub fn level_channels(&self) -> Vec<usize> {
        let s = &self.spec;
        let mut out = vec![s.init_features];
        let mut c = s.init_features;
        for (i, &n) in s.blocks.iter().enumerate() {
            c += n * s.growth;
            if i + 1 < s.blocks.len() {
                out.push(c);
                c /= 2;
            }
        }
        out.push(c);
        out
    }

    /// The features at every stride, finest first: the stem (after its BatchNorm and
    /// ReLU, stride 2), each dense block's output before its transition (strides 4,
    /// 8, …), and last the final features of [`DenseNet::forward`].
    pub fn forward_levels(
        &self,
        x: &Tensor,
        stats: NormStats,
        update: bool,
    ) -> Result<Vec<Tensor>> {
        let mut levels = Vec::with_capacity(self.blocks.len() + 1);
        let x = if x.dim(1)? == 1 {
            self.conv0.forward_replicated(x)?
        } else {
            self.conv0.forward(x)?
        };
        let stem = self.norm0.forward_relu(&x, stats, update)?;
        let mut x = max_pool_3x3_s2(&stem)?;
        levels.push(stem);
        for (b, layers) in self.blocks.iter().enumerate() {
            if self.fused_blocks && dense_block::supported(&x) {
                let refs: Vec<LayerRefs> = layers
                    .iter()
                    .map(|l| LayerRefs {
                        norm1: &l.norm1,
                        conv1: &l.conv1,
                        norm2: &l.norm2,
                        conv2: &l.conv2,
                    })
                    .collect();
                let threads = self.block_threads;
                x = dense_block::forward(&x, &refs, stats, update, threads, &self.side)?;
            } else {
                for l in layers {
                    let y = l.norm1.forward_relu(&x, stats, update)?;
                    let y = l.conv1.forward(&y)?;
                    let y = l.norm2.forward_relu(&y, stats, update)?;
                    let y = l.conv2.forward(&y)?;
                    x = Tensor::cat(&[&x, &y], 1)?;
                }
            }
            if let Some(t) = self.transitions.get(b) {
                let y = t.norm.forward_relu(&x, stats, update)?;
                levels.push(x);
                x = avg_pool_2x2(&t.conv.forward(&y)?)?;
            }
        }
        levels.push(self.norm5.forward(&x, stats, update)?);
        Ok(levels)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    fn trainable_params(vm: &VarMap) -> usize {
        vm.data()
            .lock()
            .unwrap()
            .iter()
            .filter(|(k, _)| !k.contains("running_"))
            .map(|(_, v)| v.elem_count())
            .sum()
    }

    /// torchvision's `densenet121().features` has 6,953,856 parameters.
    #[test]
    fn densenet121_has_torchvisions_parameter_count() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let spec = DenseNetSpec::densenet121();
        let _net = DenseNet::new(&spec, vb).unwrap();
        assert_eq!(trainable_params(&vm), 6_953_856);
        assert_eq!(spec.out_channels(), 1024);
        assert_eq!(spec.stride(), 32);
    }

    #[test]
    fn compact_shapes() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let spec = DenseNetSpec::compact();
        let net = DenseNet::new(&spec, vb).unwrap();
        let x = Tensor::zeros((2, 3, 64, 64), DType::F32, &Device::Cpu).unwrap();
        let y = net.forward(&x, NormStats::PerImage, false).unwrap();
        assert_eq!(spec.stride(), 8);
        assert_eq!(y.dims(), &[2, spec.out_channels(), 8, 8]);
    }

    /// The fused dense blocks compute what the layer-by-layer form computes: outputs,
    /// the gradients of the input and of every parameter, and the running statistics,
    /// in training (per-image statistics, updated) and eval (running statistics) form.
    #[test]
    fn fused_blocks_match_the_layer_by_layer_form() {
        use crate::im2col::max_abs_diff;
        use candle_core::Var;
        let d = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &d);
        let spec = DenseNetSpec {
            blocks: vec![3, 2],
            growth: 4,
            bn_size: 2,
            init_features: 6,
            stem_kernel: 3,
        };
        let plain = DenseNet::new(&spec, vb.clone()).unwrap().unfused();
        let x = Var::randn(0f32, 1.0, (2, 3, 20, 20), &d).unwrap();
        let vars: Vec<(String, Var)> = vm
            .data()
            .lock()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        let snapshot = || -> Vec<Tensor> {
            vars.iter()
                .map(|(_, v)| v.as_tensor().copy().unwrap())
                .collect()
        };
        let restore = |s: &[Tensor]| {
            for ((_, v), t) in vars.iter().zip(s) {
                v.set(t).unwrap();
            }
        };
        let scale = |t: &Tensor| {
            t.abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
                .max(1e-3)
        };
        for (threads, stats, update) in [
            (1, NormStats::PerImage, true),
            (1, NormStats::Running, false),
            (1, NormStats::PerImage, false),
            (3, NormStats::PerImage, true),
            (2, NormStats::Running, false),
        ] {
            let fused = DenseNet::new(&spec, vb.clone())
                .unwrap()
                .block_threads(threads);
            let before = snapshot();
            let run = |net: &DenseNet| {
                let y = net.forward(&x, stats, update).unwrap();
                let r = Tensor::ones(y.dims(), DType::F32, &d)
                    .unwrap()
                    .cumsum(3)
                    .unwrap()
                    .cos()
                    .unwrap();
                let mut g = (&y * &r).unwrap().sum_all().unwrap().backward().unwrap();
                net.collect_grads(&mut g).unwrap();
                (y, g)
            };
            let (yf, gf) = run(&fused);
            let after_fused = snapshot();
            restore(&before);
            let (yp, gp) = run(&plain);
            let after_plain = snapshot();
            let what = format!("{stats:?}, update {update}, {threads} threads");
            assert!(
                max_abs_diff(&yf, &yp) < 1e-4 * scale(&yp),
                "{what}: outputs"
            );
            let gx = (gf.get(&x).unwrap(), gp.get(&x).unwrap());
            assert!(max_abs_diff(gx.0, gx.1) < 1e-4 * scale(gx.1), "{what}: dx");
            // Each gradient is compared at the scale of the largest: some (the stem
            // norm's, whose scale every per-image norm after it undoes) are float
            // rounding of sums that cancel to nearly zero.
            let largest = vars
                .iter()
                .filter_map(|(_, v)| gp.get(v))
                .map(scale)
                .fold(0f32, f32::max);
            for ((name, v), (a, b)) in vars.iter().zip(after_fused.iter().zip(&after_plain)) {
                if name.contains("running_") {
                    assert!(max_abs_diff(a, b) < 1e-4 * scale(b), "{what}: {name}");
                    continue;
                }
                let (Some(a), Some(b)) = (gf.get(v), gp.get(v)) else {
                    panic!("{what}: {name} has a gradient in one form only")
                };
                let e = max_abs_diff(a, b);
                assert!(e < 1e-4 * largest, "{what}: gradient of {name} off by {e}");
            }
        }
    }
}
