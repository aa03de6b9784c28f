//! A strided "valid" convolution on channels-last tensors as im2col + one matmul
//! (NatureCNN's 8×8/4, 4×4/2 and 3×3/1 layers).
//!
//! candle 0.11's `conv2d` backward goes through `conv_transpose2d`, which is slow on the
//! CPU for strides above 1 (`armada bench sac`: NatureCNN updates were 13× slower than
//! PyTorch), and building the patch matrix from candle's `narrow`/`permute`/`cat` costs
//! more than the convolution (many small strided copies). Here the patch matrix comes
//! from a custom op: on channels-last input every (sample, output row, output column,
//! kernel row) is one contiguous run of k·C floats, so im2col is a loop of slice
//! copies, and its backward (col2im) the matching loop of slice additions. The
//! convolution itself is one matmul, whose backward candle already does well.
//!
//! The weights keep candle's `(C_out, C_in, k, k)` layout (and `candle_nn::conv2d`'s
//! names and initialisation), so the layer is a drop-in for a `Conv2d`. Off the CPU
//! (the `cuda` feature) it falls back to candle's `conv2d`.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use candle_nn::Conv2d;

/// A k×k convolution with stride s, no padding, bias.
pub struct StridedConv {
    kernel: usize,
    stride: usize,
    weight: Tensor,
    bias: Option<Tensor>,
}

impl StridedConv {
    /// Wraps a candle convolution (its weights are shared, not copied).
    pub fn new(conv: &Conv2d, stride: usize) -> Result<Self> {
        let (_, _, kh, kw) = conv.weight().dims4()?;
        if kh != kw || stride == 0 {
            return Err(candle_core::Error::Msg(format!(
                "StridedConv needs a square kernel and a stride ≥ 1, got {kh}×{kw} with \
                 stride {stride}"
            )));
        }
        Ok(Self {
            kernel: kh,
            stride,
            weight: conv.weight().clone(),
            bias: conv.bias().cloned(),
        })
    }

    /// Output side of an input side `n` (at least the kernel).
    pub fn out_side(&self, n: usize) -> usize {
        (n - self.kernel) / self.stride + 1
    }

    /// (B, H, W, C_in) → (B, H_out, W_out, C_out), channels last.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (n, h, w, c) = x.dims4()?;
        let k = self.kernel;
        if h < k || w < k {
            return Err(candle_core::Error::Msg(format!(
                "a {h}×{w} input is smaller than the {k}×{k} kernel"
            )));
        }
        let (ho, wo) = (self.out_side(h), self.out_side(w));
        let out_c = self.weight.dim(0)?;
        if !x.device().is_cpu() {
            let y = x
                .permute((0, 3, 1, 2))?
                .conv2d(&self.weight, 0, self.stride, 1, 1)?;
            let y = match &self.bias {
                Some(b) => y.broadcast_add(&b.reshape((1, out_c, 1, 1))?)?,
                None => y,
            };
            return y.permute((0, 2, 3, 1));
        }
        let cols = im2col_nhwc(x, k, self.stride)?;
        // Weight rows in the patch order (ky, kx, c).
        let wm = self
            .weight
            .permute((2, 3, 1, 0))?
            .contiguous()?
            .reshape((k * k * c, out_c))?;
        let mut y = cols.matmul(&wm)?;
        if let Some(b) = &self.bias {
            y = y.broadcast_add(b)?;
        }
        y.reshape((n, ho, wo, out_c))
    }
}

/// The patch matrix of a k×k, stride-s "valid" convolution of a channels-last tensor
/// (B, H, W, C) → (B·H_out·W_out, k·k·C), rows in (b, oy, ox) order, columns in
/// (ky, kx, c) order; differentiable (CPU only).
pub fn im2col_nhwc(x: &Tensor, kernel: usize, stride: usize) -> Result<Tensor> {
    let (n, h, w, c) = x.dims4()?;
    if h < kernel || w < kernel || stride == 0 {
        return Err(candle_core::Error::Msg(format!(
            "im2col of a {h}×{w} input with a {kernel}×{kernel} kernel, stride {stride}"
        )));
    }
    x.contiguous()?.apply_op1(Im2Col {
        kernel,
        stride,
        input: (n, h, w, c),
    })
}

/// (B, H, W, C) → (B·H_out·W_out, k·k·C), rows in (b, oy, ox), columns in (ky, kx, c).
#[derive(Clone, Copy)]
struct Im2Col {
    kernel: usize,
    stride: usize,
    input: (usize, usize, usize, usize),
}

impl Im2Col {
    fn out(&self) -> (usize, usize) {
        let (_, h, w, _) = self.input;
        (
            (h - self.kernel) / self.stride + 1,
            (w - self.kernel) / self.stride + 1,
        )
    }

    /// Calls `f(patch_offset, input_offset, len)` for every contiguous run.
    fn runs(&self, mut f: impl FnMut(usize, usize, usize)) {
        let (n, h, w, c) = self.input;
        let (k, s) = (self.kernel, self.stride);
        let (ho, wo) = self.out();
        let run = k * c;
        let mut p = 0;
        for b in 0..n {
            for oy in 0..ho {
                for ox in 0..wo {
                    for ky in 0..k {
                        let i = ((b * h + oy * s + ky) * w + ox * s) * c;
                        f(p, i, run);
                        p += run;
                    }
                }
            }
        }
    }
}

fn f32_slice<'a>(storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let CpuStorage::F32(v) = storage else {
        return Err(candle_core::Error::Msg("im2col expects f32".into()));
    };
    let Some((a, b)) = layout.contiguous_offsets() else {
        return Err(candle_core::Error::Msg(
            "im2col expects a contiguous tensor".into(),
        ));
    };
    Ok(&v[a..b])
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col-nhwc"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(storage, layout)?;
        let (n, _, _, c) = self.input;
        let (ho, wo) = self.out();
        let cols = self.kernel * self.kernel * c;
        let mut out = vec![0f32; n * ho * wo * cols];
        self.runs(|p, i, len| out[p..p + len].copy_from_slice(&x[i..i + len]));
        Ok((CpuStorage::F32(out), Shape::from((n * ho * wo, cols))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let g = grad.contiguous()?.apply_op1_no_bwd(&Col2Im(*self))?;
        Ok(Some(g))
    }
}

/// The adjoint of [`Im2Col`]: patch gradients summed back onto the input.
struct Col2Im(Im2Col);

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im-nhwc"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = f32_slice(storage, layout)?;
        let (n, h, w, c) = self.0.input;
        let mut out = vec![0f32; n * h * w * c];
        self.0.runs(|p, i, len| {
            for (o, v) in out[i..i + len].iter_mut().zip(&g[p..p + len]) {
                *o += v;
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((n, h, w, c))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};
    use candle_nn::{Conv2dConfig, Module, VarBuilder, VarMap};

    /// Forward and both gradients equal candle's conv2d on NCHW, for NatureCNN's three
    /// layer shapes (and an input side that leaves rows unread).
    #[test]
    fn matches_candle_conv2d_forward_and_backward() {
        let dev = Device::Cpu;
        for (i, (cin, cout, k, s, side)) in [(3, 4, 8, 4, 20), (4, 5, 4, 2, 9), (5, 3, 3, 1, 6)]
            .into_iter()
            .enumerate()
        {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let cfg = Conv2dConfig {
                stride: s,
                ..Default::default()
            };
            let conv = candle_nn::conv2d(cin, cout, k, cfg, vb.pp(i.to_string())).unwrap();
            let ours = StridedConv::new(&conv, s).unwrap();
            let x =
                Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, cin, side, side), &dev).unwrap())
                    .unwrap();
            let want = conv.forward(x.as_tensor()).unwrap();
            let got = ours
                .forward(&x.as_tensor().permute((0, 2, 3, 1)).unwrap())
                .unwrap()
                .permute((0, 3, 1, 2))
                .unwrap();
            assert_eq!(want.dims(), got.dims(), "layer {i}");
            let diff = |a: &Tensor, b: &Tensor| -> f32 {
                (a - b)
                    .unwrap()
                    .abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar()
                    .unwrap()
            };
            assert!(diff(&want, &got) < 1e-4, "layer {i} forward");
            // A fixed random projection of the output as the loss.
            let r = Tensor::randn(0f32, 1.0, want.dims(), &dev).unwrap();
            let gw = (&want * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let gg = (&got * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let w = conv.weight();
            assert!(
                diff(
                    gw.get(x.as_tensor()).unwrap(),
                    gg.get(x.as_tensor()).unwrap()
                ) < 1e-3,
                "layer {i} input gradient"
            );
            assert!(
                diff(gw.get(w).unwrap(), gg.get(w).unwrap()) < 1e-3,
                "layer {i} weight gradient"
            );
            let b = conv.bias().unwrap();
            assert!(
                diff(gw.get(b).unwrap(), gg.get(b).unwrap()) < 1e-3,
                "layer {i} bias gradient"
            );
        }
    }
}
