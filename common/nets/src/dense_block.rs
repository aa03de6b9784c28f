//! A DenseNet dense block as one CPU op, forward and backward.
//!
//! Built layer by layer from candle ops, every dense layer concatenates all earlier
//! feature maps into a new tensor, and backward candle starts each gradient from a
//! zeroed tensor and adds every contribution into a fresh one. This op writes each
//! layer's new channels straight into one feature buffer (the block's output), keeps
//! each layer's bottleneck activations for backward, and walks the layers in reverse
//! accumulating the features' gradient in one buffer. Its 3×3 convolutions are
//! [`Conv3x3`]'s shifted matmuls, without a patch matrix.
//!
//! The layers are torchvision's `_DenseLayer`: BatchNorm-ReLU-conv 1×1 (to
//! `bn_size·growth` channels), BatchNorm-ReLU-conv 3×3 (to `growth`), whose output is
//! appended to the features. BatchNorm uses per-image statistics (training, the
//! reference's batch-of-1 train mode) or the running ones (eval), as [`NormStats`]
//! says; the running statistics move as in [`Norm`] when asked.
//!
//! Work is done image by image; within an image every step is split over
//! [`op_threads`] threads by channels (norms, 1×1 convolution rows, the 3×3
//! convolution's input gradient), output positions (the 3×3 forward) or kernel taps
//! (its weight gradient), so that no two threads write the same element and the
//! result does not depend on timing. Blocks with small feature maps stay on one
//! thread.
//!
//! The op's candle arguments are the block input and a one-element anchor variable,
//! so that candle records the op even for a constant input. The layers' parameters are
//! tensors the op holds; backward hands their gradients to a [`SideGrads`], which the
//! network moves into the `GradStore` after `backward()`
//! ([`super::densenet::DenseNet::collect_grads`]).

use super::conv3x3::Conv3x3;
use super::inplace::{f32_contiguous, with_f32};
use super::layers::{Conv, Norm, NormStats};
use super::op_threads::{for_each_part, op_threads};
use super::reduce;
use super::sgemm::{MatRef, sgemm, sgemm_rows};
use super::side_grads::SideGrads;
use candle_core::{
    CpuStorage, CustomOp2, DType, Layout, Result, Shape, Storage, Tensor, Var, bail,
};
use std::sync::{Arc, Mutex};

/// Parameter tensors per layer, in this order: norm1 γ, β; conv1; norm2 γ, β; conv2.
const PER_LAYER: usize = 6;

/// Blocks whose input has fewer values per image than this run on one thread (the
/// threads' start-up would cost more than they save).
const MIN_VALUES_FOR_THREADS: usize = 16 * 1024;

/// One dense layer's modules.
pub(crate) struct LayerRefs<'a> {
    pub norm1: &'a Norm,
    pub conv1: &'a Conv,
    pub norm2: &'a Norm,
    pub conv2: &'a Conv,
}

/// A channel's mean and biased variance.
type MeanVar = (f32, f32);

/// Mean and biased variance of each (image, channel), image-major.
type Stats = Vec<MeanVar>;

/// Per layer, the running (mean, variance) of each channel of its two norms.
type RunningStats = Vec<[Vec<MeanVar>; 2]>;

#[derive(Debug, Clone, Copy)]
struct Geometry {
    n: usize,
    c0: usize,
    h: usize,
    w: usize,
    growth: usize,
    inner: usize,
    layers: usize,
}

impl Geometry {
    fn hw(&self) -> usize {
        self.h * self.w
    }

    /// Input channels of layer `l`.
    fn channels_in(&self, l: usize) -> usize {
        self.c0 + l * self.growth
    }

    /// Channels of the block's output.
    fn total(&self) -> usize {
        self.channels_in(self.layers)
    }

    fn conv2(&self) -> Conv3x3 {
        Conv3x3 {
            c: self.inner,
            o: self.growth,
            h: self.h,
            w: self.w,
        }
    }
}

/// What the forward pass keeps of one layer for backward.
#[derive(Default)]
struct Saved {
    stats1: Stats,
    stats2: Stats,
    /// conv1's output and norm2's (after ReLU), (N, inner, H·W); empty when the
    /// forward was not a training one (backward then recomputes them).
    z1: Vec<f32>,
    a2: Vec<f32>,
}

struct DenseBlockOp {
    geo: Geometry,
    params: Vec<Tensor>,
    /// Running (mean, variance) per channel of each layer's two norms, when the block
    /// normalises with them.
    running: Option<RunningStats>,
    eps: f32,
    keep: bool,
    threads: usize,
    saved: Arc<Mutex<Vec<Saved>>>,
    sink: SideGrads,
}

/// The f32 elements of a contiguous CPU storage.
fn cpu_f32<'a>(s: &'a Storage, l: &Layout) -> Result<&'a [f32]> {
    match s {
        Storage::Cpu(c) => f32_contiguous(c, l, "dense-block"),
        _ => bail!("dense-block: expects CPU tensors"),
    }
}

/// A norm of one image: γ, β and either fixed per-channel statistics or none (then
/// each channel's own).
#[derive(Clone, Copy)]
struct ImageNorm<'a> {
    gamma: &'a [f32],
    beta: &'a [f32],
    eps: f32,
    fixed: Option<&'a [MeanVar]>,
}

impl ImageNorm<'_> {
    /// y = relu(γ·(x − μ)/σ + β) for the `c` channels of `x` (c·hw values) into `y`;
    /// returns each channel's (mean, variance).
    fn forward(&self, threads: usize, x: &[f32], hw: usize, y: &mut [f32]) -> Result<Stats> {
        let c = y.len() / hw.max(1);
        let parts = for_each_part(threads, c, y, hw, |chans, ys| {
            let mut stats = Vec::with_capacity(chans.len());
            for (ch, ys) in chans.zip(ys.chunks_exact_mut(hw)) {
                let xs = &x[ch * hw..][..hw];
                let (mean, var) = match self.fixed {
                    Some(f) => f[ch],
                    None => {
                        let mean = reduce::sum(xs) / hw as f32;
                        (mean, reduce::sum_sq_dev(xs, mean) / hw as f32)
                    }
                };
                let k = self.gamma[ch] / (var + self.eps).sqrt();
                let t = self.beta[ch] - mean * k;
                affine_relu(ys, xs, k, t);
                stats.push((mean, var));
            }
            Ok(stats)
        })?;
        Ok(parts.concat())
    }

    /// Backward for one image's `c` channels: input `x`, output `y` (for the ReLU's
    /// mask), output gradient `dy` (c·hw each) and the forward's `stats`. Writes (or
    /// with `accumulate` adds) the input gradient into `dx` and adds the parameters'
    /// into `dgamma`, `dbeta`.
    #[allow(clippy::too_many_arguments)]
    fn backward(
        &self,
        threads: usize,
        x: &[f32],
        y: &[f32],
        dy: &[f32],
        stats: &[MeanVar],
        dx: &mut [f32],
        accumulate: bool,
        dgamma: &mut [f32],
        dbeta: &mut [f32],
    ) -> Result<()> {
        let c = stats.len();
        let hw = dx.len() / c.max(1);
        let per_image = self.fixed.is_none();
        let parts = for_each_part(threads, c, dx, hw, |chans, dxs| {
            let mut masked = vec![0f32; hw];
            let mut sums = Vec::with_capacity(chans.len());
            for (ch, dxs) in chans.zip(dxs.chunks_exact_mut(hw)) {
                let (mean, var) = stats[ch];
                let xs = &x[ch * hw..][..hw];
                relu_mask(&mut masked, &y[ch * hw..][..hw], &dy[ch * hw..][..hw]);
                let inv = 1.0 / (var + self.eps).sqrt();
                let sum_dy = reduce::sum(&masked);
                // Σ dy·x̂ = (Σ dy·x − μ·Σ dy)/σ
                let sum_dy_xhat = (reduce::dot(&masked, xs) - mean * sum_dy) * inv;
                let k = self.gamma[ch] * inv;
                // Per image: dx = γ/σ · (dy − mean(dy) − x̂·mean(dy·x̂)) = k·dy − a·x − s.
                // Running statistics: dx = k·dy.
                let (a, s) = if per_image {
                    let (m_dy, m_dy_xhat) = (sum_dy / hw as f32, sum_dy_xhat / hw as f32);
                    (k * inv * m_dy_xhat, k * (m_dy - mean * inv * m_dy_xhat))
                } else {
                    (0.0, 0.0)
                };
                if !accumulate {
                    dxs.fill(0.0);
                }
                add_affine2(dxs, &masked, xs, k, -a, -s);
                sums.push((sum_dy_xhat, sum_dy));
            }
            Ok(sums)
        })?;
        for (ch, (g, b)) in parts.concat().into_iter().enumerate() {
            dgamma[ch] += g;
            dbeta[ch] += b;
        }
        Ok(())
    }
}

/// y = max(0, k·x + t), elementwise.
fn affine_relu(y: &mut [f32], x: &[f32], k: f32, t: f32) {
    let n = y.len();
    let x = &x[..n];
    for i in 0..n {
        y[i] = (x[i] * k + t).max(0.0);
    }
}

/// m = dy where y > 0, else 0 (the ReLU's backward). Plain slices and indices, so
/// that the loop vectorises.
fn relu_mask(m: &mut [f32], y: &[f32], dy: &[f32]) {
    let n = m.len();
    let (y, dy) = (&y[..n], &dy[..n]);
    for i in 0..n {
        // Both loads unconditional: a select, not a branch.
        let (y, d) = (y[i], dy[i]);
        m[i] = if y > 0.0 { d } else { 0.0 };
    }
}

/// d += p·u + q·v + r, elementwise.
fn add_affine2(d: &mut [f32], u: &[f32], v: &[f32], p: f32, q: f32, r: f32) {
    let n = d.len();
    let (u, v) = (&u[..n], &v[..n]);
    for i in 0..n {
        d[i] += p * u[i] + q * v[i] + r;
    }
}

/// The layer's parameter slices.
struct LayerParams<'a> {
    n1w: &'a [f32],
    n1b: &'a [f32],
    c1w: &'a [f32],
    n2w: &'a [f32],
    n2b: &'a [f32],
    c2w: &'a [f32],
}

fn layer_params<'a>(p: &[&'a [f32]], l: usize) -> LayerParams<'a> {
    let q = &p[l * PER_LAYER..(l + 1) * PER_LAYER];
    LayerParams {
        n1w: q[0],
        n1b: q[1],
        c1w: q[2],
        n2w: q[3],
        n2b: q[4],
        c2w: q[5],
    }
}

/// dst (m × n, row stride `stride`) = a · b, or += with `accumulate`. On several
/// threads b's columns are split, each part multiplying into its own buffer (so each
/// thread packs only its share of b, the larger operand here) and the parts are copied
/// into place after.
fn gemm_by_columns(
    threads: usize,
    dst: &mut [f32],
    stride: usize,
    accumulate: bool,
    a: MatRef,
    b: MatRef,
) -> Result<()> {
    if threads <= 1 {
        return sgemm_rows(dst, stride, accumulate, a, b);
    }
    let parts = for_each_part(threads, b.cols, &mut [], 0, |cols, _| {
        let mut out = vec![0f32; a.rows * cols.len()];
        let part = MatRef {
            data: &b.data[cols.start * b.col_stride..],
            cols: cols.len(),
            ..b
        };
        sgemm(&mut out, false, a, part)?;
        Ok((cols, out))
    })?;
    for (cols, out) in parts {
        let width = cols.len();
        for (i, src) in out.chunks_exact(width.max(1)).enumerate() {
            let d = &mut dst[i * stride + cols.start..][..width];
            if accumulate {
                d.iter_mut().zip(src).for_each(|(d, s)| *d += s);
            } else {
                d.copy_from_slice(src);
            }
        }
    }
    Ok(())
}

impl DenseBlockOp {
    /// The two norms of layer `l`.
    fn norms<'a>(&'a self, l: usize, p: &LayerParams<'a>) -> [ImageNorm<'a>; 2] {
        let fixed = |which: usize| self.running.as_ref().map(|r| r[l][which].as_slice());
        [
            ImageNorm {
                gamma: p.n1w,
                beta: p.n1b,
                eps: self.eps,
                fixed: fixed(0),
            },
            ImageNorm {
                gamma: p.n2w,
                beta: p.n2b,
                eps: self.eps,
                fixed: fixed(1),
            },
        ]
    }

    /// Layer `l`'s bottleneck for one image whose features (its first channels at
    /// least) are `f`: norm1's output into `a1` (c·hw), conv1's into `z1`, norm2's
    /// into `a2` (inner·hw each); returns the norms' statistics. With `stats`, the
    /// norms use those (the forward's) instead of computing them.
    #[allow(clippy::too_many_arguments)]
    fn bottleneck(
        &self,
        l: usize,
        p: &LayerParams,
        f: &[f32],
        a1: &mut [f32],
        z1: &mut [f32],
        a2: &mut [f32],
        stats: Option<(&[MeanVar], &[MeanVar])>,
    ) -> Result<(Stats, Stats)> {
        let g = &self.geo;
        let (c, hw, th) = (g.channels_in(l), g.hw(), self.threads);
        let [mut n1, mut n2] = self.norms(l, p);
        if let Some((s1, s2)) = stats {
            (n1.fixed, n2.fixed) = (Some(s1), Some(s2));
        }
        let s1 = n1.forward(th, &f[..c * hw], hw, a1)?;
        // z1 (inner, hw) = W1 (inner, c) · a1 (c, hw)
        let w1 = MatRef::rows(p.c1w, g.inner, c);
        gemm_by_columns(th, z1, hw, false, w1, MatRef::rows(a1, c, hw))?;
        let s2 = n2.forward(th, z1, hw, a2)?;
        Ok((s1, s2))
    }

    fn forward(&self, x: &[f32], p: &[&[f32]]) -> Result<(Vec<f32>, Vec<Saved>)> {
        let g = self.geo;
        let (n, hw, ct) = (g.n, g.hw(), g.total());
        let (block, image) = (g.c0 * hw, ct * hw);
        let mut f = vec![0f32; n * image];
        for b in 0..n {
            f[b * image..][..block].copy_from_slice(&x[b * block..][..block]);
        }
        let bottleneck = g.inner * hw;
        let mut a1 = vec![0f32; g.channels_in(g.layers - 1) * hw];
        let (mut z1, mut a2) = (vec![0f32; n * bottleneck], vec![0f32; n * bottleneck]);
        let conv2 = g.conv2();
        let mut saved = Vec::with_capacity(g.layers);
        for l in 0..g.layers {
            let lp = layer_params(p, l);
            let c = g.channels_in(l);
            let mut s = Saved::default();
            for b in 0..n {
                let (head, new) = f[b * image..][..image].split_at_mut(c * hw);
                let (z1b, a2b) = (
                    &mut z1[b * bottleneck..][..bottleneck],
                    &mut a2[b * bottleneck..][..bottleneck],
                );
                let (s1, s2) = self.bottleneck(l, &lp, head, &mut a1[..c * hw], z1b, a2b, None)?;
                conv2.forward_image(self.threads, a2b, lp.c2w, &mut new[..g.growth * hw])?;
                s.stats1.extend(s1);
                s.stats2.extend(s2);
            }
            if self.keep {
                s.z1 = std::mem::replace(&mut z1, vec![0f32; n * bottleneck]);
                s.a2 = std::mem::replace(&mut a2, vec![0f32; n * bottleneck]);
            }
            saved.push(s);
        }
        Ok((f, saved))
    }

    /// The input gradient (N, c0, H·W) and every parameter's gradient, in the order of
    /// `params`.
    fn backward(
        &self,
        f: &[f32],
        grad: &[f32],
        p: &[&[f32]],
        saved: &[Saved],
    ) -> Result<(Vec<f32>, Vec<Vec<f32>>)> {
        let g = self.geo;
        let (n, hw, ct, th) = (g.n, g.hw(), g.total(), self.threads);
        let image = ct * hw;
        if saved.len() != g.layers {
            bail!("dense-block: backward without the forward's statistics")
        }
        let mut df = grad.to_vec();
        let mut dp: Vec<Vec<f32>> = p.iter().map(|s| vec![0f32; s.len()]).collect();
        let bottleneck = g.inner * hw;
        let cmax = g.channels_in(g.layers - 1);
        let (mut a1, mut da1) = (vec![0f32; cmax * hw], vec![0f32; cmax * hw]);
        let (mut z1_buf, mut a2_buf) = (vec![0f32; bottleneck], vec![0f32; bottleneck]);
        let (mut da2, mut dz1) = (vec![0f32; bottleneck], vec![0f32; bottleneck]);
        let mut dy = vec![0f32; g.growth * hw];
        let conv2 = g.conv2();
        for l in (0..g.layers).rev() {
            let lp = layer_params(p, l);
            let [n1, n2] = self.norms(l, &lp);
            let c = g.channels_in(l);
            let s = &saved[l];
            let base = l * PER_LAYER;
            for b in 0..n {
                let fb = &f[b * image..][..image];
                let (s1, s2) = (&s.stats1[b * c..][..c], &s.stats2[b * g.inner..][..g.inner]);
                let a1 = &mut a1[..c * hw];
                // norm1's output (conv1's weight gradient needs it) and, when the
                // forward kept none, the rest of the bottleneck.
                let (z1, a2): (&[f32], &[f32]) = if s.z1.is_empty() {
                    let st = Some((s1, s2));
                    self.bottleneck(l, &lp, fb, a1, &mut z1_buf, &mut a2_buf, st)?;
                    (&z1_buf, &a2_buf)
                } else {
                    let fixed = ImageNorm {
                        fixed: Some(s1),
                        ..n1
                    };
                    fixed.forward(th, &fb[..c * hw], hw, a1)?;
                    (
                        &s.z1[b * bottleneck..][..bottleneck],
                        &s.a2[b * bottleneck..][..bottleneck],
                    )
                };
                dy.copy_from_slice(&df[b * image + c * hw..][..g.growth * hw]);
                conv2.backward_image(th, a2, lp.c2w, &dy, &mut dp[base + 5], &mut da2)?;
                let (dn2w, rest) = dp[base + 3..].split_at_mut(1);
                n2.backward(
                    th,
                    z1,
                    a2,
                    &da2,
                    s2,
                    &mut dz1,
                    false,
                    &mut dn2w[0],
                    &mut rest[0],
                )?;
                // dW1 += dZ1 · a1ᵀ by columns of dW1; dA1 = W1ᵀ · dZ1 by rows of dA1.
                let a1 = &a1[..];
                let dz = MatRef::rows(&dz1, g.inner, hw);
                let a1t = MatRef::rows(a1, c, hw).t();
                gemm_by_columns(th, &mut dp[base + 2], c, true, dz, a1t)?;
                let w1 = lp.c1w;
                let da1 = &mut da1[..c * hw];
                for_each_part(th, c, da1, hw, |rows, d| {
                    let wt = MatRef::rows(w1, g.inner, c).t();
                    let wt = MatRef {
                        data: &w1[rows.start..],
                        rows: rows.len(),
                        ..wt
                    };
                    sgemm(d, false, wt, MatRef::rows(&dz1, g.inner, hw))
                })?;
                let (dn1w, rest) = dp[base..].split_at_mut(1);
                let dfb = &mut df[b * image..][..c * hw];
                n1.backward(
                    th,
                    &fb[..c * hw],
                    a1,
                    da1,
                    s1,
                    dfb,
                    true,
                    &mut dn1w[0],
                    &mut rest[0],
                )?;
            }
        }
        let block = g.c0 * hw;
        let mut dx = vec![0f32; n * block];
        for b in 0..n {
            dx[b * block..][..block].copy_from_slice(&df[b * image..][..block]);
        }
        Ok((dx, dp))
    }

    /// Runs `f` with the parameters' f32 data.
    fn with_params<R>(&self, f: impl FnOnce(&[&[f32]]) -> Result<R>) -> Result<R> {
        let guards: Vec<_> = self.params.iter().map(|t| t.storage_and_layout()).collect();
        let slices = guards
            .iter()
            .map(|(s, l)| cpu_f32(s, l))
            .collect::<Result<Vec<_>>>()?;
        f(&slices)
    }
}

impl CustomOp2 for DenseBlockOp {
    fn name(&self) -> &'static str {
        "dense-block"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        _s2: &CpuStorage,
        _l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32_contiguous(s1, l1, self.name())?;
        let g = self.geo;
        if x.len() != g.n * g.c0 * g.hw() {
            bail!("dense-block: {} inputs for {:?}", x.len(), g)
        }
        let (f, saved) = self.with_params(|p| self.forward(x, p))?;
        *self.saved.lock().unwrap_or_else(|e| e.into_inner()) = saved;
        Ok((CpuStorage::F32(f), Shape::from((g.n, g.total(), g.h, g.w))))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        _anchor: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let g = self.geo;
        let saved = self.saved.lock().unwrap_or_else(|e| e.into_inner());
        let (dx, dp) = with_f32(res, |f| {
            with_f32(grad, |d| {
                if d.len() != f.len() {
                    bail!("dense-block: {} gradients for {} outputs", d.len(), f.len())
                }
                self.with_params(|p| self.backward(f, d, p, &saved))
            })
        })?;
        for (param, d) in self.params.iter().zip(dp) {
            self.sink
                .push(param, Tensor::from_vec(d, param.shape(), param.device())?);
        }
        let dx = Tensor::from_vec(dx, (g.n, g.c0, g.h, g.w), res.device())?;
        Ok((Some(dx), None))
    }
}

/// Whether [`forward`] runs on this input (f32 on the CPU).
pub(crate) fn supported(x: &Tensor) -> bool {
    x.device().is_cpu() && x.dtype() == DType::F32
}

/// Per-channel (mean, variance) pairs of a norm's running statistics.
fn running_pairs(norm: &Norm) -> Result<Vec<MeanVar>> {
    let (m, v) = norm.running();
    Ok(m.to_vec1::<f32>()?
        .into_iter()
        .zip(v.to_vec1::<f32>()?)
        .collect())
}

/// The dense block `layers` on `x` (N, C0, H, W): (N, C0 + L·growth, H, W). With
/// `update` (a training forward) the per-image statistics move the running ones, and
/// the bottleneck activations are kept for backward. `threads` overrides the thread
/// count ([`op_threads`] for large enough feature maps). Parameter gradients go to
/// `sink`.
pub(crate) fn forward(
    x: &Tensor,
    layers: &[LayerRefs],
    stats: NormStats,
    update: bool,
    threads: Option<usize>,
    sink: &SideGrads,
) -> Result<Tensor> {
    let (n, c0, h, w) = x.dims4()?;
    let Some(first) = layers.first() else {
        return Ok(x.clone());
    };
    let (inner, growth) = (first.conv1.weight().dim(0)?, first.conv2.weight().dim(0)?);
    let geo = Geometry {
        n,
        c0,
        h,
        w,
        growth,
        inner,
        layers: layers.len(),
    };
    let mut params = Vec::with_capacity(layers.len() * PER_LAYER);
    for (l, m) in layers.iter().enumerate() {
        let c = geo.channels_in(l);
        let want = [
            vec![c],
            vec![c],
            vec![inner, c, 1, 1],
            vec![inner],
            vec![inner],
            vec![growth, inner, 3, 3],
        ];
        let got = [
            m.norm1.weight(),
            m.norm1.bias(),
            m.conv1.weight(),
            m.norm2.weight(),
            m.norm2.bias(),
            m.conv2.weight(),
        ];
        for (t, want) in got.into_iter().zip(want) {
            if t.dims() != want.as_slice() {
                bail!(
                    "dense-block: layer {l} has a {:?} parameter where {want:?} belongs",
                    t.dims()
                )
            }
            params.push(t.contiguous()?);
        }
    }
    let running = match stats {
        NormStats::Running => Some(
            layers
                .iter()
                .map(|m| Ok([running_pairs(m.norm1)?, running_pairs(m.norm2)?]))
                .collect::<Result<Vec<_>>>()?,
        ),
        NormStats::PerImage => None,
    };
    if update && !sink.is_empty() {
        tracing::warn!(
            "a dense block's parameter gradients were never collected after backward; dropped"
        );
        sink.clear();
    }
    let saved = Arc::new(Mutex::new(vec![]));
    let op = DenseBlockOp {
        geo,
        params,
        running,
        eps: first.norm1.eps() as f32,
        keep: update,
        threads: match threads {
            Some(t) => t.max(1),
            None if c0 * h * w >= MIN_VALUES_FOR_THREADS => op_threads(),
            None => 1,
        },
        saved: saved.clone(),
        sink: sink.clone(),
    };
    let anchor = Var::zeros(1, DType::F32, x.device())?;
    let y = x.contiguous()?.apply_op2(anchor.as_tensor(), op)?;
    if update && stats == NormStats::PerImage {
        let saved = saved.lock().unwrap_or_else(|e| e.into_inner());
        let dev = x.device();
        for (l, (m, s)) in layers.iter().zip(saved.iter()).enumerate() {
            for (norm, st, c) in [
                (m.norm1, &s.stats1, geo.channels_in(l)),
                (m.norm2, &s.stats2, inner),
            ] {
                let mean: Vec<f32> = st.iter().map(|p| p.0).collect();
                let var: Vec<f32> = st.iter().map(|p| p.1).collect();
                norm.update_running(
                    &Tensor::from_vec(mean, (n, c), dev)?,
                    &Tensor::from_vec(var, (n, c), dev)?,
                    n * h * w,
                )?;
            }
        }
    }
    Ok(y)
}
