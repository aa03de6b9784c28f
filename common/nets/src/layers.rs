//! Layers with the behaviour the push-grasp networks need and candle 0.11 lacks:
//! a convolution that is im2col + matmul (on the CPU one fused op,
//! [`super::conv_nchw`]), a normalisation that can use per-image statistics (what
//! the reference's batch-of-1 train-mode BatchNorm computes, but batchable), and a
//! 3×3/2 max pool with a backward pass.

use candle_core::{D, Device, Result, Tensor, Var};
use candle_nn::{Init, VarBuilder};

use super::conv_nchw::conv_nchw;
use super::im2col::im2col_nchw;
use super::image_norm;

/// How BatchNorm layers compute their statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NormStats {
    /// Statistics of each image on its own (the reference keeps BatchNorm in train mode
    /// with batch size 1, which is exactly this).
    PerImage,
    /// The running statistics (eval mode).
    Running,
}

/// BatchNorm2d with torchvision parameter names (`weight`, `bias`, `running_mean`,
/// `running_var`).
#[derive(Debug, Clone)]
pub struct Norm {
    weight: Tensor,
    bias: Tensor,
    running_mean: Var,
    running_var: Var,
    eps: f64,
    momentum: f64,
}

impl Norm {
    pub fn new(channels: usize, vb: VarBuilder) -> Result<Self> {
        let weight = vb.get_with_hints(channels, "weight", Init::Const(1.0))?;
        let bias = vb.get_with_hints(channels, "bias", Init::Const(0.0))?;
        let rm = vb.get_with_hints(channels, "running_mean", Init::Const(0.0))?;
        let rv = vb.get_with_hints(channels, "running_var", Init::Const(1.0))?;
        Ok(Self {
            weight,
            bias,
            running_mean: Var::from_tensor(&rm)?,
            running_var: Var::from_tensor(&rv)?,
            eps: 1e-5,
            momentum: 0.1,
        })
    }

    /// Normalises `x` (N, C, H, W). With `update_running`, the running statistics move
    /// towards the batch's (PyTorch momentum 0.1, unbiased variance).
    pub fn forward(&self, x: &Tensor, stats: NormStats, update_running: bool) -> Result<Tensor> {
        self.apply(x, stats, update_running, false)
    }

    /// relu(forward(x)), fused into the normalisation on the CPU.
    pub fn forward_relu(
        &self,
        x: &Tensor,
        stats: NormStats,
        update_running: bool,
    ) -> Result<Tensor> {
        self.apply(x, stats, update_running, true)
    }

    fn apply(
        &self,
        x: &Tensor,
        stats: NormStats,
        update_running: bool,
        relu: bool,
    ) -> Result<Tensor> {
        let (n, c, h, w) = x.dims4()?;
        let fused = image_norm::supported(x);
        if stats == NormStats::PerImage && fused {
            // One fused op each way on the CPU (see `image_norm`).
            if update_running {
                let (mean, var) = image_norm::image_stats(x)?;
                self.update_running(&mean, &var, n * h * w)?;
            }
            return image_norm::image_norm(x, &self.weight, &self.bias, self.eps, relu);
        }
        let y = if stats == NormStats::Running {
            // Folded into one per-channel scale and shift.
            let scale =
                (&self.weight / (self.running_var.as_detached_tensor() + self.eps)?.sqrt()?)?;
            let shift = (&self.bias - (self.running_mean.as_detached_tensor() * &scale)?)?;
            if fused {
                return image_norm::channel_affine(x, &scale, &shift, relu);
            }
            x.broadcast_mul(&scale.reshape((1, c, 1, 1))?)?
                .broadcast_add(&shift.reshape((1, c, 1, 1))?)?
        } else {
            // Per-image statistics, op by op (off the CPU).
            let flat = x.reshape((n, c, h * w))?;
            let mean = flat.mean_keepdim(D::Minus1)?;
            let centred = flat.broadcast_sub(&mean)?;
            let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
            let xn = centred
                .broadcast_div(&(&var + self.eps)?.sqrt()?)?
                .reshape((n, c, h, w))?;
            if update_running {
                self.update_running(&mean.flatten_from(1)?, &var.flatten_from(1)?, n * h * w)?;
            }
            xn.broadcast_mul(&self.weight.reshape((1, c, 1, 1))?)?
                .broadcast_add(&self.bias.reshape((1, c, 1, 1))?)?
        };
        if relu { y.relu() } else { Ok(y) }
    }

    /// γ (C).
    pub(crate) fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// β (C).
    pub(crate) fn bias(&self) -> &Tensor {
        &self.bias
    }

    pub(crate) fn eps(&self) -> f64 {
        self.eps
    }

    /// The running mean and (unbiased) variance, detached.
    pub(crate) fn running(&self) -> (Tensor, Tensor) {
        (
            self.running_mean.as_detached_tensor(),
            self.running_var.as_detached_tensor(),
        )
    }

    /// Moves the running statistics towards a batch's, given each image's mean and
    /// biased variance per channel ((N, C) each) over `count` values per channel.
    pub(crate) fn update_running(&self, mean: &Tensor, var: &Tensor, count: usize) -> Result<()> {
        let count = count as f64;
        let batch_mean = mean.detach().mean(0)?;
        // Variance over the whole batch: E[var_i] + Var[mean_i].
        let within = var.detach().mean(0)?;
        let between = mean.detach().broadcast_sub(&batch_mean)?.sqr()?.mean(0)?;
        let unbiased = ((within + between)? * (count / (count - 1.0).max(1.0)))?;
        let rm = ((self.running_mean.as_tensor() * (1.0 - self.momentum))?
            + (batch_mean * self.momentum)?)?;
        let rv = ((self.running_var.as_tensor() * (1.0 - self.momentum))?
            + (unbiased * self.momentum)?)?;
        self.running_mean.set(&rm)?;
        self.running_var.set(&rv)
    }
}

/// A bias-free 2-D convolution (every convolution of DenseNet and the VPG head).
#[derive(Debug, Clone)]
pub struct Conv {
    weight: Tensor,
    kernel: usize,
    stride: usize,
    padding: usize,
}

impl Conv {
    /// Kaiming-normal initialisation (fan-in, gain √2), as torchvision's DenseNet.
    pub fn new(
        in_c: usize,
        out_c: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let fan_in = (in_c * kernel * kernel) as f64;
        let std = (2.0 / fan_in).sqrt();
        let weight = vb.get_with_hints(
            (out_c, in_c, kernel, kernel),
            "weight",
            Init::Randn {
                mean: 0.0,
                stdev: std,
            },
        )?;
        Ok(Self {
            weight,
            kernel,
            stride,
            padding,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_with(x, &self.weight)
    }

    /// The (O, C, k, k) kernel.
    pub(crate) fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// For an input that stands for one plane copied into every input channel (the
    /// reference feeds depth as three identical channels): the convolution with the
    /// kernel summed over input channels, which is exactly equal and costs a third.
    pub fn forward_replicated(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_with(x, &self.weight.sum_keepdim(1)?)
    }

    fn forward_with(&self, x: &Tensor, weight: &Tensor) -> Result<Tensor> {
        if image_norm::supported(x) {
            // One fused op each way on the CPU (see `conv_nchw`).
            return conv_nchw(x, weight, self.stride, self.padding);
        }
        let (n, c, h, w) = x.dims4()?;
        let out_c = weight.dim(0)?;
        if self.kernel == 1 && self.stride == 1 && self.padding == 0 {
            // A 1×1 convolution is a matmul over channels.
            let wm = weight.reshape((out_c, c))?;
            let y = wm.broadcast_matmul(&x.reshape((n, c, h * w))?)?;
            return y.reshape((n, out_c, h, w));
        }
        if x.device().is_cpu() {
            // Any kernel, stride and padding: the patch matrix op and one matmul.
            let (k, s, p) = (self.kernel, self.stride, self.padding);
            let (ho, wo) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
            let cols = im2col_nchw(x, k, s, p)?;
            let wm = weight.reshape((out_c, c * k * k))?;
            return wm.broadcast_matmul(&cols)?.reshape((n, out_c, ho, wo));
        }
        if self.stride == 1 && 2 * self.padding + 1 == self.kernel {
            return im2col_conv(x, weight, self.kernel, self.padding);
        }
        x.conv2d(weight, self.padding, self.stride, 1, 1)
    }
}

/// A "same" stride-1 convolution as one matmul over a patch matrix. candle 0.11 runs its
/// generic 3×3 kernel at ≈ 7 GFLOP/s on this machine against 50–90 for a matmul
/// (`armada bench net`); the backward pass follows from narrow/stack/matmul. On the
/// CPU [`Conv`] uses the faster patch op of [`super::im2col`]; this form serves other
/// devices.
pub fn im2col_conv(x: &Tensor, weight: &Tensor, kernel: usize, padding: usize) -> Result<Tensor> {
    let (n, c, h, w) = x.dims4()?;
    let out_c = weight.dim(0)?;
    let xp = x
        .pad_with_zeros(2, padding, padding)?
        .pad_with_zeros(3, padding, padding)?;
    let mut patches = Vec::with_capacity(kernel * kernel);
    for dy in 0..kernel {
        for dx in 0..kernel {
            patches.push(xp.narrow(2, dy, h)?.narrow(3, dx, w)?);
        }
    }
    // (N, C, k·k, H, W) → (N, C·k·k, H·W): the row order matches weight (O, C, kh, kw).
    let cols = Tensor::stack(&patches, 2)?.reshape((n, c * kernel * kernel, h * w))?;
    let wm = weight.reshape((out_c, c * kernel * kernel))?;
    wm.broadcast_matmul(&cols)?.reshape((n, out_c, h, w))
}

/// 3×3 max pool, stride 2, padding 1 (DenseNet's stem pool), built from narrow and
/// maximum so that it has a backward pass (candle's has none when kernel ≠ stride).
/// Padding is −∞ as in PyTorch.
pub fn max_pool_3x3_s2(x: &Tensor) -> Result<Tensor> {
    let (n, c, h, w) = x.dims4()?;
    let oh = (h + 2 - 3) / 2 + 1;
    let ow = (w + 2 - 3) / 2 + 1;
    // Pad to 2·o + 2 on each axis (one in front) with a very negative value, so that
    // the three taps 2i, 2i+1, 2i+2 are strided views.
    let ph = 2 * oh + 1 - h;
    let pw = 2 * ow + 1 - w;
    let neg = |shape: (usize, usize, usize, usize), dev: &Device| {
        Tensor::full(f32::MIN, shape, dev)?.to_dtype(x.dtype())
    };
    let dev = x.device();
    let mut parts = vec![neg((n, c, 1, w), dev)?, x.clone()];
    if ph > 0 {
        parts.push(neg((n, c, ph, w), dev)?);
    }
    let xp = Tensor::cat(&parts, 2)?;
    let hp = xp.dim(2)?;
    let mut parts = vec![neg((n, c, hp, 1), dev)?, xp];
    if pw > 0 {
        parts.push(neg((n, c, hp, pw), dev)?);
    }
    let xp = Tensor::cat(&parts, 3)?;
    // Rows: max over the three taps 2i, 2i+1, 2i+2.
    let rows = |t: &Tensor, off: usize| -> Result<Tensor> {
        t.narrow(2, off, 2 * oh)?
            .reshape((n, c, oh, 2, t.dim(3)?))?
            .narrow(3, 0, 1)?
            .squeeze(3)
    };
    let r = rows(&xp, 0)?
        .maximum(&rows(&xp, 1)?)?
        .maximum(&rows(&xp, 2)?)?;
    let cols = |t: &Tensor, off: usize| -> Result<Tensor> {
        t.narrow(3, off, 2 * ow)?
            .reshape((n, c, oh, ow, 2))?
            .narrow(4, 0, 1)?
            .squeeze(4)
    };
    cols(&r, 0)?.maximum(&cols(&r, 1)?)?.maximum(&cols(&r, 2)?)
}

/// 2×2 average pool, stride 2 (DenseNet transitions); candle's has a backward here.
pub fn avg_pool_2x2(x: &Tensor) -> Result<Tensor> {
    x.avg_pool2d(2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::DType;
    use candle_nn::VarMap;

    fn rand(shape: &[usize], seed: u64) -> Tensor {
        use rand::{Rng, SeedableRng};
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| r.random_range(-1.0..1.0)).collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    fn close(a: &Tensor, b: &Tensor, tol: f32) {
        let d = crate::im2col::max_abs_diff(a, b);
        assert!(d <= tol, "max abs difference {d}");
    }

    #[test]
    fn im2col_matches_candle_conv_forward_and_backward() {
        let x = Var::from_tensor(&rand(&[2, 5, 9, 7], 1)).unwrap();
        let w = Var::from_tensor(&rand(&[4, 5, 3, 3], 2)).unwrap();
        let a = im2col_conv(&x, &w, 3, 1).unwrap();
        let b = x.conv2d(&w, 1, 1, 1, 1).unwrap();
        close(&a, &b, 1e-4);
        let ga = a.sqr().unwrap().sum_all().unwrap().backward().unwrap();
        let gb = b.sqr().unwrap().sum_all().unwrap().backward().unwrap();
        close(ga.get(&x).unwrap(), gb.get(&x).unwrap(), 1e-3);
        close(ga.get(&w).unwrap(), gb.get(&w).unwrap(), 1e-3);
    }

    #[test]
    fn max_pool_matches_candle_forward_and_has_the_right_gradient() {
        for (h, w) in [(8, 8), (9, 7), (5, 6)] {
            let x = Var::from_tensor(&rand(&[1, 2, h, w], h as u64)).unwrap();
            let y = max_pool_3x3_s2(&x).unwrap();
            // Reference: pad with −∞ by hand and use candle's pool with stride 2.
            let mut expect = vec![];
            let xv = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let (oh, ow) = ((h - 1) / 2 + 1, (w - 1) / 2 + 1);
            let mut argmax = vec![];
            for c in 0..2 {
                for i in 0..oh {
                    for j in 0..ow {
                        let mut best = (f32::MIN, 0);
                        for di in 0..3 {
                            for dj in 0..3 {
                                let (r, q) = ((2 * i + di) as i64 - 1, (2 * j + dj) as i64 - 1);
                                if r >= 0 && q >= 0 && (r as usize) < h && (q as usize) < w {
                                    let idx = c * h * w + r as usize * w + q as usize;
                                    if xv[idx] > best.0 {
                                        best = (xv[idx], idx);
                                    }
                                }
                            }
                        }
                        expect.push(best.0);
                        argmax.push(best.1);
                    }
                }
            }
            assert_eq!(y.dims(), &[1, 2, oh, ow]);
            assert_eq!(y.flatten_all().unwrap().to_vec1::<f32>().unwrap(), expect);
            // d(sum y)/dx is 1 at every argmax (random values: no ties).
            let g = y.sum_all().unwrap().backward().unwrap();
            let gx = g
                .get(&x)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let mut want = vec![0f32; xv.len()];
            for a in argmax {
                want[a] += 1.0;
            }
            assert_eq!(gx, want);
        }
    }

    #[test]
    fn per_image_norm_equals_batchnorm_train_mode_at_batch_one() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let norm = Norm::new(3, vb.pp("n")).unwrap();
        let vm2 = VarMap::new();
        let bn = candle_nn::batch_norm(
            3,
            candle_nn::BatchNormConfig::default(),
            VarBuilder::from_varmap(&vm2, DType::F32, &Device::Cpu),
        )
        .unwrap();
        let x = rand(&[2, 3, 4, 5], 9);
        let ours = norm.forward(&x, NormStats::PerImage, true).unwrap();
        for i in 0..2 {
            let xi = x.narrow(0, i, 1).unwrap();
            let theirs = candle_nn::ModuleT::forward_t(&bn, &xi, true).unwrap();
            close(&ours.narrow(0, i, 1).unwrap(), &theirs, 1e-4);
        }
        // The running statistics moved off their initial values.
        let rm = norm.running_mean.as_tensor().to_vec1::<f32>().unwrap();
        assert!(rm.iter().any(|v| v.abs() > 1e-6));
    }

    #[test]
    fn running_norm_equals_batchnorm_eval_mode() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let norm = Norm::new(3, vb.pp("n")).unwrap();
        let x = rand(&[2, 3, 4, 5], 4);
        norm.forward(&x, NormStats::PerImage, true).unwrap();
        let (rm, rv) = (norm.running_mean.as_tensor(), norm.running_var.as_tensor());
        let bn = candle_nn::BatchNorm::new(
            3,
            rm.clone(),
            rv.clone(),
            norm.weight.clone(),
            norm.bias.clone(),
            1e-5,
        )
        .unwrap();
        let y = rand(&[2, 3, 4, 5], 5);
        let ours = norm.forward(&y, NormStats::Running, false).unwrap();
        let theirs = candle_nn::ModuleT::forward_t(&bn, &y, false).unwrap();
        close(&ours, &theirs, 1e-5);
    }
}
