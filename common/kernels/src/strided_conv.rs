//! A strided "valid" convolution on channels-last tensors as im2col + one matmul
//! (NatureCNN's 8×8/4, 4×4/2 and 3×3/1 layers).
//!
//! candle 0.11's `conv2d` backward goes through `conv_transpose2d`, which is slow on the
//! CPU for strides above 1 (`armada bench sac`: NatureCNN updates were 13× slower than
//! PyTorch), and building the patch matrix from candle's `narrow`/`permute`/`cat` costs
//! more than the convolution (many small strided copies). Here the patch matrix comes
//! from [`im2col_nhwc`], a custom op of slice copies (its backward the matching slice
//! additions), and the convolution is one matmul.
//!
//! The weights keep candle's `(C_out, C_in, k, k)` layout (and `candle_nn::conv2d`'s
//! names and initialisation), so the layer is a drop-in for a `Conv2d`. Off the CPU
//! (the `cuda` feature) it falls back to candle's `conv2d`.

use super::conv_relu::conv_relu_nhwc;
use super::im2col::im2col_nhwc;
use candle_core::{DType, Result, Tensor};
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
        let (n, h, w, _) = x.dims4()?;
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
        let mut y = cols.matmul(&self.patch_weight()?)?;
        if let Some(b) = &self.bias {
            y = y.broadcast_add(b)?;
        }
        y.reshape((n, ho, wo, out_c))
    }

    /// The weight with rows in the patch order (ky, kx, c): (k·k·C_in, C_out).
    fn patch_weight(&self) -> Result<Tensor> {
        let (out_c, c, k, _) = self.weight.dims4()?;
        self.weight
            .permute((2, 3, 1, 0))?
            .contiguous()?
            .reshape((k * k * c, out_c))
    }

    /// relu(forward(x)): on the CPU, with a bias and f32, one fused op
    /// ([`conv_relu_nhwc`]) that never builds the whole patch matrix.
    pub fn forward_relu(&self, x: &Tensor) -> Result<Tensor> {
        match &self.bias {
            Some(b) if x.device().is_cpu() && x.dtype() == DType::F32 => {
                conv_relu_nhwc(x, &self.patch_weight()?, b, self.kernel, self.stride)
            }
            _ => super::relu::relu(&self.forward(x)?),
        }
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
            let diff = crate::im2col::max_abs_diff;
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
            // The fused ReLU form: forward and the weight gradient.
            let xl = x.as_tensor().permute((0, 2, 3, 1)).unwrap();
            let fused = ours.forward_relu(&xl).unwrap();
            let plain = ours.forward(&xl).unwrap().relu().unwrap();
            assert!(diff(&fused, &plain) < 1e-4, "layer {i} fused forward");
            let r = Tensor::randn(0f32, 1.0, fused.dims(), &dev).unwrap();
            let gf = (&fused * &r)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let gp = (&plain * &r)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for t in [x.as_tensor(), w, b] {
                assert!(
                    diff(gf.get(t).unwrap(), gp.get(t).unwrap()) < 1e-3,
                    "layer {i} fused gradient"
                );
            }
        }
    }
}
