//! Push-Net and Grasp-Net (docs/reference.md §6): per primitive a colour trunk and a depth
//! trunk (DenseNet features), concatenated, then BN → ReLU → 1×1 conv → BN → ReLU →
//! 1×1 conv to one Q value per cell, evaluated at every rotation of the input and mapped
//! back onto the heightmap. Pixel-wise Q maps, 16 × rows × cols per primitive.

use super::NetworkId;
use super::densenet::{DenseNet, DenseNetSpec};
use super::layers::{Conv, Norm, NormStats};
use super::rotation::RotationTables;
use super::seeded_init::seeded_builder;
use armada_core::config::{NetPreset, PushGraspNetConfig};
use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Result, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// ImageNet normalisation of the colour input (docs/reference.md §6).
const COLOUR_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const COLOUR_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// Depth input normalisation: (d − 0.01) / 0.03 (docs/reference.md §6).
const DEPTH_MEAN: f32 = 0.01;
const DEPTH_STD: f32 = 0.03;

pub use armada_core::config::BatchNormMode;

/// Everything that fixes the network's shape and behaviour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PushGraspNetSpec {
    /// Name checked when weights arrive (`compact`, `reference`).
    pub name: String,
    pub trunk: DenseNetSpec,
    /// Width of the head's hidden 1×1 layer (reference 64).
    pub head_hidden: usize,
    /// Nearest resampling of the heightmap before padding (reference 2: 1 mm pixels;
    /// compact 0.5: 4 mm pixels).
    pub input_scale: f64,
    pub rotations: usize,
    /// One colour and one depth trunk for both primitives instead of two each.
    pub share_trunk: bool,
    /// Q maps at stride 2 from [`FineHead`] instead of at the trunk's stride from
    /// [`Head`] (not in docs/reference.md).
    #[serde(default)]
    pub fine_head: bool,
    /// With `fine_head`, the push head is fine too; otherwise pushes use the coarse
    /// [`Head`] at the trunk's stride.
    #[serde(default)]
    pub fine_push_head: bool,
    /// Grasp maps at the first half of the rotations, reused for k + n/2.
    #[serde(default)]
    pub symmetric_grasp_maps: bool,
    pub batchnorm: BatchNormMode,
    /// Rotations per forward pass when computing all Q maps.
    pub inference_batch: usize,
}

impl PushGraspNetSpec {
    /// The reference network: four DenseNet-121 trunks at 2× input scale.
    pub fn reference(rotations: usize) -> Self {
        Self {
            name: NetworkId::PushGrasp(NetPreset::Reference).name().into(),
            trunk: DenseNetSpec::densenet121(),
            head_hidden: 64,
            input_scale: 2.0,
            rotations,
            share_trunk: false,
            fine_head: false,
            fine_push_head: false,
            symmetric_grasp_maps: false,
            batchnorm: BatchNormMode::AlwaysTrain,
            inference_batch: 1,
        }
    }

    /// The 2-core network: compact DenseNet trunks shared by both primitives, on 4 mm
    /// pixels, with Q maps on 8 mm cells from the fine head (the trunk's stride 8
    /// alone gives the reference's 32 mm cells).
    pub fn compact(rotations: usize) -> Self {
        Self {
            name: NetworkId::PushGrasp(NetPreset::Compact).name().into(),
            trunk: DenseNetSpec::compact(),
            head_hidden: 32,
            input_scale: 0.5,
            rotations,
            share_trunk: true,
            fine_head: true,
            fine_push_head: true,
            symmetric_grasp_maps: false,
            batchnorm: BatchNormMode::AlwaysTrain,
            inference_batch: 8,
        }
    }

    /// A tiny network for tests.
    pub fn tiny(rotations: usize) -> Self {
        Self {
            name: NetworkId::PushGrasp(NetPreset::Tiny).name().into(),
            trunk: DenseNetSpec {
                blocks: vec![1, 1],
                growth: 4,
                bn_size: 1,
                init_features: 4,
                stem_kernel: 3,
            },
            head_hidden: 4,
            input_scale: 1.0,
            rotations,
            share_trunk: true,
            fine_head: false,
            fine_push_head: false,
            symmetric_grasp_maps: false,
            batchnorm: BatchNormMode::AlwaysTrain,
            inference_batch: 4,
        }
    }
}

impl PushGraspNetSpec {
    /// Stride of the grasp Q grid in network input pixels.
    pub fn output_stride(&self) -> usize {
        self.output_stride_of(true)
    }

    /// Whether one primitive's head is the fine one.
    pub fn head_is_fine(&self, grasp: bool) -> bool {
        self.fine_head && (grasp || self.fine_push_head)
    }

    /// Stride of one primitive's Q grid in network input pixels.
    pub fn output_stride_of(&self, grasp: bool) -> usize {
        if self.head_is_fine(grasp) {
            FineHead::STRIDE
        } else {
            self.trunk.stride()
        }
    }

    /// The network `cfg` describes, for `rotations` rotations.
    pub fn from_config(cfg: &PushGraspNetConfig, rotations: usize) -> Self {
        let mut s = match cfg.preset {
            NetPreset::Reference => Self::reference(rotations),
            NetPreset::Compact => Self::compact(rotations),
            NetPreset::Tiny => Self::tiny(rotations),
        };
        if cfg.input_scale > 0.0 {
            s.input_scale = cfg.input_scale;
        }
        if cfg.inference_batch > 0 {
            s.inference_batch = cfg.inference_batch;
        }
        s.share_trunk = cfg.share_trunk.or_preset(s.share_trunk);
        s.fine_head = cfg.fine_head.or_preset(s.fine_head);
        s.fine_push_head = cfg.fine_push_head.or_preset(s.fine_push_head);
        s.symmetric_grasp_maps = cfg.symmetric_grasp_maps.or_preset(s.symmetric_grasp_maps);
        s.batchnorm = cfg.batchnorm;
        s
    }
}

/// The VPG head: BN → ReLU → 1×1 conv → BN → ReLU → 1×1 conv to one channel.
pub struct Head {
    norm0: Norm,
    conv0: Conv,
    norm1: Norm,
    conv1: Conv,
}

impl Head {
    pub fn new(c: usize, hidden: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            norm0: Norm::new(c, vb.pp("norm0"))?,
            conv0: Conv::new(c, hidden, 1, 1, 0, vb.pp("conv0"))?,
            norm1: Norm::new(hidden, vb.pp("norm1"))?,
            conv1: Conv::new(hidden, 1, 1, 1, 0, vb.pp("conv1"))?,
        })
    }

    pub fn forward(&self, x: &Tensor, s: NormStats, u: bool) -> Result<Tensor> {
        let x = self.norm0.forward_relu(x, s, u)?;
        let x = self.conv0.forward(&x)?;
        let x = self.norm1.forward_relu(&x, s, u)?;
        self.conv1.forward(&x)
    }
}

/// The fine head: a top-down decoder (as a feature pyramid network's) from the final
/// features (trunk stride) through the first dense block's output (stride 4) to the
/// stem's (stride 2): at each level the coarser map is upsampled 2× (nearest) and a
/// 1×1 projection of that level's features is added; then BN → ReLU → 1×1 conv to one
/// Q value per stride-2 cell. Needs a trunk of at least two dense blocks.
pub struct FineHead {
    top_norm: Norm,
    top: Conv,
    mid_norm: Norm,
    mid: Conv,
    low: Conv,
    out_norm0: Norm,
    out_conv0: Conv,
    out_norm1: Norm,
    out_conv1: Conv,
    /// Nearest-upsampling factor from the final features to the first block's.
    top_up: usize,
}

impl FineHead {
    /// Output stride: the stem's.
    pub const STRIDE: usize = 2;

    /// `levels`: the channels of the (colour and depth concatenated) trunk levels, as
    /// [`DenseNet::level_channels`] doubled; `trunk_stride` the final level's stride.
    pub fn new(
        levels: &[usize],
        trunk_stride: usize,
        hidden: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        if levels.len() < 3 || trunk_stride < 4 {
            candle_core::bail!("the fine head needs a trunk of at least two dense blocks");
        }
        let (low, mid, top) = (levels[0], levels[1], levels[levels.len() - 1]);
        Ok(Self {
            top_norm: Norm::new(top, vb.pp("top_norm"))?,
            top: Conv::new(top, hidden, 1, 1, 0, vb.pp("top"))?,
            mid_norm: Norm::new(mid, vb.pp("mid_norm"))?,
            mid: Conv::new(mid, hidden, 1, 1, 0, vb.pp("mid"))?,
            low: Conv::new(low, hidden, 1, 1, 0, vb.pp("low"))?,
            out_norm0: Norm::new(hidden, vb.pp("out_norm0"))?,
            out_conv0: Conv::new(hidden, hidden, 1, 1, 0, vb.pp("out_conv0"))?,
            out_norm1: Norm::new(hidden, vb.pp("out_norm1"))?,
            out_conv1: Conv::new(hidden, 1, 1, 1, 0, vb.pp("out_conv1"))?,
            top_up: trunk_stride / 4,
        })
    }

    pub fn forward(&self, levels: &[Tensor], s: NormStats, u: bool) -> Result<Tensor> {
        let top = &levels[levels.len() - 1];
        let t = self.top.forward(&self.top_norm.forward_relu(top, s, u)?)?;
        let t = upsample(&t, self.top_up)?;
        let t = (t + self
            .mid
            .forward(&self.mid_norm.forward_relu(&levels[1], s, u)?)?)?;
        // The stem's features already passed BatchNorm and ReLU.
        let t = (upsample(&t, 2)? + self.low.forward(&levels[0])?)?;
        let t = self
            .out_conv0
            .forward(&self.out_norm0.forward_relu(&t, s, u)?)?;
        self.out_conv1
            .forward(&self.out_norm1.forward_relu(&t, s, u)?)
    }
}

/// Nearest upsampling of N×C×H×W by `f`.
fn upsample(x: &Tensor, f: usize) -> Result<Tensor> {
    if f == 1 {
        return Ok(x.clone());
    }
    let (_, _, h, w) = x.dims4()?;
    x.upsample_nearest2d(h * f, w * f)
}

/// One primitive's head.
pub enum QHead {
    Coarse(Head),
    Fine(FineHead),
}

impl QHead {
    fn forward(&self, levels: &[Tensor], s: NormStats, u: bool) -> Result<Tensor> {
        match self {
            QHead::Coarse(h) => h.forward(&levels[levels.len() - 1], s, u),
            QHead::Fine(h) => h.forward(levels, s, u),
        }
    }
}

/// A heightmap pair ready for the network: normalised, channel-planar.
#[derive(Debug, Clone)]
pub struct PreparedInput {
    colour: Vec<f32>,
    depth: Vec<f32>,
}

/// Q maps of both primitives: `rotations × rows × cols`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct QMaps {
    pub rotations: usize,
    pub rows: usize,
    pub cols: usize,
    pub push: Vec<f32>,
    pub grasp: Vec<f32>,
}

impl QMaps {
    /// (value, rotation, row, col) of the largest entry of one map.
    pub fn argmax(map: &[f32], rows: usize, cols: usize) -> (f32, usize, usize, usize) {
        let (i, v) = map
            .iter()
            .enumerate()
            .fold((0, f32::NEG_INFINITY), |(bi, bv), (i, &v)| {
                if v > bv { (i, v) } else { (bi, bv) }
            });
        (v, i / (rows * cols), (i / cols) % rows, i % cols)
    }
}

/// One pixel to evaluate with gradients: the executed action of a transition.
pub struct PixelQuery<'a> {
    pub input: &'a PreparedInput,
    /// false = push, true = grasp.
    pub grasp: bool,
    pub rotation: usize,
    pub row: usize,
    pub col: usize,
}

/// The two Q-networks, their variables and rotation tables.
pub struct PushGraspNet {
    spec: PushGraspNetSpec,
    /// Input rotation and the grasp grid's (and the push grid's, unless `push_tables`).
    tables: RotationTables,
    /// The push grid's tables when its stride differs from the grasp grid's.
    push_tables: Option<RotationTables>,
    varmap: VarMap,
    device: Device,
    /// Colour and depth trunks: [push_colour, push_depth, grasp_colour, grasp_depth],
    /// or two when shared.
    trunks: Vec<DenseNet>,
    push_head: QHead,
    grasp_head: QHead,
}

impl PushGraspNet {
    /// A freshly initialised network for `rows × cols` heightmaps; the same `seed`
    /// gives the same initial weights.
    pub fn new(
        spec: &PushGraspNetSpec,
        rows: usize,
        cols: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Self> {
        spec.trunk.validate().map_err(candle_core::Error::Msg)?;
        if spec.rotations == 0
            || spec.input_scale.is_nan()
            || spec.input_scale <= 0.0
            || spec.inference_batch == 0
        {
            candle_core::bail!("rotations, input_scale and inference_batch must be > 0");
        }
        let varmap = VarMap::new();
        let vb = seeded_builder(&varmap, seed, DType::F32, device);
        let names: &[&str] = if spec.share_trunk {
            &["shared.colour", "shared.depth"]
        } else {
            &["push.colour", "push.depth", "grasp.colour", "grasp.depth"]
        };
        let trunks = names
            .iter()
            .map(|n| DenseNet::new(&spec.trunk, vb.pp(*n)))
            .collect::<Result<Vec<_>>>()?;
        let head = |name: &str, fine: bool| -> Result<QHead> {
            let vb = vb.pp(name);
            Ok(if fine {
                let levels: Vec<usize> = trunks[0].level_channels().iter().map(|c| 2 * c).collect();
                QHead::Fine(FineHead::new(
                    &levels,
                    spec.trunk.stride(),
                    spec.head_hidden,
                    vb,
                )?)
            } else {
                QHead::Coarse(Head::new(
                    2 * spec.trunk.out_channels(),
                    spec.head_hidden,
                    vb,
                )?)
            })
        };
        let push_head = head("push.head", spec.head_is_fine(false))?;
        let grasp_head = head("grasp.head", spec.head_is_fine(true))?;
        let tables_at = |stride: usize| {
            RotationTables::with_output_stride(
                rows,
                cols,
                spec.input_scale,
                spec.trunk.stride(),
                stride,
                spec.rotations,
            )
        };
        let tables = tables_at(spec.output_stride_of(true));
        let push_tables = (spec.output_stride_of(false) != spec.output_stride_of(true))
            .then(|| tables_at(spec.output_stride_of(false)));
        Ok(Self {
            spec: spec.clone(),
            tables,
            push_tables,
            varmap,
            device: device.clone(),
            trunks,
            push_head,
            grasp_head,
        })
    }

    pub fn spec(&self) -> &PushGraspNetSpec {
        &self.spec
    }

    pub fn tables(&self) -> &RotationTables {
        &self.tables
    }

    /// The tables of one primitive's Q grid (the push grid differs from the grasp
    /// grid when only the grasp head is fine).
    pub fn tables_of(&self, grasp: bool) -> &RotationTables {
        match (&self.push_tables, grasp) {
            (Some(t), false) => t,
            _ => &self.tables,
        }
    }

    /// Every variable by name (trainable parameters and BatchNorm running statistics).
    pub fn variables(&self) -> Vec<(String, Var)> {
        let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        let mut v: Vec<_> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    /// The parameters the optimizer updates (running statistics excluded).
    pub fn parameters(&self) -> Vec<(String, Var)> {
        self.variables()
            .into_iter()
            .filter(|(k, _)| !k.contains("running_"))
            .collect()
    }

    /// A copy of every variable (for checkpoints and broadcasts).
    pub fn snapshot(&self) -> Result<BTreeMap<String, Tensor>> {
        self.variables()
            .into_iter()
            .map(|(k, v)| Ok((k, v.as_tensor().to_device(&Device::Cpu)?.copy()?)))
            .collect()
    }

    /// Normalises one observation: `colour` is rows × cols × 3 u8, `depth` rows × cols
    /// metres (non-finite → 0).
    pub fn prepare(&self, colour: &[u8], depth: &[f32]) -> PreparedInput {
        let n = self.tables.rows * self.tables.cols;
        assert_eq!(colour.len(), 3 * n, "colour heightmap size");
        assert_eq!(depth.len(), n, "depth heightmap size");
        let mut c = Vec::with_capacity(3 * n);
        for ch in 0..3 {
            c.extend(
                colour
                    .chunks_exact(3)
                    .map(|px| (px[ch] as f32 / 255.0 - COLOUR_MEAN[ch]) / COLOUR_STD[ch]),
            );
        }
        let d = depth
            .iter()
            .map(|&v| (if v.is_finite() { v } else { 0.0 } - DEPTH_MEAN) / DEPTH_STD)
            .collect();
        PreparedInput {
            colour: c,
            depth: d,
        }
    }

    /// The input of the transformed scene (augmentation, [`super::augment`]).
    pub fn augmented(&self, input: &PreparedInput, a: &super::augment::Augment) -> PreparedInput {
        let (rows, cols) = (self.tables.rows, self.tables.cols);
        PreparedInput {
            colour: a.map(&input.colour, 3, rows, cols, &Self::colour_pad()),
            depth: a.map(&input.depth, 1, rows, cols, &[-DEPTH_MEAN / DEPTH_STD]),
        }
    }

    fn colour_pad() -> [f32; 3] {
        [0, 1, 2].map(|c| -COLOUR_MEAN[c] / COLOUR_STD[c])
    }

    /// `loss.backward()` with the gradients the trunks' fused dense blocks computed
    /// beside candle's graph ([`DenseNet::collect_grads`]): use this, not
    /// `loss.backward()`, for any loss computed through [`PushGraspNet::q_at`].
    pub fn backward(&self, loss: &Tensor) -> Result<GradStore> {
        let mut grads = loss.backward()?;
        for t in &self.trunks {
            t.collect_grads(&mut grads)?;
        }
        Ok(grads)
    }

    /// Rotated input tensors (colour N×3×S×S, depth N×1×S×S) for (input, rotation) pairs.
    fn batch_inputs(&self, items: &[(&PreparedInput, usize)]) -> Result<(Tensor, Tensor)> {
        let s = self.tables.side;
        let mut c = Vec::with_capacity(items.len() * 3 * s * s);
        let mut d = Vec::with_capacity(items.len() * s * s);
        let cpad = Self::colour_pad();
        let dpad = [-DEPTH_MEAN / DEPTH_STD];
        for (inp, k) in items {
            self.tables.rotate_input(&inp.colour, 3, &cpad, *k, &mut c);
            self.tables.rotate_input(&inp.depth, 1, &dpad, *k, &mut d);
        }
        let n = items.len();
        Ok((
            Tensor::from_vec(c, (n, 3, s, s), &self.device)?,
            Tensor::from_vec(d, (n, 1, s, s), &self.device)?,
        ))
    }

    /// Concatenated colour and depth features of one primitive's trunks, at every
    /// level ([`DenseNet::forward_levels`]; only the last without the fine head).
    fn features(
        &self,
        grasp: bool,
        colour: &Tensor,
        depth: &Tensor,
        s: NormStats,
        u: bool,
    ) -> Result<Vec<Tensor>> {
        let base = if self.spec.share_trunk || !grasp {
            0
        } else {
            2
        };
        // The depth input is one plane standing for the reference's three identical
        // copies; the stem sums its kernel over input channels, which is exact.
        let (fc, fd) = if self.spec.fine_head {
            (
                self.trunks[base].forward_levels(colour, s, u)?,
                self.trunks[base + 1].forward_levels(depth, s, u)?,
            )
        } else {
            (
                vec![self.trunks[base].forward(colour, s, u)?],
                vec![self.trunks[base + 1].forward(depth, s, u)?],
            )
        };
        fc.iter()
            .zip(&fd)
            .map(|(c, d)| Tensor::cat(&[c, d], 1))
            .collect()
    }

    fn head(&self, grasp: bool, f: &[Tensor], s: NormStats, u: bool) -> Result<Tensor> {
        if grasp {
            self.grasp_head.forward(f, s, u)
        } else {
            self.push_head.forward(f, s, u)
        }
    }

    /// Head output (N×1×G×G, in the rotated frame) of one primitive's branch.
    fn branch(
        &self,
        grasp: bool,
        colour: &Tensor,
        depth: &Tensor,
        s: NormStats,
        u: bool,
    ) -> Result<Tensor> {
        let f = self.features(grasp, colour, depth, s, u)?;
        self.head(grasp, &f, s, u)
    }

    fn acting_stats(&self) -> NormStats {
        match self.spec.batchnorm {
            BatchNormMode::AlwaysTrain => NormStats::PerImage,
            BatchNormMode::EvalWhenActing => NormStats::Running,
        }
    }

    /// The network's own input for `input` turned to `rotation`: the normalised colour
    /// (1×3×S×S) and depth (1×1×S×S) canvases that [`PushGraspNet::canvas_q`] reads
    /// (what another framework needs to reproduce the network, e.g. `armada.torch`).
    pub fn canvas(&self, input: &PreparedInput, rotation: usize) -> Result<(Tensor, Tensor)> {
        if rotation >= self.spec.rotations {
            candle_core::bail!("rotation {rotation} of {}", self.spec.rotations);
        }
        self.batch_inputs(&[(input, rotation)])
    }

    /// The push and grasp Q grids (N×1×G×G, in the canvas frame) of canvases as
    /// [`PushGraspNet::canvas`] makes them, as acting computes them (no gradients, no
    /// update of the running statistics).
    pub fn canvas_q(&self, colour: &Tensor, depth: &Tensor) -> Result<(Tensor, Tensor)> {
        let s = self.acting_stats();
        let shared = self.shared_features(colour, depth, s)?;
        Ok((
            self.acting_head(false, colour, depth, shared.as_deref(), s)?,
            self.acting_head(true, colour, depth, shared.as_deref(), s)?,
        ))
    }

    /// The shared trunks' features (once for both heads), or None for separate trunks.
    fn shared_features(
        &self,
        colour: &Tensor,
        depth: &Tensor,
        s: NormStats,
    ) -> Result<Option<Vec<Tensor>>> {
        self.spec
            .share_trunk
            .then(|| self.features(false, colour, depth, s, false))
            .transpose()
    }

    /// One primitive's head output while acting (detached), from the shared features
    /// when there are any, otherwise through its own branch.
    fn acting_head(
        &self,
        grasp: bool,
        colour: &Tensor,
        depth: &Tensor,
        shared: Option<&[Tensor]>,
        s: NormStats,
    ) -> Result<Tensor> {
        Ok(match shared {
            Some(f) => self.head(grasp, f, s, false)?,
            None => self.branch(grasp, colour, depth, s, false)?,
        }
        .detach())
    }

    /// Q maps of both primitives at every rotation (acting, and targets), no update of
    /// the running statistics.
    pub fn q_maps(&self, input: &PreparedInput) -> Result<QMaps> {
        let (rows, cols) = (self.tables.rows, self.tables.cols);
        let r = self.spec.rotations;
        let mut push = Vec::with_capacity(r * rows * cols);
        let mut grasp = Vec::with_capacity(r * rows * cols);
        let stats = self.acting_stats();
        // With symmetric grasp maps the grasp head runs at rotations 0..r/2 only.
        let grasp_rotations = if self.spec.symmetric_grasp_maps && r.is_multiple_of(2) {
            r / 2
        } else {
            r
        };
        let mut k0 = 0;
        while k0 < r {
            let ks: Vec<usize> = (k0..(k0 + self.spec.inference_batch).min(r)).collect();
            let items: Vec<_> = ks.iter().map(|&k| (input, k)).collect();
            let (c, d) = self.batch_inputs(&items)?;
            let shared = self.shared_features(&c, &d, stats)?;
            for (is_grasp, out) in [(false, &mut push), (true, &mut grasp)] {
                // The batch's rotations this head computes (a prefix of `ks`).
                let n = if is_grasp {
                    ks.iter().filter(|&&k| k < grasp_rotations).count()
                } else {
                    ks.len()
                };
                if n == 0 {
                    continue;
                }
                let first = |t: &Tensor| {
                    if n < ks.len() {
                        t.narrow(0, 0, n)
                    } else {
                        Ok(t.clone())
                    }
                };
                let f = match &shared {
                    Some(f) => Some(f.iter().map(first).collect::<Result<Vec<_>>>()?),
                    None => None,
                };
                let h =
                    self.acting_head(is_grasp, &first(&c)?, &first(&d)?, f.as_deref(), stats)?;
                let flat = h.flatten_all()?.to_vec1::<f32>()?;
                let tables = self.tables_of(is_grasp);
                let g2 = tables.grid * tables.grid;
                for (i, &k) in ks[..n].iter().enumerate() {
                    tables.output_to_heightmap(&flat[i * g2..(i + 1) * g2], k, out);
                }
            }
            k0 += ks.len();
        }
        // Rotation k + r/2 is the grasp of rotation k turned half a turn.
        if grasp_rotations < r {
            grasp.extend_from_within(..);
        }
        Ok(QMaps {
            rotations: r,
            rows,
            cols,
            push,
            grasp,
        })
    }

    /// Q values of the given pixels, with gradients (learner updates; BatchNorm with
    /// per-image statistics, running statistics updated). Returns a tensor of `len`.
    pub fn q_at(&self, queries: &[PixelQuery]) -> Result<Tensor> {
        let mut parts: Vec<(Vec<usize>, Tensor)> = vec![];
        for grasp in [false, true] {
            let tables = self.tables_of(grasp);
            let g2 = tables.grid * tables.grid;
            let idx: Vec<usize> = (0..queries.len())
                .filter(|&i| queries[i].grasp == grasp)
                .collect();
            if idx.is_empty() {
                continue;
            }
            let items: Vec<_> = idx
                .iter()
                .map(|&i| (queries[i].input, queries[i].rotation))
                .collect();
            let (c, d) = self.batch_inputs(&items)?;
            let h = self.branch(grasp, &c, &d, NormStats::PerImage, true)?;
            let n = idx.len();
            // Append a zero column for taps that fall outside the rotated grid.
            let h = Tensor::cat(
                &[
                    &h.reshape((n, g2))?,
                    &Tensor::zeros((n, 1), DType::F32, &self.device)?,
                ],
                1,
            )?;
            let mut gi = Vec::with_capacity(n * 4);
            let mut gw = Vec::with_capacity(n * 4);
            for &i in &idx {
                let q = &queries[i];
                for (cell, w) in tables.taps(q.rotation, q.row, q.col) {
                    gi.push(cell.unwrap_or(g2 as u32));
                    gw.push(w);
                }
            }
            let gi = Tensor::from_vec(gi, (n, 4), &self.device)?;
            let gw = Tensor::from_vec(gw, (n, 4), &self.device)?;
            let v = (h.gather(&gi, 1)? * gw)?.sum(1)?;
            parts.push((idx, v));
        }
        // Back to the order of `queries`.
        let mut order = vec![0u32; queries.len()];
        let mut pos = 0u32;
        let mut tensors = vec![];
        for (idx, v) in &parts {
            for &i in idx {
                order[i] = pos;
                pos += 1;
            }
            tensors.push(v.clone());
        }
        let all = Tensor::cat(&tensors, 0)?;
        all.index_select(&Tensor::new(order, &self.device)?, 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(rows: usize, cols: usize) -> (Vec<u8>, Vec<f32>) {
        let mut colour = vec![0u8; rows * cols * 3];
        let mut depth = vec![0.0f32; rows * cols];
        for r in 10..18 {
            for c in 20..26 {
                depth[r * cols + c] = 0.05;
                colour[(r * cols + c) * 3] = 200;
            }
        }
        (colour, depth)
    }

    /// The Q value of one pixel with gradients equals the same pixel of the full maps.
    #[test]
    fn pixel_values_agree_with_full_maps() {
        let (rows, cols) = (32, 40);
        let net =
            PushGraspNet::new(&PushGraspNetSpec::tiny(8), rows, cols, 0, &Device::Cpu).unwrap();
        let (c, d) = scene(rows, cols);
        let inp = net.prepare(&c, &d);
        assert_eq!(net.q_maps(&inp).unwrap().push.len(), 8 * rows * cols);
        pixels_agree_with_maps(
            &net,
            &inp,
            &[(false, 3, 12, 22), (true, 5, 0, 39), (true, 0, 31, 0)],
        );
    }

    /// Queries (grasp, rotation, row, col) with gradients, checks each against the
    /// full maps, and returns the queried values.
    fn pixels_agree_with_maps(
        net: &PushGraspNet,
        inp: &PreparedInput,
        picks: &[(bool, usize, usize, usize)],
    ) -> Tensor {
        let (rows, cols) = (net.tables().rows, net.tables().cols);
        let maps = net.q_maps(inp).unwrap();
        let queries: Vec<_> = picks
            .iter()
            .map(|&(grasp, rotation, row, col)| PixelQuery {
                input: inp,
                grasp,
                rotation,
                row,
                col,
            })
            .collect();
        let q = net.q_at(&queries).unwrap();
        let v = q.to_vec1::<f32>().unwrap();
        for (i, &(grasp, k, r, c)) in picks.iter().enumerate() {
            let m = if grasp { &maps.grasp } else { &maps.push };
            let want = m[(k * rows + r) * cols + c];
            assert!((v[i] - want).abs() < 1e-4, "{i}: {} vs {want}", v[i]);
        }
        q
    }

    /// The fine head: Q maps on stride-2 cells, pixel queries that agree with them,
    /// and gradients that reach every level's projection.
    #[test]
    fn the_fine_head_maps_agree_with_pixel_values_and_train_every_level() {
        let (rows, cols) = (32, 40);
        let mut spec = PushGraspNetSpec::tiny(4);
        spec.fine_head = true;
        spec.fine_push_head = true;
        let net = PushGraspNet::new(&spec, rows, cols, 0, &Device::Cpu).unwrap();
        assert_eq!(net.tables().grid, net.tables().side / 2);
        let (c, d) = scene(rows, cols);
        let inp = net.prepare(&c, &d);
        let q = pixels_agree_with_maps(&net, &inp, &[(false, 1, 12, 22), (true, 3, 14, 23)]);
        let grads = net.backward(&q.sum_all().unwrap()).unwrap();
        for level in ["top", "mid", "low", "out_conv0", "out_conv1"] {
            let name = format!("grasp.head.{level}.weight");
            let (_, var) = net
                .parameters()
                .into_iter()
                .find(|(n, _)| *n == name)
                .unwrap_or_else(|| panic!("no {name}"));
            let g = grads.get(&var).expect(&name);
            let norm = g
                .sqr()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(norm > 0.0, "{name}: zero gradient");
        }
        assert_eq!(spec.output_stride(), 2);
    }

    /// A coarse push head beside a fine grasp head: each primitive's maps on its own
    /// grid (the trunk's stride for pushes, stride 2 for grasps), with pixel queries
    /// that agree with them.
    #[test]
    fn a_coarse_push_head_beside_a_fine_grasp_head_maps_each_on_its_grid() {
        let (rows, cols) = (32, 40);
        let mut spec = PushGraspNetSpec::tiny(4);
        spec.fine_head = true;
        spec.fine_push_head = false;
        let net = PushGraspNet::new(&spec, rows, cols, 0, &Device::Cpu).unwrap();
        let side = net.tables().side;
        assert_eq!(net.tables_of(true).grid, side / 2);
        assert_eq!(net.tables_of(false).grid, side / spec.trunk.stride());
        assert!(
            net.parameters()
                .iter()
                .any(|(n, _)| n == "push.head.conv0.weight")
        );
        assert!(
            net.parameters()
                .iter()
                .any(|(n, _)| n == "grasp.head.top.weight")
        );
        let (c, d) = scene(rows, cols);
        let inp = net.prepare(&c, &d);
        pixels_agree_with_maps(
            &net,
            &inp,
            &[
                (false, 1, 12, 22),
                (false, 3, 31, 0),
                (true, 3, 14, 23),
                (true, 0, 0, 39),
            ],
        );
        let (push, grasp) = net
            .canvas_q(
                &net.canvas(&inp, 1).unwrap().0,
                &net.canvas(&inp, 1).unwrap().1,
            )
            .unwrap();
        assert_eq!(push.dims4().unwrap().2, side / spec.trunk.stride());
        assert_eq!(grasp.dims4().unwrap().2, side / 2);
    }

    /// Symmetric grasp maps: rotations k and k + n/2 share the grasp head's output at
    /// k, which is the full computation's; push maps are untouched.
    #[test]
    fn symmetric_grasp_maps_reuse_the_first_half_turn() {
        let (rows, cols) = (32, 40);
        let (c, d) = scene(rows, cols);
        for batch in [4, 3] {
            let mut spec = PushGraspNetSpec::tiny(8);
            spec.inference_batch = batch;
            let full = PushGraspNet::new(&spec, rows, cols, 0, &Device::Cpu).unwrap();
            spec.symmetric_grasp_maps = true;
            let half = PushGraspNet::new(&spec, rows, cols, 0, &Device::Cpu).unwrap();
            let inp = full.prepare(&c, &d);
            let (a, b) = (full.q_maps(&inp).unwrap(), half.q_maps(&inp).unwrap());
            assert_eq!(a.push, b.push, "batch {batch}");
            let n = rows * cols;
            assert_eq!(b.grasp.len(), 8 * n);
            assert_eq!(a.grasp[..4 * n], b.grasp[..4 * n], "batch {batch}");
            assert_eq!(b.grasp[..4 * n], b.grasp[4 * n..], "batch {batch}");
            assert_ne!(a.grasp[4 * n..], b.grasp[4 * n..], "batch {batch}");
        }
    }

    #[test]
    fn gradients_reach_every_trainable_parameter_of_the_branch() {
        let (rows, cols) = (32, 32);
        let mut spec = PushGraspNetSpec::tiny(4);
        spec.share_trunk = false;
        let net = PushGraspNet::new(&spec, rows, cols, 0, &Device::Cpu).unwrap();
        let (c, d) = scene(rows, cols);
        let inp = net.prepare(&c, &d);
        let q = net
            .q_at(&[PixelQuery {
                input: &inp,
                grasp: true,
                rotation: 1,
                row: 14,
                col: 22,
            }])
            .unwrap();
        let grads = net.backward(&q.sum_all().unwrap()).unwrap();
        for (name, var) in net.parameters() {
            let has = grads.get(&var).is_some();
            assert_eq!(has, name.starts_with("grasp."), "{name}");
        }
    }
}
